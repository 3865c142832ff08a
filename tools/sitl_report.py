#!/usr/bin/env python3
"""Measures the SITL's figures over real UDP with pymavlink (the README quotes them):

1. lockstep speed reached while a client streams offboard setpoints, at --speed 20, 100, max;
2. COMMAND_LONG -> COMMAND_ACK round trip over UDP at --speed 1;
3. telemetry rates delivered against the configured ones at --speed 1.

Usage: python tools/sitl_report.py [--bin target/release/sim-bridge] [--json]
Needs pymavlink (tests/python/requirements.txt). Starts and stops its own SITL processes on
free loopback ports.
"""

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Default rates of the vehicle's streams [Hz] (firmware/src/params.rs, TelemetryRates).
CONFIGURED_HZ = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 2.0,
    "ATTITUDE": 50.0,
    "LOCAL_POSITION_NED": 50.0,
    "GLOBAL_POSITION_INT": 10.0,
    "POSITION_TARGET_LOCAL_NED": 10.0,
    "HOME_POSITION": 0.5,
}


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Sitl:
    def __init__(self, binary, speed):
        self.client_port = free_udp_port()
        bind_api, bind_gcs, gcs_port = free_udp_port(), free_udp_port(), free_udp_port()
        self.proc = subprocess.Popen(
            [binary, "sitl", "--quiet", "--no-data-dir", "--no-web", "--json", "--speed", str(speed),
             "--api", f"{bind_api}:127.0.0.1:{self.client_port}",
             "--gcs", f"{bind_gcs}:127.0.0.1:{gcs_port}"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.mav = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.client_port}", source_system=245,
                                              source_component=190)
        if self.mav.wait_heartbeat(timeout=10) is None:
            raise RuntimeError("no heartbeat from the SITL")

    def stop(self):
        self.mav.close()
        self.proc.send_signal(2)  # SIGINT: clean shutdown, prints the JSON report
        try:
            out, _ = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        lines = [line for line in out.splitlines() if line.startswith("{")]
        return json.loads(lines[-1]) if lines else {}

    def command(self, cmd, *params, timeout=3.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.mav.command_long_send(1, 1, cmd, 0, *p)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.mav.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
            if m is not None and m.command == cmd:
                return m.result
        raise RuntimeError(f"no COMMAND_ACK for {cmd}")

    def wait(self, predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.mav.recv_match(blocking=True, timeout=0.2)
            if m is not None and predicate(m):
                return m
        raise RuntimeError(f"timed out waiting for {what}")


def hover(s):
    if s.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
        raise RuntimeError("arming refused")
    nan = float("nan")
    if s.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan) != 0:
        raise RuntimeError("takeoff refused")
    s.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == 0x02040000, 30, "TAKEOFF mode")
    s.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == 0x03040000, 120, "HOLD after takeoff")


def setpoint(s, x, y, z):
    s.mav.mav.set_position_target_local_ned_send(0, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, 0x09F8,
                                                 x, y, z, 0, 0, 0, 0, 0, 0, 0.0, 0)


def speed_with_streaming_client(binary, speed, wall_s=8.0):
    """Offboard with a client sending a setpoint for every LOCAL_POSITION_NED it receives
    (the stream follows the vehicle's clock, i.e. lockstep), for `wall_s` seconds."""
    s = Sitl(binary, speed)
    try:
        hover(s)
        setpoint(s, 0.0, 0.0, -2.5)
        if s.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 129, 6, 0) != 0:
            raise RuntimeError("offboard refused")
        t0_wall, t0_sim, t_sim = time.monotonic(), None, None
        sent, left_offboard = 0, False
        while time.monotonic() - t0_wall < wall_s:
            m = s.mav.recv_match(blocking=True, timeout=0.5)
            if m is None:
                continue
            if m.get_type() == "LOCAL_POSITION_NED":
                t_sim = m.time_boot_ms * 1e-3
                t0_sim = t_sim if t0_sim is None else t0_sim
                setpoint(s, 1.0, -1.0, -3.0)
                sent += 1
            elif m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 and m.custom_mode != 0x00060000:
                left_offboard = True
        wall = time.monotonic() - t0_wall
        return {
            "requested": speed,
            "achieved": (t_sim - t0_sim) / wall if t_sim is not None else 0.0,
            "setpoints_sent": sent,
            "stayed_in_offboard": not left_offboard,
        }
    finally:
        s.stop()


def ack_round_trip(binary, n=300):
    s = Sitl(binary, 1)
    try:
        rtts = []
        for _ in range(n):
            t0 = time.perf_counter()
            # SET_MESSAGE_INTERVAL(HEARTBEAT, default): harmless, acked at once.
            res = s.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 0)
            rtts.append((time.perf_counter() - t0) * 1e3)
            if res != 0:
                raise RuntimeError(f"SET_MESSAGE_INTERVAL refused: {res}")
        rtts.sort()
        return {
            "samples": n,
            "median_ms": statistics.median(rtts),
            "p99_ms": rtts[int(0.99 * (n - 1))],
            "max_ms": rtts[-1],
        }
    finally:
        s.stop()


def telemetry_rates(binary, window_s=10.0):
    s = Sitl(binary, 1)
    try:
        counts = {}
        first_ms, last_ms = None, None
        t_end = time.monotonic() + window_s
        while time.monotonic() < t_end:
            m = s.mav.recv_match(blocking=True, timeout=0.2)
            if m is None or m.get_srcSystem() != 1:
                continue
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
            if hasattr(m, "time_boot_ms"):
                first_ms = m.time_boot_ms if first_ms is None else first_ms
                last_ms = m.time_boot_ms
        span = (last_ms - first_ms) * 1e-3 if first_ms is not None else window_s
        return {name: {"configured_hz": hz, "delivered_hz": counts.get(name, 0) / span}
                for name, hz in CONFIGURED_HZ.items()}
    finally:
        s.stop()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", default=os.path.join(REPO, "target", "release", "sim-bridge"))
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    if not os.path.exists(args.bin):
        sys.exit(f"error: --bin {args.bin} not found (cargo build --release -p sim-bridge)")
    report = {
        "lockstep_speed": [speed_with_streaming_client(args.bin, sp) for sp in (20, 100, "max")],
        "command_ack_rtt": ack_round_trip(args.bin),
        "telemetry_rates": telemetry_rates(args.bin),
    }
    if args.json:
        print(json.dumps(report))
        return
    print("Lockstep speed with a client streaming offboard setpoints (one per LOCAL_POSITION_NED):")
    for r in report["lockstep_speed"]:
        print(f"  --speed {r['requested']!s:>4}: {r['achieved']:8.1f}x real time, "
              f"{r['setpoints_sent']} setpoints, stayed in OFFBOARD: {r['stayed_in_offboard']}")
    a = report["command_ack_rtt"]
    print(f"COMMAND_LONG -> COMMAND_ACK over UDP ({a['samples']} samples): median {a['median_ms']:.3f} ms, "
          f"p99 {a['p99_ms']:.3f} ms, max {a['max_ms']:.3f} ms")
    print("Telemetry rates at --speed 1 (configured -> delivered, per simulated second):")
    for name, r in report["telemetry_rates"].items():
        print(f"  {name:<26} {r['configured_hz']:6.1f} Hz -> {r['delivered_hz']:6.2f} Hz")


if __name__ == "__main__":
    main()
