#!/usr/bin/env python3
"""Prints one of the two commands of README.md's Quick start, as the README writes them:
`main` (the main job, SITL) or `test` (the test command). .ci/run runs the test command
through this, so CI runs exactly what a newcomer reads; tests/python/test_readme.py runs the
main job the same way.

Usage: tools/readme_command.py main|test
"""

import re
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def quick_start_commands():
    text = README.read_text()
    m = re.search(r"^## Quick start\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    if not m:
        raise SystemExit("README.md has no '## Quick start' section")
    blocks = [b.strip() for b in re.findall(r"```sh\n(.*?)```", m.group(1), re.S)]
    if len(blocks) != 2:
        raise SystemExit(f"README.md's Quick start shows {len(blocks)} commands, not 2")
    return blocks


if __name__ == "__main__":
    which = sys.argv[1:] or [""]
    if which[0] not in ("main", "test"):
        sys.exit("usage: tools/readme_command.py main|test")
    print(quick_start_commands()[0 if which[0] == "main" else 1])
