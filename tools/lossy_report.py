#!/usr/bin/env python3
"""What breaks first as the link gets worse: the client flows of tests/python/test_lossy_links.py
over `lossy-relay` (lossy-relay/src/lib.rs) in front of the SITL's API link, at several loss
rates (both directions; duplication and reordering fixed), each a few times, each run on a
fresh `sim-bridge sitl` at speed 1 with a time limit:

- offboard: MAVSDK connect, arm, offboard from the ground 2 m up, 3 m north and back, stop,
  land, auto-disarm; fails if the offboard watchdog trips or the mode leaves OFFBOARD while the
  script streams. Counted: actions retried by the script after MAVSDK's own retries failed, and
  COMMAND_LONG sends the vehicle received from MAVSDK (distinct sequence numbers, from the
  SITL's tlog) per command issued.
- params: PARAM_REQUEST_LIST, PARAM_REQUEST_READ of the missing indices; compared with the
  download over the clean GCS link. Counted: list requests, re-requests.
- mission: upload and download of 31 items with the client's timeouts (0.5 s); compared
  field by field. Counted: COUNT/item resends, re-requests by the vehicle, download resends.
- arm: pymavlink ARM then DISARM, COMMAND_LONG (confirmation 0) every 0.5 s until ACCEPTED.
  Counted: sends.

Usage:
  .venv/bin/python tools/lossy_report.py [--losses 0,10,20,30,40,50,60] [--runs 2]
      [--dup 5] [--reorder 10] [--flows offboard,params,mission,arm] [--seed 1] [--json FILE]

Percentages. Needs target/release/sim-bridge and target/release/lossy-relay (built when
missing) and the Python packages of tests/python/requirements.txt.
"""

import argparse
import asyncio
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "python"))

import conftest  # noqa: E402
import test_lossy_links as L  # noqa: E402

LIMITS = {"offboard": 120.0, "params": 60.0, "mission": 90.0, "arm": 30.0}
MAVSDK_SYSID = 245  # MAVSDK's ground-station system id


def tlog_commands(path, sysid=MAVSDK_SYSID):
    """{command: number of distinct COMMAND_LONG frames received from sysid} (relay duplicates
    share a sequence number; a client's retry has a new one)."""
    from pymavlink import mavutil
    seen = {}
    try:
        log = mavutil.mavlink_connection(str(path))
    except OSError:
        return {}
    while True:
        m = log.recv_match(type="COMMAND_LONG")
        if m is None:
            break
        if m.get_srcSystem() == sysid:
            seen.setdefault(m.command, set()).add(m.get_seq())
    return {c: len(s) for c, s in seen.items()}


def run_offboard(sitl, relay, limit, out):
    monitor = L.Monitor(sitl.gcs_url)
    counts = {}
    try:
        asyncio.run(asyncio.wait_for(
            L.mavsdk_offboard_flow(relay.mavsdk_url, monitor, counts=counts), limit))
    except asyncio.TimeoutError:
        raise AssertionError(f"time limit {limit} s") from None
    finally:
        monitor.close()
        out["app retries"] = counts.get("app_retries", 0)
        out["hb timeouts"] = counts.get("heartbeat_timeouts", 0)
        out["failures"] = "; ".join(f.split(";")[0] for f in counts.get("failures", []))


def after_offboard(sitl, out):
    """Adds the vehicle-side command counts (tlog) once the SITL has stopped."""
    cmds = tlog_commands(sitl.log_dir / "sitl.tlog")
    out["cmds"] = {str(k): v for k, v in sorted(cmds.items())}


def offboard_sends(r):
    """'arm/mode/land' COMMAND_LONG sends the vehicle received (1/2/1 without retries: arm,
    DO_SET_MODE offboard and hold, land)."""
    c = r.get("cmds") or {}
    return "/".join(str(c.get(k, 0)) for k in ("400", "176", "21"))


def run_params(sitl, relay, limit, out):
    conn = L.connect(relay.url)
    try:
        if L.wait_heartbeat(conn, 10.0) is None:
            raise AssertionError("no HEARTBEAT through the relay")
        got, counts = L.param_download(conn, timeout=limit - 10.0)
    finally:
        conn.close()
    clean = sitl.connect("gcs")
    ref, _ = L.param_download(clean, quiet=1.0)
    bad = [i for i in ref if L.param_bits(got[i]) != L.param_bits(ref[i])]
    assert len(got) == len(ref) and not bad, f"values differ at {bad}"
    return {"list reqs": counts["list_requests"], "re-requests": counts["re_requests"],
            "params": counts["count"]}


def run_mission(sitl, relay, limit, out):
    conn = L.connect(relay.url)
    try:
        if L.wait_heartbeat(conn, 10.0) is None:
            raise AssertionError("no HEARTBEAT through the relay")
        items = L.mission_plan()
        t0 = time.monotonic()
        _, up = L.mission_upload(conn, items, timeout=limit / 2)
        got, down = L.mission_download(conn, timeout=max(5.0, limit - 10 - (time.monotonic() - t0)))
        L.assert_items(got, items)
    finally:
        conn.close()
    return {"up resends": up["count_resends"] + up["item_resends"],
            "vehicle re-requests": up["re_requests"],
            "down resends": down["list_resends"] + down["item_resends"]}


def run_arm(sitl, relay, limit, out):
    conn = L.connect(relay.url)
    try:
        if L.wait_heartbeat(conn, 10.0) is None:
            raise AssertionError("no HEARTBEAT through the relay")
        attempts = int(limit / 2 / 0.5)
        a = L.arm_with_retries(conn, True, attempts=attempts)
        d = L.arm_with_retries(conn, False, attempts=attempts)
    finally:
        conn.close()
    return {"arm sends": a["sends"], "disarm sends": d["sends"]}


