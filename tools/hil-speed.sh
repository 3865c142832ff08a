#!/usr/bin/env bash
# Real-time factor of `sim-bridge hil --qemu` per board, in one run: on the truth
# (SMH_HIL_STATE), and on the board's estimator with PX4's HIL messages (`--hil-sensors
# standard`, what the bridge sent before SMH_HIL_SENSORS) and with SMH_HIL_SENSORS (the
# default). Each run is `--speed max` for DURATION simulated seconds (default 20) with no client;
# the bytes a tick are the lockstep input the bridge wrote. Needs qemu-system-arm and the
# thumbv7em-none-eabihf target. `SMH_BOARDS="stm32f405"` reports only the boards named.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
duration="${1:-20}"
bash tools/build-board.sh -q
cargo build -q --release -p sim-bridge
printf '%-11s %-26s %8s %10s\n' board input speed "B a tick"
for board in ${SMH_BOARDS:-mps2-an386 stm32f405}; do
    for input in "truth:--state truth" "estimator, standard:--hil-sensors standard" \
        "estimator, SMH_HIL_SENSORS:--hil-sensors batched"; do
        name="${input%%:*}"
        # shellcheck disable=SC2086 # the flags are words
        ./target/release/sim-bridge hil --qemu --no-web --board "$board" ${input#*:} --speed max \
            --duration "$duration" --quiet --json |
            python3 -c 'import json, sys
r = json.load(sys.stdin)
print("%-11s %-26s %7.2fx %10.0f" % (sys.argv[1], sys.argv[2], r["achieved_speed"], r["hil_bytes_per_tick"]))' \
                "$board" "$name"
    done
done
