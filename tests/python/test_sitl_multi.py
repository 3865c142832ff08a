"""Two vehicles in one `sim-bridge sitl --instances 2`, flown at the same time by two MAVSDK
scripts in two separate processes, while MAVProxy on the one GCS port lists both.

PX4 multi-instance ports (shifted to free ranges): instance i binds GCS gcs_bind+i and sends to
the one GCS port, binds API api_bind+i and sends to api_port+i. Each script connects to its
instance's API port, checks the sysid it finds, arms, takes off, flies an offboard leg to its
own target (different for the two) and reports its vehicle's final local and global position
and its home. The test fails if a script found the other vehicle, if a vehicle did not end at
its own script's target (commands going to the wrong vehicle), or if the homes are not 3 m
apart East (the default `--spacing`).
"""

import json
import math
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import sim_bridge_binary
from test_sitl_mavproxy import MavProxy, mavproxy_command

mavsdk = pytest.importorskip("mavsdk")
if int(mavsdk.__version__.split(".")[0]) < 4:
    pytest.skip("this test wants the native mavsdk >= 4 package", allow_module_level=True)

SPEED = 2
# Per instance (0-based): the offboard target (north, east, down) [m] in its own local frame.
TARGETS = [(3.0, 0.0, -3.0), (0.0, -2.5, -4.0)]

FLIGHT = r'''
import asyncio, json, math, sys
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from mavsdk.plugins.offboard import PositionNedYaw
from mavsdk_wait import connect, first  # tests/python, on PYTHONPATH

url, target = sys.argv[1], tuple(float(v) for v in sys.argv[2].split(","))


async def fly():
    sdk, system = await connect(url, timeout_s=20.0)
    try:
        sysid = await system.get_system_id()
        print(f"connected to sysid {sysid}", flush=True)
        action, offboard, tel = ActionAsync(system), OffboardAsync(system), TelemetryAsync(system)
        await first(tel.subscribe_health,
                    lambda h: h.is_global_position_ok and h.is_home_position_ok, 30.0, "health")
        home = await first(tel.subscribe_home, lambda h: True, 10.0, "home")
        await action.arm()
        await first(tel.subscribe_armed, lambda a: a, 10.0, "armed")
        await action.takeoff()
        await first(tel.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 60.0,
                    "HOLD after takeoff")
        await first(tel.subscribe_position_velocity_ned,
                    lambda pv: abs(pv.position.down_m + 2.5) < 0.15, 30.0, "hover at 2.5 m")
        pv = await first(tel.subscribe_position_velocity_ned, lambda pv: True, 5.0, "position")
        p = pv.position
        await offboard.set_position_ned(PositionNedYaw(p.north_m, p.east_m, p.down_m, 0.0))
        await offboard.start()
        await offboard.set_position_ned(PositionNedYaw(*target, 0.0))
        pv = await first(
            tel.subscribe_position_velocity_ned,
            lambda pv: math.dist((pv.position.north_m, pv.position.east_m, pv.position.down_m),
                                 target) < 0.1
            and math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s,
                           pv.velocity.down_m_s) < 0.1,
            60.0, f"target {target}")
        glob = await first(tel.subscribe_position, lambda g: True, 5.0, "global position")
        await offboard.stop()
        print("RESULT " + json.dumps({
            "sysid": sysid,
            "ned": [pv.position.north_m, pv.position.east_m, pv.position.down_m],
            "lat": glob.latitude_deg, "lon": glob.longitude_deg,
            "home_lat": home.latitude_deg, "home_lon": home.longitude_deg,
        }), flush=True)
    finally:
        sdk.destroy()

asyncio.run(asyncio.wait_for(fly(), 150.0))
'''


def free_udp_range(n):
    """The first port of n consecutive free UDP ports on 127.0.0.1 (bound, then closed)."""
    for _ in range(200):
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind(("127.0.0.1", 0))
        base = probe.getsockname()[1]
        probe.close()
        if base + n > 65535:
            continue
        socks = []
        try:
            for p in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    pytest.fail(f"no {n} consecutive free UDP ports")


