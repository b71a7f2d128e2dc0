"""``generate(config, out_dir) -> Path``: the whole ``bevloc synth`` run (CLI-independent)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import write_text_atomic
from .._progress import progress as progress_bar
from .config import SynthConfig
from .export import write_map, write_trajectory
from .landcover import resolve_landcover
from .splits import overlap_fraction, plan_trajectories
from .world import build_world, make_scene

__all__ = ["generate"]


def _world(cfg: SynthConfig, out: Path, counts: dict[str, int], index0: int, bar: Any) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    world = build_world(cfg)
    zoned = sum(1 for v in counts.values() if v > 0) > 1
    plans = plan_trajectories(cfg, world.trails, world.height, counts, cfg.seed, zoned=zoned)
    t_world = time.perf_counter() - t
    map_info = write_map(world, make_scene(world, world.map_day), out)
    scene = make_scene(world, world.ground)
    ratio = int(round(cfg.drive.sim_rate / cfg.drive.camera_rate))
    info: dict = {"map": map_info, "trajectories": {}, "world_build_s": round(t_world, 2),
                  "objects": int(len(world.ground.objects)), "trail_edges": int(len(world.trails.edges))}
    xy = {}
    for k, plan in enumerate(plans):
        res = write_trajectory(world, scene, plan, out, index0 + k, bar.update if bar is not None else None)
        step = np.hypot(*np.diff(plan.traj.xy, axis=0).T)
        info["trajectories"][plan.name] = {
            "split": plan.split, "bag": res.bag.name, "gt": res.tum.name, "frames": res.frames,
            "duration_s": round(float(plan.traj.t[-1]), 2), "length_m": round(float(step.sum()), 1),
            "gps_outages_s": [[round(a, 2), round(b, 2)] for a, b in res.gps_outages]}
        xy.setdefault(plan.split, []).append(plan.traj.xy[::ratio])
    for split in ("train", "val", "test"):
        info[split] = [p.name for p in plans if p.split == split]
    cat = {s: np.concatenate(v) for s, v in xy.items()}
    r = cfg.splits.overlap_radius
    info["overlap"] = {"radius_m": r, **{f"{s}_vs_train": round(overlap_fraction(cat[s], cat["train"], r), 4)
                                         for s in ("val", "test") if s in cat and "train" in cat}}
    return info


def generate(cfg: SynthConfig, out_dir: str | Path, progress: bool = True) -> Path:
    """Generate the world(s) of ``cfg`` into ``out_dir``; returns the path of ``splits.json``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sp = cfg.splits
    t0 = time.perf_counter()
    total = sp.frames * (sp.train + sp.val) + sp.frames_of("test") * (sp.test + sp.heldout_test)
    bar = progress_bar(total=total, unit="frame", desc="bevloc synth", disable=not progress)
    doc: dict = {"format": "bevloc-synth/1", "seed": cfg.seed, "ros2": cfg.ros2,
                 "frames_per_trajectory": sp.frames, "frames_per_test_trajectory": sp.frames_of("test"), "camera_rate_hz": cfg.drive.camera_rate,
                 "image_size": [cfg.camera.width, cfg.camera.height],
                 "landcover": resolve_landcover(cfg.world.landcover).record()}
    doc["world"] = {"dir": ".", **_world(cfg, out, {"train": sp.train, "val": sp.val, "test": sp.test}, 0, bar)}
    if sp.heldout_test > 0:
        held = cfg.heldout()
        doc["heldout"] = {"dir": "heldout", "seed": held.seed,
                          **_world(held, out / "heldout", {"test": sp.heldout_test}, 100, bar)}
    bar.close()
    doc["generation_s"] = round(time.perf_counter() - t0, 1)
    doc["disk_bytes"] = int(sum(p.stat().st_size for p in out.rglob("*") if p.is_file()))
    path = out / "splits.json"
    write_text_atomic(path, json.dumps(doc, indent=2) + "\n")
    return path
