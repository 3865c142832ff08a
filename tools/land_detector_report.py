#!/usr/bin/env python3
"""The land detector over recorded flights: every time the vehicle said it landed
(EXTENDED_SYS_STATE.landed_state turning ON_GROUND after being in the air), where the true
vehicle was. A declaration with the true height above 0.15 m is a false positive (landed in
the air), one between 0.02 and 0.15 m is early; otherwise the detection delay is the time from
the true touchdown (the true height below 0.02 m) to the declaration.

Usage: python tools/land_detector_report.py DIR... [--bin target/release/sim-bridge] [--json]
Reads every `sitl-log/` folder under the DIRs (the SITL's `--log`: sitl.tlog and sitl.csv of
one vehicle; the Python suite's SITLs write one each), with `sim-bridge log dump` for the
tlogs. Exit 0 whatever it finds (a report, not a test); 2 on a usage error.
"""

import argparse
import bisect
import csv
import json
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
ON_GROUND, IN_AIR, LANDING = 1, 2, 4
AIR_M, CONTACT_M = 0.15, 0.02


def truth(csv_path):
    """(t [s], true height [m]) rows of sitl.csv (paper frame: z up, the ground at 0)."""
    ts, zs = [], []
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            try:
                ts.append(float(row["t_s"]))
                zs.append(float(row["z"]))
            except (KeyError, ValueError):
                continue
    return ts, zs


def declarations(binary, tlog):
    """Vehicle times [s] at which landed_state became ON_GROUND from IN_AIR or LANDING (the
    time is the last ATTITUDE's time_boot_ms before it, 20 ms resolution)."""
    out = subprocess.run([binary, "log", "dump", str(tlog), "--types",
                          "EXTENDED_SYS_STATE,ATTITUDE,HEARTBEAT", "--format", "json"],
                         capture_output=True, text=True, timeout=300)
    if out.returncode != 0:
        return []
    t_boot, last, found = None, None, []
    vehicle = None
    for line in out.stdout.splitlines():
        try:
            m = json.loads(line)
        except json.JSONDecodeError:
            continue
        kind, f = m.get("type"), m.get("fields", {})
        if kind == "HEARTBEAT" and vehicle is None and f.get("autopilot") == "MAV_AUTOPILOT_PX4":
            vehicle = m.get("sysid")
        if vehicle is None or m.get("sysid") != vehicle:
            continue
        if kind == "ATTITUDE":
            t_boot = f["time_boot_ms"] * 1e-3
        elif kind == "EXTENDED_SYS_STATE":
            state = {"MAV_LANDED_STATE_ON_GROUND": ON_GROUND, "MAV_LANDED_STATE_IN_AIR": IN_AIR,
                     "MAV_LANDED_STATE_TAKEOFF": 3,
                     "MAV_LANDED_STATE_LANDING": LANDING}.get(f.get("landed_state"), 0)
            if state == ON_GROUND and last in (IN_AIR, LANDING) and t_boot is not None:
                found.append(t_boot)
            last = state
    return found


def judge(t_ev, ts, zs, since):
    """('false positive' or 'early', height) or ('landed', delay [s]) of a declaration at
    t_ev; None if the vehicle had not flown since the time `since` (a state change at boot)."""
    i = bisect.bisect_left(ts, t_ev)
    if not ts or i >= len(ts):
        return None
    if max(zs[bisect.bisect_left(ts, since):i + 1], default=0.0) <= AIR_M:
        return None
    if zs[i] > AIR_M:
        return ("false positive", zs[i])
    if zs[i] > CONTACT_M:
        return ("early", zs[i])
    # Back from the declaration to the last time the vehicle was clear of the ground.
    j = i
    while j > 0 and zs[j - 1] <= CONTACT_M:
        j -= 1
    return ("landed", ts[i] - ts[j])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--bin", default=str(REPO / "target" / "release" / "sim-bridge"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    runs = sorted({p for d in args.dirs for p in d.rglob("sitl-log") if (p / "sitl.tlog").is_file()
                   and (p / "sitl.csv").is_file()})
    landings, false_positives, early, flights = [], [], [], 0
    for run in runs:
        ts, zs = truth(run / "sitl.csv")
        if not ts:
            continue
        if max(zs) > 0.5:
            flights += 1
        since = 0.0
        for t_ev in declarations(args.bin, run / "sitl.tlog"):
            verdict = judge(t_ev, ts, zs, since)
            since = t_ev
            if verdict is None:
                continue
            where = str(run.relative_to(run.parents[2])) if len(run.parents) > 2 else str(run)
            if verdict[0] == "false positive":
                false_positives.append({"run": where, "t_s": t_ev, "height_m": verdict[1]})
            elif verdict[0] == "early":
                early.append({"run": where, "t_s": t_ev, "height_m": verdict[1]})
            else:
                landings.append({"run": where, "t_s": t_ev, "delay_s": verdict[1]})
    delays = [l["delay_s"] for l in landings]
    result_landings = sorted(landings, key=lambda l: l["delay_s"])
    result = {
        "runs": len(runs), "runs_that_flew": flights, "landings": len(landings),
        "false_positives": false_positives,
        "landings_by_delay": result_landings,
        "early": early,
        "delay_s": {"median": statistics.median(delays), "max": max(delays),
                    "min": min(delays)} if delays else None,
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{len(runs)} recorded vehicles ({flights} flew above 0.5 m): {len(landings)} "
              f"landings declared on the ground, {len(early)} in the last "
              f"{AIR_M * 100:.0f} cm above it, {len(false_positives)} in the air")
        if delays:
            d = result["delay_s"]
            print(f"detection delay after the true touchdown: median {d['median']:.2f} s, "
                  f"min {d['min']:.2f} s, max {d['max']:.2f} s")
        for e in early:
            print(f"  early: {e['run']} at t = {e['t_s']:.2f} s, true height {e['height_m']:.3f} m")
        for fp in false_positives:
            print(f"  false positive: {fp['run']} at t = {fp['t_s']:.2f} s, "
                  f"true height {fp['height_m']:.2f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
