#!/usr/bin/env bash
# Enforces the boundary between the portable flight core (firmware/src: node, controller,
# flight modes, link) and the board layer (firmware/boards: smh-bsp and the board crates): the
# core mentions nothing
# board-specific and depends on no board crate. Run by .ci/run; exits non-zero on a breach.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
fail=0

# 1. Source: no board crates, no panic handler crates, no entry points, no unsafe, no
#    mutable statics. (`forbid(unsafe_code)` in lib.rs backs the unsafe rule up.)
pattern='cortex_m|cortex-m|panic_|#\[entry\]|#\[exception\]|#\[interrupt\]|#\[panic_handler\]|\bunsafe\b|static mut|embedded_hal|smh_board|smh_bsp|stm32'
# Comment lines (docs may say "no `unsafe`") do not count.
if hits=$(grep -rnE "$pattern" firmware/src firmware/control/src firmware/estimator/src firmware/mission/src | grep -vE '^[^:]+:[0-9]+:[[:space:]]*//'); then
    echo "check-boundary: board-specific code in firmware/src:"
    echo "$hits"
    fail=1
fi

# 2. Manifest: the core's own dependencies.
if grep -nE '^(cortex-m|cortex-m-rt|panic-|embedded-hal|smh-board|smh-bsp|stm32)' firmware/Cargo.toml firmware/control/Cargo.toml firmware/estimator/Cargo.toml firmware/mission/Cargo.toml; then
    echo "check-boundary: firmware/Cargo.toml depends on a board crate"
    fail=1
fi

# 3. Resolved graph for the target: no cortex-m*, panic-*, embedded-hal crates anywhere below
#    smh-firmware.
tree=$(cargo tree -p smh-firmware --target thumbv7em-none-eabihf -e normal --prefix none)
if bad=$(echo "$tree" | grep -E '^(cortex-m|panic-|embedded-hal|critical-section|smh-board|smh-bsp|stm32)'); then
    echo "check-boundary: smh-firmware pulls board crates for thumbv7em-none-eabihf:"
    echo "$bad" | sort -u
    fail=1
fi

# 4. The core still builds for the target on its own (no std crept in).
# That it compiles for the target at all (no std crept in) is checked by .ci/run's
# `cargo clippy -p smh-firmware --target thumbv7em-none-eabihf` and by tools/build-board.sh.

if [ "$fail" -ne 0 ]; then
    exit 1
fi
echo "check-boundary: firmware/src is board-independent (source, manifest, dependency graph)"
