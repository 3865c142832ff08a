"""pymavlink against a real `sim-bridge sitl` over UDP (API link, PX4 SITL conventions):
the offboard flow with "OFFBOARD refused without a setpoint stream" and the setpoint-loss
failsafe (COM_OF_LOSS_T), and the built-in trajectory command (MAV_CMD_SMH_FLY_TRAJECTORY,
progress in SMH_CONTROLLER decoded with the generated dialect), aborted by a mode change.

Every wait has a deadline. The offboard flow runs in real time (speed 1, or $SMH_SITL_SPEED),
the trajectory test at 4x.
"""

import math
import time

from conftest import (HOLD, LAND, MISSION, MAV_CMD_SMH_FLY_TRAJECTORY, MAV_RESULT_ACCEPTED,
                      OFFBOARD, Streamer, arm, command_long, command_ok, is_armed, mode_of,
                      recv_until, set_mode, takeoff, wait_armed, wait_heartbeat, wait_mode,
                      wait_position)

NAN = float("nan")


def near(msg, target, tol):
    return math.dist((msg.x, msg.y, msg.z), target) < tol


def still(msg, tol=0.05):
    return math.hypot(msg.vx, msg.vy, msg.vz) < tol


def land_and_disarm(conn, timeout=60.0):
    command_ok(conn, 21, (NAN,) * 7)
    assert wait_mode(conn, LAND, 3.0) is not None, "LAND accepted but not shown in HEARTBEAT"
    hb = wait_armed(conn, False, timeout)
    assert hb is not None, f"no auto-disarm within {timeout} s after LAND"
    pos = recv_until(conn, "LOCAL_POSITION_NED", 2.0)
    assert pos is not None and abs(pos.z) < 0.3, f"disarmed away from the ground: {pos}"
    return hb


def test_offboard_flow_and_setpoint_loss(sitl):
    conn = sitl.connect()
    hb = wait_heartbeat(conn, 10.0)
    assert hb is not None, "no HEARTBEAT from the vehicle"
    assert hb.autopilot == 12 and hb.type == 4
    assert mode_of(hb) == HOLD and not is_armed(hb)

    arm(conn)
    takeoff(conn, 2.5)

    # OFFBOARD without a setpoint stream: refused, mode unchanged.
    ack = set_mode(conn, OFFBOARD)
    assert ack is not None, "no ACK for DO_SET_MODE OFFBOARD"
    assert ack.result != MAV_RESULT_ACCEPTED, f"OFFBOARD accepted without setpoints: {ack}"
    hb = wait_heartbeat(conn, 3.0)
    assert mode_of(hb) == HOLD, f"mode changed after a refused OFFBOARD: {hb}"

    # Stream at 20 Hz, then OFFBOARD is accepted.
    target = (1.0, -0.5, -3.0)
    setpoint = [(target, dict(yaw=0.3))]
    streamer = Streamer(conn, 0.05)
    got = streamer.run(lambda: setpoint[0], lambda m: False, 0.3)
    assert got is None
    conn.mav.command_long_send(1, 1, 176, 0, 1, OFFBOARD[0], OFFBOARD[1], 0, 0, 0, 0)
    ack = streamer.run(lambda: setpoint[0],
                       lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176, 2.0)
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"OFFBOARD: {ack}"
    hb = streamer.run(lambda: setpoint[0],
                      lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 3.0)
    assert hb is not None and mode_of(hb) == OFFBOARD, f"OFFBOARD not in HEARTBEAT: {hb}"

    # Fly to the point.
    pos = streamer.run(
        lambda: setpoint[0],
        lambda m: m.get_type() == "LOCAL_POSITION_NED" and near(m, target, 0.1) and still(m),
        30.0)
    assert pos is not None, f"did not reach {target} within 0.1 m: {conn.messages.get('LOCAL_POSITION_NED')}"
    att = recv_until(conn, "ATTITUDE", 1.0)
    assert att is not None and abs(att.yaw - 0.3) < 0.05, f"yaw not 0.3 rad: {att}"
    # The active reference (the shaped way to the setpoint) is echoed in
    # POSITION_TARGET_LOCAL_NED and ends at the setpoint.
    echo = streamer.run(lambda: setpoint[0],
                        lambda m: m.get_type() == "POSITION_TARGET_LOCAL_NED"
                        and near(m, target, 0.01), 10.0)
    assert echo is not None, f"target echo: {conn.messages.get('POSITION_TARGET_LOCAL_NED')}"
    pos = conn.messages["LOCAL_POSITION_NED"]

    # Stop the stream: within COM_OF_LOSS_T (1 s) the vehicle leaves OFFBOARD for HOLD.
    last_sent = streamer.next_send - streamer.period
    z_before = pos.z
    hb = wait_heartbeat(conn, 5.0, lambda m: mode_of(m) != OFFBOARD)
    delay = time.monotonic() - last_sent
    assert hb is not None, "still OFFBOARD 5 s after the last setpoint"
    print(f"offboard loss: left OFFBOARD {delay:.3f} s after the last setpoint -> "
          f"mode {mode_of(hb)}, system_status {hb.system_status}")
    assert mode_of(hb) == HOLD, f"loss action not HOLD: {hb}"
    assert is_armed(hb), "disarmed by the setpoint-loss failsafe"
    assert 0.9 <= delay <= 1.6, f"offboard loss after {delay:.3f} s (COM_OF_LOSS_T = 1.0 s)"

    # Altitude kept for 3 s (vehicle time) after the failsafe, no NaN.
    first = recv_until(conn, "LOCAL_POSITION_NED", 1.0)
    assert first is not None
    t_end = first.time_boot_ms + 3000
    while True:
        m = recv_until(conn, "LOCAL_POSITION_NED", 2.0)
        assert m is not None, "LOCAL_POSITION_NED stopped after the failsafe"
        assert all(math.isfinite(v) for v in (m.x, m.y, m.z, m.vx, m.vy, m.vz)), str(m)
        assert abs(m.z - z_before) < 0.5, f"altitude not kept after the failsafe: {m}"
        if m.time_boot_ms >= t_end:
            break
    hb = wait_heartbeat(conn, 3.0)
    assert mode_of(hb) == HOLD and is_armed(hb), f"after the failsafe: {hb}"

    # No automatic return to OFFBOARD when setpoints resume.
    hb = streamer.run(lambda: setpoint[0],
                      lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 3.0)
    assert hb is not None and mode_of(hb) == HOLD, f"went back to OFFBOARD by itself: {hb}"

    land_and_disarm(conn)


