"""Sequential record scanners for damaged ROS1 ``.bag`` and MCAP files.

rosbags needs a bag's index (ROS1: the connection and chunk-info records at ``index_pos``;
MCAP: the footer and summary) to open it, and a truncated or interrupted recording has none.
These scanners walk the records from the start of the file instead, as ``rosbag reindex`` would,
yield every intact message in file order, and stop with a ``Damage`` at the first record that is
cut off or malformed, reporting its byte offset. They are used to locate damage and, in lenient
mode, to deliver the messages before it; intact bags are read through rosbags' ``AnyReader``.
"""

from __future__ import annotations

import bz2
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Iterator

import lz4.frame

__all__ = ["Damage", "ScanConnection", "ScanMessage", "scan_ros1", "scan_mcap"]

_MAX_HEADER = 64 << 20  # a ROS1 record header (message definitions included) never nears this
_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_MCAP_MAGIC = b"\x89MCAP0\r\n"


class Damage(Exception):
    """The first unreadable record: ``offset`` (bytes from the file start) and why."""

    def __init__(self, offset: int, reason: str, messages_before: int) -> None:
        super().__init__(f"byte offset {offset}: {reason}")
        self.offset = offset
        self.reason = reason
        self.messages_before = messages_before
        self.file = ""  #: set by the caller that knows which file was scanned


@dataclass(frozen=True)
class ScanConnection:
    """A topic as declared inside the file."""

    id: int
    topic: str
    msgtype: str  #: normalised, e.g. ``sensor_msgs/msg/Image``
    msgdef: str  #: message definition text
    msgdef_format: str  #: ``msg`` (ROS1 / ros2msg) or ``idl``


@dataclass(frozen=True)
class ScanMessage:
    """One intact message record."""

    connection: ScanConnection
    timestamp: int  #: record (log) time, ns
    data: bytes  #: serialized payload (ROS1 or CDR)
    offset: int  #: byte offset of the record (of its chunk, for chunked records)
    index: int  #: 0-based position among the messages of the file


def _check_magic(head: bytes, magic: bytes, what: str) -> None:
    if head == magic:
        return
    if not head:
        raise Damage(0, "the file is empty", 0)
    if magic.startswith(head):
        raise Damage(0, f"the file ends inside the {what} magic (truncated)", 0)
    raise Damage(0, f"not a {what}: bad magic bytes", 0)


def _normalize(msgtype: str) -> str:
    parts = msgtype.split("/")
    return msgtype if len(parts) == 3 else f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else msgtype


def _fields(buf: bytes, where: int) -> dict[str, bytes]:
    """Parse a ROS1 record header (``len name=value`` fields)."""
    out: dict[str, bytes] = {}
    i = 0
    while i < len(buf):
        if i + 4 > len(buf):
            raise Damage(where, "record header field length cut off", 0)
        (n,) = struct.unpack_from("<I", buf, i)
        i += 4
        if n > len(buf) - i:
            raise Damage(where, f"record header field of {n} bytes overruns its header", 0)
        name, sep, value = buf[i : i + n].partition(b"=")
        if not sep or not name:
            raise Damage(where, "record header field without 'name='", 0)
        out[name.decode("latin-1")] = value
        i += n
    return out


def _u32(fields: dict[str, bytes], name: str, where: int) -> int:
    v = fields.get(name)
    if v is None or len(v) != 4:
        raise Damage(where, f"record header lacks a 4-byte {name!r} field", 0)
    return struct.unpack("<I", v)[0]


def _read_exact(f: BinaryIO, n: int, where: int, what: str, size: int) -> bytes:
    data = f.read(n)
    if len(data) != n:
        raise Damage(where, f"{what} needs {n} bytes but the file ends at byte {size} (truncated)", 0)
    return data


def _ros1_records(buf: bytes, base: int) -> Iterator[tuple[int, dict[str, bytes], bytes]]:
    """(offset in buf, header fields, data) of the records packed in a decompressed chunk."""
    i = 0
    while i < len(buf):
        where = base + i
        if i + 4 > len(buf):
            raise Damage(where, "chunk record cut off", 0)
        (hl,) = struct.unpack_from("<I", buf, i)
        if hl > len(buf) - i - 8:
            raise Damage(where, f"chunk record header length {hl} overruns the chunk", 0)
        fields = _fields(buf[i + 4 : i + 4 + hl], where)
        (dl,) = struct.unpack_from("<I", buf, i + 4 + hl)
        start = i + 8 + hl
        if dl > len(buf) - start:
            raise Damage(where, f"chunk record data length {dl} overruns the chunk", 0)
        yield i, fields, buf[start : start + dl]
        i = start + dl


