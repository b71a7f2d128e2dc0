#!/usr/bin/env bash
# Set up the environment (idempotent) and run the main job. Outputs go to out/quickstart/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/env.sh"
VENV="${BEVLOC_VENV:-$ROOT/.venv}"
OUT="$ROOT/out/quickstart"
mkdir -p "$OUT"
"$VENV/bin/bevloc" demo --out "$OUT"
