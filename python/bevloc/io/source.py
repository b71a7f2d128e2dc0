"""Open a bag, list its topics and stream its deserialized messages, turning damage into errors.

Intact bags (ROS1 ``.bag`` files, several split files of one recording, or a ROS2 directory
with sqlite3 or mcap storage) are read with rosbags' ``AnyReader``: messages come in record-time
order, one chunk in memory at a time. When rosbags cannot open a bag, or fails part-way through
it, the sequential scanners of ``_recover`` locate the first damaged record; the resulting
``CorruptBagError`` names the file, the byte offset and the message index. With ``lenient=True``
the messages before the damage are still delivered (from the scanner when the index is unusable)
and the error is kept in ``damage`` instead of being raised.
"""

from __future__ import annotations

import logging
import sqlite3
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import yaml
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore

from ..errors import BagError, CorruptBagError
from ._recover import Damage, ScanConnection, ScanMessage, scan_mcap, scan_ros1

__all__ = ["BagSource", "RawMessage", "as_paths"]

log = logging.getLogger(__name__)

#: what rosbags, its decompressors and deserializers raise on damaged input
_READ_ERRORS: tuple[type[BaseException], ...] = (
    AnyReaderError,
    Reader1Error,
    Reader2Error,
    SerdeError,
    TypesysError,
    struct.error,
    ValueError,
    IndexError,
    KeyError,
    AssertionError,
    RuntimeError,
    OSError,
    EOFError,
    sqlite3.DatabaseError,
)


@dataclass(frozen=True)
class RawMessage:
    """A deserialized message and where it came from."""

    topic: str
    msgtype: str  #: normalised type, e.g. ``sensor_msgs/msg/Image``
    timestamp: int  #: bag record time, ns
    msg: Any  #: rosbags message object
    index: int  #: 0-based position in this pass over the selected topics


def as_paths(path: str | Path | Sequence[str | Path]) -> list[Path]:
    """One bag (file or ROS2 directory) or several split ROS1 ``.bag`` files, as Paths."""
    paths = [Path(path)] if isinstance(path, (str, Path)) else [Path(p) for p in path]
    if not paths:
        raise BagError("path: expected a bag file, a ROS2 bag directory or a list of .bag files, got none")
    for p in paths:
        if not p.exists():
            raise BagError(f"{p}: no such bag file or directory")
    if len(paths) > 1 and any(p.suffix != ".bag" for p in paths):
        raise BagError(f"path: several paths must all be ROS1 .bag files, got {[str(p) for p in paths]}")
    return paths


def _kind(p: Path) -> str:
    """``ros1``, ``mcap`` or ``sqlite3``."""
    if p.is_file() and p.suffix == ".bag":
        return "ros1"
    meta = p / "metadata.yaml"
    if p.is_dir() and meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            return "mcap" if info.get("storage_identifier") == "mcap" else "sqlite3"
        except (yaml.YAMLError, KeyError, TypeError) as err:
            raise CorruptBagError(f"{meta}: unreadable rosbag2 metadata ({err})") from None
    raise BagError(f"{p}: not a ROS1 .bag file or a ROS2 bag directory (with metadata.yaml)")


