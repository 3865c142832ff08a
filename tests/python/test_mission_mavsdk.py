"""Missions, fences and rally points through MAVSDK against a real `sim-bridge sitl` (API link),
with a pymavlink monitor on the GCS link for what MAVSDK does not expose (MISSION_CURRENT
mission_state, every MISSION_ITEM_REACHED).

- test_mission_native_flow: MAVSDK-Python's `examples/mission.py` flow with the native
  `mavsdk` 4.x package: 3 waypoints (relative altitude, 1 m acceptance radius, NaN yaw,
  2 m/s) + return to launch after the mission; upload, download and compare (1e-7 deg,
  altitudes, speeds, radii), health, arm, start, progress 0 -> 3, pause (HOLD, the vehicle
  stops and stays), resume at the same item (it still flies to that waypoint), finished, RTL,
  landed at home, disarmed; the transfers run without MAVSDK retries.
- test_example_mavsdk_mission[native|grpc]: tools/examples/mavsdk_mission.py as a subprocess
  with each API (gRPC: `mavsdk-grpc` with its mavsdk_server, skipped when not installed).
- test_mission_raw_qgc_plan: tests/python/data/qgc_square.plan (takeoff, 4 waypoints, an
  inclusion polygon, a rally point) imported with mission_raw.import_qgroundcontrol_mission,
  mission + fence + rally uploaded, downloaded and compared item by item, then flown to the
  end (each waypoint passed within its radius, last one held), landed and disarmed.
- test_geofence_hold: a 20 m inclusion square around home through the geofence plugin
  (uploaded, downloaded, compared); a mission with a waypoint outside is denied at start
  ("Denied: outside the geofence", still on the ground); then offboard at 2 m/s north
  toward the fence: HOLD, "Geofence breach predicted: holding", stopped at most 1 m outside;
  then, as PX4, an offboard position target 60 m beyond the fence: OFFBOARD starts, the
  vehicle holds within 1 m of the fence with the same STATUSTEXT; land and disarm.

The SITLs run at $SMH_MISSION_SPEED (default 10) times real time: the mission transfer timers
of both sides run on the wall clock, so MAVSDK's 0.5 s timeouts are unaffected; the flight
times shrink accordingly.
"""

import asyncio
import importlib.util
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import mavsdk_wait
from conftest import EXAMPLES

mavsdk = pytest.importorskip("mavsdk")
if int(mavsdk.__version__.split(".")[0]) < 4:
    pytest.skip("these tests want the native mavsdk >= 4 package", allow_module_level=True)

from mavsdk import logging as mavsdk_logging  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.geofence import GeofenceAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402
from mavsdk.plugins.geofence import FenceType, GeofenceData, Point, Polygon  # noqa: E402
from mavsdk.plugins.mission import (MissionError, MissionItem, MissionPlan,  # noqa: E402
                                    MissionResult)
from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw  # noqa: E402

DATA = Path(__file__).resolve().parent / "data"
QGC_PLAN = DATA / "qgc_square.plan"
SPEED = float(os.environ.get("SMH_MISSION_SPEED", "10"))

HOME_LAT, HOME_LON, HOME_ALT = 47.3977420, 8.5455940, 488.0
# Metres per degree of latitude (spherical Earth, R = 6371 km, the vehicle's projection).
M_PER_DEG = math.pi * 6_371_000.0 / 180.0
COS_LAT = math.cos(math.radians(HOME_LAT))

# MISSION_CURRENT.mission_state
MISSION_STATE_NOT_STARTED, MISSION_STATE_PAUSED, MISSION_STATE_COMPLETE = 2, 4, 5


def latlon(north, east):
    """lat/lon [deg] of a (north, east) offset from home, rounded to MISSION_ITEM_INT's 1e-7."""
    return (round(HOME_LAT + north / M_PER_DEG, 7),
            round(HOME_LON + east / (M_PER_DEG * COS_LAT), 7))


def ned(lat, lon):
    """(north, east) [m] of lat/lon from home."""
    return (lat - HOME_LAT) * M_PER_DEG, (lon - HOME_LON) * M_PER_DEG * COS_LAT


# --------------------------------------------------------------------------- MAVSDK helpers

class MavsdkLog:
    """MAVSDK's own log lines (kept on stdout too), to report and to spot transfer retries."""

    def __init__(self):
        self.lines = []

    def __call__(self, level, message, file, line):
        self.lines.append((time.monotonic(), level.name, message))
        return False  # keep MAVSDK's default printing (captured by pytest)

    def problems(self, since=0.0):
        """WARN/ERROR lines, and anything about retries or timeouts, after `since`."""
        words = ("retr", "timeout", "timed out", "resend", "re-send")
        return [f"[{lvl}] {msg}" for t, lvl, msg in self.lines
                if t >= since and (lvl in ("WARN", "ERROR")
                                   or any(w in msg.lower() for w in words))]

    def tail(self, n=40):
        return "\n".join(f"[{lvl}] {msg}" for _, lvl, msg in self.lines[-n:])


