"""Drift of the built-in RGB-D visual odometry on the synthetic test trajectories, next to the
bag's own (wheel/INS-like) odometry, and its speed.

For each test trajectory (main world and held-out world) of a ``bevloc synth`` folder, the VO
(``bevloc.vo.RgbdOdometry``, used by ``bevloc localize --odom-topic none``) is run over the bag's
frames and both odometries are anchored at the first ground-truth pose; the drift is the APE RMSE,
the final position error as a share of the distance driven, and the RPE per 10 m (evo). Prints a
table and, as the last line, one JSON object.

    python benchmarks/bench_vo.py [DATA_DIR] [--max-frames N]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from bevloc.trajectory import read_tum
from bevloc.trajectory import trajectory_errors
from bevloc.io import BagReader
from bevloc.trajectory import odom_in_world
from bevloc.vo import RgbdOdometry


def _test_bags(root: Path) -> list[tuple[str, Path, Path]]:
    doc = json.loads((root / "splits.json").read_text())
    out = []
    for key in ("world", "heldout"):
        if key not in doc:
            continue
        d = root / doc[key].get("dir", ".")
        for name, t in doc[key]["trajectories"].items():
            if t["split"] == "test":
                out.append((f"{key}/{name}", d / t["bag"], d / t["gt"]))
    return out


def _drift(stamps: np.ndarray, xyyaw: np.ndarray, gt_t: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    i0 = int(np.argmin(np.abs(gt_t - stamps[0])))
    w = odom_in_world(xyyaw, gt[i0], xyyaw[0])
    err = trajectory_errors(stamps, w, gt_t, gt, rpe_deltas_m=(10.0,))
    j = np.searchsorted(gt_t, stamps[-1]).clip(0, len(gt_t) - 1)
    dist = float(np.sum(np.hypot(*np.diff(gt[i0 : j + 1, :2], axis=0).T)))
    end = float(np.hypot(*(w[-1, :2] - gt[j, :2])))
    return {"ape_rmse": err["ape_rmse"], "rpe_10m_rmse": err["rpe_10m_rmse"], "end_error_pct": 100.0 * end / max(dist, 1e-9),
            "distance_m": dist}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", default="data/standard", help="a `bevloc synth` folder (default data/standard)")
    ap.add_argument("--max-frames", type=int, default=None)
    args = ap.parse_args()
    rows, times = [], []
    for name, bag, gt_path in _test_bags(Path(args.data)):
        gt_rows = read_tum(gt_path)
        gt_t, gt = gt_rows[:, 0], gt_rows[:, 1:]
        vo, stamps, vo_xy, od_xy = None, [], [], []
        for k, f in enumerate(BagReader(bag).frames()):
            if args.max_frames is not None and k >= args.max_frames:
                break
            if vo is None:
                vo = RgbdOdometry(f.K, f.T_base_cam)
            t0 = time.perf_counter()
            step = vo.step(f.stamp, f.rgb, f.depth)
            times.append(time.perf_counter() - t0)
            stamps.append(f.stamp)
            vo_xy.append(step.odom)
            od_xy.append(f.odom)
        s = np.asarray(stamps)
        r = {"trajectory": name, "vo": _drift(s, np.asarray(vo_xy), gt_t, gt)}
        if all(o is not None for o in od_xy):
            r["bag_odometry"] = _drift(s, np.asarray(od_xy, dtype=np.float64), gt_t, gt)
        rows.append(r)
    print(f"{'trajectory':<20}{'m':>7}{'VO APE':>9}{'VO end %':>10}{'VO RPE10':>10}{'odom APE':>10}{'odom end %':>11}")
    for r in rows:
        v, o = r["vo"], r.get("bag_odometry", {})
        print(f"{r['trajectory']:<20}{v['distance_m']:>7.0f}{v['ape_rmse']:>9.2f}{v['end_error_pct']:>10.2f}{v['rpe_10m_rmse']:>10.2f}"
              f"{o.get('ape_rmse', float('nan')):>10.2f}{o.get('end_error_pct', float('nan')):>11.2f}")
    def mean(key: str, src: str) -> float:
        vals = [r[src][key] for r in rows if src in r]
        return round(float(np.mean(vals)), 3) if vals else float("nan")

    out = {"trajectories": len(rows), "vo_ape_rmse_mean": mean("ape_rmse", "vo"), "vo_end_error_pct_mean": mean("end_error_pct", "vo"),
           "vo_rpe_10m_mean": mean("rpe_10m_rmse", "vo"), "odom_ape_rmse_mean": mean("ape_rmse", "bag_odometry"),
           "odom_end_error_pct_mean": mean("end_error_pct", "bag_odometry"),
           "vo_ms_per_frame": round(1e3 * float(np.median(times)), 2) if times else float("nan"),
           "load_average": round(os.getloadavg()[0], 2)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