class BagSource:
    """Topic listing and message streaming over one recording (see the module docstring)."""

    def __init__(self, path: str | Path | Sequence[str | Path], lenient: bool = False) -> None:
        self.paths = as_paths(path)
        self.name = ", ".join(str(p) for p in self.paths)
        self.kind = _kind(self.paths[0])
        self.lenient = bool(lenient)
        self.damage: CorruptBagError | None = None  #: the error lenient mode swallowed
        self.recovering = False  #: True when messages come from the scanner (index unusable)
        self._any: AnyReader | None = None
        self._cache: dict[bool, Damage | None] = {}
        self.topics: dict[str, str] = {}  #: topic -> message type
        self.counts: dict[str, int] = {}  #: topic -> message count (intact part when recovering)
        self.start_ns = 0
        self.end_ns = 0
        try:
            reader = self._anyreader()
            reader.open()
        except _READ_ERRORS as err:
            self._open_damaged(err)
        else:
            self._any = reader
            for c in reader.connections:
                self.topics[c.topic] = c.msgtype
                self.counts[c.topic] = self.counts.get(c.topic, 0) + c.msgcount
            if reader.message_count:
                self.start_ns, self.end_ns = reader.start_time, reader.end_time

    def _anyreader(self) -> AnyReader:
        """rosbags' reader; the default typestore only serves bags without embedded definitions
        (early rosbag2 sqlite3 recordings)."""
        store = get_typestore(Stores.ROS1_NOETIC if self.kind == "ros1" else Stores.ROS2_HUMBLE)
        return AnyReader(self.paths, default_typestore=store)

    # ------------------------------------------------------------------ damage
    def _files(self) -> list[Path]:
        """The storage files in reading order."""
        if self.kind == "ros1":
            return list(self.paths)
        if self.kind == "mcap":
            files = sorted(self.paths[0].glob("*.mcap"))
            if not files:
                raise CorruptBagError(f"{self.paths[0]}: metadata.yaml names mcap storage but there is no .mcap file")
            return files
        raise CorruptBagError(f"{self.name}: sqlite3 storage cannot be scanned record by record")

    def _scan(self) -> Iterator[ScanConnection | ScanMessage]:
        """Scanner items of every storage file; a ``Damage`` carries ``.file``."""
        for f in self._files():
            try:
                yield from (scan_ros1(f) if self.kind == "ros1" else scan_mcap(f))
            except Damage as d:
                d.file = str(f)
                raise

    def _locate(self, deserialize: bool) -> Damage | None:
        """First damaged record (structure, and optionally payload deserialization); cached."""
        if deserialize not in self._cache:
            self._cache[deserialize] = self._locate_uncached(deserialize)
        return self._cache[deserialize]

    def _locate_uncached(self, deserialize: bool) -> Damage | None:
        store = _ScanTypestore(self.kind)
        for f in self._files():
            try:
                for item in scan_ros1(f) if self.kind == "ros1" else scan_mcap(f):
                    if isinstance(item, ScanConnection):
                        store.add(item)
                    elif deserialize:
                        try:
                            store.deserialize(item)
                        except Exception as err:  # noqa: BLE001 - any failure here is damage
                            reason = f"message on {item.connection.topic} does not deserialize ({type(err).__name__}: {err})"
                            raise Damage(item.offset, reason, item.index) from None
            except Damage as d:
                d.file = str(f)
                return d
        return None

    def _error(self, err: BaseException, where: str) -> CorruptBagError:
        if self.kind == "sqlite3":
            return CorruptBagError(f"{self.name}: damaged sqlite3 bag {where} ({type(err).__name__}: {err})")
        d = self._locate(deserialize=True)
        if d is None:
            return CorruptBagError(f"{self.name}: unreadable bag {where} ({type(err).__name__}: {err})")
        return CorruptBagError(
            f"{d.file}: corrupt or truncated bag at byte offset {d.offset} (message index "
            f"{d.messages_before} in file order): {d.reason}; rosbags: {err}"
        )

    def _open_damaged(self, err: BaseException) -> None:
        error = self._error(err, "(cannot open its index)")
        if not self.lenient or self.kind == "sqlite3":  # sqlite refuses damaged files outright
            raise error from None
        self._record(error)
        self.recovering = True
        store = _ScanTypestore(self.kind)
        try:
            for item in self._scan():
                if isinstance(item, ScanConnection):
                    store.add(item)
                    self.topics.setdefault(item.topic, item.msgtype)
                else:
                    self.counts[item.connection.topic] = self.counts.get(item.connection.topic, 0) + 1
                    self.start_ns = item.timestamp if not self.start_ns else min(self.start_ns, item.timestamp)
                    self.end_ns = max(self.end_ns, item.timestamp)
        except Damage:
            pass

    def _record(self, error: CorruptBagError) -> None:
        if self.damage is None:
            self.damage = error
            warnings.warn(f"lenient read: {error}", RuntimeWarning, stacklevel=3)

    # ------------------------------------------------------------------ reading
    def messages(self, topics: Iterable[str]) -> Iterator[RawMessage]:
        """Deserialized messages of ``topics`` (record-time order; file order when recovering)."""
        wanted = set(topics)
        if self.recovering:
            yield from self._scan_messages(wanted)
            return
        assert self._any is not None
        conns = [c for c in self._any.connections if c.topic in wanted]
        if not conns:
            return
        it = self._any.messages(connections=conns)
        n = 0
        last = None
        while True:
            try:
                conn, t, raw = next(it)
                msg = self._any.deserialize(raw, conn.msgtype)
            except StopIteration:
                return
            except _READ_ERRORS as err:
                where = f"while reading message #{n} of {sorted(wanted)}" + (f" after t={last / 1e9:.9f}" if last else "")
                error = self._error(err, where)
                self._reopen()  # rosbags keeps a half-updated chunk cache after a failure
                if not self.lenient:
                    raise error from None
                self._record(error)
                return
            yield RawMessage(conn.topic, conn.msgtype, t, msg, n)
            last = t
            n += 1

    def _scan_messages(self, wanted: set[str]) -> Iterator[RawMessage]:
        store = _ScanTypestore(self.kind)
        n = 0
        try:
            for item in self._scan():
                if isinstance(item, ScanConnection):
                    store.add(item)
                elif item.connection.topic in wanted:
                    try:
                        msg = store.deserialize(item)
                    except Exception:  # noqa: BLE001 - a bad payload ends the intact part
                        return
                    yield RawMessage(item.connection.topic, item.connection.msgtype, item.timestamp, msg, n)
                    n += 1
        except Damage:
            return

    def _reopen(self) -> None:
        if self._any is not None:
            try:
                self._any.close()
            finally:
                self._any = self._anyreader()
                self._any.open()

    def close(self) -> None:
        if self._any is not None:
            self._any.close()
            self._any = None

    def __enter__(self) -> "BagSource":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _ScanTypestore:
    """Typestore built from the message definitions the scanner finds (as AnyReader does)."""

    def __init__(self, kind: str) -> None:
        self.ros2 = kind != "ros1"
        self.store = get_typestore(Stores.EMPTY)
        self.fallback = get_typestore(Stores.ROS2_HUMBLE if self.ros2 else Stores.ROS1_NOETIC)

    def add(self, conn: ScanConnection) -> None:
        if conn.msgtype in self.store.types:
            return
        if not conn.msgdef:
            self.store.register({k: v for k, v in self.fallback.fielddefs.items() if k not in self.store.fielddefs})
            return
        if conn.msgdef_format == "idl":
            sep = "=" * 80 + "\n"
            typs: dict = {}
            for part in conn.msgdef.split(sep)[1:] if conn.msgdef.startswith(sep) else [conn.msgdef]:
                typs.update(get_types_from_idl(part.split("\n", 1)[1] if part.startswith("IDL: ") else part))
        else:
            typs = get_types_from_msg(conn.msgdef, conn.msgtype)
        self.store.register({k: v for k, v in typs.items() if k not in self.store.fielddefs})

    def deserialize(self, m: ScanMessage) -> Any:
        if self.ros2:
            return self.store.deserialize_cdr(m.data, m.connection.msgtype)
        return self.store.deserialize_ros1(m.data, m.connection.msgtype)