@pytest.fixture
def mavsdk_log():
    log = MavsdkLog()
    mavsdk_logging.log_subscribe(log)
    yield log
    mavsdk_logging.log_unsubscribe()


async def first(gen_factory, cond, timeout, what, log=None):
    """mavsdk_wait.first, with the MAVSDK log's tail in the failure."""
    try:
        return await mavsdk_wait.first(gen_factory, cond, timeout, what)
    except AssertionError as e:
        extra = f"\nMAVSDK log tail:\n{log.tail()}" if log is not None else ""
        pytest.fail(f"{e}{extra}")


async def wait_until(cond, timeout):
    """Polls cond() until it is true or the deadline passes; returns its last value."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() >= deadline:
            return False
        await asyncio.sleep(0.02)
    return True


connect = mavsdk_wait.connect


class Recorder:
    """Background subscriptions (progress, flight mode, status text, position) with wall
    timestamps."""

    def __init__(self, telemetry, progress_stream=None):
        self.progress = []   # (t, current, total)
        self.modes = []      # (t, FlightMode), on change
        self.texts = []      # (t, text)
        self.ned = []        # (t, north, east, down, speed)
        streams = [(telemetry.subscribe_flight_mode, self._mode),
                   (telemetry.subscribe_status_text, self._text),
                   (telemetry.subscribe_position_velocity_ned, self._pv)]
        if progress_stream is not None:
            streams.append((progress_stream, self._progress))
        self.tasks = [asyncio.ensure_future(self._run(f, cb)) for f, cb in streams]

    @staticmethod
    async def _run(factory, cb):
        async for value in factory():
            cb(value)

    def _progress(self, p):
        self.progress.append((time.monotonic(), p.current, p.total))

    def _mode(self, m):
        if not self.modes or self.modes[-1][1] != m:
            self.modes.append((time.monotonic(), m))

    def _text(self, s):
        self.texts.append((time.monotonic(), s.text))

    def _pv(self, pv):
        p, v = pv.position, pv.velocity
        self.ned.append((time.monotonic(), p.north_m, p.east_m, p.down_m,
                         math.hypot(v.north_m_s, v.east_m_s, v.down_m_s)))

    def mode_names(self):
        return [m.name for _, m in self.modes]

    def text_list(self):
        return [t for _, t in self.texts]

    async def close(self):
        for t in self.tasks:
            t.cancel()
        await asyncio.gather(*self.tasks, return_exceptions=True)


# --------------------------------------------------------------------------- GCS-link monitor

class GcsMonitor:
    """pymavlink on the SITL's GCS link in a thread: MISSION_CURRENT, MISSION_ITEM_REACHED,
    STATUSTEXT with wall timestamps."""

    TYPES = ["MISSION_CURRENT", "MISSION_ITEM_REACHED", "STATUSTEXT"]

    def __init__(self, sitl):
        self.conn = sitl.connect("gcs")
        self.current = []   # (t, seq, total, mission_state)
        self.reached = []   # (t, seq)
        self.texts = []     # (t, text)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5.0)

    def _run(self):
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(type=self.TYPES, blocking=True, timeout=0.2)
            except Exception:
                continue
            if msg is None:
                continue
            t = time.monotonic()
            kind = msg.get_type()
            if kind == "MISSION_CURRENT":
                self.current.append((t, msg.seq, msg.total, getattr(msg, "mission_state", None)))
            elif kind == "MISSION_ITEM_REACHED":
                self.reached.append((t, msg.seq))
            else:
                self.texts.append((t, msg.text))

    def states_since(self, since):
        return [s for t, _, _, s in self.current if t >= since]

    def reached_seqs(self):
        return sorted({s for _, s in self.reached})


# --------------------------------------------------------------------------- 1. mission plugin

WAYPOINTS = [(6.0, 0.0, 6.0), (6.0, 6.0, 8.0), (0.0, 6.0, 6.0)]  # north, east, rel. alt
ACCEPTANCE_M = 1.0
CRUISE_M_S = 2.0


def mission_items(waypoints=WAYPOINTS):
    nan = float("nan")
    items = []
    for n, e, alt in waypoints:
        lat, lon = latlon(n, e)
        items.append(MissionItem(
            latitude_deg=lat, longitude_deg=lon, relative_altitude_m=alt,
            speed_m_s=CRUISE_M_S, is_fly_through=True, gimbal_pitch_deg=nan,
            gimbal_yaw_deg=nan, camera_action=MissionItem.CameraAction.NONE,
            loiter_time_s=nan, camera_photo_interval_s=nan, acceptance_radius_m=ACCEPTANCE_M,
            yaw_deg=nan, camera_photo_distance_m=nan,
            vehicle_action=MissionItem.VehicleAction.NONE))
    return items


def plan_differences(uploaded, downloaded):
    if len(uploaded) != len(downloaded):
        return [f"{len(downloaded)} items downloaded, {len(uploaded)} uploaded"]
    diffs = []
    for i, (u, d) in enumerate(zip(uploaded, downloaded)):
        for name, tol in (("latitude_deg", 1e-7 / 2), ("longitude_deg", 1e-7 / 2),
                          ("relative_altitude_m", 1e-3), ("speed_m_s", 1e-3),
                          ("acceptance_radius_m", 1e-3)):
            a, b = getattr(u, name), getattr(d, name)
            if not abs(a - b) <= tol:
                diffs.append(f"item {i} {name}: uploaded {a!r}, downloaded {b!r}")
        if d.is_fly_through != u.is_fly_through:
            diffs.append(f"item {i} is_fly_through: uploaded {u.is_fly_through}, "
                         f"downloaded {d.is_fly_through}")
        if not math.isnan(d.yaw_deg):
            diffs.append(f"item {i} yaw_deg: uploaded NaN, downloaded {d.yaw_deg!r}")
        if d.vehicle_action != u.vehicle_action:
            diffs.append(f"item {i} vehicle_action: {u.vehicle_action} vs {d.vehicle_action}")
    return diffs


async def native_mission_flow(sitl, log, mon):
    sdk, system = await connect(sitl.api_mavsdk_url)
    rec = None
    try:
        mission, telemetry, action = MissionAsync(system), TelemetryAsync(system), \
            ActionAsync(system)
        items = mission_items()

        t_transfer = time.monotonic()
        await mission.set_return_to_launch_after_mission(True)
        t0 = time.monotonic()
        await mission.upload_mission(MissionPlan(items))
        upload_s = time.monotonic() - t0
        t0 = time.monotonic()
        plan = await mission.download_mission()
        download_s = time.monotonic() - t0
        diffs = plan_differences(items, plan.mission_items)
        assert not diffs, "download differs from upload:\n" + "\n".join(diffs)
        assert await mission.get_return_to_launch_after_mission(), \
            "downloaded mission has no RTL at the end"
        # 3 waypoints + 3 DO_CHANGE_SPEED + RTL = 7 MAVLink items, each a round trip well
        # under MAVSDK's 0.5 s item timeout, so no retry at all.
        assert upload_s < 0.5 and download_s < 0.5, (upload_s, download_s)
        assert not log.problems(t_transfer), \
            "MAVSDK complained during the transfers:\n" + "\n".join(log.problems(t_transfer))
        cur = await first(lambda: mon_wait(mon), lambda c: c[2] == 7, 5.0,
                          "MISSION_CURRENT total 7 (3 WP + 3 speed + RTL)")
        assert cur[1] == 0 and cur[3] == MISSION_STATE_NOT_STARTED, \
            f"MISSION_CURRENT before the start (t, seq, total, state): {cur} (want seq 0, state 2)"

        await first(telemetry.subscribe_health,
                    lambda h: h.is_global_position_ok and h.is_home_position_ok, 20.0,
                    "health: global position and home", log)
        home = await telemetry.home()
        assert abs(home.latitude_deg - HOME_LAT) < 1e-7 and \
            abs(home.longitude_deg - HOME_LON) < 1e-7 and \
            abs(home.absolute_altitude_m - HOME_ALT) < 0.1, vars(home)

        rec = Recorder(telemetry, mission.subscribe_mission_progress)
        await action.arm()
        await first(telemetry.subscribe_armed, lambda a: a, 5.0, "armed")
        await mission.start_mission()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.MISSION, 5.0,
                    "MISSION mode", log)
        await first(telemetry.subscribe_in_air, lambda a: a, 20.0, "in_air")

        # Pause while flying to waypoint 1 (progress 1), from 0 to 1 only by reaching wp 0.
        await first(mission.subscribe_mission_progress, lambda p: p.current == 1, 60.0,
                    "progress 1/3", log)
        n0, e0 = ned(items[0].latitude_deg, items[0].longitude_deg)
        closest0 = min(math.hypot(n - n0, e - e0) for _, n, e, _, _ in rec.ned)
        assert closest0 < ACCEPTANCE_M + 0.2, f"progress 1 but wp 0 passed at {closest0:.2f} m"
        await mission.pause_mission()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 5.0,
                    "HOLD after pause_mission", log)
        pv = await first(telemetry.subscribe_position_velocity_ned,
                         lambda pv: math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s,
                                               pv.velocity.down_m_s) < 0.05,
                         20.0, "stopped while paused", log)
        t_stopped = time.monotonic()
        paused_at = (pv.position.north_m, pv.position.east_m, pv.position.down_m)
        n1, e1 = ned(items[1].latitude_deg, items[1].longitude_deg)
        gap = math.hypot(paused_at[0] - n1, paused_at[1] - e1)
        print(f"paused at N {paused_at[0]:.2f} E {paused_at[1]:.2f} D {paused_at[2]:.2f}, "
              f"{gap:.2f} m before waypoint 1")
        assert gap > ACCEPTANCE_M, f"paused only {gap:.2f} m before wp 1: pause came too late"
        await asyncio.sleep(1.0)  # 10 s at 10x
        pv = await first(telemetry.subscribe_position_velocity_ned, lambda pv: True, 5.0, "pos")
        drift = math.dist(paused_at, (pv.position.north_m, pv.position.east_m,
                                      pv.position.down_m))
        assert drift < 0.2, f"moved {drift:.2f} m while paused"
        progress = await mission.mission_progress()
        assert (progress.current, progress.total) == (1, 3), \
            f"progress while paused {progress.current}/{progress.total}, expected 1/3"
        assert await telemetry.flight_mode() == FlightMode.HOLD
        assert not await mission.is_mission_finished()
        states = mon.states_since(t_stopped)
        assert states and all(s == MISSION_STATE_PAUSED for s in states), \
            f"MISSION_CURRENT.mission_state while paused: {states} (want 4 = paused)"

        # Resume: same item (it flies to waypoint 1 before progress 2).
        t_resume = time.monotonic()
        await mission.start_mission()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.MISSION, 5.0,
                    "MISSION mode after resume", log)
        await first(mission.subscribe_mission_progress, lambda p: p.current >= 2, 60.0,
                    "progress 2/3 after resume", log)
        after = [(n, e) for t, n, e, _, _ in rec.ned if t >= t_resume]
        closest1 = min(math.hypot(n - n1, e - e1) for n, e in after)
        assert closest1 < ACCEPTANCE_M + 0.2, \
            f"after resume waypoint 1 passed at {closest1:.2f} m: not resumed at the same item"
        resumed_currents = [c for t, c, _ in rec.progress if t >= t_resume]
        assert resumed_currents and resumed_currents[0] in (1, 2), resumed_currents

        await first(mission.subscribe_mission_progress,
                    lambda p: p.current == 3 and p.total == 3, 60.0, "progress 3/3", log)
        deadline = time.monotonic() + 5.0
        while not await mission.is_mission_finished():
            assert time.monotonic() < deadline, "progress 3/3 but is_mission_finished() false"
            await asyncio.sleep(0.05)

        await first(telemetry.subscribe_flight_mode,
                    lambda m: m == FlightMode.RETURN_TO_LAUNCH, 20.0,
                    "RETURN_TO_LAUNCH after the mission", log)
        await first(telemetry.subscribe_in_air, lambda a: not a, 60.0, "landed", log)
        await first(telemetry.subscribe_armed, lambda a: not a, 20.0, "disarmed", log)
        pv = await first(telemetry.subscribe_position_velocity_ned, lambda pv: True, 5.0, "pos")
        assert math.hypot(pv.position.north_m, pv.position.east_m) < 0.5 and \
            abs(pv.position.down_m) < 0.3, f"landed away from home: {vars(pv.position)}"
        assert await mission.is_mission_finished()

        currents = [c for _, c, _ in rec.progress]
        assert currents == sorted(currents), f"progress went backwards: {currents}"
        assert {0, 1, 2, 3} <= set(currents), f"progress values {currents}"
        modes = rec.mode_names()
        for m in ("MISSION", "HOLD", "RETURN_TO_LAUNCH"):
            assert m in modes, f"flight modes {modes}"
        assert "Mission finished" in rec.text_list(), rec.text_list()
        # Vehicle side: every item reached (DO_CHANGE_SPEED and RTL included), then complete.
        assert mon.reached_seqs() == list(range(7)), \
            f"MISSION_ITEM_REACHED seqs {mon.reached_seqs()} (want 0..6)"
        assert MISSION_STATE_COMPLETE in mon.states_since(t_resume), \
            f"mission_state after resume: {sorted(set(mon.states_since(t_resume)))}"
    finally:
        if rec is not None:
            await rec.close()
        sdk.destroy()


async def mon_wait(mon):
    """Async generator of the GCS monitor's MISSION_CURRENT entries as they arrive."""
    i = 0
    while True:
        while i < len(mon.current):
            yield mon.current[i]
            i += 1
        await asyncio.sleep(0.02)


