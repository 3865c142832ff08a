#!/usr/bin/env python3
"""What the vehicle's flight log costs the SITL, in one run of this script: the lockstep speed
reached at `--speed max` with the ULog written from boot (SDLOG_MODE 2), with a data directory
but no log (SDLOG_MODE 0, never armed), and with no data directory at all (`--no-data-dir`),
each for the same simulated time; and the log's bytes per simulated second.

Usage: python tools/logging_cost.py [--bin target/release/sim-bridge] [--duration 60] [--json]
Needs pymavlink (to set SDLOG_MODE once, as a user would). Uses free loopback ports.
"""

import argparse
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def links():
    return ["--api", f"{free_port()}:127.0.0.1:{free_port()}",
            "--gcs", f"{free_port()}:127.0.0.1:{free_port()}"]


def set_sdlog_mode(binary, data, mode):
    """A short real-time session that sets SDLOG_MODE (kept in DATA/params.bin)."""
    client = free_port()
    cmd = [binary, "sitl", "--quiet", "--no-web", "--speed", "1", "--data-dir", str(data),
           "--api", f"{free_port()}:127.0.0.1:{client}", "--gcs", f"{free_port()}:127.0.0.1:{free_port()}"]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        mav = mavutil.mavlink_connection(f"udpin:127.0.0.1:{client}", source_system=245)
        if mav.wait_heartbeat(timeout=10) is None:
            raise RuntimeError("no heartbeat from the SITL")
        value = struct.unpack("<f", struct.pack("<i", mode))[0]
        for _ in range(5):
            mav.mav.param_set_send(1, 1, b"SDLOG_MODE", value, 6)
            m = mav.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if m is not None and m.param_id == "SDLOG_MODE":
                break
        else:
            raise RuntimeError("SDLOG_MODE not acknowledged")
        time.sleep(1.5)  # saved once a wall-clock second
    finally:
        proc.terminate()
        proc.wait(10)
    shutil.rmtree(data / "log", ignore_errors=True)


def run(binary, duration, data_args):
    cmd = [binary, "sitl", "--quiet", "--no-web", "--json", "--speed", "max", "--duration", str(duration),
           *data_args, *links()]
    t0 = time.monotonic()
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=duration * 10 + 120,
                         stdin=subprocess.DEVNULL)
    wall = time.monotonic() - t0
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {out.returncode}: {out.stderr[-800:]}")
    report = json.loads(out.stdout.strip().splitlines()[-1])
    return report, wall


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bin", default=str(REPO / "target" / "release" / "sim-bridge"))
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="smh-logging-cost-"))
    try:
        logged, plain = work / "logged", work / "plain"
        set_sdlog_mode(args.bin, logged, 2)
        rows = {}
        for name, data_args in (("ULog from boot (SDLOG_MODE 2)", ["--data-dir", str(logged)]),
                                ("data directory, no log (SDLOG_MODE 0)", ["--data-dir", str(plain)]),
                                ("no data directory (--no-data-dir)", ["--no-data-dir"])):
            report, wall = run(args.bin, args.duration, data_args)
            rows[name] = {"achieved_speed": report["achieved_speed"],
                          "sim_seconds": report["sim_seconds"], "wall_seconds": wall}
        logs = sorted(logged.glob("log/*/*.ulg"))
        size = sum(p.stat().st_size for p in logs)
        sim = rows["ULog from boot (SDLOG_MODE 2)"]["sim_seconds"]
        result = {"runs": rows, "log_files": len(logs), "log_bytes": size,
                  "log_bytes_per_sim_second": size / sim if sim else None}
        if args.json:
            print(json.dumps(result))
        else:
            print(f"{'run':<40} {'speed':>8} {'wall [s]':>9}")
            for name, r in rows.items():
                print(f"{name:<40} {r['achieved_speed']:>7.1f}x {r['wall_seconds']:>9.1f}")
            print(f"log: {len(logs)} file(s), {size} B, "
                  f"{result['log_bytes_per_sim_second']:.0f} B per simulated second")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
