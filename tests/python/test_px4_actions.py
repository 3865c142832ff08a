"""PX4 users' action scripts through MAVSDK (native mavsdk 4.x) against a real `sim-bridge
sitl`, checked by what the vehicle does, not only by the ACK:

- test_goto_speed_fence_kill: a geofence (a 60 m square and a 20 m circle, inclusion) is
  uploaded; `action.goto_location()` flies to a point 15 m north, 8 m west,
  6 m above home with a heading of 90 deg and ends there (within 2 m, asked altitude,
  heading); a second go-to slowed by `action.set_current_speed(1.0)` on the way flies at
  1 m/s; a go-to outside the fence is refused (ActionError) and nothing moves;
  `action.kill()` in the air disarms at once and the vehicle falls.
- test_gps_info_imu_rate_and_quaternion: `telemetry.gps_info()` yields (GPS_RAW_INT always,
  fix type NO_GPS on motion capture), `set_rate_imu(200)` then `imu()` reads -g down at rest,
  `set_rate_attitude_quaternion` then a unit quaternion.
- test_attitude_offboard_holds_the_roll: `offboard.set_attitude()` then `offboard.start()`
  (SET_ATTITUDE_TARGET into the attitude loop alone): a 10 deg roll is held within 1 deg,
  pitch within 1 deg of level; `set_attitude_rate` at -10 deg/s for 1 s brings the roll back
  to level (within 2 deg); `offboard.stop()` brakes to rest in HOLD.
- test_velocity_body_moves_along_the_nose: facing east, `offboard.set_velocity_body(1, 0, 0)`
  moves the vehicle east.
- test_offboard_acceleration_ned: `offboard.set_acceleration_ned(1, 0, 0)` alone (flown on
  the measured state, the acceleration as feedforward) speeds the vehicle north past 1.5 m/s
  with the height held within 0.3 m; the opposite acceleration brakes it, a zero velocity
  setpoint stops it.
- test_posctl_with_sticks: MAVSDK-Python's manual_control flow (`set_manual_control_input`,
  `start_position_control`): centred sticks hold within 0.3 m, full pitch flies forward,
  throttle up climbs, and when the sticks stop NAV_RCL_ACT returns; the swash-mass travel of the
  flight is printed from the tlog.
- test_follow_me: MAVSDK-Python's follow_me flow (set_config, start, set_target_location at
  1 Hz): a target walking north at 1 m/s is followed within 2 m of the station 8 m behind and
  8 m up.
- test_do_orbit: `action.do_orbit()` 10 m clockwise at 2 m/s facing the centre: within 1.5 m
  of the circle, at least 270 deg swept in 30 s, mean speed 2 m/s.

MAVSDK 4.1's native geofence plugin refuses a radius-0 "placeholder" circle itself
(INVALID_ARGUMENT, nothing on the wire: seen in the tlog), so the vehicle's acceptance of one
is tested at the node (firmware/tests/mission.rs).

The SITL runs at $SMH_MISSION_SPEED (default 10) times real time.
"""

import asyncio
import math
import time

import pytest

from test_mission_mavsdk import (HOME_ALT, SPEED, Recorder, connect, first, latlon,  # noqa: F401
                                 mavsdk_log, ned)

from mavsdk.plugins.action import ActionError, OrbitYawBehavior  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.follow_me import FollowMeAsync  # noqa: E402
from mavsdk.asyncio.plugins.geofence import GeofenceAsync  # noqa: E402
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402
from mavsdk.plugins.follow_me import Config as FollowConfig, TargetLocation  # noqa: E402
from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon  # noqa: E402
from mavsdk.plugins.offboard import (AccelerationNed, Attitude, AttitudeRate,  # noqa: E402
                                     PositionNedYaw, VelocityBodyYawspeed, VelocityNedYaw)

FENCE_HALF_M = 30.0


