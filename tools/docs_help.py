#!/usr/bin/env python3
"""The usage blocks of README.md and docs/*.md are generated from the programs themselves.

A block is written as

    <!-- help: sim-bridge sitl --help -->
    ```text
    ...the exact standard output of that command...
    ```

and this tool runs each command (its first word, `sim-bridge` or `lossy-relay`, is the
binary of that name in target/release/) and compares or rewrites the block.

Usage: tools/docs_help.py [--write] [--bin-dir DIR] [FILES...]
  (no --write)   check: print each block that differs from its command's output, exit 1 if any
  --write        rewrite the blocks in place
  --bin-dir DIR  where the binaries are (default target/release)
FILES default to README.md and docs/**/*.md.
"""

import argparse
import difflib
import re
import shlex
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- help: (?P<cmd>[^>]+?) -->\n```text\n)(?P<body>.*?)(\n```)", re.S)


def doc_files():
    return [REPO / "README.md"] + sorted((REPO / "docs").rglob("*.md"))


def output_of(cmd, bin_dir):
    """The command's standard output, trailing newlines trimmed (an error names the block)."""
    argv = shlex.split(cmd)
    exe = Path(bin_dir) / argv[0]
    if not exe.is_file():
        raise SystemExit(f"{exe} not found (cargo build --release) for block `{cmd}`")
    done = subprocess.run([str(exe)] + argv[1:], capture_output=True, text=True, timeout=60)
    if done.returncode != 0:
        raise SystemExit(f"`{cmd}` exited {done.returncode}: {done.stderr.strip()}")
    return done.stdout.rstrip("\n")


def blocks(text):
    """(command, body) of every generated block of a page."""
    return [(m.group("cmd"), m.group("body")) for m in BLOCK.finditer(text)]


def process(path, bin_dir, write):
    """The differences of one page (a list of messages); rewrites the page with --write."""
    text = path.read_text()
    problems = []

    def replace(m):
        want = output_of(m.group("cmd"), bin_dir)
        if m.group("body") != want:
            diff = "\n".join(difflib.unified_diff(m.group("body").split("\n"), want.split("\n"),
                                                  "page", "program", lineterm="", n=1))
            problems.append(f"{path.relative_to(REPO)}: block `{m.group('cmd')}` is stale:\n{diff}")
        return m.group(1) + want + m.group(4)

    new = BLOCK.sub(replace, text)
    if write and new != text:
        path.write_text(new)
    return problems


def main():
    ap = argparse.ArgumentParser(description="check or rewrite the generated usage blocks")
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--bin-dir", default=str(REPO / "target" / "release"))
    ap.add_argument("files", nargs="*", type=Path)
    args = ap.parse_args()
    files = [f.resolve() for f in args.files] or doc_files()
    problems = [p for f in files for p in process(f, args.bin_dir, args.write)]
    count = sum(len(blocks(f.read_text())) for f in files)
    if problems and not args.write:
        print("\n".join(problems))
        print(f"{len(problems)} of {count} usage blocks differ from their program's output; "
              "regenerate them with tools/docs_help.py --write")
        return 1
    print(f"{count} usage blocks {'rewritten' if args.write else 'up to date'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
