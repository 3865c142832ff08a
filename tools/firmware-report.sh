#!/usr/bin/env bash
# Prints the firmware figures of each board image: flash, static RAM, the largest symbols,
# then a HIL flight under QEMU (20 s of the helix, the same MAVLink flight in SITL for
# comparison) with the board's instructions per controller, estimator and node tick, its stack
# high-water mark and the HIL/SITL RMSE ratio.
# Needs qemu-system-arm, the thumbv7em-none-eabihf target and llvm-tools
# (`rustup component add llvm-tools`). `SMH_BOARDS="stm32f405"` reports only the boards named.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
bash tools/build-board.sh -q
bin="$(rustc --print sysroot)/lib/rustlib/$(rustc -vV | sed -n 's/^host: //p')/bin"
[ -x "$bin/llvm-size" ] || { echo "llvm-size missing: rustup component add llvm-tools" >&2; exit 1; }
for board in ${SMH_BOARDS:-mps2-an386 stm32f405}; do
    image=target/board/thumbv7em-none-eabihf/release/smh-board-$board
    echo "== $board ($image)"
    "$bin/llvm-size" -A "$image" | awk '
        $1 == ".vector_table" || $1 == ".text" || $1 == ".rodata" { flash += $2 }
        $1 == ".data" { data = $2 } $1 == ".bss" { bss = $2 } $1 == ".uninit" { un = $2 }
        { if ($1 ~ /^\.(vector_table|text|rodata|data|bss|uninit)$/) printf "  %-14s %7d B\n", $1, $2 }
        END {
            printf "flash (.vector_table + .text + .rodata + .data init): %d B = %.1f KiB\n", flash + data, (flash + data) / 1024
            printf "static RAM (.data + .bss + .uninit): %d B = %.1f KiB\n", data + bss + un, (data + bss + un) / 1024
        }'
    echo "largest symbols (flash):"
    "$bin/llvm-nm" --print-size --size-sort --radix=d -C "$image" | grep -i ' [tr] ' | tail -8 | tac |
        awk '{ n = $2 + 0; $1 = ""; $2 = ""; $3 = ""; sub(/^ +/, ""); printf "  %7d B  %s\n", n, substr($0, 1, 90) }'
    cargo run -q --release -p sim-bridge --example hil_figures -- --board "$board" "$image" 20
done