def fly(sitl_factory, flow, log, timeout):
    """Runs `flow(sitl, log)` against a SITL at SPEED, within `timeout` wall seconds."""
    sitl = sitl_factory(speed=SPEED)
    asyncio.run(asyncio.wait_for(flow(sitl, log), timeout))
    return sitl


async def settle(telemetry, log, what, timeout=30.0):
    """The first position/velocity sample at rest (|v| < 0.05 m/s)."""
    return await first(telemetry.subscribe_position_velocity_ned,
                       lambda pv: math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s,
                                             pv.velocity.down_m_s) < 0.05, timeout, what, log)


async def take_off(action, telemetry, log):
    """Health (global position and home), a Recorder, arm, take off, HOLD at the takeoff
    altitude; returns the Recorder."""
    await first(telemetry.subscribe_health,
                lambda h_: h_.is_global_position_ok and h_.is_home_position_ok, 20.0,
                "health: global position and home", log)
    rec = Recorder(telemetry)
    await action.arm()
    await action.takeoff()
    await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 30.0,
                "HOLD after takeoff", log)
    return rec


async def goto_flow(sitl, log):
    sdk, system = await connect(sitl.api_mavsdk_url)
    rec = None
    try:
        action, geofence, telemetry = ActionAsync(system), GeofenceAsync(system), \
            TelemetryAsync(system)
        h = FENCE_HALF_M
        corners = [latlon(h, -h), latlon(h, h), latlon(-h, h), latlon(-h, -h)]
        polygon = Polygon([Point(lat, lon) for lat, lon in corners], FenceType.INCLUSION)
        circle = Circle(Point(*latlon(0.0, 0.0)), 20.0, FenceType.INCLUSION)
        await geofence.upload_geofence(GeofenceData([polygon], [circle]))

        rec = await take_off(action, telemetry, log)
        await settle(telemetry, log, "hover after takeoff")

        # 1. goto_location: 15 m north, 8 m west, 6 m above home, heading 90 deg (east).
        lat, lon = latlon(15.0, -8.0)
        await action.goto_location(lat, lon, HOME_ALT + 6.0, 90.0)
        t_goto = time.monotonic()
        await first(telemetry.subscribe_position_velocity_ned,
                    lambda pv: math.hypot(pv.position.north_m - 15.0,
                                          pv.position.east_m + 8.0) < 2.0
                    and abs(pv.position.down_m + 6.0) < 0.5, 60.0, "at the go-to point", log)
        pv = await settle(telemetry, log, "at rest at the go-to point")
        p = pv.position
        miss = math.dist((p.north_m, p.east_m, p.down_m), (15.0, -8.0, -6.0))
        heading = (await first(telemetry.subscribe_heading, lambda _h: True, 5.0,
                               "heading", log)).heading_deg
        print(f"goto_location: ended at N {p.north_m:.3f} E {p.east_m:.3f} D {p.down_m:.3f}"
              f" ({miss:.3f} m from the point), heading {heading:.2f} deg")
        assert miss < 2.0, f"ended {miss:.2f} m from the go-to point"
        assert abs(p.down_m + 6.0) < 0.3, f"altitude {-p.down_m:.2f} m, asked 6 m"
        assert abs(heading - 90.0) < 3.0, f"heading {heading:.1f} deg, asked 90"
        assert await telemetry.flight_mode() == FlightMode.HOLD
        top = max(s for t, _, _, _, s in rec.ned if t >= t_goto)
        assert top > 1.8, f"the go-to never flew faster than {top:.2f} m/s"

        # 2. A go-to back to home, slowed to 1 m/s once under way.
        lat, lon = latlon(-10.0, -8.0)
        await action.goto_location(lat, lon, HOME_ALT + 6.0, float("nan"))
        await first(telemetry.subscribe_position_velocity_ned,
                    lambda pv: pv.position.north_m < 10.0, 30.0, "under way south", log)
        await action.set_current_speed(1.0)
        t_slow = time.monotonic()
        await first(telemetry.subscribe_position_velocity_ned,
                    lambda pv: pv.position.north_m < -2.0, 60.0, "past home going south", log)
        # The measured speed (the estimator's) wobbles about 10 % around the reference's; the
        # mean over the leg from 3 s after the change is what the cap sets.
        leg = [(t, n, s) for t, n, _, _, s in rec.ned if t >= t_slow + 3.0 / SPEED]
        (t0, n0, _), (t1, n1, _) = leg[0], leg[-1]
        mean = (n0 - n1) / ((t1 - t0) * SPEED)
        top = max(s for _, _, s in leg)
        print(f"set_current_speed(1.0): mean {mean:.3f} m/s over {n0 - n1:.1f} m, "
              f"measured max {top:.3f} m/s")
        assert abs(mean - 1.0) < 0.1, f"after set_current_speed(1.0): mean {mean:.2f} m/s"
        assert top < 1.3, f"after set_current_speed(1.0): measured {top:.2f} m/s"
        await settle(telemetry, log, "at rest after the slow go-to")

        # 3. Outside the fence: refused, nothing moves.
        before = (await first(telemetry.subscribe_position_velocity_ned, lambda _pv: True, 5.0,
                              "position", log)).position
        lat, lon = latlon(45.0, 0.0)
        with pytest.raises(ActionError):
            await action.goto_location(lat, lon, HOME_ALT + 6.0, float("nan"))
        await asyncio.sleep(2.0 / SPEED)
        after = (await first(telemetry.subscribe_position_velocity_ned, lambda _pv: True, 5.0,
                             "position", log)).position
        moved = math.dist((before.north_m, before.east_m), (after.north_m, after.east_m))
        assert moved < 0.3, f"moved {moved:.2f} m after a refused go-to"
        assert any("geofence" in t for t in rec.text_list()), rec.text_list()

        # 4. Kill in the air: disarmed at once, and it falls.
        await action.kill()
        t_kill = time.monotonic()
        await first(telemetry.subscribe_armed, lambda a: not a, 2.0, "disarmed by kill", log)
        print(f"kill: disarmed {time.monotonic() - t_kill:.3f} s (wall) after the ACK")
        await first(telemetry.subscribe_position_velocity_ned,
                    lambda pv: pv.velocity.down_m_s > 1.0, 10.0, "falling after kill", log)
    finally:
        if rec is not None:
            await rec.close()
        del sdk


