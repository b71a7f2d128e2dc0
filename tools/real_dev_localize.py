"""Localize every development trajectory of a real-orthophoto set (``bevloc synth --preset real``)
with ``bevloc localize BAG --map MAP --out DIR --classical --gps first --gt GT`` and tabulate the
APE RMSE of the classical mode against odometry alone, per trajectory, per place and pooled
(RMSE over all poses). Resumable: a trajectory whose ``summary.json`` exists is not run again.

    python tools/real_dev_localize.py data/real --out out/real_dev [--mode classical|learned|combined|dense] [--config FILE] [--checkpoint MODEL]

Writes ``OUT/results.json`` and ``OUT/results.md``. Only the dev places are run; nothing here is
tuned on them.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path


def _pool(rows: list[dict], key: str) -> float:
    n = sum(r["poses"] for r in rows if math.isfinite(r[key]))
    return math.sqrt(sum(r["poses"] * r[key] ** 2 for r in rows if math.isfinite(r[key])) / n) if n else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--mode", choices=("classical", "learned", "combined", "dense"), default="classical")
    ap.add_argument("--config", default=None, help="LocalizerConfig overrides (bevloc localize --config)")
    ap.add_argument("--places", nargs="*", default=None, help="only these development places")
    ap.add_argument("--checkpoint", default=None, help="the learned model (bevloc localize --checkpoint; default: the shipped one)")
    args = ap.parse_args()
    pdocs = {p.parent.name: json.loads(p.read_text()) for p in sorted((args.data / "places").glob("*/splits.json"))}
    dev = sorted(n for n, d in pdocs.items() if d.get("place_split") == "dev" and (not args.places or n in args.places))
    rows = []
    t0 = time.perf_counter()
    for place in dev:
        info = pdocs[place]["place_info"]
        pdir = args.data / info["dir"]
        w = pdocs[place]["world"]
        for name in w["test"]:
            t = w["trajectories"][name]
            out = args.out / place / name
            summ = out / "summary.json"
            cmd = [sys.executable, "-m", "bevloc", "localize", str(pdir / t["bag"]), "--map", str(pdir / "map.tif"),
                   "--out", str(out), "--gps", "first", "--gt", str(pdir / t["gt"])]
            cmd += ["--mode", args.mode, "--volumes", "0"] + (["--config", args.config] if args.config else [])
            cmd += ["--checkpoint", args.checkpoint] if args.checkpoint else []
            if not summ.is_file():
                r = subprocess.run(cmd, capture_output=True, text=True)
                if r.returncode != 0:
                    raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stderr[-2000:]}")
            doc = json.loads(summ.read_text())
            m = doc["metrics_vs_ground_truth"]
            integ = doc.get("registration_integrity", {}).get("all", {})
            row = {"place": place, "trajectory": name, "frames": t["frames"], "length_m": t["length_m"],
                   "poses": int(m["odometry"]["matched_poses"]), "odometry": float(m["odometry"]["ape_rmse"]),
                   "bevloc": float(m["bevloc"]["ape_rmse"]), "bevloc_online": float(m["bevloc_online"]["ape_rmse"]),
                   "gap": info["map"]["domain_gap"]["kind"], "command": " ".join(cmd[2:]),
                   "accepted": integ.get("registrations", 0), "beyond_3_sigma": integ.get("beyond", 0),
                   "fps": doc["frames_per_second"]}
            rows.append(row)
            print(f"{place}/{name}: odometry {row['odometry']:.2f} m, {args.mode} {row['bevloc']:.2f} m "
                  f"(online {row['bevloc_online']:.2f} m), {row['length_m']} m, {row['beyond_3_sigma']}/{row['accepted']} "
                  f"accepted beyond 3 sigma, {row['fps']} frames/s", flush=True)
    places = {}
    for r in rows:
        places.setdefault(r["place"], []).append(r)
    per_place = {p: {k: _pool(v, k) for k in ("odometry", "bevloc", "bevloc_online")} | {"trajectories": len(v), "length_m": sum(x["length_m"] for x in v)}
                 for p, v in places.items()}
    pooled = {k: _pool(rows, k) for k in ("odometry", "bevloc", "bevloc_online")}
    n_acc = sum(r["accepted"] for r in rows)
    pooled["integrity_beyond_3_sigma"] = sum(r["beyond_3_sigma"] for r in rows) / n_acc if n_acc else float("nan")
    pooled["worse_than_odometry"] = sum(r["bevloc"] > r["odometry"] for r in rows)
    wins = sum(1 for v in per_place.values() if v["bevloc"] < v["odometry"])
    res = {"data": str(args.data), "dev_places": dev, "mode": args.mode, "gps": "first", "trajectories": rows, "per_place": per_place,
           "pooled": pooled, "places_where_better_than_odometry": wins, "places": len(per_place),
           "seconds": round(time.perf_counter() - t0, 1)}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(res, indent=2) + "\n")
    lines = [f"| place | map | trajectories | length m | odometry APE m | {args.mode} APE m (batch) | online APE m |", "|---|---|---|---|---|---|---|"]
    for p, v in per_place.items():
        lines.append(f"| {p} | {places[p][0]['gap']} | {v['trajectories']} | {v['length_m']:.0f} | {v['odometry']:.2f} | {v['bevloc']:.2f} | {v['bevloc_online']:.2f} |")
    lines.append(f"| **pooled** | | {len(rows)} | {sum(r['length_m'] for r in rows):.0f} | {pooled['odometry']:.2f} | {pooled['bevloc']:.2f} | {pooled['bevloc_online']:.2f} |")
    lines.append(f"\naccepted registrations beyond 3 sigma of their covariance: {100 * pooled['integrity_beyond_3_sigma']:.1f} % "
                 f"of {n_acc}; trajectories worse than odometry: {pooled['worse_than_odometry']} of {len(rows)}")
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(json.dumps({"pooled": pooled, "better_places": f"{wins}/{len(per_place)}"}))


if __name__ == "__main__":
    main()
