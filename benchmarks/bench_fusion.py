"""Benchmark of the GTSAM fusion on a simulated drive: cost per frame online, the batch pass, accuracy.

A 10-minute drive at 10 Hz (default) around a ~300 m loop (repeated), odometry with a 3 % scale
error and a 0.01 rad/s yaw-rate bias, registrations at 5 Hz with 1.5 m noise and 1 in 16 a gross
outlier, GPS at the start only. Per frame: add_frame, the registration when due, estimate()
(what ``bevloc localize`` does). Prints a summary, then as the last line one JSON object.

    python benchmarks/bench_fusion.py [--duration S] [--hz HZ] [--lag S|none]

``--hours H`` instead drives H hours (36000 frames per hour at 10 Hz) twice, each in a fresh
process one after the other: with the default fixed-lag online solver and with the unbounded
iSAM2 (``online_lag_s=None``), which ``--unbounded-minutes M`` may stop after M minutes when it
gets too slow. It prints the online cost per frame minute by minute (first vs last minute) and
the resident memory the online loop added, and their lagged / unbounded ratios; no batch pass.

    python benchmarks/bench_fusion.py --hours 1 [--unbounded-minutes M]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bevloc.fusion import FusionConfig
from bevloc.fusion.graph import FusionGraph
from bevloc.fusion.initial import WorldFix

# the test oracles live in the repository's tests/reference/, outside the package
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference.fusion_sim import dead_reckoning, position_rmse, simulate_drive, simulate_registration  # noqa: E402


def _drive_loop(graph: FusionGraph, drive, rng: np.random.Generator, frames: int) -> tuple[np.ndarray, list[bool], int]:
    """Run the first ``frames`` frames through ``graph``: per-frame ms, outliers' fates, registrations."""
    per_frame, outliers, n_reg = [], [], 0
    for k in range(frames):
        stamp = drive.t[k]
        fix = WorldFix(float(stamp), drive.gt[k, :2] + rng.normal(0.0, 1.0, 2), np.eye(2)) if k == 0 else None
        t0 = time.perf_counter()
        graph.add_frame(stamp, drive.odom[k], gps=fix)
        if graph.registration_due(stamp):
            outlier = n_reg % 16 == 5
            n_reg += 1
            rec = graph.add_registration(simulate_registration(drive, k, rng, 1.5, outlier))
            if outlier:
                outliers.append(rec.accepted)
        graph.estimate()
        per_frame.append(time.perf_counter() - t0)
    return 1e3 * np.array(per_frame), outliers, n_reg


def _drive(duration: float, hz: float):
    # one loop per 60 s, repeated: the same curvy lap as the tests, for as long as asked
    laps = max(1, int(round(duration / 60.0)))
    return simulate_drive(seed=0, duration=60.0 * laps, hz=hz, laps=laps)


def _rss_mb() -> float:
    """Resident memory of this process now (MB), from /proc (0 where there is none)."""
    try:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024.0
    except (OSError, StopIteration):
        return 0.0


def _long_run(hours: float, hz: float, lag: float | None, minutes: float | None) -> dict:
    """One online pass over an ``hours`` drive (stopped after ``minutes``), in this process."""
    drive = _drive(3600.0 * hours, hz)
    frames = len(drive.t) if minutes is None else min(len(drive.t), int(round(60.0 * minutes * hz)) + 1)
    graph = FusionGraph(replace(FusionConfig(gps_mode="first"), online_lag_s=lag))
    rss0 = _rss_mb()
    t0 = time.perf_counter()
    ms, _, _ = _drive_loop(graph, drive, np.random.default_rng(1), frames)
    wall = time.perf_counter() - t0
    rss1 = _rss_mb()
    per_min = int(round(60.0 * hz))
    minute = [float(ms[i:i + per_min].mean()) for i in range(0, len(ms) - per_min + 1, per_min)]
    traj = graph.trajectory()
    return {
        "online_lag_s": lag, "frames": frames, "wall_s": wall, "ms_per_minute": minute,
        "rss_start_mb": rss0, "rss_end_mb": rss1, "variables": graph._isam.window_size(),
        "factors": graph._isam.factor_count(), "rmse_online_m": position_rmse(traj[:, 1:3], drive.gt[:frames]),
    }