def test_goto_speed_fence_kill(sitl_factory, mavsdk_log):
    fly(sitl_factory, goto_flow, mavsdk_log, 180.0)


async def telemetry_flow(sitl, log):
    sdk, system = await connect(sitl.api_mavsdk_url)
    try:
        telemetry = TelemetryAsync(system)
        # GPS_RAW_INT always (the default SITL flies on motion capture: no GNSS, fix type 0).
        info = await first(telemetry.subscribe_gps_info, lambda _g: True, 10.0, "gps_info", log)
        print(f"gps_info: {info.fix_type.name}, {info.num_satellites} satellites")
        assert info.fix_type.name == "NO_GPS", info
        # HIGHRES_IMU on request: at rest the accelerometer reads -g along FRD down.
        await telemetry.set_rate_imu(200.0)
        imu = await first(telemetry.subscribe_imu, lambda _i: True, 10.0, "imu", log)
        down = imu.acceleration_frd.down_m_s2
        print(f"imu: down {down:.3f} m/s^2, gyro z {imu.angular_velocity_frd.down_rad_s:.4f}")
        assert abs(down + 9.81) < 0.3, f"accelerometer down {down}"
        # ATTITUDE_QUATERNION on request (MAVSDK's attitude_quaternion).
        await telemetry.set_rate_attitude_quaternion(10.0)
        q = await first(telemetry.subscribe_attitude_quaternion, lambda _q: True, 10.0,
                        "attitude_quaternion", log)
        assert abs(math.sqrt(q.w**2 + q.x**2 + q.y**2 + q.z**2) - 1.0) < 1e-4, q
    finally:
        del sdk