def _decompress_chunk(fields: dict[str, bytes], data: bytes, where: int) -> bytes:
    comp = fields.get("compression", b"none").decode("latin-1")
    size = _u32(fields, "size", where)
    try:
        if comp == "none":
            raw = data
        elif comp == "lz4":
            raw = lz4.frame.decompress(data)
        elif comp == "bz2":
            raw = bz2.decompress(data)
        else:
            raise Damage(where, f"chunk compression {comp!r} is unknown", 0)
    except (RuntimeError, OSError, ValueError, EOFError) as err:
        raise Damage(where, f"{comp} chunk does not decompress ({err})", 0) from None
    if len(raw) != size:
        raise Damage(where, f"chunk decompresses to {len(raw)} bytes, its header says {size}", 0)
    return raw


def scan_ros1(path: Path) -> Iterator[ScanConnection | ScanMessage]:
    """Yield connections (when first declared) and messages of a ROS1 bag in file order.

    Raises ``Damage`` at the first truncated or malformed record (after yielding what precedes).
    """
    size = path.stat().st_size
    count = 0
    conns: dict[int, ScanConnection] = {}
    with path.open("rb") as f:
        _check_magic(f.read(len(_ROS1_MAGIC)), _ROS1_MAGIC, "ROS1 bag ('#ROSBAG V2.0')")
        index_pos = None
        while True:
            where = f.tell()
            head = f.read(4)
            if not head:
                return
            try:
                if len(head) != 4:
                    raise Damage(where, "record length cut off (truncated)", count)
                (hl,) = struct.unpack("<I", head)
                if hl > _MAX_HEADER or hl > size - where:
                    raise Damage(where, f"record header length {hl} is implausible or runs past the end", count)
                fields = _fields(_read_exact(f, hl, where, "record header", size), where)
                (dl,) = struct.unpack("<I", _read_exact(f, 4, where, "record data length", size))
                op = fields.get("op", b"")
                if len(op) != 1:
                    raise Damage(where, "record header lacks its 'op' code", count)
                if dl > size - f.tell():
                    what = "index record" if index_pos is not None and where >= index_pos else "record"
                    reason = f"{what} (op {op[0]}) needs {dl} data bytes but the file ends at byte {size} (truncated)"
                    raise Damage(where, reason, count)
                data = f.read(dl)
                if op[0] == 0x03:  # bag header: remember where the index starts
                    (ip,) = struct.unpack("<Q", fields.get("index_pos", b"\0" * 8)[:8].ljust(8, b"\0"))
                    index_pos = ip if 0 < ip <= size else None
                    continue
                if index_pos is not None and where >= index_pos and op[0] not in (0x06, 0x07):
                    raise Damage(where, f"record op {op[0]} inside the index section", count)
                if op[0] != 0x05:  # index data, chunk info, connection (index) records
                    if op[0] not in (0x04, 0x06, 0x07):
                        raise Damage(where, f"unknown record op code {op[0]}", count)
                    continue
                raw = _decompress_chunk(fields, data, where)
                for off, rf, rdata in _ros1_records(raw, where):
                    rop = rf.get("op", b"\0")[0]
                    if rop == 0x07:
                        conn = _ros1_connection(rf, rdata, where)
                        if conn.id not in conns:
                            conns[conn.id] = conn
                            yield conn
                    elif rop == 0x02:
                        cid = _u32(rf, "conn", where)
                        t = rf.get("time", b"")
                        if cid not in conns or len(t) != 8:
                            raise Damage(where, f"message record +{off} names unknown connection {cid} or lacks its time", count)
                        sec, nsec = struct.unpack("<II", t)
                        yield ScanMessage(conns[cid], sec * 1_000_000_000 + nsec, rdata, where, count)
                        count += 1
                    else:
                        raise Damage(where, f"unexpected record op {rop} inside the chunk (+{off})", count)
            except struct.error as err:
                raise Damage(where, f"record too short to parse ({err})", count) from None
            except Damage as d:
                raise Damage(d.offset, d.reason, count) from None


def _ros1_connection(rf: dict[str, bytes], rdata: bytes, where: int) -> ScanConnection:
    cid = _u32(rf, "conn", where)
    inner = _fields(rdata, where)
    topic = rf.get("topic", inner.get("topic", b"")).decode("utf-8", "replace")
    msgtype = inner.get("type", b"").decode("utf-8", "replace")
    if not topic or not msgtype:
        raise Damage(where, f"connection record {cid} lacks its topic or type", 0)
    return ScanConnection(cid, topic, _normalize(msgtype), inner.get("message_definition", b"").decode("utf-8", "replace"), "msg")


