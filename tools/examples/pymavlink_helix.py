#!/usr/bin/env python3
"""Streams the paper's helix (scenario B) to the SMH in OFFBOARD with pymavlink and prints
the tracking RMSE per axis.

Curve (paper frame, z up), shifted to start at the current hover position p0:
    x = 2 (1 - cos(pi t / 18)),  y = 2 sin(pi t / 9),  z = t,  psi = 0,  0 <= t <= 60 s.
The paper frame is North-West-Up, so in LOCAL_NED: north = x, east = -y, down = -z.
Each SET_POSITION_TARGET_LOCAL_NED (50 Hz) carries position, velocity and acceleration (the
curve's exact derivatives) and yaw: type_mask 0x0800 (only yaw rate ignored).

Timing: the curve is parameterised by the *vehicle's* clock (time_boot_ms), estimated
from its telemetry (VehicleClock: rate from a long baseline, offset from the least-delayed
recent sample), so the stream stays in step with the vehicle even when a loaded SITL runs
a little slower than real time (or at --speed N).

RMSE: from LOCAL_POSITION_NED, against the reference evaluated exactly at each sample's
time_boot_ms (the curve is analytic), so the telemetry latency is not
counted as tracking error while the setpoint latency (what the vehicle really gets) is.
For comparison the RMSE against the reference at each sample's *receive* time (the vehicle
clock estimated when it arrived) is printed too: it includes the telemetry latency. Both
cover t in [0, 60] s, initial transient included, like `sim-bridge scenario helix`.

Start: like scenario B, the helix starts with the vehicle at rest and its yaw at
psi = pi/3 (paper, counter-clockwise) = -60 deg NED, while the curve flies yaw 0: the yaw
transient at the start is part of the scenario and dominates its RMSE. So the script first
hovers in OFFBOARD at p0 with yaw --start-yaw (default -60 deg NED; `current` keeps the
current yaw) until at rest, then starts the curve.

The script arms and takes off (NAV_TAKEOFF) when the vehicle is on the ground, flies the
helix (60 m of climb), holds the end point, switches to HOLD, and with --land lands.

Usage:  python3 tools/examples/pymavlink_helix.py [--url udpin:0.0.0.0:14540] [--json]
Exit status 0 on success; 1 on failure (refused command, failsafe, lost telemetry,
non-finite data, or an RMSE above --max-rmse).
"""

import argparse
import json
import math
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

DEFAULT_URL = "udpin:0.0.0.0:14540"  # the PX4 SITL API port, where sim-bridge sends

HOLD = (4, 3)
OFFBOARD = (6, 0)
TYPE_MASK_PVA_YAW = 0x0800  # ignore yaw rate only: use x y z, vx vy vz, ax ay az, yaw
HELIX_DURATION = 60.0


class Failure(Exception):
    pass


def helix_ned(t):
    """Scenario B at time t [s] relative to its start, as NED offsets: (pos, vel, acc)."""
    wx, wy = math.pi / 18.0, math.pi / 9.0
    # paper frame (x North, y West, z Up)
    px, py, pz = 2.0 * (1.0 - math.cos(wx * t)), 2.0 * math.sin(wy * t), t
    vx, vy, vz = 2.0 * wx * math.sin(wx * t), 2.0 * wy * math.cos(wy * t), 1.0
    ax, ay, az = 2.0 * wx * wx * math.cos(wx * t), -2.0 * wy * wy * math.sin(wy * t), 0.0
    # NED = (x, -y, -z)
    return (px, -py, -pz), (vx, -vy, -vz), (ax, -ay, -az)


