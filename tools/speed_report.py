#!/usr/bin/env python3
"""Speed of the whole `sim-bridge scenario helix` process (60 s simulated, robust controller,
paper plant, RK4 at 1 kHz, controller at 100 Hz): wall time from exec to exit, JSON output
included, N runs each, median and min, and the real-time factor 60 s / wall. With
`--baseline PATH` a second binary is timed in the same run, interleaved run by run so both see
the same machine load, and the ratio is printed. `--bench` also runs the criterion benches
(`cargo bench -p sim-bridge --bench sim`: the plant RK4 steps, the controller tick, the whole
scenario in-process). The issue's other two speed figures come in the same run:
`--sweep-runs N` times `sim-bridge sweep helix --runs N` on 1 thread and on every core (runs per
second), `--log-mb M` runs tools/log_bench.py on an M MB tlog (`log stats` against pymavlink's
mavlogdump.py; needs the venv's python for pymavlink, e.g. `.venv/bin/python`).

    tools/speed_report.py [--no-build] [--runs 50] [--baseline PATH] [--plant paper|rigid]
                          [--binary PATH] [--bench] [--sweep-runs 200] [--log-mb 100]

The machine is shared and noisy: compare binaries in one run, read the min as the least
disturbed figure and the median as the typical one. Standard library only.
"""
import argparse
import json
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


def sweep_report(binary, runs):
    """Runs per second of a helix sweep (60 s flights, mass uniform within 10 %) on one thread
    and on every core, from the sweep's own --json summary."""
    cores = os.cpu_count() or 1
    print(f"`sim-bridge sweep helix --runs {runs} --vary mass=uniform:-10%,10%`:")
    for threads in sorted({1, cores}):
        out = subprocess.run(
            [binary, "sweep", "helix", "--runs", str(runs), "--seed", "7", "--vary",
             "mass=uniform:-10%,10%", "--threads", str(threads), "--quiet", "--json"],
            capture_output=True, text=True, check=True).stdout
        summary = json.loads(out)
        print(f"  {threads} thread(s): {summary['wall_seconds']:.2f} s, "
              f"{summary['runs_per_second']:.1f} runs/s")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-build", action="store_true", help="do not run cargo build --release")
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--binary", default=os.path.join(ROOT, "target/release/sim-bridge"))
    ap.add_argument("--baseline", help="a second sim-bridge binary to time in the same run")
    ap.add_argument("--plant", default="paper", choices=["paper", "rigid"])
    ap.add_argument("--bench", action="store_true", help="also run the criterion benches")
    ap.add_argument("--sweep-runs", type=int, default=0,
                    help="also time a helix sweep of this many runs on 1 and all threads")
    ap.add_argument("--log-mb", type=float, default=0.0,
                    help="also run tools/log_bench.py on a tlog of this size [MB]")
    a = ap.parse_args()
    if a.runs < 1 or a.sweep_runs < 0 or a.log_mb < 0:
        ap.error("--runs must be >= 1, --sweep-runs and --log-mb >= 0")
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
    if a.sweep_runs:
        sweep_report(a.binary, a.sweep_runs)
    if a.log_mb:
        sys.stdout.flush()
        subprocess.run([sys.executable, os.path.join(ROOT, "tools/log_bench.py"),
                        "--size-mb", str(a.log_mb), "--binary", a.binary], check=True)
    if a.bench:
        sys.stdout.flush()
        subprocess.run(["cargo", "bench", "-p", "sim-bridge", "--bench", "sim"], cwd=ROOT,
                       check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
