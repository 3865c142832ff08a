#!/usr/bin/env python3
"""What the web view costs the SITL, in one run of this script: the lockstep speed reached at
`--speed max` with 0, 1 and 5 browsers on the page (headless Chromium pages through
Playwright, or plain event-stream readers with `--clients sse`), each for the same simulated
time, and the bytes per second each browser receives.

Usage: python tools/web_cost.py [--bin target/release/sim-bridge] [--duration 300]
                                [--clients chromium|sse] [--json]
Chromium: Debian's (`/usr/bin/chromium`) with the playwright package. Free loopback ports.
"""

import argparse
import json
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def free_port(kind=socket.SOCK_DGRAM):
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sse_reader(url, counter, stop):
    """Reads the event stream until the SITL ends it; adds the bytes to counter[0]."""
    try:
        with urllib.request.urlopen(url + "events", timeout=5) as r:
            while not stop.is_set():
                chunk = r.read1(65536)
                if not chunk:
                    return
                counter[0] += len(chunk)
    except OSError:
        return


def run(binary, duration, n, clients):
    web = free_port(socket.SOCK_STREAM)
    cmd = [binary, "sitl", "--quiet", "--json", "--no-data-dir", "--speed", "max",
           "--duration", str(duration), "--web", f"127.0.0.1:{web}",
           "--api", f"{free_port()}:127.0.0.1:{free_port()}",
           "--gcs", f"{free_port()}:127.0.0.1:{free_port()}"]
    url = f"http://127.0.0.1:{web}/"
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    counters, stop, pw, browser = [[0] for _ in range(n)], threading.Event(), None, None
    t0 = time.monotonic()
    try:
        # The page is up once the server answers.
        for _ in range(100):
            try:
                urllib.request.urlopen(url + "api/state", timeout=1).read()
                break
            except OSError:
                time.sleep(0.02)
        if clients == "sse":
            for c in counters:
                threading.Thread(target=sse_reader, args=(url, c, stop), daemon=True).start()
        elif n:
            from playwright.sync_api import sync_playwright
            pw = sync_playwright().start()
            browser = pw.chromium.launch(executable_path=shutil.which("chromium"),
                                         args=["--no-sandbox"])
            for _ in range(n):
                browser.new_page(viewport={"width": 1280, "height": 800}).goto(url)
        out, err = proc.communicate(timeout=duration * 20 + 120)
    finally:
        stop.set()
        if browser is not None:
            browser.close()
        if pw is not None:
            pw.stop()
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}: {err[-800:]}")
    report = json.loads(out.strip().splitlines()[-1])
    # Counted by the server: what it wrote to the event streams.
    sent = report.get("web_bytes_sent") or 0
    per_client = sent / n / wall if n else None
    return report, wall, per_client


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bin", default=str(REPO / "target" / "release" / "sim-bridge"))
    ap.add_argument("--duration", type=float, default=300.0, help="simulated seconds per run")
    ap.add_argument("--clients", choices=["chromium", "sse"], default="chromium")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    for n in (0, 1, 5):
        report, wall, per_client = run(args.bin, args.duration, n, args.clients)
        rows.append({"browsers": n, "achieved_speed": report["achieved_speed"],
                     "wall_seconds": wall, "bytes_per_s_per_client": per_client})
    if args.json:
        print(json.dumps({"clients": args.clients, "runs": rows}))
        return 0
    base = rows[0]["achieved_speed"]
    print(f"{'browsers':>8} {'speed':>9} {'vs none':>8} {'wall [s]':>9}  B/s per client ({args.clients})")
    for r in rows:
        per = r["bytes_per_s_per_client"]
        per = f"{per:.0f}" if per else "-"
        print(f"{r['browsers']:>8} {r['achieved_speed']:>8.1f}x {r['achieved_speed'] / base:>7.3f} "
              f"{r['wall_seconds']:>9.1f}  {per}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
