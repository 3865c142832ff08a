"""MAVSDK against a real `sim-bridge sitl` over UDP (API link).

- test_mavsdk_native_offboard_flow: the native `mavsdk` 4.x package (ctypes binding, no
  mavsdk_server) in-process through `mavsdk.asyncio`: connect, health (global position +
  home), arm, takeoff, offboard start with an initial setpoint, a few NED positions with yaw,
  offboard stop (Hold must be accepted), land, auto-disarm; checks position_velocity_ned,
  attitude_euler yaw, flight_mode and in_air along the way.
- test_example_mavsdk_offboard[native|grpc]: tools/examples/mavsdk_offboard.py as a
  subprocess with each API (gRPC: `mavsdk-grpc`, skipped when not installed).
"""

import asyncio
import importlib.util
import math
import subprocess
import sys

import pytest

from conftest import EXAMPLES

mavsdk = pytest.importorskip("mavsdk")
if int(mavsdk.__version__.split(".")[0]) < 4:
    pytest.skip("these tests want the native mavsdk >= 4 package", allow_module_level=True)

from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402
from mavsdk.plugins.offboard import PositionNedYaw  # noqa: E402

from mavsdk_wait import connect, first  # noqa: E402


def yaw_error_deg(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


async def native_flow(url):
    sdk, system = await connect(url)
    try:
        assert await system.has_autopilot()
        action, offboard, telemetry = ActionAsync(system), OffboardAsync(system), \
            TelemetryAsync(system)

        health = await first(telemetry.subscribe_health,
                             lambda h: h.is_global_position_ok and h.is_home_position_ok,
                             20.0, "health")
        assert health.is_local_position_ok and health.is_armable, vars(health)
        mode = await first(telemetry.subscribe_flight_mode, lambda m: True, 5.0, "flight mode")
        assert mode == FlightMode.HOLD, mode
        assert not await first(telemetry.subscribe_in_air, lambda a: True, 5.0, "in_air")

        await action.arm()
        await first(telemetry.subscribe_armed, lambda a: a, 5.0, "armed")
        assert await action.get_takeoff_altitude() == pytest.approx(2.5)
        await action.takeoff()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.TAKEOFF, 5.0,
                    "TAKEOFF mode")
        await first(telemetry.subscribe_in_air, lambda a: a, 20.0, "in_air after takeoff")
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 30.0,
                    "HOLD after takeoff")
        pv = await first(telemetry.subscribe_position_velocity_ned,
                         lambda pv: abs(pv.position.down_m + 2.5) < 0.1
                         and abs(pv.velocity.down_m_s) < 0.1, 20.0, "hover at 2.5 m")
        start = pv.position

        await offboard.set_position_ned(
            PositionNedYaw(start.north_m, start.east_m, start.down_m, 0.0))
        await offboard.start()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.OFFBOARD, 5.0,
                    "OFFBOARD")
        assert await offboard.is_active()

        for n, e, d, yaw in [(1.5, 0.0, -3.0, 30.0), (1.5, -1.5, -3.5, 120.0),
                             (0.0, 0.0, -3.0, -60.0)]:
            target = (start.north_m + n, start.east_m + e, d)
            await offboard.set_position_ned(PositionNedYaw(*target, yaw))
            pv = await first(
                telemetry.subscribe_position_velocity_ned,
                lambda pv: math.dist((pv.position.north_m, pv.position.east_m,
                                      pv.position.down_m), target) < 0.1
                and math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s,
                               pv.velocity.down_m_s) < 0.1,
                30.0, f"position {target}")
            att = await first(telemetry.subscribe_attitude_euler,
                              lambda a: yaw_error_deg(a.yaw_deg, yaw) < 2.0, 10.0,
                              f"yaw {yaw} deg")
            assert abs(att.roll_deg) < 10 and abs(att.pitch_deg) < 10, vars(att)
            assert await telemetry.in_air()
            assert await offboard.is_active(), "MAVSDK stopped its offboard stream"

        await offboard.stop()  # DO_SET_MODE Hold: raises OffboardError unless ACCEPTED
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 5.0,
                    "HOLD after offboard stop")
        assert not await offboard.is_active()

        await action.land()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.LAND, 5.0,
                    "LAND")
        await first(telemetry.subscribe_in_air, lambda a: not a, 60.0, "landed")
        await first(telemetry.subscribe_armed, lambda a: not a, 20.0, "auto-disarm")
        pv = await first(telemetry.subscribe_position_velocity_ned, lambda pv: True, 5.0,
                         "position")
        assert abs(pv.position.down_m) < 0.3, vars(pv.position)
    finally:
        sdk.destroy()


def test_mavsdk_native_offboard_flow(sitl):
    asyncio.run(asyncio.wait_for(native_flow(sitl.api_mavsdk_url), 180.0))


def grpc_available():
    if importlib.util.find_spec("mavsdk_grpc") is None:
        return False
    return True


@pytest.mark.parametrize("api", ["native", "grpc"])
def test_example_mavsdk_offboard(sitl_factory, api):
    if api == "grpc" and not grpc_available():
        pytest.skip("mavsdk-grpc not installed")
    sitl = sitl_factory(speed=2)
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / "mavsdk_offboard.py"), "--url", sitl.api_mavsdk_url,
         "--api", api], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        timeout=240)
    print(proc.stdout[-4000:])
    assert proc.returncode == 0, proc.stdout[-4000:]
    assert "landed and disarmed: OK" in proc.stdout
