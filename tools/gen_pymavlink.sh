#!/usr/bin/env bash
# Generate the pymavlink Python module for the SMH dialect from the repo's XML
# (mav-dialect/message_definitions/smh.xml, which includes the repo's common.xml; pymavlink's
# bundled common.xml is older and is not used).
#
# Usage: tools/gen_pymavlink.sh [OUTPUT_DIR]     (default: tools/generated/, git-ignored)
# Writes OUTPUT_DIR/smh.py. Uses $PYTHON (default: python3), which needs pymavlink
# (see tests/python/requirements.txt).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/.." && pwd)"
out="${1:-$repo/tools/generated}"
python="${PYTHON:-python3}"

mkdir -p "$out"
out="$(cd "$out" && pwd)"
"$python" -m pymavlink.tools.mavgen \
    --lang=Python3 \
    --wire-protocol=2.0 \
    --output "$out/smh.py" \
    "$repo/mav-dialect/message_definitions/smh.xml"
test -s "$out/smh.py"
echo "generated $out/smh.py"
