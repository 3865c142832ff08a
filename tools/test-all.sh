#!/usr/bin/env bash
# Runs every test of the project: the Rust workspace (unit, closed-loop, CLI, dialect, HIL under
# QEMU), the fuzz targets' regressions and a short fuzz smoke (firmware/fuzz, cargo-fuzz), and the
# Python end-to-end tests (pymavlink, MAVSDK, MAVProxy against real SITL and HIL
# processes), in a virtual environment it makes itself (.venv, git-ignored) from
# tests/python/requirements.txt.
#
# Usage: tools/test-all.sh            (from anywhere; needs cargo, rustup and python3; installs
#                                      the thumbv7em target, and QEMU when run as root)
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"

# What a fresh machine lacks: the Cortex-M4F target and QEMU (the HIL tests fail without them).
rustup target add thumbv7em-none-eabihf >/dev/null 2>&1 || true
if ! command -v qemu-system-arm >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        apt-get update -qq && apt-get install -y -qq qemu-system-arm
    else
        echo "error: qemu-system-arm is missing (Debian: apt-get install qemu-system-arm)" >&2
        exit 1
    fi
fi

echo "== cargo test (workspace)"
bash tools/build-board.sh -q  # the image the HIL tests fly (they rebuild it too, if stale)
cargo test --workspace --all-targets

echo "== fuzzing: the regressions and seeds replayed, then a short smoke of every target"
# The long runs (10 million executions per target) are a report: tools/fuzz.sh --runs 10000000.
(cd firmware/fuzz && cargo test -q)
bash tools/fuzz.sh --install --time "${SMH_FUZZ_SMOKE_S:-15}"

echo "== python tests"
venv="$repo/.venv"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
"$venv/bin/python" -m pytest -q tests/python

echo "== report commands, smoke (the figures come from the full runs: see README, Speed)"
# tools/speed_report.py --sweep-runs 200 --log-mb 100 is the report; here a few runs of each part.
"$venv/bin/python" tools/speed_report.py --no-build --runs 3 --sweep-runs 4 --log-mb 1

echo "== python tests against HIL (the pymavlink flow and the mission tests of pymavlink, MAVSDK and MAVProxy, unchanged, against the M4F image in QEMU)"
# On the truth: with its estimator the board needs about 510 B of HIL_SENSOR/ATT_POS_MOCAP per 10 ms
# tick, which QEMU's UART model takes 18-30 ms to deliver (one byte per main-loop iteration), too slow
# for these wall-clock flows; sim-bridge/tests/hil_qemu.rs flies the board on its estimator.
SMH_VEHICLE=hil SMH_STATE=truth "$venv/bin/python" -m pytest -q tests/python/test_sitl_pymavlink.py \
    tests/python/test_mission_pymavlink.py tests/python/test_mission_mavsdk.py \
    tests/python/test_mission_mavproxy.py

echo "== python tests against HIL on the STM32F405 image (QEMU netduinoplus2): the pymavlink flows"
SMH_VEHICLE=hil SMH_BOARD=stm32f405 SMH_STATE=truth "$venv/bin/python" -m pytest -q \
    tests/python/test_sitl_pymavlink.py tests/python/test_mission_pymavlink.py
