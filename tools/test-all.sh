#!/usr/bin/env bash
# Runs every test of the project: the Rust workspace (unit, closed-loop, CLI, dialect) and the
# Python tests (pymavlink against the generated dialect), in a virtual environment it makes
# itself (.venv, git-ignored) from tests/python/requirements.txt.
#
# Usage: tools/test-all.sh            (from anywhere; needs cargo and python3)
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"

echo "== cargo test (workspace)"
bash tools/build-board.sh -q  # the image the HIL tests fly (they rebuild it too, if stale)
cargo test --workspace --all-targets

echo "== python tests"
venv="$repo/.venv"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
"$venv/bin/python" -m pytest -q tests/python

echo "== python tests against HIL (the pymavlink flow, unchanged, against the M4F image in QEMU)"
SMH_VEHICLE=hil "$venv/bin/python" -m pytest -q tests/python/test_sitl_pymavlink.py
