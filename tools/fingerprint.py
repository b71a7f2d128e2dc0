"""Fingerprint fixed-seed localize runs, to check that a refactor leaves trajectories bit-identical.

Generates (once) a small synthetic world with a fixed seed and procedural land cover, localizes its
test drive in several modes through the ``bevloc localize`` CLI of the interpreter that runs this
script, and prints one JSON object: per run, the SHA-256 of ``trajectory.tum`` and of the
trajectory columns of ``trajectory.csv``, and the APE. Compare two JSON files with ``--compare``.

    python tools/fingerprint.py --world /tmp/fp/world --out /tmp/fp/before > before.json
    python tools/fingerprint.py --world /tmp/fp/world --out /tmp/fp/after > after.json
    python tools/fingerprint.py --compare before.json after.json
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import subprocess
import sys
from pathlib import Path

#: run name -> extra ``bevloc localize`` arguments
RUNS = {
    "classical_gps_first": ["--classical", "--gps", "first"],
    "classical_vo": ["--classical", "--gps", "first", "--odom-topic", "none"],
    "learned_torch_gps_first": ["--mode", "learned", "--backend", "torch", "--gps", "first"],
    "learned_onnx_gps_first": ["--mode", "learned", "--backend", "onnx", "--gps", "first"],
    "learned_torch_gps_sparse": ["--mode", "learned", "--backend", "torch"],
    "dense_gps_first": ["--mode", "dense", "--gps", "first"],
    "combined_gps_first": ["--mode", "combined", "--gps", "first"],
}
#: trajectory.csv columns that are timings (they differ from run to run and are not compared)
TIMING_WORDS = ("time_ms", "_ms", "fps", "wall")


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _csv_digest(path: Path) -> str:
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    keep = [i for i, name in enumerate(rows[0]) if not any(w in name for w in TIMING_WORDS)]
    return _sha("\n".join(",".join(r[i] for i in keep) for r in rows).encode())


def _world(world: Path, frames: int) -> None:
    if (world / "splits.json").exists():
        return
    subprocess.run([sys.executable, "-m", "bevloc", "synth", str(world), "--preset", "small", "--seed", "0",
                    "--world-size", "400", "--frames", "30", "--test-frames", str(frames), "--landcover", "procedural"],
                   check=True, stdout=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", type=Path, help="world folder (generated when missing)")
    ap.add_argument("--out", type=Path, help="output folder for the runs")
    ap.add_argument("--frames", type=int, default=300, help="test-drive frames (default 300)")
    ap.add_argument("--only", help="comma-separated run names (default: all of %s)" % ", ".join(RUNS))
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = ap.parse_args()
    if args.compare:
        a, b = (json.loads(p.read_text()) for p in args.compare)
        bad = [k for k in a if k in b and (a[k]["tum"], a[k]["csv"]) != (b[k]["tum"], b[k]["csv"])]
        for k in a:
            print(f"{k:28s} {'identical' if k not in bad else 'DIFFERENT'}  ape {a[k]['ape']} -> {b.get(k, {}).get('ape')}")
        sys.exit(1 if bad else 0)
    if args.world is None or args.out is None:
        ap.error("--world and --out are required (or --compare)")
    _world(args.world, args.frames)
    result = {}
    for name, extra in RUNS.items():
        if args.only and name not in args.only.split(","):
            continue
        out = args.out / name
        subprocess.run([sys.executable, "-m", "bevloc", "localize", str(args.world / "test_00.bag"),
                        "--map", str(args.world / "map.tif"), "--out", str(out), "--gt", str(args.world / "test_00.gt.tum"),
                        "--volumes", "0", *extra], check=True, stdout=subprocess.DEVNULL)
        summary = json.loads((out / "summary.json").read_text())
        result[name] = {"tum": _sha((out / "trajectory.tum").read_bytes()), "csv": _csv_digest(out / "trajectory.csv"),
                        "ape": round(summary["metrics_vs_ground_truth"]["bevloc"]["ape_rmse"], 6)}
        print(name, result[name], file=sys.stderr, flush=True)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
