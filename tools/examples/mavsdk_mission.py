#!/usr/bin/env python3
"""MAVSDK mission example for the SMH SITL (`sim-bridge sitl`), after MAVSDK-Python's
`examples/mission.py`: three waypoints a few metres from home (relative altitude, 1 m
acceptance radius, NaN yaw, 2 m/s), return to launch after the mission; upload, download and
compare, wait for health, arm, start, follow the progress, pause (Hold) and resume once, wait
until the mission is finished, then for the return, the landing and the disarm.

Runs with either MAVSDK Python API:
- `--api native` (default when installed): the `mavsdk` package >= 4, the native ctypes
  binding (no mavsdk_server), used through its asyncio wrapper `mavsdk.asyncio`;
- `--api grpc`: the gRPC API, `mavsdk-grpc` (`import mavsdk_grpc`) or `mavsdk<4`
  (`import mavsdk`), which starts the mavsdk_server binary shipped in its wheel.
Plugin calls are the same in both; connecting, the stream names (native
`x.subscribe_y()`, gRPC `x.y()`) and the error results differ, which `Drone` hides.

Usage:  python3 tools/examples/mavsdk_mission.py [--url udpin://0.0.0.0:14540]
                                                 [--api native|grpc] [--no-pause]
Prints one line per step; the last one is "landed and disarmed: OK".
Exit status 0 on success, 1 on any failure (with the reason on stderr).
"""

import argparse
import asyncio
import math
import socket
import sys
import time

DEFAULT_URL = "udpin://0.0.0.0:14540"  # the PX4 SITL API port, where sim-bridge sends

# Waypoints: (north, east) [m] from home, relative altitude [m]. The legs are 6 m long, so
# that the pause lands in the middle of one even at 10x real time.
WAYPOINTS = [(6.0, 0.0, 6.0), (6.0, 6.0, 8.0), (0.0, 6.0, 6.0)]
SPEED_M_S = 2.0
ACCEPTANCE_M = 1.0
# Metres per degree of latitude (spherical Earth, R = 6371 km, as the vehicle uses).
M_PER_DEG = math.pi * 6_371_000.0 / 180.0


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


def ned_of(lat, lon, home_lat, home_lon):
    """(north, east) [m] of lat/lon from home (equirectangular, as the vehicle)."""
    return ((lat - home_lat) * M_PER_DEG,
            (lon - home_lon) * M_PER_DEG * math.cos(math.radians(home_lat)))


def latlon_of(north, east, home_lat, home_lon):
    """lat/lon of a (north, east) offset from home, rounded to the 1e-7 deg of MISSION_ITEM_INT."""
    lat = home_lat + north / M_PER_DEG
    lon = home_lon + east / (M_PER_DEG * math.cos(math.radians(home_lat)))
    return round(lat, 7), round(lon, 7)


class Drone:
    """action / mission / telemetry plugins of one autopilot, whichever API is used."""

    def __init__(self, api):
        self.api = api
        self._mavsdk = None
        self._grpc_system = None

    async def connect(self, url, timeout):
        if self.api == "native":
            from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
            from mavsdk.asyncio.plugins.action import ActionAsync
            from mavsdk.asyncio.plugins.mission import MissionAsync
            from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
            from mavsdk.plugins import mission as mission_types
            config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            self._mavsdk = Mavsdk(config)
            await self._mavsdk.add_any_connection(url)
            system = await self._mavsdk.first_autopilot(timeout_s=timeout)
            if system is None:
                raise Failure(f"no autopilot on {url} within {timeout} s")
            self.action = ActionAsync(system)
            self.mission = MissionAsync(system)
            self.telemetry = TelemetryAsync(system)
            self.types = mission_types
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
            self.mission = self._grpc_system.mission
            self.telemetry = self._grpc_system.telemetry
            self.types = __import__(module.__name__ + ".mission", fromlist=["mission"])

    def stream(self, plugin, name):
        """The async generator of `plugin`'s stream `name` (e.g. telemetry "in_air")."""
        obj = getattr(self, plugin)
        if self.api == "native":
            return getattr(obj, "subscribe_" + name)()
        return getattr(obj, name)()

    async def first(self, name, cond=lambda v: True, timeout=10.0, what=None,
                    plugin="telemetry"):
        """The first value of stream `name` satisfying cond; Failure at the deadline."""
        async def scan():
            gen = self.stream(plugin, name)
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

    def error_name(self, err):
        """The result name (e.g. "DENIED") of a MissionError of either API."""
        result = getattr(err, "result", None)
        if result is None:
            result = getattr(getattr(err, "_result", None), "result", None)
        return getattr(result, "name", str(result))

    async def close(self):
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
        if self._grpc_system is not None:
            self._grpc_system._stop_mavsdk_server()
            self._grpc_system = None