def transfer_record(tlog):
    """From a SITL tlog: the vehicle's MISSION_REQUEST_INT (mission_type, seq) in order, and
    every MISSION_ACK that is not ACCEPTED."""
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(str(tlog))
    requests, bad_acks = [], []
    while True:
        msg = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"])
        if msg is None:
            break
        if msg.get_type() == "MISSION_ACK":
            if msg.type != 0:
                bad_acks.append(str(msg))
        elif msg.get_srcSystem() == 1:
            requests.append((msg.get_type(), msg.mission_type, msg.seq))
    conn.close()
    return requests, bad_acks


def test_mission_native_flow(sitl_factory, mavsdk_log):
    sitl = sitl_factory(speed=SPEED)
    with GcsMonitor(sitl) as mon:
        asyncio.run(asyncio.wait_for(native_mission_flow(sitl, mavsdk_log, mon), 120.0))
    sitl.stop()
    # The vehicle's re-request timer (250 ms) runs on the wall clock: at 10x it must not fire
    # while MAVSDK answers within milliseconds, so each item is requested exactly once.
    requests, bad_acks = transfer_record(sitl.log_dir / "sitl.tlog")
    assert requests == [("MISSION_REQUEST_INT", 0, seq) for seq in range(7)], requests
    assert not bad_acks, bad_acks


