"""Benchmark of the GTSAM fusion on a simulated drive: cost per frame online, the batch pass, accuracy.

A 10-minute drive at 10 Hz (default) around a ~300 m loop (repeated), odometry with a 3 % scale
error and a 0.01 rad/s yaw-rate bias, registrations at 5 Hz with 1.5 m noise and 1 in 16 a gross
outlier, GPS at the start only. Per frame: add_frame, the registration when due, estimate()
(what ``bevloc localize`` does). Prints a summary, then as the last line one JSON object.

    python benchmarks/bench_fusion.py [--duration S] [--hz HZ]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from bevloc.fusion import FusionConfig
from bevloc.fusion.graph import FusionGraph
from bevloc.fusion.initial import WorldFix

# the test oracles live in the repository's tests/reference/, outside the package
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference.fusion_sim import dead_reckoning, position_rmse, simulate_drive, simulate_registration  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="simulated seconds (default 600)")
    parser.add_argument("--hz", type=float, default=10.0, help="frame rate (default 10)")
    args = parser.parse_args()

    # one loop per 60 s, repeated: the same curvy lap as the tests, for as long as asked
    laps = max(1, int(round(args.duration / 60.0)))
    drive = simulate_drive(seed=0, duration=60.0 * laps, hz=args.hz, laps=laps)
    rng = np.random.default_rng(1)
    graph = FusionGraph(FusionConfig(gps_mode="first"))
    per_frame, outliers, n_reg = [], [], 0
    for k, stamp in enumerate(drive.t):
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
    ms = 1e3 * np.array(per_frame)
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
    print(f"{out['frames']} frames ({args.duration:.0f} s at {args.hz:g} Hz); machine: {os.cpu_count()} cores, load {load:.1f}")
    print(f"online: {out['online_ms_per_frame_mean']:.2f} ms/frame mean (first minute {out['online_ms_per_frame_first_minute']:.2f}, "
          f"last minute {out['online_ms_per_frame_last_minute']:.2f}, p95 {out['online_ms_per_frame_p95']:.2f}); "
          f"LM pass {smooth_s:.2f} s ({smooth_cov_s:.2f} s with marginal covariances)")
    print(f"APE RMSE: odometry {out['rmse_odometry_m']:.2f} m, online {out['rmse_online_m']:.2f} m, smoothed {out['rmse_smoothed_m']:.2f} m; "
          f"outliers accepted {out['outliers_accepted']}/{out['outliers']}, inliers rejected {out['inliers_rejected']}")
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}))


if __name__ == "__main__":
    main()
