"""Smoke run of tools/soak.py (the long SITL soak) so that CI exercises it: 0.1 simulated hours
at 40x real time (about 9 s of wall time; the real soak runs at --speed max for 10 hours or
more), with every client thread (connect/leave on both links, parameter churn, mission uploads
and downloads, bad-input bursts) and the SITL's own figures (HEARTBEAT gaps, stream counts,
node counters in its --json report). The script's verdict must be PASS.
"""

import json
import subprocess
import sys
import time

from conftest import REPO, sim_bridge_binary

SOAK = REPO / "tools" / "soak.py"


def test_soak_smoke(tmp_path):
    out = tmp_path / "soak.json"
    cmd = [sys.executable, str(SOAK), "--sim-hours", "0.1", "--speed", "40", "--seed", "7",
           "--bin", str(sim_bridge_binary()), "--json", str(out), "--max-wall-s", "90"]
    t0 = time.monotonic()
    run = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=150,
                         cwd=tmp_path)
    wall = time.monotonic() - t0
    text = run.stdout.decode(errors="replace")
    print(text)
    print(f"soak smoke: {wall:.1f} s wall")
    assert out.is_file(), f"no --json written (exit {run.returncode}):\n{text}"
    f = json.loads(out.read_text())
    assert run.returncode == 0 and f["ok"], f"soak smoke failed: {f['failures']}\n{text}"

    r = f["sitl"]
    assert abs(r["sim_seconds"] - 360.0) < 0.1, r["sim_seconds"]
    # What the SITL measured itself, on simulated time.
    assert r["heartbeats_sent"] >= 358 and r["heartbeat_max_gap_us"] <= 1_000_000, r
    assert r["streams"]["attitude"]["max_gap_us"] == 20_000, r["streams"]
    assert r["streams"]["sys_status"]["count"] >= 358, r["streams"]
    node = r["node"]
    assert node is not None and node["frames_in"] > 0 and node["parser_crc_errors"] > 0 \
        and node["parser_unknown_id"] > 0 and node["setpoints_rejected"] > 0, node
    assert r["peers_learned"] >= 3, r
    # Every client operation ran and succeeded at least once.
    for name, op in f["ops"].items():
        assert op["attempted"] > 0 and op["succeeded"] > 0, (name, op)
    assert f["rss"]["samples"] >= 10 and f["rss"]["max_kib"] > 0, f["rss"]
    assert wall < 60.0, f"smoke took {wall:.1f} s"
