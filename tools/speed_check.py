#!/usr/bin/env python3
"""Checks that two sim-bridge binaries fly the same scenarios: every figure of
`scenario {helix,rest-to-rest} --compare --json` (paper and rigid plant) and every value of the
per-tick `--csv` of helix (robust controller, both plants) within a relative tolerance (default
1e-9, or an absolute 1e-12 near 0). The CSV prints 8 significant digits, so there a value may
also differ by one unit in its last printed digit (a rounding boundary crossed by a 1e-16
change). Wall-clock fields (wall_seconds, real_time_factor) are not compared.

    tools/speed_check.py BASELINE_BINARY [NEW_BINARY] [--rel 1e-9] [--abs 1e-12]

Exit status 0 when everything agrees, 1 otherwise (the first differences are printed).
Standard library only.
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile

SKIP = {"wall_seconds", "real_time_factor"}


def close(a, b, rel, abs_tol):
    return a == b or abs(a - b) <= max(rel * max(abs(a), abs(b)), abs_tol)


def walk(a, b, path, out, rel, abs_tol):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in SKIP:
                continue
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in one output")
                continue
            walk(a[k], b[k], f"{path}.{k}", out, rel, abs_tol)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: lengths {len(a)} vs {len(b)}")
        for i, (x, y) in enumerate(zip(a, b)):
            walk(x, y, f"{path}[{i}]", out, rel, abs_tol)
    elif isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, (int, float)):
        if a != b:
            out.append(f"{path}: {a!r} vs {b!r}")
    elif not isinstance(b, (int, float)):
        out.append(f"{path}: {a!r} vs {b!r}")
    elif not close(float(a), float(b), rel, abs_tol):
        out.append(f"{path}: {a!r} vs {b!r} (rel {abs(a - b) / max(abs(a), abs(b)):.2e})")


def last_digit_unit(text):
    """One unit in the last printed digit of a number like 1.2345678e-3 or 0.010."""
    mant, _, exp = text.lower().partition("e")
    digits = len(mant.split(".")[1]) if "." in mant else 0
    return 10.0 ** (int(exp or 0) - digits)


def compare_csv(pa, pb, rel, abs_tol, out, name):
    with open(pa) as fa, open(pb) as fb:
        ra, rb = list(csv.reader(fa)), list(csv.reader(fb))
    if ra[0] != rb[0] or len(ra) != len(rb):
        out.append(f"{name}: header or row count differ ({len(ra)} vs {len(rb)} rows)")
        return
    header = ra[0]
    for i, (x, y) in enumerate(zip(ra[1:], rb[1:]), start=1):
        for col, u, v in zip(header, x, y):
            if u == v:
                continue
            try:
                a, b = float(u), float(v)
            except ValueError:
                out.append(f"{name} row {i} {col}: {u!r} vs {v!r}")
                continue
            tol = max(rel * max(abs(a), abs(b)), abs_tol, 1.000001 * last_digit_unit(u))
            if abs(a - b) > tol:
                out.append(f"{name} row {i} {col}: {u} vs {v}")


def run(binary, args):
    r = subprocess.run([binary, *args], capture_output=True, text=True)
    if r.returncode not in (0, 3):
        sys.exit(f"{binary} {' '.join(args)} failed ({r.returncode}): {r.stderr}")
    return r.stdout


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("baseline")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ap.add_argument("new", nargs="?", default=os.path.join(root, "target/release/sim-bridge"))
    ap.add_argument("--rel", type=float, default=1e-9)
    ap.add_argument("--abs", type=float, default=1e-12, dest="abs_tol")
    a = ap.parse_args()
    problems = []
    checked = 0
    for plant in ("paper", "rigid"):
        for scen in ("helix", "rest-to-rest"):
            args = ["scenario", scen, "--compare", "--json", "--plant", plant]
            ja = json.loads(run(a.baseline, args))
            jb = json.loads(run(a.new, args))
            found = []
            walk(ja, jb, f"{scen}/{plant}", found, a.rel, a.abs_tol)
            problems += found
            checked += 1
            print(f"{scen:12} --plant {plant} --compare --json: "
                  f"{'same' if not found else f'{len(found)} differences'}")
        with tempfile.TemporaryDirectory() as d:
            ca, cb = os.path.join(d, "a.csv"), os.path.join(d, "b.csv")
            run(a.baseline, ["scenario", "helix", "--plant", plant, "--csv", ca, "--json"])
            run(a.new, ["scenario", "helix", "--plant", plant, "--csv", cb, "--json"])
            found = []
            compare_csv(ca, cb, a.rel, a.abs_tol, found, f"helix/{plant}.csv")
            problems += found
            print(f"helix        --plant {plant} --csv (per tick): "
                  f"{'same' if not found else f'{len(found)} differences'}")
    for p in problems[:20]:
        print("  " + p)
    if problems:
        print(f"FAIL: {len(problems)} differences beyond rel {a.rel:g} / abs {a.abs_tol:g}")
        return 1
    print(f"OK: all figures within rel {a.rel:g} (abs {a.abs_tol:g} near 0)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
