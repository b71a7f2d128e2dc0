#!/usr/bin/env bash
# Set up the environment (idempotent) and run the main job: generate a small synthetic world (400 m)
# with one 30 s bag (once, about a minute), then localize that bag in its aerial map with GPS only at the start, with the shipped model.
# Outputs go to out/quickstart/ (trajectory.tum/.csv/.png, summary.json, volumes/).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/env.sh"
VENV="${BEVLOC_VENV:-$ROOT/.venv}"
OUT="$ROOT/out/quickstart"
WORLD="$OUT/world"
if [ ! -f "$WORLD/splits.json" ]; then
  "$VENV/bin/bevloc" synth "$WORLD" --preset small --seed 0 --frames 300 --world-size 400
fi
BAG="$(ls "$WORLD"/*.bag | head -n 1)"
"$VENV/bin/bevloc" localize "$BAG" --map "$WORLD/map.tif" --out "$OUT/localize" \
  --gt "${BAG%.bag}.gt.tum" --gps first
echo "[quickstart] open $OUT/localize/trajectory.png"