def log(*args):
    print(*args, flush=True)


def make_items(types, home_lat, home_lon):
    MissionItem = types.MissionItem
    nan = float("nan")
    items = []
    for north, east, alt in WAYPOINTS:
        lat, lon = latlon_of(north, east, home_lat, home_lon)
        items.append(MissionItem(
            latitude_deg=lat, longitude_deg=lon, relative_altitude_m=alt, speed_m_s=SPEED_M_S,
            is_fly_through=True, gimbal_pitch_deg=nan, gimbal_yaw_deg=nan,
            camera_action=MissionItem.CameraAction.NONE, loiter_time_s=nan,
            camera_photo_interval_s=nan, acceptance_radius_m=ACCEPTANCE_M, yaw_deg=nan,
            camera_photo_distance_m=nan, vehicle_action=MissionItem.VehicleAction.NONE))
    return items


def compare_plans(uploaded, downloaded):
    """Differences (a list of strings) between two lists of MissionItem."""
    if len(uploaded) != len(downloaded):
        return [f"{len(downloaded)} items downloaded, {len(uploaded)} uploaded"]
    diffs = []
    for i, (u, d) in enumerate(zip(uploaded, downloaded)):
        for name, tol in (("latitude_deg", 1e-7), ("longitude_deg", 1e-7),
                          ("relative_altitude_m", 1e-3), ("speed_m_s", 1e-3),
                          ("acceptance_radius_m", 1e-3)):
            a, b = getattr(u, name), getattr(d, name)
            if not (abs(a - b) <= tol):
                diffs.append(f"item {i} {name}: uploaded {a!r}, downloaded {b!r}")
        if bool(u.is_fly_through) != bool(d.is_fly_through):
            diffs.append(f"item {i} is_fly_through: {u.is_fly_through} vs {d.is_fly_through}")
        if not math.isnan(d.yaw_deg):
            diffs.append(f"item {i} yaw_deg: uploaded NaN, downloaded {d.yaw_deg!r}")
    return diffs


