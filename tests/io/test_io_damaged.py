"""Damaged bags (built here from good ones): clear errors naming file and offset; lenient reads."""

from __future__ import annotations

import shutil
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest

from _io_bags import K, T0, Truth, write_standard
from bevloc.errors import CorruptBagError
from bevloc.io import BagReader, BagWriter, bag_summary

SMALL_CHUNKS = {"chunk_threshold": 6000}  # many ROS1 chunks, so truncation leaves some intact


@pytest.fixture(scope="module", params=["none", "lz4"])
def ros1_bag(request, tmp_path_factory) -> Truth:
    path = tmp_path_factory.mktemp("good") / f"good_{request.param}.bag"
    return write_standard(path, n=16, writer_kw={**SMALL_CHUNKS, "compression": request.param})


def _lenient(path: Path, **kw) -> tuple[list, BagReader, list]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        reader = BagReader(path, lenient=True, **kw)
        frames = list(reader)
    return frames, reader, [w for w in caught if issubclass(w.category, RuntimeWarning)]


def _assert_exact_frames(frames: list, truth: Truth) -> None:
    """Each delivered frame is exactly a frame that was written, in order."""
    idx = [truth.stamps.index(f.stamp) for f in frames]
    assert idx == sorted(idx)
    for f, i in zip(frames, idx):
        np.testing.assert_array_equal(f.rgb, truth.rgb[i])
        np.testing.assert_array_equal(f.depth, truth.depth[i])


def _chunk_records(data: bytes) -> list[tuple[int, int]]:
    """(record offset, data offset) of every ROS1 chunk record, found by walking the file."""
    out, pos = [], 13
    while pos + 4 <= len(data):
        (hl,) = struct.unpack_from("<I", data, pos)
        header = data[pos + 4 : pos + 4 + hl]
        (dl,) = struct.unpack_from("<I", data, pos + 4 + hl)
        if b"op=\x05" in header:
            out.append((pos, pos + 8 + hl))
        pos += 8 + hl + dl
    return out


@pytest.mark.parametrize("fraction", [0.15, 0.4, 0.7, 0.97])
def test_truncated_ros1(ros1_bag, tmp_path, fraction):
    data = ros1_bag.path.read_bytes()
    cut = int(len(data) * fraction)
    bad = tmp_path / "cut.bag"
    bad.write_bytes(data[:cut])
    with pytest.raises(CorruptBagError) as e:
        BagReader(bad)
    msg = str(e.value)
    assert str(bad) in msg and "byte offset" in msg and "message index" in msg and "truncated" in msg
    offset = int(msg.split("byte offset ")[1].split()[0])
    assert 4109 <= offset <= cut  # the first record follows the 4096-byte bag header
    frames, reader, warned = _lenient(bad)
    _assert_exact_frames(frames, ros1_bag)
    assert [f.stamp for f in frames] == ros1_bag.stamps[: len(frames)]  # a prefix
    if fraction >= 0.4:
        assert len(frames) >= 1
    assert len(frames) < len(ros1_bag.stamps) or fraction > 0.9
    assert warned and reader.stats.errors and str(bad) in reader.stats.errors[0]
    with pytest.warns(RuntimeWarning, match="lenient read"):
        s = bag_summary(bad, lenient=True)
    assert s.damage and s.topics["/cam/image"][1] >= len(frames)


def test_more_data_more_frames(ros1_bag, tmp_path):
    data = ros1_bag.path.read_bytes()
    counts = []
    for fraction in (0.3, 0.9):
        bad = tmp_path / f"cut{fraction}.bag"
        bad.write_bytes(data[: int(len(data) * fraction)])
        counts.append(len(_lenient(bad)[0]))
    assert counts == sorted(counts) and counts[-1] > counts[0]


@pytest.mark.parametrize("nbytes", [0, 10, 100, 4200])
def test_truncated_in_header(ros1_bag, tmp_path, nbytes):
    bad = tmp_path / "head.bag"
    bad.write_bytes(ros1_bag.path.read_bytes()[:nbytes])
    with pytest.raises(CorruptBagError, match=str(bad)) as e:
        BagReader(bad)
    assert ("empty" if nbytes == 0 else "truncated") in str(e.value)
    with pytest.warns(RuntimeWarning), pytest.raises(CorruptBagError, match="lacks a required topic"):
        BagReader(bad, lenient=True)


def test_flipped_bytes_in_chunk(ros1_bag, tmp_path):
    data = bytearray(ros1_bag.path.read_bytes())
    chunks = _chunk_records(bytes(data))
    assert len(chunks) >= 6
    rec, start = chunks[3]
    data[start : start + 4] = b"\xff\xff\xff\x7f"  # first inner record length / lz4 frame magic
    bad = tmp_path / "flip.bag"
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptBagError) as e:
        list(BagReader(bad))
    msg = str(e.value)
    assert str(bad) in msg and f"byte offset {rec} " in msg and "message index" in msg
    frames, reader, warned = _lenient(bad)
    _assert_exact_frames(frames, ros1_bag)
    assert frames and warned and reader.stats.errors and str(bad) in reader.stats.errors[0]
    # the intact chunks before the damage are all delivered; odometry stops at the damage
    assert [f.stamp for f in frames[:2]] == ros1_bag.stamps[:2]
    assert reader.odometry.stamps[-1] < ros1_bag.odom_stamps[-1]


