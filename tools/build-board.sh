#!/usr/bin/env bash
# Builds the board images (firmware/boards, their own workspace) for the Cortex-M4F:
#   target/board/thumbv7em-none-eabihf/release/smh-board-mps2-an386   (QEMU mps2-an386)
#   target/board/thumbv7em-none-eabihf/release/smh-board-stm32f405    (STM32F405; QEMU netduinoplus2)
# One cargo call per board: the STM32 HAL turns on cortex-m-rt's `device` feature, which a
# board without a device crate (mps2-an386) cannot link with, and features unify within a call.
# Extra arguments go to both calls (e.g. -q, --features panic-test). Needs the
# thumbv7em-none-eabihf target. `SMH_BOARDS="stm32f405"` builds only the boards named.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
for board in ${SMH_BOARDS:-mps2-an386 stm32f405}; do
    cargo build --release --target thumbv7em-none-eabihf \
        --manifest-path firmware/boards/Cargo.toml --target-dir target/board \
        -p "smh-board-$board" "$@"
done