def test_gps_info_imu_rate_and_quaternion(sitl_factory, mavsdk_log):
    fly(sitl_factory, telemetry_flow, mavsdk_log, 60.0)


async def orbit_flow(sitl, log):
    sdk, system = await connect(sitl.api_mavsdk_url)
    rec = None
    try:
        action, telemetry = ActionAsync(system), TelemetryAsync(system)
        rec = await take_off(action, telemetry, log)
        await settle(telemetry, log, "hover after takeoff")
        # 10 m clockwise at 2 m/s round a centre 12 m north, 5 m above home, facing the centre.
        lat, lon = latlon(12.0, 0.0)
        await action.do_orbit(10.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                              lat, lon, HOME_ALT + 5.0)
        t0 = time.monotonic()
        await first(telemetry.subscribe_position_velocity_ned,
                    lambda pv: abs(math.hypot(pv.position.north_m - 12.0, pv.position.east_m)
                                   - 10.0) < 0.5 and abs(pv.position.down_m + 5.0) < 0.5,
                    60.0, "on the circle", log)
        t_on = time.monotonic()
        await asyncio.sleep(30.0 / SPEED)
        track = [(n, e, d) for t, n, e, d, _ in rec.ned if t >= t_on]
        off = max(abs(math.hypot(n - 12.0, e) - 10.0) for n, e, _ in track)
        swept = 0.0
        for (n0, e0, _), (n1, e1, _) in zip(track, track[1:]):
            da = math.atan2(e1, n1 - 12.0) - math.atan2(e0, n0 - 12.0)
            swept += (da + math.pi) % (2 * math.pi) - math.pi
        speeds = [s for t, _, _, _, s in rec.ned if t >= t_on + 5.0 / SPEED]
        mean_speed = sum(speeds) / len(speeds)
        print(f"do_orbit: {len(track)} samples over 30 s on the circle (reached after "
              f"{(t_on - t0) * SPEED:.1f} s), max {off:.3f} m off the circle, swept "
              f"{math.degrees(swept):.1f} deg (clockwise positive), mean speed "
              f"{mean_speed:.3f} m/s")
        assert off < 1.5, f"{off:.2f} m off the circle"
        assert math.degrees(swept) > 270.0, f"swept {math.degrees(swept):.0f} deg clockwise"
        assert abs(mean_speed - 2.0) < 0.2, f"mean speed {mean_speed:.2f}"
    finally:
        if rec is not None:
            await rec.close()
        del sdk


def test_do_orbit(sitl_factory, mavsdk_log):
    fly(sitl_factory, orbit_flow, mavsdk_log, 120.0)


async def body_velocity_flow(sitl, log):
    sdk, system = await connect(sitl.api_mavsdk_url)
    rec = None
    try:
        action, offboard, telemetry = ActionAsync(system), OffboardAsync(system), \
            TelemetryAsync(system)
        rec = await take_off(action, telemetry, log)
        # Nose east, then 1 m/s forward in the body frame (MAV_FRAME_BODY_NED).
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.5, 90.0))
        await offboard.start()
        await first(telemetry.subscribe_heading, lambda h: abs(h.heading_deg - 90.0) < 1.0,
                    30.0, "heading east", log)
        await settle(telemetry, log, "at rest facing east")
        p0 = (await first(telemetry.subscribe_position_velocity_ned, lambda _pv: True, 5.0,
                          "position", log)).position
        await offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(4.0 / SPEED)
        p1 = (await first(telemetry.subscribe_position_velocity_ned, lambda _pv: True, 5.0,
                          "position", log)).position
        north, east = p1.north_m - p0.north_m, p1.east_m - p0.east_m
        print(f"set_velocity_body(1, 0, 0) facing east: moved N {north:.3f} E {east:.3f} m")
        assert east > 2.0, f"moved only {east:.2f} m east along the nose"
        assert abs(north) < 0.2 * east, f"moved {north:.2f} m north, across the nose"
    finally:
        if rec is not None:
            await rec.close()
        del sdk


