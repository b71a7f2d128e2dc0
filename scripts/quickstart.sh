#!/usr/bin/env bash
# Install bevloc without torch (idempotent) and run the main job: generate a small synthetic world (400 m)
# with one 30 s bag (once, about a minute), then localize that bag in its aerial map with GPS only at the start, with the shipped model.
# Outputs go to out/quickstart/ (trajectory.tum/.csv/.png, summary.json, volumes/).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# The light install: `pip install .` (no torch; the learned mode runs on ONNX Runtime) into its own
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
if [ ! -f "$WORLD/splits.json" ]; then
  "$VENV/bin/bevloc" synth "$WORLD" --preset small --seed 0 --frames 300 --world-size 400
fi
BAG="$(ls "$WORLD"/*.bag | head -n 1)"
"$VENV/bin/bevloc" localize "$BAG" --map "$WORLD/map.tif" --out "$OUT/localize" \
  --gt "${BAG%.bag}.gt.tum" --gps first
echo "[quickstart] open $OUT/localize/trajectory.png"
