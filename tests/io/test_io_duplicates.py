"""Bags whose messages appear twice (two copies merged): exact duplicates are dropped and counted;
two different images with one stamp are still refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from _io_bags import T0, bag_path, write_standard
from bevloc import _core
from bevloc.io import BagReader, BagWriter


def _merged_copy(src: Path, dst: Path, conflict_at: int | None = None) -> None:
    """Rewrite ``src`` with every message twice, as merging a bag with itself does. With
    ``conflict_at``, the copy of that colour image carries the previous colour image's data instead
    (same stamp, other content: not a duplicate)."""
    from rosbags.highlevel import AnyReader

    with AnyReader([src]) as r, BagWriter(dst) as w:
        image_topic = next(c.topic for c in r.connections if "image" in c.topic and "depth" not in c.topic
                           and c.msgtype.endswith(("/Image", "/CompressedImage")))
        k, prev = 0, None
        for conn, t, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            latched = conn.topic == "/tf_static"
            w.write_message(conn.topic, conn.msgtype, msg, t * 1e-9, latched=latched)
            copy = msg
            if conn.topic == image_topic:
                if k == conflict_at and prev is not None:
                    copy = r.deserialize(raw, conn.msgtype)
                    copy.data = prev.data.copy()
                prev, k = msg, k + 1
            w.write_message(conn.topic, conn.msgtype, copy, t * 1e-9, latched=latched)


def test_exact_duplicates_are_dropped_and_counted(tmp_path):
    truth = write_standard(bag_path(tmp_path, "ros1", "single"), n=8)
    merged = tmp_path / "merged.bag"
    _merged_copy(truth.path, merged)
    with BagReader(merged) as r:
        frames = list(r)
        stats = r.stats
    assert [f.stamp for f in frames] == pytest.approx(truth.stamps, abs=1e-9)
    assert stats.duplicates_dropped == 2 * 8  # each colour and each depth message once
    assert stats.color_images == 8 and stats.depth_images == 8 and stats.dropped_no_depth == 0
    for f, rgb in zip(frames, truth.rgb):
        np.testing.assert_array_equal(f.rgb, rgb)
    with BagReader(truth.path) as r:
        list(r)
        assert r.stats.duplicates_dropped == 0


def test_same_stamp_other_data_is_not_a_duplicate(tmp_path):
    truth = write_standard(bag_path(tmp_path, "ros1", "single"), n=6)
    merged = tmp_path / "conflict.bag"
    _merged_copy(truth.path, merged, conflict_at=3)
    with BagReader(merged) as r:
        frames = list(r)
        stats = r.stats
    stamps = [f.stamp for f in frames]
    assert len(frames) == 7 and stamps.count(T0 + 0.3) == 2  # both images of t = T0 + 0.3 delivered
    assert stats.duplicates_dropped == 2 * 6 - 1


needs_renderer = pytest.mark.skipif(not hasattr(_core, "Scene"), reason="the synthetic-world renderer is not built")


@needs_renderer
def test_localize_a_merged_bag_reports_the_duplicates(tiny_world, tmp_path, capsys):
    from bevloc.cli import main

    world = tiny_world(25)
    bag = sorted(world.glob("*.bag"))[0]
    merged = tmp_path / "merged.bag"
    _merged_copy(bag, merged)
    out = tmp_path / "out"
    assert main(["localize", "--classical", str(merged), "--map", str(world / "map.tif"), "--out", str(out), "--volumes", "0"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 25 and summary["reader"]["duplicates_dropped"] == 50
    assert "dropped 50 exact duplicate" in capsys.readouterr().out


@needs_renderer
def test_localize_still_refuses_real_disorder(tiny_world, tmp_path, capsys):
    from bevloc.cli import main

    world = tiny_world(25)
    bag = sorted(world.glob("*.bag"))[0]
    bad = tmp_path / "conflict.bag"
    _merged_copy(bag, bad, conflict_at=10)
    rc = main(["localize", "--classical", str(bad), "--map", str(world / "map.tif"), "--out", str(tmp_path / "o"), "--volumes", "0"])
    assert rc == 2
    assert "frames must come in increasing time order" in capsys.readouterr().err