# --------------------------------------------------------------------------- 2. example, both APIs

def grpc_available():
    """mavsdk-grpc importable and its wheel's mavsdk_server present."""
    spec = importlib.util.find_spec("mavsdk_grpc")
    if spec is None or spec.origin is None:
        return False
    return (Path(spec.origin).parent / "bin" / "mavsdk_server").is_file()


@pytest.mark.parametrize("api", ["native", "grpc"])
def test_example_mavsdk_mission(sitl_factory, api):
    if api == "grpc" and not grpc_available():
        pytest.skip("mavsdk-grpc not installed")
    sitl = sitl_factory(speed=SPEED)
    args = [sys.executable, str(EXAMPLES / "mavsdk_mission.py"), "--url", sitl.api_mavsdk_url,
            "--api", api]
    if api == "grpc":
        args.append("--no-pause")  # the shorter flow; the pause is covered natively
    proc = subprocess.run(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          timeout=120)
    print(proc.stdout[-6000:])
    assert proc.returncode == 0, proc.stdout[-6000:]
    for line in ("download matches the upload", "mission finished: OK",
                 "landed and disarmed: OK"):
        assert line in proc.stdout, f"missing {line!r}"
    if api == "native":
        assert "resumed at waypoint 1" in proc.stdout


# --------------------------------------------------------------------------- 3. mission_raw + QGC

