#!/usr/bin/env python3
"""Speed of the whole `sim-bridge scenario helix` process (60 s simulated, robust controller,
paper plant, RK4 at 1 kHz, controller at 100 Hz): wall time from exec to exit, JSON output
included, N runs each, median and min, and the real-time factor 60 s / wall. With
`--baseline PATH` a second binary is timed in the same run, interleaved run by run so both see
the same machine load, and the ratio is printed. `--bench` also runs the criterion benches
(`cargo bench -p sim-bridge --bench sim`: the plant RK4 steps, the controller tick, the whole
scenario in-process).

    tools/speed_report.py [--no-build] [--runs 50] [--baseline PATH] [--plant paper|rigid]
                          [--binary PATH] [--bench]

The machine is shared and noisy: compare binaries in one run, read the min as the least
disturbed figure and the median as the typical one. Standard library only.
"""
import argparse
import os
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM_SECONDS = 60.0


def time_once(binary, args):
    t = time.perf_counter()
    subprocess.run([binary, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   check=True)
    return time.perf_counter() - t


def describe(name, times):
    med, best = statistics.median(times), min(times)
    print(f"{name:10} median {med * 1e3:7.2f} ms  min {best * 1e3:7.2f} ms   "
          f"real time x{SIM_SECONDS / med:8,.0f} (median)  x{SIM_SECONDS / best:8,.0f} (min)")
    return med, best


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-build", action="store_true", help="do not run cargo build --release")
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--binary", default=os.path.join(ROOT, "target/release/sim-bridge"))
    ap.add_argument("--baseline", help="a second sim-bridge binary to time in the same run")
    ap.add_argument("--plant", default="paper", choices=["paper", "rigid"])
    ap.add_argument("--bench", action="store_true", help="also run the criterion benches")
    a = ap.parse_args()
    if not a.no_build:
        subprocess.run(["cargo", "build", "--release", "-p", "sim-bridge"], cwd=ROOT, check=True)
    args = ["scenario", "helix", "--json", "--plant", a.plant]
    bins = [("current", a.binary)] + ([("baseline", a.baseline)] if a.baseline else [])
    for _, b in bins:
        time_once(b, args)  # warm the page cache
    times = {name: [] for name, _ in bins}
    for _ in range(a.runs):
        for name, b in bins:
            times[name].append(time_once(b, args))
    print(f"`sim-bridge {' '.join(args)}`, whole process, {a.runs} runs each (interleaved):")
    res = {name: describe(name, times[name]) for name, _ in bins}
    if a.baseline:
        (cm, cb), (bm, bb) = res["current"], res["baseline"]
        print(f"speed-up   median x{bm / cm:.2f}  min x{bb / cb:.2f}")
    if a.bench:
        sys.stdout.flush()
        subprocess.run(["cargo", "bench", "-p", "sim-bridge", "--bench", "sim"], cwd=ROOT,
                       check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
