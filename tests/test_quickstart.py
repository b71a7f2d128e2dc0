"""The quick start (``scripts/quickstart.sh``): its world reads nothing outside the repository and
its sample drive is long enough for odometry to drift (>= 100 m, >= 10 m odometry-only APE).
Replays the script's own ``bevloc synth`` flags without rendering: the route and the odometry
are drawn from the same seeds ``bevloc synth`` uses."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "quickstart.sh"


def _code(text: str) -> list[str]:
    """The script's lines without comments."""
    return [ln for ln in text.splitlines() if not ln.lstrip().startswith("#")]


def _synth_args(tmp: Path) -> list[str]:
    text = SCRIPT.read_text().replace("\\\n", " ")
    (line,) = [ln for ln in _code(text) if re.search(r"bevloc\"? synth ", ln)]
    line = line.replace('"$WORLD"', str(tmp / "world")).replace('"$LANDCOVER"', "procedural")
    tokens = shlex.split(line)
    return tokens[tokens.index("synth"):]


def test_quickstart_world_is_procedural_unless_told():
    text = SCRIPT.read_text()
    assert not [ln for ln in _code(text) if "shared" in ln]  # no data from outside the repository
    assert 'LANDCOVER="${BEVLOC_LANDCOVER:-procedural}"' in text and '--landcover "$LANDCOVER"' in text


def test_quickstart_drive_is_long_enough_for_odometry_to_drift(tmp_path):
    from bevloc.cli import build_parser
    from bevloc.trajectory import odom_in_world
    from bevloc.synth.cli import config_from_args
    from bevloc.synth.sensors import odometry
    from bevloc.synth.splits import plan_trajectories
    from bevloc.synth.world import build_world

    args = build_parser().parse_args(_synth_args(tmp_path))
    cfg = config_from_args(args)
    assert cfg.world.landcover == "procedural"
    sp = cfg.splits
    world = build_world(cfg)
    plans = plan_trajectories(cfg, world.trails, world.height, {"train": sp.train, "val": sp.val, "test": sp.test}, cfg.seed)
    index = [p.name for p in plans].index("test_00")  # the bag the script localizes; write_trajectory's index
    assert f'"$WORLD/{plans[index].name}.bag"' in SCRIPT.read_text()
    tr = plans[index].traj
    odom = odometry(np.random.default_rng([cfg.seed, 7, index]), tr, cfg.odometry)
    ratio = int(round(cfg.drive.sim_rate / cfg.drive.camera_rate))
    cam = np.arange(0, len(tr), ratio)[: sp.frames_of("test")]
    truth0 = np.array([tr.xy[cam[0], 0], tr.xy[cam[0], 1], tr.yaw[cam[0]]])
    odom_w = odom_in_world(odom[cam], truth0, odom[cam[0]])
    ape = float(np.sqrt(np.mean(np.sum((odom_w[:, :2] - tr.xy[cam]) ** 2, axis=1))))
    length = float(np.hypot(*np.diff(tr.xy, axis=0).T).sum())
    assert length >= 100.0, length
    assert ape >= 10.0, ape
    assert len(cam) * cfg.splits.frames_of("test") > 0 and len(cam) <= 900  # a few minutes on 2 cores


def test_quickstart_prints_both_errors():
    text = SCRIPT.read_text()
    assert "--gt" in text and "--gps first" in text
    assert "m['bevloc']['ape_rmse']" in text and "m['odometry']['ape_rmse']" in text and "odometry only" in text
