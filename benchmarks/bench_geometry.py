"""Benchmark of the geometry kernels: Rust vs the numpy reference vs the torch (CPU) implementation.

A realistic frame: the demo's ray-cast scene at 512 x 384 (ground plane, boxes and cylinders, sky
and 1% dropouts as invalid depth), 64 feature channels at 1/4 resolution (128 x 96) and at full
resolution, the default grid (107 x 107 x 5 voxels of 0.3 x 0.3 x 3 m). Lifting =
unproject + voxelize + voxel mean + pillar max. Temporal stack: 8 BEVs of 64 x 107 x 107.
2 threads for Rust and torch; torch is also timed with 1 thread (``*_vs_torch_1t``), because on a
machine busier than its core count torch's OpenMP threads slow down far more than rayon's.
Prints a table, then as the last line one JSON object of medians (ms) and ratios
(reference time / Rust time).

    python benchmarks/bench_geometry.py [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable

from pathlib import Path

import numpy as np
import torch

import bevloc
from bevloc import GridSpec, _core, lift
from bevloc.demo import demo_poses
from bevloc.demo_scene import Camera, render
# the test oracles live in the repository's tests/reference/, outside the package
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference import geometry as ref  # noqa: E402


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up (pool start, allocations)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def torch_ms(fn: Callable[[], object], repeats: int, threads: int) -> tuple[float, float]:
    """Median ms of a torch forward (no autograd) with ``threads`` and with 1 thread."""
    times = []
    for n in (threads, 1):
        torch.set_num_threads(n)
        with torch.no_grad():
            times.append(median_ms(fn, repeats))
    torch.set_num_threads(threads)
    return times[0], times[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15, help="timed runs of each Rust/torch case")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    bevloc.set_num_threads(args.threads)
    torch.set_num_threads(args.threads)
    slow = max(3, args.repeats // 5)  # the numpy reference is timed fewer times

    grid = GridSpec()
    cam = Camera()
    _, depth = render(cam)
    K, T = cam.K(), cam.T_base_cam()
    rng = np.random.default_rng(0)
    rows: list[tuple[str, float, float, float, float]] = []
    out: dict[str, float] = {}
    for name, stride in (("lift", 4), ("lift_full", 1)):
        feats = rng.normal(size=(64, cam.height // stride, cam.width // stride)).astype(np.float32)
        feats_t = torch.from_numpy(feats)
        rust = median_ms(lambda: _core.lift_bev(feats, depth, K, T, *grid.core_args(), stride), args.repeats)
        numpy_ = median_ms(lambda: ref.lift_bev(feats, depth, K, T, *grid.core_args(), stride), slow)
        torch_, torch1 = torch_ms(lambda: lift.lift_to_bev(feats_t, depth, K, T, grid, stride), args.repeats, args.threads)
        rows.append((f"{name} (64 ch, stride {stride})", rust, numpy_, torch_, torch1))
        out.update({f"{name}_ms": rust, f"{name}_vs_numpy": numpy_ / rust, f"{name}_vs_torch": torch_ / rust})
        out[f"{name}_vs_torch_1t"] = torch1 / rust

    bevs = rng.normal(size=(8, 64, *grid.bev_shape)).astype(np.float32)
    poses = demo_poses(8)
    xy = (grid.voxel_size[:2], grid.origin[:2])
    bevs_t, poses_t = torch.from_numpy(bevs), torch.from_numpy(poses)
    rust = median_ms(lambda: _core.temporal_stack(bevs, poses, *xy), args.repeats)
    numpy_ = median_ms(lambda: ref.temporal_stack(bevs, poses, *xy), slow)
    torch_, torch1 = torch_ms(lambda: lift.temporal_stack_torch(bevs_t, poses_t, grid), args.repeats, args.threads)
    rows.append(("temporal_stack (8 x 64 x 107 x 107)", rust, numpy_, torch_, torch1))
    out.update({"warp8_ms": rust, "warp8_vs_numpy": numpy_ / rust, "warp8_vs_torch": torch_ / rust})
    out["warp8_vs_torch_1t"] = torch1 / rust

    valid = np.isfinite(depth).mean()
    load = os.getloadavg()[0]
    print(f"frame 512 x 384 ({100 * valid:.1f}% valid depth), grid {grid.shape}, {args.threads} threads, median of {args.repeats} runs")
    print(f"machine: {os.cpu_count()} cores, load average {load:.1f} (timings on a busy machine are pessimistic)")
    print(f"{'case':38s} {'rust ms':>8s} {'numpy ms':>9s} {'torch ms':>9s} {'torch 1t':>9s} {'vs numpy':>9s} {'vs torch':>9s}")
    for case, r, n, t, t1 in rows:
        print(f"{case:38s} {r:8.2f} {n:9.2f} {t:9.2f} {t1:9.2f} {n / r:8.1f}x {t / r:8.1f}x")
    print(json.dumps({k: round(v, 3) for k, v in out.items()}))


if __name__ == "__main__":
    main()
