#!/usr/bin/env bash
# Install bevloc without torch (idempotent) and run the main job: generate a small synthetic world
# (400 m, procedural land cover: nothing outside the repository is read) with a 60 s, ~150 m
# test drive (once, a few minutes), localize that drive in its aerial map with GPS only at the
# start, and print the estimate's and odometry-only APE.
# Outputs go to out/quickstart/ (world/, localize/: trajectory.tum/.csv/.png, summary.json, volumes/).
# BEVLOC_LANDCOVER=DIR generates the world with real NAIP land cover instead (e.g. ../shared/data;
# see `bevloc synth --help`); BEVLOC_QUICKSTART_MODE=classical|learned|combined|dense picks the
# localization mode (default: combined, the classical matcher and the shipped dense model on ONNX
# Runtime, which is also what `bevloc localize` alone runs).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# The light install: `pip install .` (no torch; the learned and dense modes run on ONNX Runtime) into its own
# venv. A re-run rebuilds the wheel (cargo is incremental) and reinstalls bevloc only.
VENV="${BEVLOC_LIGHT_VENV:-$ROOT/.venv-light}"
command -v cargo >/dev/null || { echo "error: cargo not found (install Rust with rustup)" >&2; exit 1; }
if [ ! -x "$VENV/bin/python" ]; then
  "${PYTHON:-$(command -v python3.11 || command -v python3)}" -m venv "$VENV"
fi
echo "[quickstart] pip install $ROOT into $VENV (no torch; first run: a few minutes)"
CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}" "$VENV/bin/python" -m pip install -q "$ROOT"
OUT="$ROOT/out/quickstart"
WORLD="$OUT/world"
LANDCOVER="${BEVLOC_LANDCOVER:-procedural}"
MODE="${BEVLOC_QUICKSTART_MODE:-combined}"
BAG="$WORLD/test_00.bag"
if [ ! -f "$WORLD/splits.json" ] || [ ! -e "$BAG" ]; then
  rm -rf "$WORLD"  # an older quick start's world (one 30 s train bag) is replaced
  "$VENV/bin/bevloc" synth "$WORLD" --preset small --seed 0 --world-size 400 --frames 30 --test-frames 600 \
    --landcover "$LANDCOVER"
fi
case "$MODE" in
  classical|learned|combined|dense) MODE_ARGS=(--mode "$MODE") ;;
  *) echo "error: BEVLOC_QUICKSTART_MODE must be classical, learned, combined or dense, got '$MODE'" >&2; exit 2 ;;
esac
"$VENV/bin/bevloc" localize "$BAG" --map "$WORLD/map.tif" --out "$OUT/localize" \
  --gt "$WORLD/test_00.gt.tum" --gps first ${MODE_ARGS[@]+"${MODE_ARGS[@]}"}
"$VENV/bin/python" - "$WORLD/splits.json" "$OUT/localize/summary.json" <<'PY'
import json, sys
splits, summary = (json.load(open(p)) for p in sys.argv[1:3])
drive = splits["world"]["trajectories"]["test_00"]
m = summary["metrics_vs_ground_truth"]
print(f"[quickstart] {summary['frames']} frames, {drive['length_m']:.0f} m in {drive['duration_s']:.0f} s "
      f"({splits['landcover']['kind']} land cover), GPS at the start only: APE RMSE {summary['mode']} "
      f"{m['bevloc']['ape_rmse']:.2f} m, odometry only {m['odometry']['ape_rmse']:.2f} m")
PY
echo "[quickstart] open $OUT/localize/trajectory.png"
