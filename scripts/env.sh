#!/usr/bin/env bash
# Create (once) and refresh the project environment: a virtualenv at .venv with every Python
# dependency from PyPI, and the Rust extension built in release mode into python/bevloc/.
# Idempotent: dependencies are reinstalled only when pyproject.toml changes; the extension is
# rebuilt incrementally by cargo. Source it (`. scripts/env.sh`) or run it.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${BEVLOC_VENV:-$ROOT/.venv}"
PY="${PYTHON:-$(command -v python3.11 || command -v python3)}"

command -v cargo >/dev/null || { echo "error: cargo not found (install Rust with rustup)" >&2; exit 1; }
if [ ! -x "$VENV/bin/python" ]; then
  echo "[env] creating virtualenv $VENV with $PY"
  "$PY" -m venv "$VENV"
fi
STAMP="$VENV/.bevloc-deps-$(sha256sum "$ROOT/pyproject.toml" | cut -c1-16)"
if [ ! -f "$STAMP" ]; then
  echo "[env] installing Python dependencies (first run: torch from PyPI is a CUDA build, ~3 GB; it runs on the CPU)"
  # The installed environment takes about 7 GB (torch, its nvidia packages and triton); say so
  # up front rather than leave pip to fail half-way with ENOSPC.
  FREE_KB="$(df -Pk "$VENV" | awk 'NR==2 {print $4}')"
  if [ -n "$FREE_KB" ] && [ "$FREE_KB" -lt $((8 * 1024 * 1024)) ]; then
    echo "[env] warning: only $((FREE_KB / 1024)) MiB free under $VENV; the install needs about 7 GB" >&2
  fi
  "$VENV/bin/python" -m pip install -q --upgrade pip "maturin>=1.9,<2"
  # test + train + viz: CI covers the rerun recording, the torch backend, training and export as well as the onnx backend
  "$VENV/bin/python" -m pip install -q -e "$ROOT[test,train,viz]"
  rm -f "$VENV"/.bevloc-deps-*
  touch "$STAMP"
fi
echo "[env] building the Rust extension (release, incremental)"
( cd "$ROOT" && VIRTUAL_ENV="$VENV" "$VENV/bin/maturin" develop --release --skip-install --quiet )
"$VENV/bin/python" -c "import bevloc; print('[env] bevloc', bevloc.__version__, 'ready')"
