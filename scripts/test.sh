#!/usr/bin/env bash
# Set up the environment (idempotent) and run every test: cargo test, then pytest.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -k lift -x`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/env.sh"
VENV="${BEVLOC_VENV:-$ROOT/.venv}"
cd "$ROOT"
echo "[test] cargo test"
cargo test --release --quiet
echo "[test] pytest"
"$VENV/bin/python" -m pytest -q "$@"