def test_velocity_body_moves_along_the_nose(sitl_factory, mavsdk_log):
    fly(sitl_factory, body_velocity_flow, mavsdk_log, 120.0)


async def acceleration_flow(sitl, log):
    sdk, system = await connect(sitl.api_mavsdk_url)
    rec = None
    try:
        action, offboard, telemetry = ActionAsync(system), OffboardAsync(system), \
            TelemetryAsync(system)
        rec = await take_off(action, telemetry, log)
        p0 = (await settle(telemetry, log, "at rest after takeoff")).position
        # 1 m/s^2 north, nothing else given (MAVSDK ignores position, velocity and yaw).
        await offboard.set_acceleration_ned(AccelerationNed(1.0, 0.0, 0.0))
        await offboard.start()
        pv = await first(telemetry.subscribe_position_velocity_ned,
                         lambda pv: pv.velocity.north_m_s > 1.5, 20.0, "1.5 m/s north", log)
        v, p = pv.velocity, pv.position
        d = p.north_m - p0.north_m
        print(f"set_acceleration_ned(1, 0, 0): {v.north_m_s:.2f} m/s north after {d:.2f} m "
              f"(v^2/2d = {v.north_m_s ** 2 / (2 * d):.3f} m/s^2), east {v.east_m_s:+.3f} "
              f"m/s, down {v.down_m_s:+.3f} m/s, height change {p0.down_m - p.down_m:+.3f} m")
        assert abs(v.east_m_s) < 0.2 and abs(v.down_m_s) < 0.2, vars(v)
        assert abs(p.down_m - p0.down_m) < 0.3, "height not held by the thrust feedforward"
        # Braking: the opposite acceleration, then a velocity setpoint of zero.
        await offboard.set_acceleration_ned(AccelerationNed(-1.0, 0.0, 0.0))
        await first(telemetry.subscribe_position_velocity_ned,
                    lambda pv: pv.velocity.north_m_s < 0.3, 20.0, "braked", log)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await settle(telemetry, log, "at rest after braking")
        await offboard.stop()
    finally:
        if rec is not None:
            await rec.close()
        del sdk


def test_offboard_acceleration_ned(sitl_factory, mavsdk_log):
    fly(sitl_factory, acceleration_flow, mavsdk_log, 120.0)