FLOWS = {"offboard": run_offboard, "params": run_params, "mission": run_mission, "arm": run_arm}


def one_run(flow, loss, dup, reorder, seed, workdir):
    workdir.mkdir(parents=True)
    (workdir / "sitl").mkdir()
    sitl = conftest.Sitl(conftest.sim_bridge_binary(), workdir / "sitl", speed=1)
    relay = None
    t0 = time.monotonic()
    result = {"flow": flow, "loss": loss, "seed": seed}
    try:
        relay = L.relay_for(sitl, workdir / "relay", loss=loss, dup=dup, reorder=reorder,
                            seed=seed)
        result.update(FLOWS[flow](sitl, relay, LIMITS[flow], result) or {})
        result["ok"] = True
    except Exception as e:  # a failed flow is a result
        result["ok"] = False
        result["error"] = f"{type(e).__name__}: {str(e).splitlines()[0][:160] if str(e) else ''}"
    result["time"] = time.monotonic() - t0
    if relay is not None:
        stats = relay.stop()
        if stats:
            moved = sum(stats[d]["in"] for d in ("to_client", "to_vehicle"))
            dropped = sum(stats[d]["dropped"] for d in ("to_client", "to_vehicle"))
            result["measured loss"] = dropped / moved if moved else math.nan
    sitl.stop()
    if flow == "offboard":
        after_offboard(sitl, result)
    return result


def fmt_counts(r):
    skip = {"flow", "loss", "seed", "ok", "time", "error", "measured loss", "cmds", "failures"}
    parts = [f"{k} {v}" for k, v in r.items() if k not in skip]
    if r["flow"] == "offboard" and r.get("cmds") is not None:
        parts.append(f"rx arm/mode/land {offboard_sends(r)}")
    if r.get("failures"):
        parts.append(f"[{r['failures']}]")
    if not r["ok"]:
        parts.append(f"FAILED: {r['error']}")
    return ", ".join(parts)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--losses", default="0,10,20,30,40,50,60", help="loss rates [%%]")
    ap.add_argument("--runs", type=int, default=2, help="runs of each flow at each rate")
    ap.add_argument("--dup", type=float, default=5.0, help="duplication [%%]")
    ap.add_argument("--reorder", type=float, default=10.0, help="reordering [%%]")
    ap.add_argument("--flows", default="offboard,params,mission,arm")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", help="write every run's result to this file")
    ap.add_argument("--from-json", help="print the table of an earlier --json file, run nothing")
    args = ap.parse_args()
    losses = [float(x) for x in args.losses.split(",")]
    flows = args.flows.split(",")
    for f in flows:
        if f not in FLOWS:
            ap.error(f"--flows: unknown flow {f!r} (one of {', '.join(FLOWS)})")
    if args.from_json:
        results = json.loads(Path(args.from_json).read_text())
        losses = sorted({r["loss"] * 100 for r in results})
        flows = [f for f in FLOWS if any(r["flow"] == f for r in results)]
        table(results, losses, flows)
        return
    conftest.install_smh_dialect(tempfile.mkdtemp(prefix="smh_dialect"))
    L.relay_binary()
    root = Path(tempfile.mkdtemp(prefix="lossy_report"))
    print(f"lossy_report: dup {args.dup} %, reorder {args.reorder} %, runs {args.runs}, "
          f"limits {LIMITS} s, work dir {root}", flush=True)
    results = []
    for loss in losses:
        for flow in flows:
            for run in range(args.runs):
                seed = args.seed * 1000 + int(loss) * 10 + run
                r = one_run(flow, loss / 100, args.dup / 100, args.reorder / 100, seed,
                            root / f"{flow}-{int(loss)}-{run}")
                results.append(r)
                print(f"  loss {loss:4.0f} % {flow:8s} run {run}: "
                      f"{'ok  ' if r['ok'] else 'FAIL'} {r['time']:6.1f} s  {fmt_counts(r)}",
                      flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    table(results, losses, flows)


def table(results, losses, flows):
    """One row per loss rate and flow, then the loss at which each flow first failed."""
    print()
    print(f"{'loss':>5} {'flow':9} {'ok':>5} {'time [s]':>14}  counts (per run)")
    for loss in losses:
        for flow in flows:
            rs = [r for r in results if r["flow"] == flow and abs(r["loss"] * 100 - loss) < 1e-6]
            ok = sum(r["ok"] for r in rs)
            times = "/".join(f"{r['time']:.1f}" for r in rs)
            counts = " | ".join(fmt_counts(r) for r in rs)
            print(f"{loss:4.0f}% {flow:9} {ok:>2}/{len(rs):<2} {times:>14}  {counts}")
    print()
    for flow in flows:
        failed = sorted({r["loss"] for r in results if r["flow"] == flow and not r["ok"]})
        first = f"first fails at {failed[0] * 100:.0f} % loss" if failed else \
            "never failed in this range"
        print(f"{flow:9}: {first}")
    firsts = [(min(r["loss"] for r in results if r["flow"] == f and not r["ok"]), f)
              for f in flows if any(r["flow"] == f and not r["ok"] for r in results)]
    if firsts:
        loss, flow = min(firsts)
        print(f"what breaks first: {flow} at {loss * 100:.0f} % loss")
    else:
        print("nothing broke in this range")


if __name__ == "__main__":
    main()