def norm_frame(frame):
    """MAV_FRAME_GLOBAL(_INT) -> 0, GLOBAL_RELATIVE_ALT(_INT) -> 3, others unchanged."""
    return {5: 0, 6: 3}.get(frame, frame)


def same_float(a, b, tol=1e-4):
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= tol


def raw_differences(what, uploaded, downloaded, check_current):
    if len(uploaded) != len(downloaded):
        return [f"{what}: {len(downloaded)} items downloaded, {len(uploaded)} uploaded"]
    diffs = []
    for u, d in zip(uploaded, downloaded):
        tag = f"{what}[{u.seq}]"
        for name in ("seq", "command", "autocontinue", "x", "y", "mission_type"):
            if getattr(u, name) != getattr(d, name):
                diffs.append(f"{tag} {name}: uploaded {getattr(u, name)}, "
                             f"downloaded {getattr(d, name)}")
        if norm_frame(u.frame) != norm_frame(d.frame):
            diffs.append(f"{tag} frame: uploaded {u.frame}, downloaded {d.frame}")
        for name in ("param1", "param2", "param3", "param4", "z"):
            if not same_float(getattr(u, name), getattr(d, name)):
                diffs.append(f"{tag} {name}: uploaded {getattr(u, name)!r}, "
                             f"downloaded {getattr(d, name)!r}")
        if check_current and u.current != d.current:
            diffs.append(f"{tag} current: uploaded {u.current}, downloaded {d.current}")
    return diffs


