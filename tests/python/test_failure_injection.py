"""Failure injection as PX4 users rehearse it, against a real `sim-bridge sitl` (real time):
MAV_CMD_INJECT_FAILURE behind SYS_FAILURE_EN, through pymavlink and MAVSDK's Failure plugin,
and `--fault` on the command line. Each test checks the vehicle's response in its own
telemetry and in the recorded flight (sitl.csv: the true state).

- test_pymavlink_position_source_off_lands[vio|gps]: DENIED while SYS_FAILURE_EN = 0; then,
  hovering, motion capture off (mocap sensors) or GPS off (gps sensors) -> the position-loss
  failsafe lands (AUTO.LAND) within the estimator's 5 s dead-reckoning limit (PX4's
  COM_POS_FS_DELAY is 1 s after its own EKF gives up); touchdown, "Landing detected" (the
  IMU's ground contact: no usable estimate), the rotor spools down, disarmed, and the vehicle
  stays on the ground; every message finite. (On the gps profile the height estimate still
  runs away on the ground; before the spool-down the controller climbed off again after it.)
- test_mavsdk_motor_off_terminates_and_falls: MAVSDK refuses to inject while the vehicle's
  SYS_FAILURE_EN reads 0 (DISABLED); set to 1 through MAVSDK's Param plugin, the upper rotor off in the hover: the yaw
  torque is unbalanced, the vehicle spins and tilts past FD_FAIL_R/P (60 deg), the failure
  detector terminates (disarmed), the vehicle falls to the ground; no NaN in the telemetry or
  the recorded truth.
- test_fault_on_the_command_line: `--fault servo:stuck:1@T` as the operator (no
  SYS_FAILURE_EN): the vehicle reports the injection, and while it flies the plant's l_x pair
  stays put while l_y moves.
"""

import asyncio
import csv
import math
import struct
import time

import pytest

from conftest import (HOLD, LAND, arm, command_long, command_ok, non_finite_fields,
                      recv_until, takeoff, wait_heartbeat, wait_mode, wait_param)

TAKEOFF = (4, 2)

INJECT_FAILURE = 420
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2
FAILURE_UNIT_GPS = 4
FAILURE_UNIT_VIO = 6
FAILURE_UNIT_MOTOR = 101
FAILURE_TYPE_OFF = 1


def set_int_param(conn, name, value):
    """PARAM_SET of an INT32 (bytewise in the float, as PX4) and its PARAM_VALUE echo."""
    as_float = struct.unpack("<f", struct.pack("<i", value))[0]
    conn.mav.param_set_send(1, 1, name.encode(), as_float, 6)
    echo = wait_param(conn, name, 3.0)
    assert echo is not None, f"no PARAM_VALUE for {name}"
    got = struct.unpack("<i", struct.pack("<f", echo.param_value))[0]
    assert got == value, f"{name} = {got}, wanted {value}"


def vehicle_record(sitl):
    """The vehicle's STATUSTEXTs and its messages with a NaN/Inf float, from the tlog."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(sitl.log_dir / "sitl.tlog"))
    texts, bad, n = [], [], 0
    while (m := log.recv_match()) is not None:
        if m.get_type() == "BAD_DATA" or m.get_srcSystem() != 1:
            continue
        n += 1
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        if non_finite_fields(m):
            bad.append(str(m))
    assert n > 100, f"{n} vehicle messages in the tlog"
    return texts, bad


def truth_rows(sitl):
    """(t, z, roll, pitch, all-finite) of the recorded flight's true state (paper frame)."""
    rows = []
    with open(sitl.log_dir / "sitl.csv") as f:
        for r in csv.DictReader(f):
            vals = [float(r[k]) for k in ("x", "y", "z", "vx", "vy", "vz", "phi", "theta")]
            rows.append((float(r["t_s"]), float(r["z"]), float(r["phi"]), float(r["theta"]),
                         all(math.isfinite(v) for v in vals)))
    return rows


@pytest.mark.parametrize("unit,sensors", [(FAILURE_UNIT_VIO, "mocap"),
                                          (FAILURE_UNIT_GPS, "gps")], ids=["vio", "gps"])
def test_pymavlink_position_source_off_lands(sitl_factory, unit, sensors):
    sitl = sitl_factory(extra=["--sensors", sensors])
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None
    ack = command_long(conn, INJECT_FAILURE, (unit, FAILURE_TYPE_OFF, 0))
    assert ack is not None and ack.result == MAV_RESULT_DENIED, f"with SYS_FAILURE_EN 0: {ack}"
    set_int_param(conn, "SYS_FAILURE_EN", 1)
    arm(conn)
    # Take-off complete (HOLD) rather than conftest's 10 cm hover check: the gps profile's
    # estimate wanders by more than that.
    command_ok(conn, 22, (float("nan"),) * 7)
    assert wait_mode(conn, TAKEOFF, 3.0) is not None, "no AUTO.TAKEOFF"
    assert wait_mode(conn, HOLD, 40.0) is not None, "take-off did not complete"
    t0 = time.monotonic()
    ack = command_long(conn, INJECT_FAILURE, (unit, FAILURE_TYPE_OFF, 0))
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"{sensors} off: {ack}"
    text = recv_until(conn, "STATUSTEXT", 10.0,
                      lambda m: m.text.startswith("Failsafe: no valid position"))
    assert text is not None, f"no position-loss failsafe within 10 s of {sensors} going off"
    hb = wait_mode(conn, LAND, 3.0)
    assert hb is not None, "not in AUTO.LAND after the position-loss failsafe"
    landing_after = time.monotonic() - t0
    time.sleep(12.0)
    assert sitl.stop() == 0, sitl.stderr()[-2000:]
    rows = truth_rows(sitl)
    assert all(ok for *_, ok in rows), "a non-finite true state"
    hover = max(z for _, z, *_ in rows)
    contact = next((t for t, z, *_ in rows if t > 5.0 and z <= 0.0), None)
    end = rows[-1][0]
    texts, bad = vehicle_record(sitl)
    print(f"{sensors} off: LAND {landing_after:.2f} s after the injection; true height "
          f"{hover:.2f} m at most; touchdown at {contact} s of {end:.1f} s; 'Landing detected' "
          f"{'Landing detected' in texts}, 'Disarmed' {'Disarmed' in texts}")
    assert bad == [], bad[:5]
    assert hover > 2.0 and contact is not None, "did not come down"
    stayed = [z for t, z, *_ in rows if t >= contact]
    assert max(stayed) < 0.05, f"left the ground again after the touchdown: {max(stayed):.2f} m"
    assert "Disarmed" in texts, "not disarmed after the touchdown"