async def attitude_flow(sitl, log):
    sdk, system = await connect(sitl.api_mavsdk_url)
    rec, watch = None, None
    try:
        action, offboard, telemetry = ActionAsync(system), OffboardAsync(system), \
            TelemetryAsync(system)
        rec = await take_off(action, telemetry, log)
        await settle(telemetry, log, "at rest after takeoff")
        # MAVSDK-Python's offboard attitude flow: a setpoint before start, then the demand.
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
        await offboard.start()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.OFFBOARD, 5.0,
                    "OFFBOARD on attitude setpoints", log)
        samples = []

        async def record_attitude():
            async for a in telemetry.subscribe_attitude_euler():
                samples.append((time.monotonic(), a.roll_deg, a.pitch_deg))

        watch = asyncio.ensure_future(record_attitude())
        # 10 deg right roll; the thrust keeps the vertical force of hover (0.5 hovers).
        thrust = 0.5 / math.cos(math.radians(10.0))
        t0 = time.monotonic()
        await offboard.set_attitude(Attitude(10.0, 0.0, 0.0, thrust))
        await asyncio.sleep(2.0 / SPEED)
        held = [(r, p) for t, r, p in samples if t >= t0 + 1.0 / SPEED]
        assert len(held) >= 5, f"{len(held)} ATTITUDE samples in the last second"
        roll_err = max(abs(r - 10.0) for r, _ in held)
        pitch_err = max(abs(p) for _, p in held)
        print(f"set_attitude(roll 10 deg): over the second second roll within {roll_err:.3f} deg"
              f" of 10, pitch within {pitch_err:.3f} deg of 0 ({len(held)} samples)")
        assert roll_err <= 1.0, f"roll off by {roll_err:.2f} deg"
        assert pitch_err <= 1.0, f"pitch off by {pitch_err:.2f} deg"
        # Body rates (set_attitude_rate, type_mask 128): -10 deg/s of roll for 1 s from the
        # 10 deg the vehicle has brings it back to level, then zero rates hold it there.
        await offboard.set_attitude_rate(AttitudeRate(-10.0, 0.0, 0.0, thrust))
        await asyncio.sleep(1.0 / SPEED)
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.5))
        t1 = time.monotonic()
        await asyncio.sleep(1.5 / SPEED)
        level = [r for t, r, _ in samples if t >= t1 + 0.5 / SPEED]
        assert len(level) >= 5, f"{len(level)} ATTITUDE samples"
        worst = max(abs(r) for r in level)
        print(f"set_attitude_rate(roll -10 deg/s for 1 s, then 0): roll within {worst:.3f} deg"
              f" of level ({len(level)} samples)")
        assert worst <= 2.0, f"roll {worst:.2f} deg after the rates brought it back"
        # Back to Hold: the vehicle brakes from where it is and comes to rest.
        await offboard.stop()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 5.0,
                    "HOLD after offboard stop", log)
        await settle(telemetry, log, "at rest in HOLD after the attitude flight")
    finally:
        if watch is not None:
            watch.cancel()
        if rec is not None:
            await rec.close()
        del sdk


def test_attitude_offboard_holds_the_roll(sitl_factory, mavsdk_log):
    fly(sitl_factory, attitude_flow, mavsdk_log, 120.0)


async def sticks_flow(sitl, log):
    sdk, system = await connect(sitl.api_mavsdk_url)
    rec = None
    try:
        action, manual, telemetry = ActionAsync(system), ManualControlAsync(system), \
            TelemetryAsync(system)
        rec = await take_off(action, telemetry, log)
        await settle(telemetry, log, "hover after takeoff")

        async def hold_sticks(x, y, z, r, seconds):
            """MANUAL_CONTROL at 20 Hz of the simulated time for `seconds` simulated."""
            end = time.monotonic() + seconds / SPEED
            while time.monotonic() < end:
                await manual.set_manual_control_input(x, y, z, r)
                await asyncio.sleep(0.05 / SPEED)

        # MAVSDK-Python's manual_control example: input first, then POSCTL.
        await manual.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
        await manual.start_position_control()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.POSCTL, 5.0,
                    "POSCTL", log)
        t0 = time.monotonic()
        await hold_sticks(0.0, 0.0, 0.5, 0.0, 5.0)
        pts = [(n, e, d) for t, n, e, d, _ in rec.ned if t >= t0]
        drift = max(math.dist(p, pts[0]) for p in pts)
        print(f"POSCTL centred sticks: {drift:.3f} m from where they were centred over 5 s")
        assert drift < 0.3, f"centred sticks: drifted {drift:.2f} m"
        # Full pitch forward (the nose north): flies north.
        p0 = rec.ned[-1]
        t_fwd = time.monotonic()
        await hold_sticks(1.0, 0.0, 0.5, 0.0, 4.0)
        p1 = rec.ned[-1]
        top = max(s for t, _, _, _, s in rec.ned if t >= t_fwd)
        print(f"POSCTL full pitch 4 s: N {p1[1] - p0[1]:+.2f} E {p1[2] - p0[2]:+.2f} m, "
              f"top speed {top:.2f} m/s")
        assert p1[1] - p0[1] > 3.0 and abs(p1[2] - p0[2]) < 0.5, (p0, p1)
        # Throttle up: climbs.
        await hold_sticks(0.0, 0.0, 1.0, 0.0, 3.0)
        p2 = rec.ned[-1]
        print(f"POSCTL throttle up 3 s: climbed {p1[3] - p2[3]:.2f} m")
        assert p1[3] - p2[3] > 1.5, (p1, p2)
        # Sticks stop: COM_RC_LOSS_T 0.5 s, NAV_RCL_ACT 2 (return).
        await first(telemetry.subscribe_flight_mode,
                    lambda m: m == FlightMode.RETURN_TO_LAUNCH, 10.0,
                    "RTL after the sticks stopped", log)
        assert any("manual control lost" in t for t in rec.text_list()), rec.text_list()
    finally:
        if rec is not None:
            await rec.close()
        del sdk


