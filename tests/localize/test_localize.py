"""``bevloc localize`` end to end on a tiny synthetic world, and its bad-input errors."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bevloc import _core
from bevloc.cli import main
from bevloc.trajectory import read_tum

pytestmark = pytest.mark.skipif(not hasattr(_core, "Scene"), reason="the synthetic-world renderer is not built")


@pytest.fixture(scope="module")
def world(tiny_world) -> Path:
    return tiny_world(25)


def _bag(world: Path) -> Path:
    return sorted(world.glob("*.bag"))[0]


def test_localize_writes_every_output(world, tmp_path, capsys):
    bag = _bag(world)
    gt = bag.with_suffix("").with_suffix(".gt.tum") if bag.name.endswith(".gt.tum") else Path(str(bag)[:-4] + ".gt.tum")
    rc = main(["localize", "--classical", str(bag), "--map", str(world / "map.tif"), "--out", str(tmp_path), "--gt", str(gt), "--gps", "first"])
    assert rc == 0
    for f in ("trajectory.tum", "trajectory_online.tum", "trajectory.csv", "trajectory.png", "summary.json"):
        assert (tmp_path / f).is_file(), f
    traj = read_tum(tmp_path / "trajectory.tum")
    online = read_tum(tmp_path / "trajectory_online.tum")
    assert len(traj) == len(online) >= 20
    assert np.all(np.diff(traj[:, 0]) > 0)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] == 25 and summary["mode"] == "classical"
    m = summary["metrics_vs_ground_truth"]
    assert math.isfinite(m["bevloc"]["ape_rmse"]) and math.isfinite(m["odometry"]["ape_rmse"])
    # the estimate starts at the first GPS fix: within a few metres of the truth
    gt_rows = read_tum(gt)
    assert np.hypot(*(traj[0, 1:3] - gt_rows[0, 1:3])) < 10.0
    rows = (tmp_path / "trajectory.csv").read_text().splitlines()
    assert len(rows) == len(online) + 1 and rows[0].startswith("stamp,x,y,yaw")
    assert "APE RMSE" in capsys.readouterr().out


def test_interrupted_run_leaves_a_valid_partial_trajectory(world, tmp_path):
    rc = main(["localize", "--classical", str(_bag(world)), "--map", str(world / "map.tif"), "--out", str(tmp_path), "--max-frames", "8", "--volumes", "0"])
    assert rc == 0
    part = read_tum(tmp_path / "trajectory_online.tum")
    assert 1 <= len(part) <= 8


def test_map_that_does_not_cover_the_route(world, tmp_path, capsys):
    from bevloc.maps import load_map, save_map

    m = load_map(world / "map.tif")
    far = replace(m, top_left=(m.top_left[0] + 50_000.0, m.top_left[1]))
    save_map(far, tmp_path / "far.tif")
    rc = main(["localize", "--classical", str(_bag(world)), "--map", str(tmp_path / "far.tif"), "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "outside the aerial map" in capsys.readouterr().err


def test_missing_depth_topic_lists_topics(world, tmp_path, capsys):
    rc = main(["localize", "--classical", str(_bag(world)), "--map", str(world / "map.tif"), "--out", str(tmp_path), "--depth-topic", "/no/such/depth"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "/no/such/depth" in err and "/multisense/left/image_rect_color" in err


def test_without_gps_the_initial_pose_must_be_given(world, tmp_path, capsys):
    args = ["localize", "--classical", str(_bag(world)), "--map", str(world / "map.tif"), "--gps", "none"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 2
    assert "initial_position" in capsys.readouterr().err
    gt = read_tum(Path(str(_bag(world))[:-4] + ".gt.tum"))
    start = f"{gt[0, 1]:.2f},{gt[0, 2]:.2f}"
    assert main([*args, "--out", str(tmp_path / "b"), "--initial-position", start, "--volumes", "0"]) == 0
    online = read_tum(tmp_path / "b" / "trajectory_online.tum")
    # the first online estimate is P0 itself (no registration before the local BEV has 3 frames)
    np.testing.assert_allclose(online[0, 1:3], [round(gt[0, 1], 2), round(gt[0, 2], 2)], atol=2e-4)
    assert main([*args, "--out", str(tmp_path / "c"), "--initial-position", "12;4"]) == 2
    assert "--initial-position" in capsys.readouterr().err


def test_stage_timings_add_up_to_the_wall_time(world, tmp_path):
    """summary.json accounts for the run's wall time: the loop's parts per frame (bag reading, the
    localizer's stages, outputs, pictures, progress, ...) add up to the loop's time per frame, the
    run's parts (setup, loop, smoothing, metrics, plot) to the whole run; what no stage measured is
    reported as "other" / "step_other" and is under 10 % of it."""
    bag = _bag(world)
    rc = main(["localize", "--classical", str(bag), "--map", str(world / "map.tif"), "--out", str(tmp_path), "--gt", str(bag)[:-4] + ".gt.tum", "--gps", "first"])
    assert rc == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    per_frame = s["stage_ms_per_frame"]
    assert {"read", "odometry", "graph", "colour_bev", "bev_render", "register", "gate", "estimate", "step_other",
            "recorder", "outputs", "pictures", "memory", "progress", "close", "other"} <= set(per_frame)
    assert all(v >= 0.0 for v in per_frame.values())
    assert s["ms_per_frame"] == pytest.approx(1e3 * s["seconds"] / s["frames"], rel=0.01)
    assert sum(per_frame.values()) == pytest.approx(s["ms_per_frame"], rel=0.01)
    assert per_frame["other"] + per_frame["step_other"] < 0.1 * s["ms_per_frame"]
    run = s["run_seconds"]
    assert set(run) == {"setup", "loop", "smooth", "metrics", "plot", "other"}
    assert run["loop"] == pytest.approx(s["seconds"], abs=0.01)
    assert sum(run.values()) == pytest.approx(s["wall_seconds"], rel=0.01)
    assert run["other"] < 0.1 * s["wall_seconds"]
