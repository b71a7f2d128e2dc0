"""Make a development set for localization work: long trajectories in the *validation* zone of a
``bevloc synth --preset standard`` world, laid out like a ``bevloc synth`` folder so that
``bevloc eval DEV_DIR --splits test`` runs on them.

Localization settings (tracking windows, gates, fusion noise) are chosen on this set, never on
the test trajectories. The routes use their own seed stream, so they differ from ``val_00`` and
``val_01``; they stay in the validation zone (south of the world, west of the test zone), so they
share no trail edge with the test split. The map files are linked from the source folder, whose
world is rebuilt from its seed (the world does not depend on the split settings).

    python tools/synth_dev.py data/standard data/dev --trajectories 4 --frames 600
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bevloc.synth.config import preset
from bevloc._atomic import write_text_atomic
from bevloc.synth.export import write_trajectory
from bevloc.synth.splits import PlannedTrajectory, plan_trajectories
from bevloc.synth.world import build_world, make_scene

DEV_SEED_OFFSET = 5000  #: route seed = world seed + this (the test routes use the world seed)
DEV_INDEX0 = 200  #: sensor-noise stream index of the first dev trajectory (train/val/test use 0..19)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("source", type=Path, help="a `bevloc synth --preset standard` folder")
    ap.add_argument("out", type=Path, help="output folder (created)")
    ap.add_argument("--trajectories", type=int, default=4)
    ap.add_argument("--frames", type=int, default=600)
    args = ap.parse_args()
    src = json.loads((args.source / "splits.json").read_text())
    cfg = preset("standard", seed=int(src["seed"]), ros2=bool(src["ros2"]))
    cfg = replace(cfg, splits=replace(cfg.splits, train=0, val=args.trajectories, test=0, heldout_test=0, frames=args.frames))
    t0 = time.perf_counter()
    world = build_world(cfg)
    plans = plan_trajectories(cfg, world.trails, world.height, {"val": args.trajectories}, cfg.seed + DEV_SEED_OFFSET)
    plans = [replace(p, name=f"dev_{k:02d}") for k, p in enumerate(q for q in plans if q.split == "val")]
    scene = make_scene(world, world.ground)
    args.out.mkdir(parents=True, exist_ok=True)
    wmap = src["world"]["map"]
    for key in ("tif", "yaml"):
        link = args.out / wmap[key]
        if not link.exists():
            link.symlink_to((args.source / wmap[key]).resolve())
    png = args.source / "map.png"
    if png.exists() and not (args.out / "map.png").exists():
        (args.out / "map.png").symlink_to(png.resolve())
    info = {}
    with tqdm(total=args.frames * len(plans), unit="frame", desc="dev set") as bar:
        for k, plan in enumerate(plans):
            res = write_trajectory(world, scene, plan, args.out, DEV_INDEX0 + k, bar.update)
            step = np.hypot(*np.diff(plan.traj.xy, axis=0).T)
            info[plan.name] = {"split": "dev", "bag": res.bag.name, "gt": res.tum.name, "frames": res.frames,
                               "duration_s": round(float(plan.traj.t[-1]), 2), "length_m": round(float(step.sum()), 1),
                               "gps_outages_s": [[round(a, 2), round(b, 2)] for a, b in res.gps_outages]}
    doc = {"format": "bevloc-synth/1", "seed": cfg.seed, "ros2": cfg.ros2, "purpose": "development set (validation zone)",
           "route_seed": cfg.seed + DEV_SEED_OFFSET, "frames_per_test_trajectory": args.frames,
           "world": {"dir": ".", "map": wmap, "trajectories": info, "test": [p.name for p in plans]},
           "generation_s": round(time.perf_counter() - t0, 1)}
    write_text_atomic(args.out / "splits.json", json.dumps(doc, indent=2) + "\n")
    print(json.dumps({k: {"length_m": v["length_m"], "frames": v["frames"]} for k, v in info.items()}))


if __name__ == "__main__":
    main()