mavsdk = pytest.importorskip("mavsdk")
if int(mavsdk.__version__.split(".")[0]) < 4:
    pytest.skip("these tests want the native mavsdk >= 4 package", allow_module_level=True)

from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.failure import FailureAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402
from mavsdk.plugins.failure import (FailureError, FailureResult, FailureType,  # noqa: E402
                                    FailureUnit)

from mavsdk_wait import connect, first  # noqa: E402


async def motor_off_flow(url):
    sdk, system = await connect(url)
    try:
        action, telemetry = ActionAsync(system), TelemetryAsync(system)
        failure, param = FailureAsync(system), ParamAsync(system)
        await first(telemetry.subscribe_health, lambda h: h.is_armable, 20.0, "armable")
        assert await param.get_param_int("SYS_FAILURE_EN") == 0
        with pytest.raises(FailureError) as refused:
            await failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
        assert refused.value.result == FailureResult.DISABLED, refused.value
        await param.set_param_int("SYS_FAILURE_EN", 1)
        # MAVSDK's Failure plugin reads SYS_FAILURE_EN once, when it is made (its parameter
        # subscription is never called in MAVSDK 4.1; mavsdk_server makes plugins on first
        # use, so there the order of the calls is enough): a new one sees the 1.
        failure = FailureAsync(system)

        await action.arm()
        await action.takeoff()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 30.0,
                    "HOLD after takeoff")
        await first(telemetry.subscribe_position_velocity_ned,
                    lambda pv: abs(pv.position.down_m + 2.5) < 0.15, 20.0, "hover")
        t0 = time.monotonic()
        await failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
        await first(telemetry.subscribe_armed, lambda a: not a, 5.0, "disarm by termination")
        terminated_after = time.monotonic() - t0
        await asyncio.sleep(3.0)
        return terminated_after
    finally:
        del sdk


def test_mavsdk_motor_off_terminates_and_falls(sitl):
    terminated_after = asyncio.run(asyncio.wait_for(motor_off_flow(sitl.api_mavsdk_url), 120))
    assert sitl.stop() == 0, sitl.stderr()[-2000:]
    texts, bad = vehicle_record(sitl)
    assert any(t.startswith("Attitude failure detected") for t in texts), texts
    rows = truth_rows(sitl)
    assert all(ok for *_, ok in rows), "a non-finite true state"
    tilt = max(max(abs(r), abs(p)) for _, _, r, p, _ in rows)
    final_z = rows[-1][1]
    print(f"motor 1 off: terminated {terminated_after:.2f} s after the injection, largest "
          f"true tilt {math.degrees(tilt):.1f} deg, final height {final_z:.3f} m")
    assert final_z < 0.01, f"not on the ground: {final_z}"
    assert math.degrees(tilt) > 60.0
    assert bad == [], bad[:5]


def test_fault_on_the_command_line(sitl_factory):
    sitl = sitl_factory(extra=["--fault", "servo:stuck:1@3"])
    conn = sitl.connect()
    text = recv_until(conn, "STATUSTEXT", 15.0, lambda m: m.text == "Failure injected")
    assert text is not None, "no 'Failure injected' from --fault servo:stuck:1@3"
    arm(conn)
    takeoff(conn, 2.5)
    assert sitl.stop() == 0, sitl.stderr()[-2000:]
    # The plant's swash-pair positions while airborne (the controller's command goes on
    # moving: the failure is after it).
    with open(sitl.log_dir / "sitl.csv") as f:
        rows = [(float(r["z"]), float(r["servo_lx"]), float(r["servo_ly"]), float(r["lx"]))
                for r in csv.DictReader(f)]
    flying = [r for r in rows if r[0] > 0.5]
    assert len(flying) > 100, f"{len(flying)} airborne ticks"
    held = {lx for _, lx, _, _ in flying}
    span = lambda xs: max(xs) - min(xs)  # noqa: E731
    print(f"--fault servo:stuck:1@3: l_x held at {sorted(held)} m over {len(flying)} airborne "
          f"ticks; l_y spanned {span([r[2] for r in flying]) * 1e3:.3f} mm, the l_x command "
          f"{span([r[3] for r in flying]) * 1e3:.3f} mm")
    assert len(held) == 1, "the stuck l_x pair moved"
    assert span([r[2] for r in flying]) > 0.0, "l_y did not move either"