def test_posctl_with_sticks(sitl_factory, mavsdk_log):
    sitl = fly(sitl_factory, sticks_flow, mavsdk_log, 120.0)
    # How far the swash masses travelled for those sticks (SMH_ACTUATORS in the tlog).
    sitl.stop()
    from pymavlink import mavutil
    tlog = mavutil.mavlink_connection(str(sitl.log_dir / "sitl.tlog"))
    lx = ly = 0.0
    saturated = 0
    while True:
        m = tlog.recv_match(type="SMH_ACTUATORS")
        if m is None:
            break
        lx, ly = max(lx, abs(m.l_x_cmd)), max(ly, abs(m.l_y_cmd))
        saturated += m.limits != 0
    print(f"swash masses over the stick flight: max |l_x| {lx * 1000:.2f} mm, max |l_y| "
          f"{ly * 1000:.2f} mm, {saturated} SMH_ACTUATORS samples with a limit flag")


async def follow_flow(sitl, log):
    sdk, system = await connect(sitl.api_mavsdk_url)
    rec = None
    try:
        action, follow, telemetry = ActionAsync(system), FollowMeAsync(system), \
            TelemetryAsync(system)
        await first(telemetry.subscribe_health,
                    lambda h_: h_.is_global_position_ok and h_.is_home_position_ok, 20.0,
                    "health: global position and home", log)
        rec = Recorder(telemetry)
        # MAVSDK-Python's follow_me example: the config (FLW_TGT_* parameters), arm, take off,
        # start, then target locations at 1 Hz.
        await follow.set_config(FollowConfig(8.0, 8.0, 0.1, FollowConfig.FollowAltitudeMode(0),
                                             8.0, 180.0))
        await action.arm()
        await action.takeoff()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 30.0,
                    "HOLD after takeoff", log)
        await follow.start()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.FOLLOW_ME, 5.0,
                    "FOLLOW_ME", log)
        t_start = time.monotonic()
        worst, samples = 0.0, 0
        for k in range(40):
            t_sim = (time.monotonic() - t_start) * SPEED
            north = 10.0 + 1.0 * t_sim  # the target walks north at 1 m/s
            if t_sim > 20.0:
                # Where the vehicle is as this fix goes out, against the station of this fix.
                _, n, e, d, _ = rec.ned[-1]
                err = (n - (north - 8.0), e - 5.0, d + 8.0)
                worst = max(worst, math.hypot(*err))
                samples += 1
            lat, lon = latlon(north, 5.0)
            await follow.set_target_location(TargetLocation(lat, lon, HOME_ALT, 1.0, 0.0, 0.0))
            await asyncio.sleep(1.0 / SPEED)
        print(f"follow_me: worst distance from the station (8 m behind, 8 m up) over "
              f"{samples} s: {worst:.3f} m")
        assert samples >= 10 and worst < 2.0, f"{worst:.2f} m from the station"
    finally:
        if rec is not None:
            await rec.close()
        del sdk


def test_follow_me(sitl_factory, mavsdk_log):
    fly(sitl_factory, follow_flow, mavsdk_log, 120.0)