def mode_of(hb):
    return ((hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF)


class VehicleClock:
    """Estimates the vehicle's time_boot_ms *now* from its timestamped telemetry: the rate
    (vehicle ms per local ms: 1 in real time, N in a SITL at --speed N, and whatever a loaded
    SITL really achieves) from a long baseline, the offset from the least-delayed recent
    sample. The helix is driven by this clock, so it stays in step with the vehicle even if
    the vehicle's clock runs at another rate than ours."""

    def __init__(self):
        self.first = None
        self.recent = []
        self.rate = 1.0

    def update(self, time_boot_ms):
        now = time.monotonic() * 1000.0
        if self.first is None:
            self.first = (now, time_boot_ms)
        base = now - self.first[0]
        if base > 2000.0:
            self.rate = (time_boot_ms - self.first[1]) / base
        self.recent.append((now, time_boot_ms))
        if len(self.recent) > 100:
            del self.recent[:50]

    def now_ms(self):
        if not self.recent:
            raise Failure("no timestamped telemetry yet")
        now = time.monotonic() * 1000.0
        return max(tb + self.rate * (now - t) for t, tb in self.recent[-50:])


class Vehicle:
    def __init__(self, url, target_system=1):
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.sys = target_system
        self.last_hb = None
        self.on_message = None
        self.clock = VehicleClock()

    def recv(self, timeout):
        m = self.conn.recv_match(blocking=True, timeout=max(0.0, timeout))
        if m is None:
            return None
        if m.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE"):
            self.clock.update(m.time_boot_ms)
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.last_hb = m
        if self.on_message is not None:
            self.on_message(m)
        return m

    def wait(self, cond, timeout, what):
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise Failure(f"timeout ({timeout} s) waiting for {what}")
            m = self.recv(min(left, 0.5))
            if m is not None and cond(m):
                return m

    def command(self, cmd, params, what, timeout=3.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.sys, 1, cmd, 0, *p)
        ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
                        timeout, f"COMMAND_ACK of {what}")
        if ack.result != 0:
            raise Failure(f"{what} refused: result {ack.result}")
        return ack

    def send_setpoint(self, pos, vel, acc, yaw):
        self.conn.mav.set_position_target_local_ned_send(
            int(time.monotonic() * 1000) & 0xFFFFFFFF, self.sys, 1,
            mavutil.mavlink.MAV_FRAME_LOCAL_NED, TYPE_MASK_PVA_YAW,
            *pos, *vel, *acc, yaw, 0.0)


def stream(vehicle, setpoint_at, duration, rate, until=None, timebase=None, done=None):
    """Sends setpoint_at(t) every 1/rate s for at most duration s of local time, receiving
    in between (no blind sleeps); t = timebase() (default: local seconds since the start).
    Returns the message for which until(m) was true, or None at the end (duration elapsed
    or done() true)."""
    period = 1.0 / rate
    t0 = time.monotonic()
    next_send = t0
    while True:
        now = time.monotonic()
        if now - t0 >= duration or (done is not None and done()):
            return None
        if now >= next_send:
            t = timebase() if timebase is not None else next_send - t0
            vehicle.send_setpoint(*setpoint_at(t))
            next_send += period
            if next_send < now:  # fell behind: skip, do not burst
                next_send = now + period
        m = vehicle.recv(min(next_send, t0 + duration) - time.monotonic())
        if m is not None and until is not None and until(m):
            return m


def rmse(errors):
    n = len(errors)
    return [math.sqrt(sum(e[i] ** 2 for e in errors) / n) for i in range(3)]