async def mission_raw_flow(sitl, log, mon):
    sdk, system = await connect(sitl.api_mavsdk_url)
    rec = None
    try:
        raw, telemetry, action = MissionRawAsync(system), TelemetryAsync(system), \
            ActionAsync(system)
        data = await raw.import_qgroundcontrol_mission(str(QGC_PLAN))
        plan = json.loads(QGC_PLAN.read_text())
        mission, fence, rally = data.mission_items, data.geofence_items, data.rally_items
        assert [m.command for m in mission] == [it["command"] for it in
                                                 plan["mission"]["items"]], \
            [str(m) for m in mission]
        assert len(fence) == 4 and {f.command for f in fence} == {5001}, [str(f) for f in fence]
        assert len(rally) == 1 and rally[0].command == 5100, [str(r) for r in rally]

        t_transfer = time.monotonic()
        await raw.upload_mission(mission)
        await raw.upload_geofence(fence)
        await raw.upload_rally_points(rally)
        got_mission = await raw.download_mission()
        got_fence = await raw.download_geofence()
        got_rally = await raw.download_rallypoints()
        diffs = (raw_differences("mission", mission, got_mission, True)
                 + raw_differences("fence", fence, got_fence, False)
                 + raw_differences("rally", rally, got_rally, False))
        assert not diffs, "downloads differ from the uploads:\n" + "\n".join(diffs)
        assert not log.problems(t_transfer), \
            "MAVSDK complained during the transfers:\n" + "\n".join(log.problems(t_transfer))

        await first(telemetry.subscribe_health,
                    lambda h: h.is_global_position_ok and h.is_home_position_ok, 20.0,
                    "health: global position and home", log)
        rec = Recorder(telemetry, raw.subscribe_mission_progress)
        await action.arm()
        await first(telemetry.subscribe_armed, lambda a: a, 5.0, "armed")
        t_start = time.monotonic()
        await raw.start_mission()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.MISSION, 5.0,
                    "MISSION mode", log)
        n = len(mission)
        await first(raw.subscribe_mission_progress, lambda p: p.current == n and p.total == n,
                    90.0, f"mission_raw progress {n}/{n}", log)
        deadline = time.monotonic() + 5.0
        while not await raw.is_mission_finished():
            assert time.monotonic() < deadline, "progress complete, is_mission_finished false"
            await asyncio.sleep(0.05)

        # Takeoff to 5 m above home, then each waypoint passed within its 1 m radius.
        flown = [(t, n_, e, d) for t, n_, e, d, _ in rec.ned if t >= t_start]
        top = min(d for _, _, _, d in flown)
        assert -5.3 < top < -4.7, f"highest point {-top:.2f} m, takeoff item says 5 m"
        for item in mission[1:]:
            wn, we = ned(item.x * 1e-7, item.y * 1e-7)
            closest = min(math.hypot(n_ - wn, e - we) for _, n_, e, _ in flown)
            assert closest < item.param2 + 0.2, \
                f"waypoint {item.seq} (N {wn:.1f} E {we:.1f}) passed at {closest:.2f} m"
        # The last waypoint is held (PX4: loiter there, mission complete).
        last = mission[-1]
        wn, we = ned(last.x * 1e-7, last.y * 1e-7)
        pv = await first(telemetry.subscribe_position_velocity_ned,
                         lambda pv: math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s,
                                               pv.velocity.down_m_s) < 0.05, 20.0,
                         "hover at the last waypoint", log)
        p = pv.position
        assert math.hypot(p.north_m - wn, p.east_m - we) < 0.3 and abs(p.down_m + last.z) < 0.3, \
            f"holding at {vars(p)}, last waypoint N {wn:.2f} E {we:.2f} alt {last.z}"
        assert await telemetry.in_air()
        assert mon.reached_seqs() == list(range(n)), \
            f"MISSION_ITEM_REACHED seqs {mon.reached_seqs()} (want 0..{n - 1})"
        t_check = time.monotonic()
        await wait_until(lambda: mon.states_since(t_check), 3.0)
        assert mon.states_since(t_check) and mon.current[-1][3] == MISSION_STATE_COMPLETE, \
            f"last MISSION_CURRENT {mon.current[-1] if mon.current else None} (want state 5)"

        await action.land()
        await first(telemetry.subscribe_in_air, lambda a: not a, 60.0, "landed", log)
        await first(telemetry.subscribe_armed, lambda a: not a, 20.0, "disarmed", log)
        currents = [c for _, c, _ in rec.progress]
        assert currents == sorted(currents), f"progress went backwards: {currents}"
        await raw.clear_mission()
        assert await raw.download_mission() == [], "mission left after clear_mission"
    finally:
        if rec is not None:
            await rec.close()
        sdk.destroy()