def _mcap_records(buf: bytes, base: int) -> Iterator[tuple[int, int, bytes]]:
    i = 0
    while i < len(buf):
        if i + 9 > len(buf):
            raise Damage(base + i, "MCAP record cut off", 0)
        op = buf[i]
        (n,) = struct.unpack_from("<Q", buf, i + 1)
        if n > len(buf) - i - 9:
            raise Damage(base + i, f"MCAP record (op {op:#04x}) of {n} bytes overruns its container", 0)
        yield i, op, buf[i + 9 : i + 9 + n]
        i += 9 + n


def _mcap_str(b: bytes, i: int, where: int) -> tuple[str, int]:
    if i + 4 > len(b):
        raise Damage(where, "MCAP string length cut off", 0)
    (n,) = struct.unpack_from("<I", b, i)
    if i + 4 + n > len(b):
        raise Damage(where, "MCAP string overruns its record", 0)
    return b[i + 4 : i + 4 + n].decode("utf-8", "replace"), i + 4 + n


def scan_mcap(path: Path) -> Iterator[ScanConnection | ScanMessage]:
    """Like ``scan_ros1`` for an MCAP file (rosbags' ROS2 mcap storage): file order, stops at damage."""
    size = path.stat().st_size
    schemas: dict[int, tuple[str, str, str]] = {}
    conns: dict[int, ScanConnection] = {}
    count = 0
    with path.open("rb") as f:
        _check_magic(f.read(8), _MCAP_MAGIC, "MCAP file")
        while True:
            where = f.tell()
            head = f.read(9)
            if not head:
                raise Damage(where, "file ends without the MCAP footer (truncated)", count)
            try:
                if len(head) != 9:
                    raise Damage(where, "record length cut off (truncated)", count)
                op = head[0]
                (n,) = struct.unpack_from("<Q", head, 1)
                if n > size - where - 9:
                    raise Damage(where, f"record (op {op:#04x}) needs {n} bytes but the file ends at byte {size} (truncated)", count)
                body = f.read(n)
                if op == 0x02:  # footer
                    return
                items = [(where, op, body)]
                if op == 0x06:
                    items = [(where, o, b) for _, o, b in _mcap_records(_mcap_chunk(body, where), where)]
                for w, o, b in items:
                    if o == 0x03:
                        (sid,) = struct.unpack_from("<H", b, 0)
                        name, i = _mcap_str(b, 2, w)
                        enc, i = _mcap_str(b, i, w)
                        (dn,) = struct.unpack_from("<I", b, i)
                        schemas[sid] = (name, enc, b[i + 4 : i + 4 + dn].decode("utf-8", "replace"))
                    elif o == 0x04:
                        cid, sid = struct.unpack_from("<HH", b, 0)
                        topic, _ = _mcap_str(b, 4, w)
                        if sid not in schemas:
                            raise Damage(w, f"channel {cid} ({topic}) names unknown schema {sid}", count)
                        name, enc, text = schemas[sid]
                        if cid not in conns:
                            conns[cid] = ScanConnection(cid, topic, name, text, "idl" if enc == "ros2idl" else "msg")
                            yield conns[cid]
                    elif o == 0x05:
                        if len(b) < 22:
                            raise Damage(w, "message record shorter than its 22-byte header", count)
                        cid, _, log_time, _ = struct.unpack_from("<HIQQ", b, 0)
                        if cid not in conns:
                            raise Damage(w, f"message names unknown channel {cid}", count)
                        yield ScanMessage(conns[cid], log_time, b[22:], w, count)
                        count += 1
            except struct.error as err:
                raise Damage(where, f"record too short to parse ({err})", count) from None
            except Damage as d:
                raise Damage(d.offset, d.reason, count) from None


def _mcap_chunk(body: bytes, where: int) -> bytes:
    if len(body) < 32:
        raise Damage(where, "MCAP chunk header cut off", 0)
    _, _, usize, crc = struct.unpack_from("<QQQI", body, 0)
    comp, i = _mcap_str(body, 28, where)
    (csize,) = struct.unpack_from("<Q", body, i)
    data = body[i + 8 : i + 8 + csize]
    if len(data) != csize:
        raise Damage(where, "MCAP chunk data overruns its record", 0)
    try:
        if comp == "":
            raw = data
        elif comp == "lz4":
            raw = lz4.frame.decompress(data)
        else:
            raise Damage(where, f"MCAP chunk compression {comp!r} is not supported by the recovery scanner", 0)
    except RuntimeError as err:
        raise Damage(where, f"MCAP chunk does not decompress ({err})", 0) from None
    if len(raw) != usize:
        raise Damage(where, f"MCAP chunk decompresses to {len(raw)} bytes, its header says {usize}", 0)
    if crc and zlib.crc32(raw) != crc:
        raise Damage(where, "MCAP chunk CRC mismatch", 0)
    return raw
