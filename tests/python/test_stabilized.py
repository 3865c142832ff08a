"""STABILIZED with sticks, as a pymavlink ground station flies it against a real `sim-bridge
sitl` (real time): MANUAL_CONTROL at 20 Hz, DO_SET_MODE 7 (PX4's STABILIZED), and the vehicle's
own ATTITUDE shows the sticks as angles.

- test_stabilized_sticks_are_angles: half right roll stick at mid throttle holds 15 deg of roll
  (half the 30 deg tilt limit) within 1 deg, pitch level within 1 deg; centred sticks bring it
  back level; without sticks the mode is refused (TEMPORARILY_REJECTED).
- test_altctl_sticks_tilt_and_mid_throttle_holds_the_height: ALTCTL (2/0) with half right roll
  at mid throttle tilts the vehicle to the stick's angle within 1.5 deg and holds the height
  within 0.3 m; centred sticks level it.
- test_acro_sticks_are_rates_and_centred_sticks_hold_the_attitude: ACRO (5/0) with full right
  roll for 0.2 s rolls the vehicle right; centred sticks hold the roll reached within 1.5 deg.
"""

import math
import time

from conftest import (HOLD, MAV_RESULT_ACCEPTED, arm, set_mode, takeoff, wait_heartbeat,
                      wait_mode)

STABILIZED = (7, 0)
MAV_RESULT_TEMPORARILY_REJECTED = 1


def pump(conn, sticks, until, timeout):
    """Sends sticks[0] = (x, y, z, r) as MANUAL_CONTROL every 50 ms while reading; returns
    the first message for which `until` is true, or None after `timeout` s."""
    end = time.monotonic() + timeout
    next_send = 0.0
    while time.monotonic() < end:
        now = time.monotonic()
        if now >= next_send:
            x, y, z, r = sticks[0]
            conn.mav.manual_control_send(1, x, y, z, r, 0)
            next_send = now + 0.05
        m = conn.recv_match(blocking=True, timeout=0.02)
        if m is not None and until(m):
            return m
    return None


def attitudes(conn, sticks, seconds):
    """(t, roll, pitch) [deg] of every ATTITUDE over `seconds` while the sticks stream."""
    got = []

    def keep(m):
        if m.get_type() == "ATTITUDE" and m.get_srcComponent() == 1:
            got.append((time.monotonic(), math.degrees(m.roll), math.degrees(m.pitch)))
        return False

    pump(conn, sticks, keep, seconds)
    return got


def airborne_in(sitl, mode, name, sticks):
    """Connects, arms, takes off to 2.5 m, streams sticks[0] and switches to `mode`
    (DO_SET_MODE, which must be ACCEPTED); returns the connection."""
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None, "no HEARTBEAT from the vehicle"
    arm(conn)
    takeoff(conn, 2.5)
    pump(conn, sticks, lambda m: False, 0.3)
    conn.mav.command_long_send(1, 1, 176, 0, 1, mode[0], mode[1], 0, 0, 0, 0)
    ack = pump(conn, sticks, lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176, 2.0)
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"{name}: {ack}"
    return conn


def centred_sticks_level_it(conn, sticks, mode):
    """Centres the sticks: within 0.7 s the roll is within 1 deg of level."""
    sticks[0] = (0, 0, 500, 0)
    t1 = time.monotonic()
    seen = attitudes(conn, sticks, 1.2)
    level = [r for t, r, _ in seen if t >= t1 + 0.7]
    worst = max(abs(r) for r in level)
    print(f"{mode}, centred sticks: roll within {worst:.3f} deg of level")
    assert worst <= 1.0, f"roll {worst:.2f} deg with centred sticks"