def test_mission_raw_qgc_plan(sitl_factory, mavsdk_log):
    sitl = sitl_factory(speed=SPEED)
    with GcsMonitor(sitl) as mon:
        asyncio.run(asyncio.wait_for(mission_raw_flow(sitl, mavsdk_log, mon), 120.0))


# --------------------------------------------------------------------------- 4. geofence

FENCE_HALF_M = 10.0


async def geofence_flow(sitl, log):
    sdk, system = await connect(sitl.api_mavsdk_url)
    rec = None
    try:
        geofence, mission, telemetry, action, offboard, param = (
            GeofenceAsync(system), MissionAsync(system), TelemetryAsync(system),
            ActionAsync(system), OffboardAsync(system), ParamAsync(system))
        assert await param.get_param_int("GF_ACTION") == 2

        h = FENCE_HALF_M
        corners = [latlon(h, -h), latlon(h, h), latlon(-h, h), latlon(-h, -h)]
        north_edge = ned(*corners[0])[0]
        polygon = Polygon([Point(lat, lon) for lat, lon in corners], FenceType.INCLUSION)
        await geofence.upload_geofence(GeofenceData([polygon], []))
        got = await geofence.download_geofence()
        assert len(got.polygons) == 1 and not got.circles, str(got)
        assert got.polygons[0].fence_type == FenceType.INCLUSION
        got_pts = [(p.latitude_deg, p.longitude_deg) for p in got.polygons[0].points]
        assert len(got_pts) == 4 and all(
            abs(a[0] - b[0]) < 5e-8 and abs(a[1] - b[1]) < 5e-8
            for a, b in zip(got_pts, corners)), (got_pts, corners)

        await first(telemetry.subscribe_health,
                    lambda h_: h_.is_global_position_ok and h_.is_home_position_ok, 20.0,
                    "health: global position and home", log)
        rec = Recorder(telemetry)

        # A mission with its second waypoint 20 m north (10 m outside): denied at start.
        await mission.set_return_to_launch_after_mission(False)
        await mission.upload_mission(MissionPlan(mission_items([(5.0, 0.0, 5.0),
                                                                 (20.0, 0.0, 5.0)])))
        # MISSION_SET_CURRENT (MAVSDK re-sends it until MISSION_CURRENT shows the seq): start
        # at the outside waypoint, which must not change what the fence check sees.
        await mission.set_current_mission_item(1)
        progress = await mission.mission_progress()
        assert (progress.current, progress.total) == (1, 2), \
            f"progress after set_current_mission_item(1): {progress.current}/{progress.total}"
        await action.arm()
        await first(telemetry.subscribe_armed, lambda a: a, 5.0, "armed")
        t_deny = time.monotonic()
        with pytest.raises(MissionError) as err:
            await mission.start_mission()
        assert err.value.result == MissionResult.DENIED, \
            f"start_mission with a waypoint outside the fence: {err.value.result.name}, " \
            "expected DENIED"
        await wait_until(lambda: any("outside the geofence" in t for ts, t in rec.texts
                                     if ts >= t_deny), 3.0)
        texts = [t for ts, t in rec.texts if ts >= t_deny]
        assert any("outside the geofence" in t for t in texts), \
            f"status texts after the denied start: {texts}"
        assert await telemetry.flight_mode() != FlightMode.MISSION
        assert not await telemetry.in_air()

        # Take off (re-arm if the preflight auto-disarm came first) and fly north offboard.
        if not await telemetry.armed():
            await action.arm()
        await action.takeoff()
        await first(telemetry.subscribe_in_air, lambda a: a, 20.0, "in_air after takeoff", log)
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 30.0,
                    "HOLD after takeoff", log)
        await first(telemetry.subscribe_position_velocity_ned,
                    lambda pv: abs(pv.position.down_m + 2.5) < 0.1
                    and abs(pv.velocity.down_m_s) < 0.1, 20.0, "hover at 2.5 m", log)

        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.OFFBOARD, 5.0,
                    "OFFBOARD", log)
        t_fly = time.monotonic()
        await offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 30.0,
                    "HOLD from the geofence (flying north at 2 m/s)", log)
        pv = await first(telemetry.subscribe_position_velocity_ned,
                         lambda pv: math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s,
                                               pv.velocity.down_m_s) < 0.05, 20.0,
                         "stopped by the geofence", log)
        stop_n = pv.position.north_m
        max_n = max(n for t, n, _, _, _ in rec.ned if t >= t_fly)
        reached_speed = max(s for t, _, _, _, s in rec.ned if t >= t_fly)
        print(f"geofence: edge N {north_edge:.2f}, max N {max_n:.2f}, stopped at N {stop_n:.2f}"
              f", top speed {reached_speed:.2f} m/s")
        assert reached_speed > 1.8, f"never flew at 2 m/s (max {reached_speed:.2f})"
        assert max_n <= north_edge + 1.0, \
            f"went {max_n - north_edge:.2f} m past the fence (edge N {north_edge:.2f}), " \
            "limit 1 m"
        assert stop_n <= north_edge + 1.0, \
            f"stopped {stop_n - north_edge:.2f} m outside the fence"
        assert stop_n > north_edge - 5.0, f"stopped at N {stop_n:.2f}, long before the fence"
        await wait_until(lambda: any(t == "Geofence breach predicted: holding"
                                     for ts, t in rec.texts if ts >= t_fly), 3.0)
        texts = [t for ts, t in rec.texts if ts >= t_fly]
        assert "Geofence breach predicted: holding" in texts, f"status texts: {texts}"

        # Back 5 m inside; then, as PX4, a target 60 m beyond the fence is a setpoint like
        # any other: OFFBOARD starts with it, the vehicle flies toward it, and the breach
        # prediction holds it at the fence with its STATUSTEXT.
        await offboard.stop()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 5.0,
                    "HOLD after offboard stop", log)
        back = (north_edge - 5.0, 0.0, -2.5)
        await offboard.set_position_ned(PositionNedYaw(*back, 0.0))
        await offboard.start()
        await first(telemetry.subscribe_position_velocity_ned,
                    lambda pv: math.dist((pv.position.north_m, pv.position.east_m,
                                          pv.position.down_m), back) < 0.2
                    and math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s) < 0.1, 30.0,
                    f"offboard back to {back}", log)
        await offboard.stop()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 5.0,
                    "HOLD after offboard stop", log)
        t_out = time.monotonic()
        far = north_edge + 60.0
        await offboard.set_position_ned(PositionNedYaw(far, 0.0, -2.5, 0.0))
        await offboard.start()  # raises OffboardError if the vehicle refuses it
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 30.0,
                    f"HOLD from the geofence (target N {far:.1f})", log)
        pv = await first(telemetry.subscribe_position_velocity_ned,
                         lambda pv: math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s,
                                               pv.velocity.down_m_s) < 0.05, 20.0,
                         "stopped by the geofence", log)
        modes_out = [m.name for t, m in rec.modes if t >= t_out]
        assert "OFFBOARD" in modes_out, f"OFFBOARD never started: {modes_out}"
        max_n = max(n for t, n, _, _, _ in rec.ned if t >= t_out)
        stop_n = pv.position.north_m
        print(f"target {far - north_edge:.0f} m beyond the fence: max N {max_n:.2f}, stopped at"
              f" N {stop_n:.2f} (edge {north_edge:.2f}), modes {modes_out}")
        assert max_n <= north_edge + 1.0, \
            f"went {max_n - north_edge:.2f} m past the fence (edge N {north_edge:.2f})"
        assert abs(stop_n - north_edge) <= 1.0, \
            f"held {north_edge - stop_n:.2f} m from the fence (limit 1 m)"
        assert await wait_until(lambda: any(t == "Geofence breach predicted: holding"
                                            for ts, t in rec.texts if ts >= t_out), 3.0), \
            f"no breach STATUSTEXT for the target beyond the fence: {rec.text_list()}"

        # A setpoint inside the fence is followed.
        inside = (north_edge - 4.0, 2.0, -3.0)
        await offboard.set_position_ned(PositionNedYaw(*inside, 0.0))
        if await telemetry.flight_mode() != FlightMode.OFFBOARD:
            await offboard.start()
        await first(telemetry.subscribe_position_velocity_ned,
                    lambda pv: math.dist((pv.position.north_m, pv.position.east_m,
                                          pv.position.down_m), inside) < 0.1, 30.0,
                    f"offboard position {inside} inside the fence", log)
        await offboard.stop()
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 5.0,
                    "HOLD after offboard stop", log)

        await action.land()
        await first(telemetry.subscribe_in_air, lambda a: not a, 60.0, "landed", log)
        await first(telemetry.subscribe_armed, lambda a: not a, 20.0, "disarmed", log)
    finally:
        if rec is not None:
            await rec.close()
        sdk.destroy()


def test_geofence_hold(sitl_factory, mavsdk_log):
    sitl = sitl_factory(speed=SPEED)
    asyncio.run(asyncio.wait_for(geofence_flow(sitl, mavsdk_log), 120.0))