def east_m(lat0, lon0, lon1):
    """Metres East between two longitudes at latitude lat0 (spherical Earth, R = 6371 km)."""
    return math.radians(lon1 - lon0) * 6_371_000.0 * math.cos(math.radians(lat0))


def test_two_mavsdk_scripts_fly_two_vehicles_while_mavproxy_lists_both(tmp_path):
    mavproxy_command()  # skips when MAVProxy is missing
    base = free_udp_range(7)
    gcs_bind, api_bind, api_port, gcs_port = base, base + 2, base + 4, base + 6
    log_dir = tmp_path / "log"
    cmd = [str(sim_bridge_binary()), "sitl", "--quiet", "--no-data-dir", "--no-web", "--instances", "2",
           "--speed", str(SPEED), "--log", str(log_dir),
           "--gcs", f"{gcs_bind}:127.0.0.1:{gcs_port}",
           "--api", f"{api_bind}:127.0.0.1:{api_port}"]
    with open(tmp_path / "sitl.stderr", "wb") as err:
        sitl = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=err)
    mp = None
    flights = []
    try:
        mp = MavProxy(f"udpin:127.0.0.1:{gcs_port}", tmp_path / "mavproxy")
        seen = set()
        while len(seen) < 2:
            m = mp.expect(r"Detected vehicle (\d+):1 on link 0", 30.0)
            seen.add(int(m.group(1)))
        assert seen == {1, 2}

        script = tmp_path / "fly.py"
        script.write_text(FLIGHT)
        for i, target in enumerate(TARGETS):
            flights.append(subprocess.Popen(
                [sys.executable, str(script), f"udpin://127.0.0.1:{api_port + i}",
                 ",".join(str(v) for v in target)],
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                env=dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parent))))
        outputs = []
        for f in flights:
            out, _ = f.communicate(timeout=170)
            outputs.append((f.returncode, out))
        for i, (rc, out) in enumerate(outputs):
            print(f"--- flight {i}:\n{out[-3000:]}")
        for i, (rc, out) in enumerate(outputs):
            assert rc == 0, f"flight {i} failed:\n{out[-3000:]}"

        # MAVProxy still knows both vehicles after the flights (`alllinks` lists them).
        mp.send("alllinks link list")
        mp.expect(r"Sending to:\s+\{1, 2\}", 10.0)

        results = [json.loads(next(line[7:] for line in out.splitlines()
                                   if line.startswith("RESULT ")))
                   for _, out in outputs]
        for i, r in enumerate(results):
            assert r["sysid"] == i + 1, f"script {i} flew sysid {r['sysid']}"
            err = math.dist(r["ned"], TARGETS[i])
            assert err < 0.15, f"vehicle {i + 1} ended {err:.2f} m from its target: {r}"
        # Each local frame starts at its own home; the homes are 3 m apart East, so the
        # global positions differ by the targets' difference plus the offset.
        h1, h2 = results
        assert abs(east_m(h1["home_lat"], h1["home_lon"], h2["home_lon"]) - 3.0) < 0.05
        assert abs(h2["home_lat"] - h1["home_lat"]) < 1e-6
        for r, (n, e, _) in zip(results, TARGETS):
            assert abs(east_m(h1["home_lat"], r["home_lon"], r["lon"]) - e) < 0.2, r
            assert abs(math.radians(r["lat"] - r["home_lat"]) * 6_371_000.0 - n) < 0.2, r
        for sysid in (1, 2):
            assert (log_dir / str(sysid) / "sitl.tlog").stat().st_size > 0
    finally:
        for f in flights:
            if f.poll() is None:
                f.kill()
                f.wait(5)
        if mp is not None:
            mp.close()
        sitl.terminate()
        try:
            rc = sitl.wait(10)
        except subprocess.TimeoutExpired:
            sitl.kill()
            rc = sitl.wait(5)
        stderr = (tmp_path / "sitl.stderr").read_text(errors="replace")
    assert rc == 0, stderr[-2000:]
