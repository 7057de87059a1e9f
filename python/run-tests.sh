#!/usr/bin/env bash
# The Python package's tests (python/tests) against the liquids binary: a venv with numpy,
# Pillow, scipy and pytest (and PyTorch when its wheel can be had; its tests skip, saying so,
# without it), the package installed from python/, then pytest.
#
#   python/run-tests.sh            # after `cargo build --release` (or `cargo test --release`)
#
# LIQUIDS_BIN: the binary (default: $CARGO_TARGET_DIR or target/, release/liquids).
# LIQUIDS_VENV: where the venv lives (default /var/tmp/liquids-venv; reused between runs).
# LIQUIDS_TORCH=0: do not try to install PyTorch.
set -euo pipefail
cd "$(dirname "$0")/.."

target="${CARGO_TARGET_DIR:-target}"
export LIQUIDS_BIN="${LIQUIDS_BIN:-$target/release/liquids}"
if [ ! -x "$LIQUIDS_BIN" ]; then
  cargo build --release -q -p liquids
fi
venv="${LIQUIDS_VENV:-/var/tmp/liquids-venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
pip() { "$venv/bin/python" -m pip "$@"; }
pip install -q --disable-pip-version-check numpy pillow scipy pytest
if [ "${LIQUIDS_TORCH:-1}" != 0 ] && ! "$venv/bin/python" -c "import torch" 2>/dev/null; then
  # The PyPI wheel (the project's peer version first); a few GB, so a failure only skips.
  pip install -q --disable-pip-version-check torch==2.13.0 \
    || pip install -q --disable-pip-version-check torch \
    || echo "PyPI's torch wheel could not be installed: the PyTorch tests skip"
fi
pip install -q --disable-pip-version-check --force-reinstall --no-deps ./python
"$venv/bin/python" -m pytest -q -rs python/tests