def test_stabilized_sticks_are_angles(sitl):
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None, "no HEARTBEAT from the vehicle"
    arm(conn)
    takeoff(conn, 2.5)

    ack = set_mode(conn, STABILIZED)
    assert ack is not None and ack.result == MAV_RESULT_TEMPORARILY_REJECTED, \
        f"STABILIZED without stick input: {ack}"

    sticks = [(0, 500, 500, 0)]  # half right roll, mid throttle
    pump(conn, sticks, lambda m: False, 0.3)
    conn.mav.command_long_send(1, 1, 176, 0, 1, STABILIZED[0], STABILIZED[1], 0, 0, 0, 0)
    ack = pump(conn, sticks, lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176, 2.0)
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"STABILIZED: {ack}"

    t0 = time.monotonic()
    seen = attitudes(conn, sticks, 1.5)
    held = [(r, p) for t, r, p in seen if t >= t0 + 0.8]
    assert len(held) >= 5, f"{len(held)} ATTITUDE samples"
    roll_err = max(abs(r - 15.0) for r, _ in held)
    pitch_err = max(abs(p) for _, p in held)
    print(f"STABILIZED, half right roll stick: roll within {roll_err:.3f} deg of 15, pitch "
          f"within {pitch_err:.3f} deg of level ({len(held)} samples)")
    assert roll_err <= 1.0, f"roll off by {roll_err:.2f} deg"
    assert pitch_err <= 1.0, f"pitch off by {pitch_err:.2f} deg"

    centred_sticks_level_it(conn, sticks, "STABILIZED")

    # Back to HOLD: it brakes from the drift and holds.
    conn.mav.command_long_send(1, 1, 176, 0, 1, HOLD[0], HOLD[1], 0, 0, 0, 0)
    assert wait_mode(conn, HOLD, 3.0) is not None, "HOLD not shown after STABILIZED"


ALTCTL = (2, 0)


def test_altctl_sticks_tilt_and_mid_throttle_holds_the_height(sitl):
    """ALTCTL (PX4 2/0): half right roll stick at mid throttle tilts the vehicle right (the
    acceleration a 15 deg tilt gives) with the height held; centred sticks level it."""
    sticks = [(0, 500, 500, 0)]
    conn = airborne_in(sitl, ALTCTL, "ALTCTL", sticks)

    heights = []

    def keep(m):
        if m.get_type() == "LOCAL_POSITION_NED":
            heights.append(-m.z)
        return False

    t0 = time.monotonic()
    seen = attitudes(conn, sticks, 1.5)
    pump(conn, sticks, keep, 0.5)
    held = [r for t, r, _ in seen if t >= t0 + 0.8]
    assert len(held) >= 5, f"{len(held)} ATTITUDE samples"
    # The stick's angle after PX4's deadzone and expo: (0.4 d + 0.6 d^3) of 30 deg.
    d = (0.5 - 0.1) / 0.9
    want = 30.0 * (0.4 * d + 0.6 * d ** 3)
    roll_err = max(abs(r - want) for r in held)
    drift = max(abs(h - 2.5) for h in heights)
    print(f"ALTCTL, half right roll stick: roll within {roll_err:.3f} deg of {want:.2f}, height "
          f"within {drift:.3f} m of 2.5 m")
    assert roll_err <= 1.5, f"roll off by {roll_err:.2f} deg"
    assert drift <= 0.3, f"height drifted {drift:.2f} m"

    centred_sticks_level_it(conn, sticks, "ALTCTL")


ACRO = (5, 0)


def test_acro_sticks_are_rates_and_centred_sticks_hold_the_attitude(sitl):
    """ACRO (PX4 5/0): full right roll for about 0.2 s at 100 deg/s rolls the vehicle right by
    about 20 deg; centred sticks then hold that roll (rates, not angles)."""
    sticks = [(0, 0, 500, 0)]
    conn = airborne_in(sitl, ACRO, "ACRO", sticks)
    pump(conn, sticks, lambda m: False, 0.5)
    sticks[0] = (0, 1000, 500, 0)
    pump(conn, sticks, lambda m: False, 0.2)
    sticks[0] = (0, 0, 500, 0)
    t0 = time.monotonic()
    seen = attitudes(conn, sticks, 1.5)
    held = [r for t, r, _ in seen if t >= t0 + 0.5]
    assert len(held) >= 5, f"{len(held)} ATTITUDE samples"
    spread = max(held) - min(held)
    print(f"ACRO, full right roll for 0.2 s then centred: roll {min(held):.2f}..{max(held):.2f} "
          f"deg held")
    assert 8.0 <= min(held) and max(held) <= 30.5, f"roll {min(held):.1f}..{max(held):.1f}"
    assert spread <= 1.5, f"roll not held: spread {spread:.2f} deg"
