#!/usr/bin/env python3
"""MAVSDK offboard example for the SMH SITL (`sim-bridge sitl`): connect, wait for health,
arm, take off, send an initial setpoint, start offboard, fly to a few NED positions with yaw,
stop offboard (-> Hold), land and wait for the auto-disarm.

Runs with either MAVSDK Python API:
- `--api native` (default when installed): the `mavsdk` package >= 4, the native ctypes
  binding (no mavsdk_server), used through its asyncio wrapper `mavsdk.asyncio`;
- `--api grpc`: the gRPC API, `mavsdk-grpc` (`import mavsdk_grpc`) or `mavsdk<4`
  (`import mavsdk`), which starts the mavsdk_server binary shipped in its wheel.
Plugin calls are the same in both; only connecting and the telemetry stream names differ
(native: `telemetry.subscribe_x()`, gRPC: `telemetry.x()`), which `Drone` hides.

Usage:  python3 tools/examples/mavsdk_offboard.py [--url udpin://0.0.0.0:14540] [--api native|grpc]
Exit status 0 on success, 1 on any failure (with the reason on stderr).
"""

import argparse
import asyncio
import math
import socket
import sys

DEFAULT_URL = "udpin://0.0.0.0:14540"  # the PX4 SITL API port, where sim-bridge sends

# (north, east, down) [m] relative to the takeoff point, yaw [deg] (NED: clockwise from North)
WAYPOINTS = [
    (0.0, 0.0, -3.0, 0.0),
    (2.0, 0.0, -3.0, 45.0),
    (2.0, 2.0, -4.0, 90.0),
    (0.0, 2.0, -3.0, -90.0),
    (0.0, 0.0, -3.0, 0.0),
]


class Failure(Exception):
    pass


def native_available():
    try:
        import mavsdk
        return int(getattr(mavsdk, "__version__", "0").split(".")[0]) >= 4
    except Exception:
        return False


def grpc_module():
    """mavsdk_grpc (package mavsdk-grpc), or mavsdk < 4 which is the same API."""
    try:
        import mavsdk_grpc
        return mavsdk_grpc
    except ImportError:
        pass
    try:
        import mavsdk
        if int(getattr(mavsdk, "__version__", "4").split(".")[0]) < 4:
            return mavsdk
    except ImportError:
        pass
    return None


def free_tcp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Drone:
    """action / offboard / telemetry plugins of one autopilot, whichever API is used."""

    def __init__(self, api):
        self.api = api
        self._mavsdk = None
        self._grpc_system = None

    async def connect(self, url, timeout):
        if self.api == "native":
            from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
            from mavsdk.asyncio.plugins.action import ActionAsync
            from mavsdk.asyncio.plugins.offboard import OffboardAsync
            from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
            from mavsdk.plugins import offboard as offboard_types
            config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            self._mavsdk = Mavsdk(config)
            await self._mavsdk.add_any_connection(url)
            system = await self._mavsdk.first_autopilot(timeout_s=timeout)
            if system is None:
                raise Failure(f"no autopilot on {url} within {timeout} s")
            self.action = ActionAsync(system)
            self.offboard = OffboardAsync(system)
            self.telemetry = TelemetryAsync(system)
            self.types = offboard_types
        else:
            module = grpc_module()
            if module is None:
                raise Failure("gRPC API not installed (pip install mavsdk-grpc)")
            # Own gRPC port, so that several examples can run at the same time.
            self._grpc_system = module.System(port=free_tcp_port())
            await self._grpc_system.connect(system_address=url)

            async def connected():
                async for state in self._grpc_system.core.connection_state():
                    if state.is_connected:
                        return
            try:
                await asyncio.wait_for(connected(), timeout)
            except asyncio.TimeoutError:
                raise Failure(f"no autopilot on {url} within {timeout} s")
            self.action = self._grpc_system.action
            self.offboard = self._grpc_system.offboard
            self.telemetry = self._grpc_system.telemetry
            self.types = __import__(module.__name__ + ".offboard", fromlist=["offboard"])

    def stream(self, name):
        """The async generator of telemetry `name` (e.g. "position_velocity_ned")."""
        if self.api == "native":
            return getattr(self.telemetry, "subscribe_" + name)()
        return getattr(self.telemetry, name)()

    async def first(self, name, cond=lambda v: True, timeout=10.0, what=None):
        """The first value of telemetry `name` satisfying cond; Failure at the deadline."""
        async def scan():
            gen = self.stream(name)
            try:
                async for value in gen:
                    if cond(value):
                        return value
            finally:
                await gen.aclose()
        try:
            return await asyncio.wait_for(scan(), timeout)
        except asyncio.TimeoutError:
            raise Failure(f"timeout ({timeout} s) waiting for {what or name}")

    async def close(self):
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
        if self._grpc_system is not None:
            self._grpc_system._stop_mavsdk_server()
            self._grpc_system = None


