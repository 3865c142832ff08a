#!/usr/bin/env bash
# Prints the firmware figures: flash and static RAM of the Cortex-M4F image, then a HIL flight
# under QEMU (20 s of the helix, same MAVLink flight in SITL for comparison) with the board's
# instructions per controller tick and per node tick and its stack high-water mark.
# Needs qemu-system-arm, the thumbv7em-none-eabihf target and llvm-tools
# (`rustup component add llvm-tools`).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
bash tools/build-board.sh -q
image=target/board/thumbv7em-none-eabihf/release/smh-board
size="$(rustc --print sysroot)/lib/rustlib/$(rustc -vV | sed -n 's/^host: //p')/bin/llvm-size"
[ -x "$size" ] || { echo "llvm-size missing: rustup component add llvm-tools" >&2; exit 1; }
"$size" -A "$image" | awk '
    $1 == ".vector_table" || $1 == ".text" || $1 == ".rodata" { flash += $2 }
    $1 == ".data" { data = $2 } $1 == ".bss" { bss = $2 } $1 == ".uninit" { un = $2 }
    { if ($1 ~ /^\.(vector_table|text|rodata|data|bss|uninit)$/) printf "  %-14s %7d B\n", $1, $2 }
    END {
        printf "flash (.vector_table + .text + .rodata + .data init): %d B = %.1f KiB (must <= 128, aim <= 48)\n", flash + data, (flash + data) / 1024
        printf "static RAM (.data + .bss + .uninit): %d B = %.1f KiB (must <= 32, aim <= 8)\n", data + bss + un, (data + bss + un) / 1024
    }'
cargo run -q -p sim-bridge --example hil_figures -- "$image" 20
