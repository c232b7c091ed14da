#!/usr/bin/env bash
# Builds the Python bindings into a venv and runs their tests (pytest, with Gymnasium's
# environment checker and the package's doctests). Used by .ci/run; needs PyPI.
# VENV (default python/.venv) and CARGO_TARGET_DIR (default the main crate's
# target, so the lcv library built by `cargo build --release` is reused: python/Cargo.lock
# pins the same versions as ../Cargo.lock) may be set.
set -euo pipefail
cd "$(dirname "$0")"
VENV="${VENV:-$PWD/.venv}"
if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV"
fi
"$VENV/bin/pip" install -q --disable-pip-version-check maturin pytest gymnasium numpy
export VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/../target}"
maturin develop --release -q
python -m pytest -q tests --doctest-modules pysrc/lcv