def controller_messages(conn, timeout, stop):
    """SMH_CONTROLLER messages until stop(msg) (inclusive) or the deadline."""
    out = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = recv_until(conn, "SMH_CONTROLLER", deadline - time.monotonic())
        if m is None:
            break
        out.append(m)
        if stop(m):
            break
    return out


def test_builtin_trajectory_rest_to_rest_and_abort(sitl_factory, smh_dialect):
    """Vehicle-time checks only, so it runs at 4x real time."""
    assert smh_dialect.MAV_CMD_SMH_FLY_TRAJECTORY == MAV_CMD_SMH_FLY_TRAJECTORY
    rest_to_rest = smh_dialect.SMH_TRAJECTORY_REST_TO_REST
    sitl = sitl_factory(speed=4)
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None
    arm(conn)
    start = takeoff(conn, 2.5)

    # Rest-to-rest to (2, 1, -3.5) NED in 4 s, yaw 0.5 rad.
    target = (start.x + 2.0, start.y + 1.0, -3.5)
    ack = command_long(conn, MAV_CMD_SMH_FLY_TRAJECTORY,
                       (rest_to_rest, 4.0, NAN, 0.5, *target))
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"trajectory: {ack}"
    hb = wait_mode(conn, MISSION, 3.0)
    assert hb is not None, "built-in trajectory not shown as AUTO.MISSION"
    msgs = controller_messages(conn, 15.0, lambda m: m.traj_id != rest_to_rest)
    flying = [m for m in msgs if m.traj_id == rest_to_rest]
    assert len(flying) >= 10, f"too few SMH_CONTROLLER during the trajectory: {msgs[:3]}"
    progress = [m.traj_progress for m in flying]
    assert all(0.0 <= p <= 1.0 for p in progress), progress
    assert all(b >= a for a, b in zip(progress, progress[1:])), f"progress not monotonic: {progress}"
    assert progress[0] < 0.2 and progress[-1] > 0.9, progress
    duration_ms = flying[-1].time_boot_ms - flying[0].time_boot_ms
    assert 3000 <= duration_ms <= 4500, f"trajectory took {duration_ms} ms of vehicle time"
    assert msgs[-1].traj_id == smh_dialect.SMH_TRAJECTORY_NONE, f"after the end: {msgs[-1]}"
    hb = wait_mode(conn, HOLD, 3.0)
    assert hb is not None, "not HOLD after the trajectory"
    pos = wait_position(conn, lambda m: still(m, 0.05), 10.0)
    assert pos is not None and near(pos, target, 0.1), f"end point {target}: {pos}"
    att = recv_until(conn, "ATTITUDE", 1.0)
    assert abs(att.yaw - 0.5) < 0.05, f"end yaw: {att}"

    # A long one, aborted by a mode change to HOLD at ~20 % progress.
    far = (start.x - 3.0, start.y - 2.0, -3.5)
    ack = command_long(conn, MAV_CMD_SMH_FLY_TRAJECTORY, (rest_to_rest, 20.0, NAN, NAN, *far))
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"trajectory: {ack}"
    msgs = controller_messages(conn, 15.0, lambda m: m.traj_progress > 0.2)
    assert msgs and msgs[-1].traj_progress > 0.2, "no progress of the long trajectory"
    ack = set_mode(conn, HOLD)
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"HOLD: {ack}"
    assert wait_mode(conn, HOLD, 2.0) is not None
    m = recv_until(conn, "SMH_CONTROLLER", 2.0, lambda m: m.traj_id == 0)
    assert m is not None, "SMH_CONTROLLER still reports the trajectory after the abort"
    pos = wait_position(conn, lambda m: still(m, 0.05), 15.0)
    assert pos is not None, "did not come to rest after the abort"
    assert math.dist((pos.x, pos.y, pos.z), far) > 2.0, f"flew on to the target: {pos}"
    hb = wait_heartbeat(conn, 2.0)
    assert mode_of(hb) == HOLD and is_armed(hb)

    # Refusals: unknown trajectory id, bad duration, NaN target.
    for params in [(3, 4.0, NAN, NAN, *target), (rest_to_rest, -1.0, NAN, NAN, *target),
                   (rest_to_rest, 4.0, NAN, NAN, NAN, 1.0, -3.0)]:
        ack = command_long(conn, MAV_CMD_SMH_FLY_TRAJECTORY, params)
        assert ack is not None and ack.result != MAV_RESULT_ACCEPTED, f"{params}: {ack}"
    hb = wait_heartbeat(conn, 2.0)
    assert mode_of(hb) == HOLD

    land_and_disarm(conn)
