#!/usr/bin/env bash
# Fails when a board image links core::fmt's float formatting (about 12 KB of flash: grisu,
# dragon, float_to_decimal/exponential, <f32 as Debug>::fmt). It comes in through a panic
# or Debug path whose payload holds a float (`f32::clamp`'s assert, `expect`/`unwrap` on a
# `Result` whose error holds an f32, `assert!`/`panic!` with float arguments); the images
# must have none. Builds nothing: run after tools/build-board.sh. Checks each image present
# under target/board (`SMH_BOARDS="stm32f405"` checks only the boards named); FAILS when none
# is. Needs llvm-tools (`rustup component add llvm-tools`).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
bin="$(rustc --print sysroot)/lib/rustlib/$(rustc -vV | sed -n 's/^host: //p')/bin"
nm="$bin/llvm-nm"
[ -x "$nm" ] || { echo "check-firmware-symbols: llvm-nm missing: rustup component add llvm-tools" >&2; exit 1; }
# Demangled names (llvm-nm -C): core::fmt::float::*, core::num::flt2dec::* (grisu, dragon,
# digits_to_dec_str), float_to_{decimal,exponential}_common_*, <f32|f64 as core::fmt::*>::fmt
# (Debug, Display, LowerExp, UpperExp).
pattern='fmt::float|flt2dec|float_to_decimal|float_to_exponential|<f(32|64) as core::fmt|f(32|64)\$u20\$as\$u20\$core\.\.fmt'
checked=0
fail=0
for board in ${SMH_BOARDS:-mps2-an386 stm32f405}; do
    image=target/board/thumbv7em-none-eabihf/release/smh-board-$board
    [ -f "$image" ] || { echo "check-firmware-symbols: $board: no image ($image), skipped"; continue; }
    checked=$((checked + 1))
    syms=$("$nm" -C --print-size --size-sort --radix=d "$image")
    if hits=$(echo "$syms" | grep -E "$pattern"); then
        total=$(echo "$hits" | awk '{ s += $2 } END { print s + 0 }')
        echo "check-firmware-symbols: $board links core::fmt float formatting ($total B):"
        echo "$hits" | awk '{ n = $2 + 0; $1 = ""; $2 = ""; $3 = ""; sub(/^ +/, ""); printf "  %6d B  %s\n", n, $0 }'
        fail=1
    else
        echo "check-firmware-symbols: $board: no float formatting linked"
    fi
done
if [ "$checked" -eq 0 ]; then
    echo "check-firmware-symbols: no board image found: run tools/build-board.sh first" >&2
    exit 1
fi
exit "$fail"