async def fly(args):
    drone = Drone(args.api)
    tasks = []
    try:
        log(f"connecting to {args.url} ({args.api} API)")
        await drone.connect(args.url, args.timeout)
        home = await drone.first("home", lambda h: math.isfinite(h.latitude_deg)
                                 and h.latitude_deg != 0.0, args.timeout, "home position")
        log(f"home {home.latitude_deg:.7f} {home.longitude_deg:.7f} "
            f"{home.absolute_altitude_m:.1f} m")
        items = make_items(drone.types, home.latitude_deg, home.longitude_deg)

        await drone.mission.set_return_to_launch_after_mission(True)
        t0 = time.monotonic()
        await drone.mission.upload_mission(drone.types.MissionPlan(items))
        log(f"uploaded {len(items)} waypoints + RTL in {time.monotonic() - t0:.3f} s")
        t0 = time.monotonic()
        plan = await drone.mission.download_mission()
        log(f"downloaded {len(plan.mission_items)} waypoints in {time.monotonic() - t0:.3f} s")
        diffs = compare_plans(items, plan.mission_items)
        if diffs:
            raise Failure("download differs from upload: " + "; ".join(diffs))
        if not await drone.mission.get_return_to_launch_after_mission():
            raise Failure("downloaded mission lost its return to launch")
        log("download matches the upload")

        log("waiting for health (global position and home)")
        await drone.first("health", lambda h: h.is_global_position_ok and h.is_home_position_ok,
                          args.timeout, "health: global position and home ok")

        progress = []   # (monotonic time, current, total)
        modes = []      # flight mode names, deduplicated

        async def record_progress():
            async for p in drone.stream("mission", "mission_progress"):
                progress.append((time.monotonic(), p.current, p.total))
                log(f"mission progress: {p.current}/{p.total}")

        async def record_modes():
            async for m in drone.stream("telemetry", "flight_mode"):
                if not modes or modes[-1] != m.name:
                    modes.append(m.name)
                    log(f"flight mode: {m.name}")
        tasks = [asyncio.ensure_future(record_progress()), asyncio.ensure_future(record_modes())]

        log("arming")
        await drone.action.arm()
        await drone.first("armed", lambda a: a, 5.0, "armed")
        log("starting the mission")
        await drone.mission.start_mission()
        await drone.first("flight_mode", lambda m: m.name == "MISSION", 5.0, "MISSION mode")

        total = len(items)
        if not args.no_pause:
            await drone.first("mission_progress", lambda p: p.current == 1, 60.0,
                              "progress 1 (flying to the second waypoint)", plugin="mission")
            log("pausing")
            await drone.mission.pause_mission()
            await drone.first("flight_mode", lambda m: m.name == "HOLD", 5.0, "HOLD (paused)")

            def still(pv):
                v = pv.velocity
                return math.hypot(v.north_m_s, v.east_m_s, v.down_m_s) < 0.1
            pv = await drone.first("position_velocity_ned", still, 20.0, "stopped while paused")
            p = pv.position
            n1, e1 = ned_of(items[1].latitude_deg, items[1].longitude_deg,
                            home.latitude_deg, home.longitude_deg)
            gap = math.hypot(p.north_m - n1, p.east_m - e1)
            log(f"paused at N {p.north_m:.2f} E {p.east_m:.2f} D {p.down_m:.2f}, "
                f"{gap:.2f} m before waypoint 1")
            await asyncio.sleep(0.5)
            pv2 = await drone.first("position_velocity_ned")
            drift = math.dist((p.north_m, p.east_m, p.down_m),
                              (pv2.position.north_m, pv2.position.east_m, pv2.position.down_m))
            if drift > 0.3:
                raise Failure(f"moved {drift:.2f} m while paused")
            current = progress[-1][1] if progress else None
            if current != 1:
                raise Failure(f"progress while paused is {current}, expected 1")
            log("resuming")
            await drone.mission.start_mission()
            await drone.first("flight_mode", lambda m: m.name == "MISSION", 5.0,
                              "MISSION mode (resumed)")
            # The resumed mission must still go to waypoint 1 before waypoint 2.
            closest = [gap]

            def until_next(pv):
                q = pv.position
                closest[0] = min(closest[0], math.hypot(q.north_m - n1, q.east_m - e1))
                return progress and progress[-1][1] >= 2
            await drone.first("position_velocity_ned", until_next, 60.0, "progress 2")
            if closest[0] > ACCEPTANCE_M + 0.3:
                raise Failure(f"resumed mission skipped waypoint 1 (closest {closest[0]:.2f} m)")
            log(f"resumed at waypoint 1 (passed within {closest[0]:.2f} m)")

        await drone.first("mission_progress", lambda p: p.current == total and p.total == total,
                          120.0, f"progress {total}/{total}", plugin="mission")
        deadline = time.monotonic() + 10.0
        while not await drone.mission.is_mission_finished():
            if time.monotonic() > deadline:
                raise Failure("progress complete but is_mission_finished() is false")
            await asyncio.sleep(0.1)
        currents = [c for _, c, _ in progress]
        if currents != sorted(currents):
            raise Failure(f"progress went backwards: {currents}")
        log("mission finished: OK")

        await drone.first("flight_mode", lambda m: m.name == "RETURN_TO_LAUNCH", 20.0,
                          "RETURN_TO_LAUNCH after the mission")
        log("returning to launch")
        await drone.first("in_air", lambda a: not a, 120.0, "landed")
        await drone.first("armed", lambda a: not a, 30.0, "auto-disarm")
        pv = await drone.first("position_velocity_ned")
        p = pv.position
        if math.hypot(p.north_m, p.east_m) > 1.0 or abs(p.down_m) > 0.3:
            raise Failure(f"landed at N {p.north_m:.2f} E {p.east_m:.2f} D {p.down_m:.2f}, "
                          "not at home")
        log(f"flight modes: {' -> '.join(modes)}")
        log("landed and disarmed: OK")
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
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
    parser.add_argument("--no-pause", action="store_true",
                        help="fly the mission without the pause and resume")
    args = parser.parse_args()
    try:
        asyncio.run(fly(args))
    except Failure as e:
        print(f"FAILED: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # a plugin error (MissionError, ActionError, ...) or a bug
        print(f"FAILED: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