def test_unindexed_bag_recovers_everything(ros1_bag, tmp_path):
    """A recorder killed before writing the index leaves index_pos = 0 (rosbag reindex case)."""
    data = bytearray(ros1_bag.path.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at : at + 8] = bytes(8)
    bad = tmp_path / "noindex.bag"
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptBagError, match="not indexed"):
        BagReader(bad)
    frames, reader, warned = _lenient(bad)
    assert [f.stamp for f in frames] == ros1_bag.stamps
    _assert_exact_frames(frames, ros1_bag)
    assert reader.stats.no_odometry == 0 and warned


def test_garbage_file(tmp_path):
    bad = tmp_path / "junk.bag"
    bad.write_bytes(b"this is not a rosbag\n" * 300)
    with pytest.raises(CorruptBagError, match=r"junk\.bag.*magic"):
        BagReader(bad)


def _big_ros2(path: Path, storage: str) -> Truth:
    # ~130 kB per frame: rosbags' 1 MiB MCAP chunks, so three chunks
    return write_standard(path, n=16, writer_kw={"ros2": True, "storage": storage}, size=(120, 160))


def test_truncated_mcap(tmp_path):
    truth = _big_ros2(tmp_path / "good", "mcap")
    mcap = next(truth.path.glob("*.mcap"))
    data = mcap.read_bytes()
    bad = tmp_path / "bad"
    shutil.copytree(truth.path, bad)
    cut = int(len(data) * 0.7)
    (bad / mcap.name).write_bytes(data[:cut])
    with pytest.raises(CorruptBagError) as e:
        BagReader(bad)
    msg = str(e.value)
    assert str(bad / mcap.name) in msg and "byte offset" in msg and "truncated" in msg
    assert int(msg.split("byte offset ")[1].split()[0]) <= cut
    frames, reader, warned = _lenient(bad)
    assert frames and [f.stamp for f in frames] == truth.stamps[: len(frames)] and len(frames) < 16
    _assert_exact_frames(frames, truth)
    assert warned and reader.stats.errors


def test_truncated_sqlite3_is_reported(tmp_path):
    truth = write_standard(tmp_path / "good", n=6, writer_kw={"ros2": True, "storage": "sqlite3"})
    db = next(truth.path.glob("*.db3"))
    bad = tmp_path / "bad"
    shutil.copytree(truth.path, bad)
    (bad / db.name).write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    for lenient in (False, True):  # sqlite refuses a damaged file outright: nothing to salvage
        with pytest.raises(CorruptBagError, match=r"sqlite3.*malformed"):
            BagReader(bad, lenient=lenient)


def test_malformed_image_payload(tmp_path):
    path = tmp_path / "short.bag"
    rgb = np.full((24, 32, 3), 7, np.uint8)
    with BagWriter(path) as w:
        w.write_tf_static([("base_link", "cam", np.eye(4))])
        w.write_camera_info("/cam/camera_info", T0, K, 32, 24, "cam")
        types = w.typestore.types
        Image, Header, Time = (types[f"{p}/msg/{n}"] for p, n in [("sensor_msgs", "Image"), ("std_msgs", "Header"), ("builtin_interfaces", "Time")])
        for i in range(4):
            t = T0 + 0.1 * i
            n = 32 * 24 * 3 if i != 2 else 100  # frame 2: far fewer bytes than step * height
            header = Header(seq=i, stamp=Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9))), frame_id="cam")
            msg = Image(header=header, height=24, width=32, encoding="rgb8", is_bigendian=0, step=96, data=np.full(n, 7, np.uint8))
            w.write_message("/cam/image", "sensor_msgs/msg/Image", msg, t)
            w.write_depth("/cam/depth", t, np.ones((24, 32), np.float32), "cam")
    with pytest.raises(CorruptBagError) as e:
        list(BagReader(path))
    assert str(path) in str(e.value) and "/cam/image" in str(e.value) and "message #" in str(e.value)
    frames, reader, _ = _lenient(path)
    assert len(frames) == 3 and reader.stats.dropped_corrupt == 1
    assert all((f.rgb == rgb).all() for f in frames)


def test_flipped_bytes_in_mcap_record(tmp_path):
    truth = _big_ros2(tmp_path / "good", "mcap")
    mcap = next(truth.path.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    # walk the top-level records to the second chunk (op 0x06) and break the length of its
    # first inner record (MCAP chunks written by rosbags carry no CRC)
    pos, chunks = 8, []
    while pos < len(data) - 9:
        op, (n,) = data[pos], struct.unpack_from("<Q", data, pos + 1)
        if op == 0x06:
            chunks.append(pos)
        pos += 9 + n
    second = chunks[1]
    (clen,) = struct.unpack_from("<I", data, second + 9 + 28)
    records = second + 9 + 28 + 4 + clen + 8
    data[records + 1 : records + 9] = struct.pack("<Q", 2**40)
    bad = tmp_path / "bad"
    shutil.copytree(truth.path, bad)
    (bad / mcap.name).write_bytes(bytes(data))
    with pytest.raises(CorruptBagError) as e:
        list(BagReader(bad))
    assert str(bad / mcap.name) in str(e.value) and f"byte offset {second} " in str(e.value)
    frames, reader, warned = _lenient(bad)
    assert frames and [f.stamp for f in frames] == truth.stamps[: len(frames)] and len(frames) < 16
    _assert_exact_frames(frames, truth)
