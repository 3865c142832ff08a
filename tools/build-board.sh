#!/usr/bin/env bash
# Builds the Cortex-M4F image (firmware/board, its own workspace) for QEMU mps2-an386:
#   target/board/thumbv7em-none-eabihf/release/smh-board
# Same as `cd firmware/board && cargo build --release`. Needs the thumbv7em-none-eabihf target.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
cargo build --release --target thumbv7em-none-eabihf \
    --manifest-path firmware/board/Cargo.toml --target-dir target/board "$@"
