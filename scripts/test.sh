#!/usr/bin/env bash
# Set up the environment (idempotent) and run every test: cargo test, the stub check of the native
# module (mypy's stubtest: python/bevloc/_core.pyi against the built extension), then pytest.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -k lift -x`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/env.sh"
VENV="${BEVLOC_VENV:-$ROOT/.venv}"
cd "$ROOT"
echo "[test] cargo test"
cargo test --release --quiet
echo "[test] stubtest bevloc._core"
"$VENV/bin/python" -m mypy.stubtest bevloc._core
echo "[test] pytest"
"$VENV/bin/python" -m pytest -q "$@"
