"""``bevloc synth OUT_DIR``: generate a synthetic world with its bags, map and splits."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from .._paths import output_dir
from ..errors import ConfigError
from .config import RealConfig, preset
from .landcover import resolve_landcover, shared_data_dir


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("out_dir", metavar="OUT_DIR", help="output folder (created)")
    p.add_argument("--preset", choices=("small", "standard", "real"), default="small",
                   help="small: one short train, validation and test trajectory (30 images each) in a 200 m "
                        "world (seconds); standard: the benchmark set (1 km world, 15/2/3 trajectories + a "
                        "held-out world); real: one world per real orthophoto place of <shared data>/aerial "
                        "(naip-ca + ortho), split by place into train/val/dev")
    p.add_argument("--orthophotos", nargs="+", default=None, metavar="PATH",
                   help="build the worlds from real orthophotos instead of procedural land cover: "
                        "GeoTIFFs (any CRS), folders of them (<name>_<year>_<n>.tif = one place on "
                        "several dates), PNG/JPG as PATH:METRES_PER_PIXEL or with a map_server YAML sidecar")
    p.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    p.add_argument("--world-size", type=float, default=None, metavar="M", help="world edge length, m")
    p.add_argument("--trajectories", type=int, default=None, metavar="N",
                   help="number of TRAINING trajectories (val/test keep the preset's counts)")
    p.add_argument("--frames", type=int, default=None, metavar="N", help="images per train/val trajectory")
    p.add_argument("--test-frames", type=int, default=None, metavar="N",
                   help="images per test trajectory (0 = as --frames; standard preset: 600); "
                        "real-orthophoto worlds: per development trajectory (default 150)")
    p.add_argument("--landcover", metavar="DIR", default=None,
                   help="real land cover for the ground and map albedo: a folder of NAIP GeoTIFF tiles "
                        "(m_<quad>_<YYYYMMDD>.tif, R G B NIR; crown statistics from ../elevation/hag.tif when "
                        "present), a folder holding naip/, or 'procedural'. Default: $BEVLOC_LANDCOVER, else "
                        "the project's ../shared/data next to a source checkout, else procedural")
    p.add_argument("--ros2", action="store_true", help="write ROS2 mcap bags instead of ROS1 .bag")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run_real(args: argparse.Namespace) -> int:
    from .realpipeline import aerial_sources, generate_real  # see run

    for flag in ("world_size", "trajectories"):
        if getattr(args, flag) is not None:
            raise ConfigError(f"--{flag.replace('_', '-')}: not used by real-orthophoto worlds (one world per place)")
    cfg = preset("standard", seed=args.seed, ros2=args.ros2)
    real = RealConfig()
    if args.frames is not None:
        if args.frames < 2:
            raise ConfigError(f"--frames: expected >= 2, got {args.frames}")
        real = RealConfig(frames_train=args.frames, frames_dev=max(args.frames, real.frames_dev))
    if args.test_frames is not None:
        if args.test_frames < 2:
            raise ConfigError(f"--test-frames: expected >= 2 development frames, got {args.test_frames}")
        real = replace(real, frames_dev=args.test_frames)
    sources = args.orthophotos or aerial_sources(Path(shared_data_dir()) / "aerial")
    path = generate_real(cfg, real, sources, args.out_dir, progress=not args.no_progress)
    doc = json.loads(path.read_text())
    c = doc["counts"]
    parts = ", ".join(f"{s}: {v['places']} places / {v['trajectories']} trajectories / {v['frames']} frames" for s, v in c.items())
    print(f"wrote {len(doc['places'])} places ({parts}) to {args.out_dir} in {doc['generation_s']} s "
          f"(CPU {doc['cpu_s']} s, {doc['disk_bytes'] / 1e6:.1f} MB); splits: {path}")
    return 0


def config_from_args(args: argparse.Namespace):
    """The ``SynthConfig`` the parsed ``bevloc synth`` arguments ask for."""
    cfg = preset(args.preset, seed=args.seed, ros2=args.ros2)
    cfg = replace(cfg, world=replace(cfg.world, landcover=args.landcover))
    if args.world_size is not None:
        cfg = replace(cfg, world=replace(cfg.world, size=args.world_size))
    if args.trajectories is not None or args.frames is not None or args.test_frames is not None:
        sp = cfg.splits
        cfg = replace(cfg, splits=replace(sp, train=sp.train if args.trajectories is None else args.trajectories,
                                          frames=sp.frames if args.frames is None else args.frames,
                                          test_frames=sp.test_frames if args.test_frames is None else args.test_frames))
    return cfg


def run(args: argparse.Namespace) -> int:
    # the generator loads scipy.ndimage/sparse, OpenCV and the renderer (~1.5 s): not to build
    # the ``bevloc`` parser, which imports this module
    from .pipeline import generate

    output_dir(args.out_dir, "OUT_DIR")
    if args.orthophotos is not None or args.preset == "real":
        return _run_real(args)
    cfg = config_from_args(args)
    print(f"bevloc synth: {resolve_landcover(args.landcover).describe()}", flush=True)  # a bad --landcover fails here
    path = generate(cfg, args.out_dir, progress=not args.no_progress)
    doc = json.loads(path.read_text())
    worlds = [doc["world"]] + ([doc["heldout"]] if "heldout" in doc else [])
    n = sum(len(w["trajectories"]) for w in worlds)
    print(f"wrote {n} trajectories and {len(worlds)} map(s) to {args.out_dir} in {doc['generation_s']} s "
          f"({doc['disk_bytes'] / 1e6:.1f} MB); splits: {path}")
    if "test_vs_train" in doc["world"]["overlap"]:
        print(f"test poses within {doc['world']['overlap']['radius_m']} m of a train pose: "
              f"{100 * doc['world']['overlap']['test_vs_train']:.2f} %")
    return 0
