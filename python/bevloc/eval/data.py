"""The trajectories an evaluation runs on: the test split of each world of a ``bevloc synth`` folder."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError
from .config import WORLDS

__all__ = ["EvalTrajectory", "EvalWorld", "read_worlds"]


@dataclass(frozen=True)
class EvalTrajectory:
    """One test trajectory as the evaluation reads it back: its bag and ground truth (TUM, map CRS).
    (The generator's sampled drive is ``bevloc.synth.trajectory.Trajectory``.)"""

    name: str  #: the trajectory's name in ``splits.json`` (e.g. ``test_00``)
    bag: Path  #: ROS bag
    gt: Path  #: ground-truth TUM file, map CRS


@dataclass(frozen=True)
class EvalWorld:
    """A world of a ``bevloc synth`` folder as the evaluation reads it back: its aerial map and test
    trajectories. (The generator's in-memory world is ``bevloc.synth.world.World``.)"""

    key: str  #: ``splits.json`` key (``world`` or ``heldout``)
    name: str  #: output name (``test`` or ``heldout``)
    map_tif: Path  #: the aerial GeoTIFF
    resolution: float  #: map metres per pixel
    trajectories: tuple[EvalTrajectory, ...]  #: the test split, in ``splits.json`` order


def read_worlds(root: str | Path, names: tuple[str, ...] | None = None, max_trajectories: int | None = None) -> list[EvalWorld]:
    """The worlds named (``test``: the main world's test split, ``heldout``: the held-out world)
    of the ``bevloc synth`` folder ``root``, default every one it has; a named world the folder
    lacks raises ConfigError."""
    root = Path(root)
    if not (root / "splits.json").is_file():
        raise ConfigError(f"DATA_DIR: {root} has no splits.json (make one with `bevloc synth`)")
    doc = json.loads((root / "splits.json").read_text())
    by_name = {v: k for k, v in WORLDS.items()}
    if names is None:
        names = tuple(n for n, k in by_name.items() if k in doc)
    out = []
    for name in names:
        if name not in by_name:
            raise ConfigError(f"--splits: expected names from {sorted(by_name)}, got {name!r}")
        key = by_name[name]
        if key not in doc:
            raise ConfigError(f"--splits: {root}/splits.json has no {key!r} world (it has {sorted(k for k in doc if k in WORLDS)})")
        wd = doc[key]
        base = root / wd.get("dir", ".")
        tests = list(wd.get("test", []))[: max_trajectories or None]
        if not tests:
            raise ConfigError(f"--splits: the {key!r} world of {root} has no test trajectories (`bevloc synth OUT` "
                              "writes one test trajectory with the small preset, three with --preset standard)")
        trajs = tuple(EvalTrajectory(n, base / wd["trajectories"][n]["bag"], base / wd["trajectories"][n]["gt"]) for n in tests)
        for t in trajs:
            for p in (t.bag, t.gt):
                if not p.exists():
                    raise ConfigError(f"{root}: {p} (trajectory {t.name}) is missing")
        out.append(EvalWorld(key, name, base / wd["map"]["tif"], float(wd["map"]["resolution"]), trajs))
    return out