def long_main(args: argparse.Namespace) -> None:
    """``--hours``: the lagged and the unbounded online solver over the same long drive."""
    lag = FusionConfig().online_lag_s
    spawn = multiprocessing.get_context("spawn")  # a fresh interpreter per solver: its own RSS
    runs = {}
    for name, run_lag, minutes in (("lagged", lag, None), ("unbounded", None, args.unbounded_minutes)):
        with spawn.Pool(1) as pool:
            runs[name] = pool.apply(_long_run, (args.hours, args.hz, run_lag, minutes))
    lagged, full = runs["lagged"], runs["unbounded"]
    n = min(len(lagged["ms_per_minute"]), len(full["ms_per_minute"]))  # minutes both ran
    out = {"hours": args.hours, "hz": args.hz, "online_lag_s": lag, "unbounded_frames": full["frames"]}
    for name, r in runs.items():
        m = r["ms_per_minute"]
        out[f"{name}_frames"] = r["frames"]
        out[f"{name}_ms_first_minute"] = m[0]
        out[f"{name}_ms_last_minute"] = m[-1]
        out[f"{name}_last_over_first"] = m[-1] / m[0]
        out[f"{name}_ms_at_minute_{n}"] = m[n - 1]
        out[f"{name}_rss_growth_mb"] = r["rss_end_mb"] - r["rss_start_mb"]
        out[f"{name}_rss_end_mb"] = r["rss_end_mb"]
        out[f"{name}_variables"] = r["variables"]
        out[f"{name}_factors"] = r["factors"]
        out[f"{name}_rmse_online_m"] = r["rmse_online_m"]
        out[f"{name}_wall_s"] = r["wall_s"]
    out["lagged_over_unbounded_ms_at_minute"] = lagged["ms_per_minute"][n - 1] / full["ms_per_minute"][n - 1]
    out["lagged_over_unbounded_rss_growth"] = out["lagged_rss_growth_mb"] / max(out["unbounded_rss_growth_mb"], 1e-9)
    out["compared_minute"] = n
    load = os.getloadavg()[0]
    print(f"{args.hours:g} h at {args.hz:g} Hz ({lagged['frames']} frames); machine: {os.cpu_count()} cores, load {load:.1f}")
    if full["frames"] < lagged["frames"]:
        print(f"the unbounded iSAM2 was stopped after {args.unbounded_minutes:g} min ({full['frames']} frames, --unbounded-minutes)")
    step = max(1, n // 12)
    print("minute  " + "  ".join(f"{i + 1:6d}" for i in range(0, n, step)))
    for name, r in runs.items():
        print(f"{name:9s}" + "  ".join(f"{r['ms_per_minute'][i]:6.2f}" for i in range(0, n, step)) + "  ms/frame")
    for name, r in runs.items():
        m = r["ms_per_minute"]
        print(f"{name}: {m[0]:.2f} ms/frame in the first minute, {m[-1]:.2f} in the last (minute {len(m)}): x{m[-1] / m[0]:.2f}; "
              f"RSS +{r['rss_end_mb'] - r['rss_start_mb']:.0f} MB over the online loop ({r['rss_end_mb']:.0f} MB); "
              f"{r['variables']} variables, {r['factors']} factors in the online solver; online APE RMSE {r['rmse_online_m']:.2f} m; "
              f"{r['wall_s']:.0f} s")
    print(f"lagged / unbounded at minute {n}: cost per frame x{out['lagged_over_unbounded_ms_at_minute']:.2f}, "
          f"RSS growth x{out['lagged_over_unbounded_rss_growth']:.2f} (both keep every factor for the batch smooth())")
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="simulated seconds (default 600)")
    parser.add_argument("--hz", type=float, default=10.0, help="frame rate (default 10)")
    parser.add_argument("--lag", default=None, help="FusionConfig.online_lag_s in s, or 'none' (default: the config's)")
    parser.add_argument("--hours", type=float, default=None, help="compare the lagged and the unbounded solver over H hours")
    parser.add_argument("--unbounded-minutes", type=float, default=None, help="with --hours: stop the unbounded one after M minutes")
    args = parser.parse_args()
    if args.hours is not None:
        long_main(args)
        return

    drive = _drive(args.duration, args.hz)
    cfg = FusionConfig(gps_mode="first")
    if args.lag is not None:
        cfg = replace(cfg, online_lag_s=None if args.lag.lower() == "none" else float(args.lag))
    graph = FusionGraph(cfg)
    ms, outliers, n_reg = _drive_loop(graph, drive, np.random.default_rng(1), len(drive.t))
    traj = graph.trajectory()
    t0 = time.perf_counter()
    smoothed = graph.smooth(covariances=False)
    smooth_s = time.perf_counter() - t0
    lm = np.array([[e.x, e.y] for e in smoothed])
    t0 = time.perf_counter()
    graph.smooth(covariances=True)
    smooth_cov_s = time.perf_counter() - t0
    last_min = ms[-int(60 * args.hz):]
    out = {
        "frames": len(drive.t),
        "online_lag_s": cfg.online_lag_s,
        "online_ms_per_frame_mean": float(ms.mean()),
        "online_ms_per_frame_p95": float(np.percentile(ms, 95)),
        "online_ms_per_frame_first_minute": float(ms[: int(60 * args.hz)].mean()),
        "online_ms_per_frame_last_minute": float(last_min.mean()),
        "smooth_s": smooth_s,
        "smooth_with_covariances_s": smooth_cov_s,
        "rmse_odometry_m": position_rmse(dead_reckoning(drive, traj[0, 1:]), drive.gt),
        "rmse_online_m": position_rmse(traj[:, 1:3], drive.gt),
        "rmse_smoothed_m": position_rmse(lm, drive.gt),
        "registrations": n_reg,
        "outliers_accepted": int(sum(outliers)),
        "outliers": len(outliers),
        "inliers_rejected": int(sum(not r.accepted for r in graph.registrations) - (len(outliers) - sum(outliers))),
    }
    load = os.getloadavg()[0]
    print(f"{out['frames']} frames ({args.duration:.0f} s at {args.hz:g} Hz); online lag {cfg.online_lag_s} s; "
          f"machine: {os.cpu_count()} cores, load {load:.1f}")
    print(f"online: {out['online_ms_per_frame_mean']:.2f} ms/frame mean (first minute {out['online_ms_per_frame_first_minute']:.2f}, "
          f"last minute {out['online_ms_per_frame_last_minute']:.2f}, p95 {out['online_ms_per_frame_p95']:.2f}); "
          f"LM pass {smooth_s:.2f} s ({smooth_cov_s:.2f} s with marginal covariances)")
    print(f"APE RMSE: odometry {out['rmse_odometry_m']:.2f} m, online {out['rmse_online_m']:.2f} m, smoothed {out['rmse_smoothed_m']:.2f} m; "
          f"outliers accepted {out['outliers_accepted']}/{out['outliers']}, inliers rejected {out['inliers_rejected']}")
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}))


if __name__ == "__main__":
    main()
