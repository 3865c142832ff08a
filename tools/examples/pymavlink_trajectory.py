#!/usr/bin/env python3
"""Flies one of the SMH's built-in trajectories (dialect command MAV_CMD_SMH_FLY_TRAJECTORY,
31100) with pymavlink and follows its progress in SMH_CONTROLLER (52801).

  --kind rest-to-rest (p1 = 2): a rest-to-rest move to --target N,E,D (LOCAL_NED) in
        --duration seconds, yaw --yaw (deg, NED; omit to keep it);
  --kind helix (p1 = 1): the paper's helix (scenario B) from the current hover.
The vehicle shows AUTO.MISSION while flying it and HOLD afterwards; --abort-at P switches to
HOLD at progress P (0..1) to show that a mode change aborts it.

The SMH messages need the dialect's pymavlink module: it is generated on first use by
tools/gen_pymavlink.sh into tools/generated/ (git-ignored).

Usage:  python3 tools/examples/pymavlink_trajectory.py [--url udpin:0.0.0.0:14540]
            [--kind rest-to-rest --target=2,1,-3.5 --duration 6 --yaw 30] [--abort-at 0.5]
(negative numbers: write --target=-2,1,-3.5)
Exit status 0 on success, 1 on failure.
"""

import argparse
import importlib.util
import math
import os
import subprocess
import sys
import time
from pathlib import Path

DEFAULT_URL = "udpin:0.0.0.0:14540"  # the PX4 SITL API port, where sim-bridge sends
TOOLS = Path(__file__).resolve().parents[1]
HOLD, MISSION = (4, 3), (4, 4)


class Failure(Exception):
    pass


def load_dialect():
    """Makes the generated SMH dialect pymavlink's current dialect; returns its module."""
    out = TOOLS / "generated"
    path = out / "smh.py"
    if not path.is_file():
        env = dict(os.environ, PYTHON=sys.executable)
        subprocess.run(["bash", str(TOOLS / "gen_pymavlink.sh"), str(out)], check=True,
                       env=env, stdout=subprocess.DEVNULL)
    os.environ["MAVLINK20"] = "1"
    spec = importlib.util.spec_from_file_location("pymavlink.dialects.v20.smh", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["pymavlink.dialects.v20.smh"] = module
    spec.loader.exec_module(module)
    import pymavlink.dialects.v20 as v20
    v20.smh = module
    from pymavlink import mavutil
    mavutil.set_dialect("smh")
    return module


def mode_of(hb):
    return ((hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF)


def run(args):
    smh = load_dialect()
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(args.url, source_system=255, source_component=190)

    def wait(cond, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = conn.recv_match(blocking=True, timeout=min(0.5, deadline - time.monotonic()))
            if m is not None and cond(m):
                return m
        raise Failure(f"timeout ({timeout} s) waiting for {what}")

    def is_hb(m):
        return m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1

    def command(cmd, params, what):
        p = list(params) + [0.0] * (7 - len(params))
        conn.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 3.0,
                   f"ACK of {what}")
        if ack.result != 0:
            raise Failure(f"{what} refused (result {ack.result})")

    print(f"connecting to {args.url}")
    hb = wait(is_hb, args.timeout, "HEARTBEAT")
    ext = wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE", 10.0, "EXTENDED_SYS_STATE")
    nan = float("nan")
    if not hb.base_mode & 128 or ext.landed_state == 1:
        print("arming and taking off")
        if not hb.base_mode & 128:
            command(400, (1,), "ARM")
        command(22, (nan,) * 7, "NAV_TAKEOFF")
        wait(lambda m: is_hb(m) and mode_of(m) == HOLD, 60.0, "HOLD after takeoff")
    wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and math.hypot(m.vx, m.vy, m.vz) < 0.05,
         20.0, "hover at rest")

    yaw = math.radians(args.yaw) if args.yaw is not None else nan
    if args.kind == "helix":
        params = (smh.SMH_TRAJECTORY_HELIX, nan, nan, nan, nan, nan, nan)
        print("helix (scenario B) from the current hover")
    else:
        n, e, d = args.target
        params = (smh.SMH_TRAJECTORY_REST_TO_REST, args.duration, nan, yaw, n, e, d)
        print(f"rest-to-rest to N {n} E {e} D {d} in {args.duration} s")
    command(smh.MAV_CMD_SMH_FLY_TRAJECTORY, params, "MAV_CMD_SMH_FLY_TRAJECTORY")
    wait(lambda m: is_hb(m) and mode_of(m) == MISSION, 3.0, "AUTO.MISSION")

    shown, aborted, last = -1.0, False, None
    deadline = time.monotonic() + args.timeout + 120.0
    while time.monotonic() < deadline:
        m = conn.recv_match(type=["SMH_CONTROLLER", "HEARTBEAT", "STATUSTEXT"], blocking=True,
                            timeout=1.0)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT":
            print(f"  vehicle: {m.text}")
        elif m.get_type() == "SMH_CONTROLLER":
            if m.traj_id == 0 and last is not None:
                break  # finished or aborted
            if m.traj_id != 0:
                last = m
                if m.traj_progress - shown >= 0.1:
                    shown = m.traj_progress
                    err = math.sqrt(sum(e * e for e in m.error[:3]))
                    print(f"  progress {100 * m.traj_progress:5.1f} %  position error "
                          f"{err:.3f} m  (t = {m.time_boot_ms / 1000:.2f} s)")
                if args.abort_at is not None and not aborted and \
                        m.traj_progress >= args.abort_at:
                    print(f"aborting at {100 * m.traj_progress:.1f} % (DO_SET_MODE HOLD)")
                    command(176, (1, HOLD[0], HOLD[1]), "DO_SET_MODE HOLD")
                    aborted = True
    else:
        raise Failure("trajectory did not end")
    hb = wait(lambda m: is_hb(m), 3.0, "HEARTBEAT")
    if mode_of(hb) != HOLD:
        raise Failure(f"not in HOLD after the trajectory: mode {mode_of(hb)}")
    pos = wait(lambda m: m.get_type() == "LOCAL_POSITION_NED"
               and math.hypot(m.vx, m.vy, m.vz) < 0.05, 30.0, "rest")
    print(f"{'aborted' if aborted else 'done'}: at N {pos.x:.3f} E {pos.y:.3f} D {pos.z:.3f}, HOLD")
    if args.kind == "rest-to-rest" and not aborted:
        miss = math.dist((pos.x, pos.y, pos.z), args.target)
        if miss > 0.1:
            raise Failure(f"ended {miss:.3f} m from the target")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default=DEFAULT_URL,
                        help=f"pymavlink connection string (default {DEFAULT_URL})")
    parser.add_argument("--kind", choices=["rest-to-rest", "helix"], default="rest-to-rest")
    parser.add_argument("--target", default="2,1,-3.5",
                        type=lambda s: tuple(float(v) for v in s.split(",")),
                        help="rest-to-rest target N,E,D [m, LOCAL_NED]")
    parser.add_argument("--duration", type=float, default=6.0, help="rest-to-rest time [s]")
    parser.add_argument("--yaw", type=float, default=None, help="final yaw [deg, NED]")
    parser.add_argument("--abort-at", type=float, default=None,
                        help="switch to HOLD at this progress (0..1)")
    parser.add_argument("--timeout", type=float, default=30.0)
    args = parser.parse_args()
    if args.kind == "rest-to-rest" and len(args.target) != 3:
        parser.error("--target needs N,E,D")
    try:
        run(args)
    except Failure as e:
        print(f"FAILED: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