def log(*args):
    print(*args, flush=True)


async def fly(args):
    drone = Drone(args.api)
    try:
        log(f"connecting to {args.url} ({args.api} API)")
        await drone.connect(args.url, args.timeout)
        log("waiting for health (global position and home)")
        await drone.first("health", lambda h: h.is_global_position_ok and h.is_home_position_ok,
                          args.timeout, "health: global position and home ok")

        log("arming")
        await drone.action.arm()
        await drone.first("armed", lambda a: a, 5.0, "armed")
        log("taking off")
        await drone.action.takeoff()
        await drone.first("in_air", lambda a: a, 20.0, "in_air")
        # Takeoff ends in Hold at MIS_TAKEOFF_ALT.
        await drone.first("flight_mode", lambda m: m.name == "HOLD", 60.0, "HOLD after takeoff")
        start = (await drone.first("position_velocity_ned")).position
        log(f"hovering at N {start.north_m:.2f} E {start.east_m:.2f} D {start.down_m:.2f}")

        PositionNedYaw = drone.types.PositionNedYaw
        # Initial setpoint (the current hover), then start offboard.
        await drone.offboard.set_position_ned(
            PositionNedYaw(start.north_m, start.east_m, start.down_m, 0.0))
        log("starting offboard")
        try:
            await drone.offboard.start()
        except drone.types.OffboardError as e:
            raise Failure(f"offboard start failed: {e}")
        await drone.first("flight_mode", lambda m: m.name == "OFFBOARD", 5.0, "OFFBOARD")

        for n, e, d, yaw in WAYPOINTS:
            target = (start.north_m + n, start.east_m + e, d)
            log(f"-> N {target[0]:.1f} E {target[1]:.1f} D {target[2]:.1f} yaw {yaw:.0f} deg")
            await drone.offboard.set_position_ned(PositionNedYaw(*target, yaw))

            def there(pv):
                p, v = pv.position, pv.velocity
                dist = math.dist((p.north_m, p.east_m, p.down_m), target)
                speed = math.hypot(v.north_m_s, v.east_m_s, v.down_m_s)
                return dist < args.tolerance and speed < 0.1
            pv = await drone.first("position_velocity_ned", there, 30.0,
                                   f"position within {args.tolerance} m of {target}")

            def yaw_ok(att):
                return abs((att.yaw_deg - yaw + 180.0) % 360.0 - 180.0) < 3.0
            att = await drone.first("attitude_euler", yaw_ok, 10.0, f"yaw {yaw} deg")
            p = pv.position
            log(f"   reached N {p.north_m:.3f} E {p.east_m:.3f} D {p.down_m:.3f} "
                f"yaw {att.yaw_deg:.1f} deg")

        log("stopping offboard (-> HOLD)")
        try:
            await drone.offboard.stop()
        except drone.types.OffboardError as e:
            raise Failure(f"offboard stop failed: {e}")
        await drone.first("flight_mode", lambda m: m.name == "HOLD", 5.0, "HOLD after offboard")

        log("landing")
        await drone.action.land()
        await drone.first("in_air", lambda a: not a, 60.0, "on the ground")
        await drone.first("armed", lambda a: not a, 20.0, "auto-disarm")
        log("landed and disarmed: OK")
    finally:
        await drone.close()


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default=DEFAULT_URL,
                        help=f"MAVSDK connection URL (default {DEFAULT_URL}; the host is "
                             "required: udpin://:14540 is invalid)")
    parser.add_argument("--api", choices=["native", "grpc"],
                        default="native" if native_available() else "grpc")
    parser.add_argument("--timeout", type=float, default=30.0,
                        help="seconds to wait for the vehicle and its health")
    parser.add_argument("--tolerance", type=float, default=0.1,
                        help="position tolerance at each waypoint [m]")
    args = parser.parse_args()
    try:
        asyncio.run(fly(args))
    except Failure as e:
        print(f"FAILED: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # a plugin error (ActionError, OffboardError, ...) or a bug
        print(f"FAILED: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