def run(args):
    v = Vehicle(args.url)
    log = (lambda *a: print(*a, file=sys.stderr, flush=True)) if args.json else \
        (lambda *a: print(*a, flush=True))
    log(f"connecting to {args.url}")
    v.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1,
           args.timeout, "HEARTBEAT")
    hb = v.last_hb
    ext = v.wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE", 10.0, "EXTENDED_SYS_STATE")
    if not (hb.base_mode & 128) or ext.landed_state == 1:
        log("arming and taking off (MIS_TAKEOFF_ALT)")
        if not hb.base_mode & 128:
            v.command(400, (1,), "ARM")
        nan = float("nan")
        v.command(22, (nan,) * 7, "NAV_TAKEOFF")
        v.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
               and mode_of(m) == HOLD, 60.0, "HOLD after takeoff")
    pos = v.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED"
                 and math.hypot(m.vx, m.vy, m.vz) < 0.05, 20.0, "hover at rest")
    att = v.wait(lambda m: m.get_type() == "ATTITUDE", 5.0, "ATTITUDE")
    p0 = (pos.x, pos.y, pos.z)
    yaw0 = att.yaw if args.start_yaw == "current" else math.radians(float(args.start_yaw))

    zero = (0.0, 0.0, 0.0)
    hover = lambda t: (p0, zero, zero, yaw0)  # noqa: E731
    stream(v, hover, 0.5, args.rate)
    v.conn.mav.command_long_send(v.sys, 1, 176, 0, 1, OFFBOARD[0], OFFBOARD[1], 0, 0, 0, 0)
    ack = stream(v, hover, 3.0, args.rate,
                 lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176)
    if ack is None or ack.result != 0:
        raise Failure(f"OFFBOARD refused: {ack}")
    if stream(v, hover, 3.0, args.rate,
              lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
              and mode_of(m) == OFFBOARD) is None:
        raise Failure("OFFBOARD not shown in HEARTBEAT")

    # Settle at the start: at rest on p0 with yaw yaw0 (scenario B starts at rest).
    settled = {"pos": False, "att": False}

    def at_rest(m):
        if m.get_type() == "LOCAL_POSITION_NED":
            settled["pos"] = math.dist((m.x, m.y, m.z), p0) < 0.005 and \
                math.hypot(m.vx, m.vy, m.vz) < 0.005
        elif m.get_type() == "ATTITUDE":
            settled["att"] = abs(math.remainder(m.yaw - yaw0, 2 * math.pi)) < 0.005 and \
                abs(m.yawspeed) < 0.005 and abs(m.roll) < 0.005 and abs(m.pitch) < 0.005
        return settled["pos"] and settled["att"]
    if stream(v, hover, 30.0, args.rate, at_rest) is None:
        raise Failure(f"did not settle at {p0} yaw {math.degrees(yaw0):.1f} deg")
    log(f"at rest at N {p0[0]:.3f} E {p0[1]:.3f} D {p0[2]:.3f} yaw "
        f"{math.degrees(yaw0):.1f} deg (NED); the helix starts here with yaw 0")

    def helix_setpoint(t):
        p, vel, acc = helix_ned(min(t, args.duration))
        if t > args.duration:
            vel, acc = zero, zero
        return tuple(a + b for a, b in zip(p0, p)), vel, acc, 0.0

    samples = []  # (estimated vehicle ms at receipt, time_boot_ms, x, y, z)
    state = {"t0": None, "left": None, "bad": None}

    def on_message(m):
        t = m.get_type()
        if t == "LOCAL_POSITION_NED" and state["t0"] is not None:
            vals = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
            if not all(math.isfinite(x) for x in vals):
                state["bad"] = str(m)
            samples.append((v.clock.now_ms(), m.time_boot_ms, m.x, m.y, m.z))
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1 and mode_of(m) != OFFBOARD \
                and state["left"] is None and state["t0"] is not None:
            state["left"] = ((v.clock.now_ms() - state["t0"]) / 1000.0, mode_of(m))

    v.on_message = on_message
    log(f"streaming the helix for {args.duration:.0f} s at {args.rate:.0f} Hz "
        f"(pos+vel+acc+yaw, type_mask 0x{TYPE_MASK_PVA_YAW:04X})")
    t0_vehicle = v.clock.now_ms()
    helix_time = lambda: (v.clock.now_ms() - t0_vehicle) / 1000.0  # noqa: E731
    state["t0"] = t0_vehicle
    # Bounded in local time too (3x the helix, for a vehicle clock much slower than ours).
    stream(v, helix_setpoint, 3.0 * args.duration + 10.0, args.rate,
           lambda m: state["left"] is not None, timebase=helix_time,
           done=lambda: helix_time() > args.duration + 0.1)
    if state["left"] is not None:
        raise Failure(f"left OFFBOARD during the helix at t = {state['left'][0]:.2f} s "
                      f"(mode {state['left'][1]})")
    # hold the end point (not counted)
    stream(v, lambda t: helix_setpoint(args.duration + 1.0 + t), 2.0, args.rate)
    v.on_message = None
    if state["bad"]:
        raise Failure(f"non-finite LOCAL_POSITION_NED: {state['bad']}")
    v.command(176, (1, HOLD[0], HOLD[1]), "DO_SET_MODE HOLD")

    in_window = [s for s in samples if (s[1] - t0_vehicle) / 1000.0 <= args.duration + 0.5]
    if len(in_window) < args.duration * 10:
        raise Failure(f"only {len(in_window)} LOCAL_POSITION_NED in {args.duration} s")

    def errors(time_of):
        out = []
        for s in in_window:
            t = time_of(s)
            if 0.0 <= t <= args.duration:
                ref, _, _ = helix_ned(t)
                out.append(tuple(s[2 + i] - (p0[i] + ref[i]) for i in range(3)))
        return out

    err_vehicle = errors(lambda s: (s[1] - t0_vehicle) / 1000.0)
    err_receive = errors(lambda s: (s[0] - t0_vehicle) / 1000.0)
    a = v.clock.rate * 1000.0
    # Report in the paper's axes (x North, y West, z Up): same magnitudes as NED per axis.
    r_vehicle, r_receive = rmse(err_vehicle), rmse(err_receive)
    final = in_window[-1]
    result = {
        "samples": len(err_vehicle),
        "rmse": dict(zip("xyz", r_vehicle)),
        "rmse_at_receive_time": dict(zip("xyz", r_receive)),
        "vehicle_ms_per_s": a,
        "start_ned": p0,
        "final_ned": final[2:],
    }
    log(f"{len(err_vehicle)} samples; vehicle clock {a:.1f} ms per local s")
    log("RMSE [m] (reference at the vehicle's time_boot_ms): "
        + "  ".join(f"{k} {x:.4f}" for k, x in zip("xyz", r_vehicle)))
    log("RMSE [m] (reference at receive time):              "
        + "  ".join(f"{k} {x:.4f}" for k, x in zip("xyz", r_receive)))
    if args.json:
        print(json.dumps(result))

    if args.land:
        log("landing")
        v.command(21, (float("nan"),) * 7, "NAV_LAND")
        v.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
               and not m.base_mode & 128, 300.0, "auto-disarm")
        log("landed and disarmed")

    if args.max_rmse is not None and max(r_vehicle) > args.max_rmse:
        raise Failure(f"RMSE {max(r_vehicle):.4f} m above --max-rmse {args.max_rmse}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default=DEFAULT_URL,
                        help=f"pymavlink connection string (default {DEFAULT_URL})")
    parser.add_argument("--rate", type=float, default=50.0, help="setpoint rate [Hz]")
    parser.add_argument("--duration", type=float, default=HELIX_DURATION,
                        help="helix duration [s] (scenario B: 60)")
    parser.add_argument("--timeout", type=float, default=30.0,
                        help="seconds to wait for the vehicle")
    parser.add_argument("--start-yaw", default="-60",
                        help="yaw [deg, NED] to hover at before the helix starts, or "
                             "'current'. Default -60: scenario B's initial psi = pi/3 "
                             "(paper frame, counter-clockwise), so that the run matches "
                             "`sim-bridge scenario helix` (the helix itself flies yaw 0)")
    parser.add_argument("--land", action="store_true", help="land at the end")
    parser.add_argument("--max-rmse", type=float, default=None,
                        help="fail if any axis' RMSE is above this [m]")
    parser.add_argument("--json", action="store_true",
                        help="print the result as one JSON line on stdout (log on stderr)")
    args = parser.parse_args()
    if not (0 < args.duration <= HELIX_DURATION) or not (1 <= args.rate <= 200):
        parser.error("--duration must be in (0, 60], --rate in [1, 200]")
    try:
        run(args)
    except Failure as e:
        print(f"FAILED: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
