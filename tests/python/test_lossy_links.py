"""The vehicle behind a lossy link: `lossy-relay` (lossy-relay/src/lib.rs) between the SITL's
API link and the client, 20 % loss, 5 % duplication, 10 % reordering in both directions
(fixed seeds). The GCS link stays clean: a pymavlink monitor there records what the vehicle
really did (HEARTBEAT modes, STATUSTEXT).

- test_mavsdk_offboard_flow_over_lossy_link: MAVSDK (native 4.x) connect, health, arm,
  offboard start from the ground with a setpoint 2 m up, 3 m north and back, offboard stop,
  land, auto-disarm. The offboard watchdog must not trip (no "Failsafe: offboard setpoints
  lost", every GCS HEARTBEAT OFFBOARD while the script streams). A MAVSDK action that still
  fails after MAVSDK's own retries is tried again (at most 3 times, counted), as a robust
  script does.
- test_param_download_over_lossy_link: PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index
  for the missing ones (as QGroundControl and MAVProxy do) until the set is complete; every
  name, index, type and value (bitwise) equals a download over the clean GCS link.
- test_mission_upload_download_over_lossy_link: an upload of 31 items (every kind the vehicle
  accepts) with the client's timeouts resending what it sent last, and a download requesting
  each item until it comes; the downloaded items equal the uploaded ones in every field.
- test_log_download_over_lossy_link: a flight's ULog listed and downloaded through the relay
  (the list asked again after silence, lost LOG_DATA ranges asked again), byte for byte.
- test_duplicated_commands_handled_once: the relay duplicates every datagram to the vehicle
  (no loss), and each COMMAND_LONG is sent again 0.5 s later with the same confirmation (as
  MAVSDK retries after a lost ACK): arm, disarm, arm, takeoff, DO_SET_MODE POSCTL and HOLD,
  land. Each of the 4 copies gets an ACCEPTED COMMAND_ACK, and the vehicle changes state once
  (one STATUSTEXT of the change, the expected HEARTBEAT mode/armed state).
- test_duplicated_fly_trajectory_runs_once: the same for MAV_CMD_SMH_FLY_TRAJECTORY
  (rest-to-rest 4 m in 6 s, then the helix). It fails on the current firmware: a copy received
  after the trajectory started either restarts it (rest-to-rest: complete 6.5 s after the
  first copy instead of 6 s) or is refused with TEMPORARILY_REJECTED (helix, already moving).
- test_duplicated_mission_item_is_not_answered_twice: one MISSION_ITEM_INT received twice
  during an upload (clean link otherwise). It fails on the current firmware: the vehicle
  answers the stale copy with an immediate MISSION_REQUEST_INT, so every later request and
  item travels twice (and each further duplicate adds another copy).

The relay is target/release/lossy-relay ($LOSSY_RELAY overrides; built with cargo when
missing). Everything runs in real time (speed 1): MAVSDK's 0.5 s command timeouts and the
mission protocol's timers are wall-clock.

The flows (`mavsdk_offboard_flow`, `param_download`, `mission_round_trip`, `arm_with_retries`)
return what they counted and raise AssertionError when they fail; tools/lossy_report.py runs
them at other loss rates.
"""

import asyncio
import json
import math
import signal
import struct
import subprocess
import threading
import time
from pathlib import Path

import pytest

from mavsdk_wait import connect as mavsdk_connect, first
from conftest import (HOLD, LAND, OFFBOARD, POSCTL, TAKEOFF, MAV_CMD_SMH_FLY_TRAJECTORY,
                      cargo_binary,
                      free_udp_ports, is_armed, mode_of, recv_until, wait_heartbeat)

NAN = float("nan")

# The link of the tests: loss, duplication, reordering in both directions.
LOSS, DUP, REORDER = 0.2, 0.05, 0.1
SEED = 20240

# MAVLink ids used here.
CMD_ARM, CMD_TAKEOFF, CMD_LAND, CMD_SET_MODE = 400, 22, 21, 176
MAV_RESULT_ACCEPTED = 0
MISSION_T = 0
MISSION_ACCEPTED = 0
REAL32 = 9

# --------------------------------------------------------------------------- the relay

def relay_binary():
    """target/release/lossy-relay (or $LOSSY_RELAY); built once per session if missing."""
    return cargo_binary("lossy-relay", "LOSSY_RELAY", package="lossy-relay")


class LossyRelay:
    """`lossy-relay` in front of a SITL link: the SITL sends to `listen_port` (its link's
    default remote), the client listens on `client_port` (pymavlink `url`, MAVSDK
    `mavsdk_url`) and its answers go to `vehicle_port` (the link's bound port)."""

    def __init__(self, workdir, listen_port, vehicle_port, loss=LOSS, dup=DUP, reorder=REORDER,
                 seed=SEED, extra=(), binary=None):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        (self.client_port,) = free_udp_ports(1)
        self.stats_path = self.workdir / "relay-stats.json"
        self.cmd = [str(binary or relay_binary()),
                    "--listen", f"127.0.0.1:{listen_port}",
                    "--vehicle", f"127.0.0.1:{vehicle_port}",
                    "--client", f"127.0.0.1:{self.client_port}",
                    "--loss", str(loss), "--dup", str(dup), "--reorder", str(reorder),
                    "--seed", str(seed), "--stats", str(self.stats_path), *extra]
        self.url = f"udpin:127.0.0.1:{self.client_port}"
        self.mavsdk_url = f"udpin://127.0.0.1:{self.client_port}"
        self.stdout_path = self.workdir / "relay.stdout"
        self._out = open(self.stdout_path, "wb")
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.DEVNULL, stdout=self._out,
                                     stderr=subprocess.STDOUT)
        self.stats = None
        deadline = time.monotonic() + 10.0
        while "ready" not in self.output():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"lossy-relay did not start: {self.cmd}\n{self.output()}")
            time.sleep(0.02)

    def output(self):
        try:
            return self.stdout_path.read_text(errors="replace")
        except OSError:
            return ""

    def stop(self, timeout=10.0):
        """SIGTERM (the relay prints and writes its counts), then SIGKILL; returns the counts
        ({"to_client": {...}, "to_vehicle": {...}}) or None."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        if not self._out.closed:
            self._out.close()
        if self.stats is None and self.stats_path.is_file():
            self.stats = json.loads(self.stats_path.read_text())
        return self.stats


def relay_for(sitl, workdir, link="api", **kw):
    """A relay in front of one link of a running conftest.Sitl."""
    if link == "api":
        return LossyRelay(workdir, sitl.api_port, sitl.api_bind, **kw)
    return LossyRelay(workdir, sitl.gcs_port, sitl.gcs_bind, **kw)


def connect(url, source_system=255, source_component=190):
    from pymavlink import mavutil
    return mavutil.mavlink_connection(url, source_system=source_system,
                                      source_component=source_component)


@pytest.fixture
def lossy(sitl_factory, tmp_path):
    """lossy(speed=1, **relay options) -> (sitl, relay): a SITL with a relay on its API link."""
    relays = []

    def start(speed=1, **kw):
        sitl = sitl_factory(speed=speed)
        relay = relay_for(sitl, tmp_path / f"relay{len(relays)}", **kw)
        relays.append(relay)
        return sitl, relay

    yield start
    for r in relays:
        stats = r.stop()
        print(f"relay {r.cmd[1:]}: {stats}")


def assert_lossy(relay, loss=LOSS, min_in=(100, 10)):
    """The relay really dropped about `loss` of what crossed it (so the test ran lossy):
    at least min_in = (to-client, to-vehicle) datagrams, each direction's drop rate within
    5 sigma (+ 2 %) of `loss`."""
    stats = relay.stop()
    assert stats is not None, f"relay wrote no counts: {relay.output()}"
    for name, least in zip(("to_client", "to_vehicle"), min_in):
        s = stats[name]
        assert s["in"] >= least, f"{name}: only {s['in']} datagrams crossed the relay: {stats}"
        rate = s["dropped"] / s["in"]
        sigma = math.sqrt(loss * (1 - loss) / s["in"])
        assert abs(rate - loss) < 5 * sigma + 0.02, f"{name}: dropped {rate:.3f}: {stats}"
    return stats


# --------------------------------------------------------------------------- GCS monitor

class Monitor:
    """Reads the clean GCS link in a thread: HEARTBEATs (time, mode, armed) and STATUSTEXTs
    (time, text) of the autopilot."""

    def __init__(self, url):
        self.conn = connect(url, source_system=254)
        self.heartbeats = []
        self.texts = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            m = self.conn.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True,
                                     timeout=0.2)
            if m is None or m.get_srcComponent() != 1:
                continue
            now = time.monotonic()
            if m.get_type() == "HEARTBEAT":
                self.heartbeats.append((now, mode_of(m), is_armed(m)))
            else:
                self.texts.append((now, m.text))

    def texts_since(self, t0, word=None):
        return [text for t, text in list(self.texts)
                if t >= t0 and (word is None or word in text)]

    def wait_text(self, word, since, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for t, text in list(self.texts):
                if t >= since and word in text:
                    return t
            time.sleep(0.02)
        return None

    def wait_heartbeat(self, cond, since, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for t, mode, armed in list(self.heartbeats):
                if t >= since and cond(mode, armed):
                    return t
            time.sleep(0.02)
        return None

    def close(self):
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()


# --------------------------------------------------------------------------- MAVSDK offboard

class MavsdkLog:
    """MAVSDK's log lines; counts those about retries and timeouts."""

    WORDS = ("retr", "timeout", "timed out", "resend")

    def __init__(self):
        self.lines = []

    def __call__(self, level, message, file, line):
        self.lines.append((level.name, message))
        return True  # keep them off the console

    def retries(self):
        return [m for _, m in self.lines if any(w in m.lower() for w in self.WORDS)]

    def heartbeat_timeouts(self):
        """MAVSDK's "Heartbeats from system 1 timed out" (3 s without one: disconnected)."""
        return sum("heartbeats from system" in m.lower() and "timed out" in m.lower()
                   for _, m in self.lines)


async def robust(what, call, counts, attempts=3):
    """await call(); a MAVSDK error (after MAVSDK's own retries) is retried, counted."""
    from mavsdk.exceptions import MavsdkError
    errors = []
    for _ in range(attempts):
        try:
            return await call()
        except MavsdkError as e:
            errors.append(str(e))
            counts["app_retries"] = counts.get("app_retries", 0) + 1
            counts.setdefault("failures", []).append(f"{what}: {errors[-1]}")
            await asyncio.sleep(0.2)
    raise AssertionError(f"{what} failed {attempts} times: "
                         f"{[e.split(';')[0] for e in errors]}")


async def mavsdk_offboard_flow(url, monitor, north=3.0, up=2.0, counts=None):
    """Connect, arm, offboard from the ground to `up` m, `north` m and back, stop, land,
    auto-disarm. Returns counts (filled in `counts` if given, also when it fails); the
    offboard window (start, stop) is in counts["window"]."""
    from mavsdk import logging as mavsdk_logging
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
    from mavsdk.plugins.offboard import PositionNedYaw

    counts = {} if counts is None else counts
    counts["app_retries"] = 0
    log = MavsdkLog()
    mavsdk_logging.log_subscribe(log)
    sdk, system = await mavsdk_connect(url)
    try:
        action, offboard, telemetry = ActionAsync(system), OffboardAsync(system), \
            TelemetryAsync(system)
        await first(telemetry.subscribe_health,
                    lambda h: h.is_local_position_ok and h.is_armable, 20.0, "armable")
        await robust("arm", action.arm, counts)
        await first(telemetry.subscribe_armed, lambda a: a, 5.0, "armed")
        pv = await first(telemetry.subscribe_position_velocity_ned, lambda pv: True, 5.0,
                         "position")
        n0, e0 = pv.position.north_m, pv.position.east_m
        d0 = pv.position.down_m

        async def goto(n, e, d, tol=0.15, timeout=30.0):
            target = (n, e, d)
            await offboard.set_position_ned(PositionNedYaw(n, e, d, 0.0))
            await first(telemetry.subscribe_position_velocity_ned,
                        lambda pv: math.dist((pv.position.north_m, pv.position.east_m,
                                              pv.position.down_m), target) < tol
                        and math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s,
                                       pv.velocity.down_m_s) < 0.2,
                        timeout, f"position {target}")
            assert await offboard.is_active(), "MAVSDK stopped its offboard stream"

        # The initial setpoint (MAVSDK streams it before and after start), then OFFBOARD.
        await offboard.set_position_ned(PositionNedYaw(n0, e0, d0 - up, 0.0))
        await robust("offboard start", offboard.start, counts)
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.OFFBOARD, 5.0,
                    "OFFBOARD")
        start = time.monotonic()
        await goto(n0, e0, d0 - up)
        await goto(n0 + north, e0, d0 - up)
        await goto(n0, e0, d0 - up)
        counts["window"] = (start, time.monotonic())
        await robust("offboard stop", offboard.stop, counts)
        await first(telemetry.subscribe_flight_mode, lambda m: m == FlightMode.HOLD, 5.0,
                    "HOLD after offboard stop")
        await robust("land", action.land, counts)
        await first(telemetry.subscribe_in_air, lambda a: not a, 30.0, "landed")
        await first(telemetry.subscribe_armed, lambda a: not a, 15.0, "auto-disarm")
    finally:
        sdk.destroy()
        mavsdk_logging.log_unsubscribe()
        counts["heartbeat_timeouts"] = log.heartbeat_timeouts()
        counts["mavsdk_retry_lines"] = len(log.retries())
        counts["mavsdk_log"] = log.retries()[-10:]
    # What the vehicle did, seen on the clean link.
    lost = [t for t in monitor.texts_since(0.0, "offboard setpoints lost")]
    assert not lost, f"the offboard watchdog tripped: {lost}"
    t0, t1 = counts["window"]
    modes = [(round(t - t0, 2), m) for t, m, _ in list(monitor.heartbeats) if t0 <= t <= t1]
    assert modes, "no HEARTBEAT on the GCS link during the offboard flight"
    assert all(m == OFFBOARD for _, m in modes), f"left OFFBOARD while streaming: {modes}"
    return counts


# --------------------------------------------------------------------------- parameters

def param_download(conn, timeout=60.0, quiet=0.3, batch=10):
    """PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for the missing ones whenever no
    PARAM_VALUE came for `quiet` s; returns ({index: PARAM_VALUE}, counts)."""
    counts = {"list_requests": 1, "re_requests": 0, "rounds": 0, "duplicates": 0}
    conn.mav.param_request_list_send(1, 1)
    got, count = {}, None
    deadline = time.monotonic() + timeout
    while count is None or len(got) < count:
        assert time.monotonic() < deadline, \
            f"parameter download incomplete after {timeout:.0f} s: {len(got)} of {count} ({counts})"
        m = recv_until(conn, "PARAM_VALUE", quiet)
        if m is not None:
            if count is None:
                count = m.param_count
            assert m.param_count == count, f"param_count changed: {m}"
            if 0 <= m.param_index < count:
                if m.param_index in got:
                    counts["duplicates"] += 1
                    assert got[m.param_index].param_id == m.param_id, (got[m.param_index], m)
                got[m.param_index] = m
            continue
        counts["rounds"] += 1
        if count is None:
            conn.mav.param_request_list_send(1, 1)
            counts["list_requests"] += 1
            continue
        for i in [i for i in range(count) if i not in got][:batch]:
            conn.mav.param_request_read_send(1, 1, b"", i)
            counts["re_requests"] += 1
    counts["count"] = count
    return got, counts


def param_bits(m):
    return (m.param_id, m.param_type, struct.pack("<f", m.param_value))


# --------------------------------------------------------------------------- missions

LAT0, LON0, ALT0 = 47.3977420, 8.5455940, 488.0
M_PER_DEG = math.pi / 180.0 * 6371000.0


def geo_e7(north, east):
    lat = LAT0 + north / M_PER_DEG
    lon = LON0 + east / (M_PER_DEG * math.cos(math.radians(LAT0)))
    return round(lat * 1e7), round(lon * 1e7)


def mission_plan(n_waypoints=20):
    """(command, frame, p1..p4, x, y, z, autocontinue) items of every accepted kind, then
    waypoints around home."""
    def wp(n, e, alt, hold=0.0, radius=0.0, yaw=NAN, frame=6, command=16, auto=1):
        x, y = geo_e7(n, e)
        return (command, frame, hold, radius, 0.0, yaw, x, y, alt, auto)
    plan = [
        wp(0, 0, 3.0, frame=3, command=22),
        wp(5, 0, 4.0, radius=1.5),
        (178, 2, 1.0, 3.0, -1.0, 0.0, 0, 0, 0.0, 1),
        wp(5, 5, ALT0 + 5.5, hold=2.0, yaw=90.0, frame=5, auto=0),
        wp(0, 5, ALT0 + 4.0, hold=3.0, frame=0, command=19),
        (93, 2, 1.5, -1.0, -1.0, -1.0, 0, 0, 0.0, 1),
        (177, 2, 1.0, 2.0, NAN, NAN, 0, 0, 0.0, 1),
        (MAV_CMD_SMH_FLY_TRAJECTORY, 2, 1.0, NAN, NAN, NAN, 0, 0, 0.0, 1),
    ]
    for k in range(n_waypoints):
        a = 2 * math.pi * k / n_waypoints
        plan.append(wp(8 * math.cos(a), 8 * math.sin(a), 3.0 + 0.1 * k, hold=0.5 * (k % 3),
                       radius=0.5 + 0.1 * k))
    plan += [wp(2, 2, 4.0, command=17), (20, 2, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0, 1),
             (21, 6, 0.0, 0.0, 0.0, NAN, 0, 0, 0.0, 1)]
    return plan


def send_item(conn, seq, it):
    command, frame, p1, p2, p3, p4, x, y, z, auto = it
    conn.mav.mission_item_int_send(1, 1, seq, frame, command, 1 if seq == 0 else 0, auto,
                                   p1, p2, p3, p4, x, y, z, MISSION_T)


def for_me(conn, m):
    return (m.target_system, m.target_component) == (conn.mav.srcSystem, conn.mav.srcComponent) \
        and getattr(m, "mission_type", 0) == MISSION_T


def mission_upload(conn, items, timeout=60.0, resend_after=0.5):
    """MISSION_COUNT, the requested items, the final ACK. Whenever nothing comes for
    `resend_after` s, what was sent last (the COUNT, or the last item: the vehicle acks a
    repeated last item again) is sent again. Returns (MISSION_ACK, counts)."""
    counts = {"count_resends": 0, "item_resends": 0, "re_requests": 0}
    conn.mav.mission_count_send(1, 1, len(items), mission_type=MISSION_T)
    sent, last = set(), None
    deadline = time.monotonic() + timeout
    while True:
        assert time.monotonic() < deadline, \
            f"upload stalled after {timeout:.0f} s: sent {len(sent)} of {len(items)} ({counts})"
        m = recv_until(conn, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                       resend_after, lambda m: for_me(conn, m))
        if m is None:
            if last is None:
                conn.mav.mission_count_send(1, 1, len(items), mission_type=MISSION_T)
                counts["count_resends"] += 1
            else:
                send_item(conn, last, items[last])
                counts["item_resends"] += 1
            continue
        if m.get_type() == "MISSION_ACK":
            if m.type == MISSION_ACCEPTED and len(sent) < len(items):
                continue  # a stale ACK (an earlier transfer); ours is not complete
            assert m.type == MISSION_ACCEPTED, f"upload refused: {m} ({counts})"
            return m, counts
        assert m.get_type() == "MISSION_REQUEST_INT", f"legacy request: {m}"
        assert 0 <= m.seq < len(items), f"request out of range: {m}"
        if m.seq in sent:
            counts["re_requests"] += 1
        sent.add(m.seq)
        last = m.seq
        send_item(conn, m.seq, items[m.seq])


def mission_download(conn, timeout=60.0, resend_after=0.5):
    """REQUEST_LIST until a COUNT, REQUEST_INT each item until it comes, the final ACK.
    Returns ([MISSION_ITEM_INT], counts)."""
    counts = {"list_resends": 0, "item_resends": 0}
    deadline = time.monotonic() + timeout

    def ask(send, types, cond, key):
        while True:
            assert time.monotonic() < deadline, f"download stalled after {timeout:.0f} s ({counts})"
            send()
            m = recv_until(conn, types, resend_after, lambda m: for_me(conn, m) and cond(m))
            if m is not None:
                return m
            counts[key] += 1

    count = ask(lambda: conn.mav.mission_request_list_send(1, 1, MISSION_T), "MISSION_COUNT",
                lambda m: True, "list_resends")
    got = []
    for seq in range(count.count):
        got.append(ask(lambda: conn.mav.mission_request_int_send(1, 1, seq, MISSION_T),
                       "MISSION_ITEM_INT", lambda m: m.seq == seq, "item_resends"))
    conn.mav.mission_ack_send(1, 1, MISSION_ACCEPTED, MISSION_T)
    return got, counts


def same_f32(a, b):
    fa, fb = struct.pack("<f", a), struct.pack("<f", b)
    return fa == fb or (math.isnan(a) and math.isnan(b))


def assert_items(got, items):
    assert len(got) == len(items), f"{len(got)} items downloaded, {len(items)} uploaded"
    for seq, (m, it) in enumerate(zip(got, items)):
        command, frame, p1, p2, p3, p4, x, y, z, auto = it
        where = f"item {seq}: {m} vs uploaded {it}"
        assert (m.seq, m.command, m.frame, m.autocontinue, m.x, m.y) == \
            (seq, command, frame, auto, x, y), where
        for got_v, want in ((m.param1, p1), (m.param2, p2), (m.param3, p3), (m.param4, p4),
                            (m.z, z)):
            assert same_f32(got_v, want), where


def mission_round_trip(conn, items):
    ack, up = mission_upload(conn, items)
    got, down = mission_download(conn)
    assert_items(got, items)
    return {"upload": up, "download": down, "opaque_id": getattr(ack, "opaque_id", None)}


# --------------------------------------------------------------------------- commands

def arm_with_retries(conn, arm=True, attempts=10, period=0.5):
    """COMMAND_LONG ARM/DISARM (confirmation 0, as MAVSDK) every `period` s until an ACCEPTED
    ACK, then the HEARTBEAT shows it. Returns counts."""
    counts = {"sends": 0, "acks": 0}
    for _ in range(attempts):
        conn.mav.command_long_send(1, 1, CMD_ARM, 0, 1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0)
        counts["sends"] += 1
        ack = recv_until(conn, "COMMAND_ACK", period, lambda m: m.command == CMD_ARM)
        if ack is not None:
            counts["acks"] += 1
            assert ack.result == MAV_RESULT_ACCEPTED, f"{'arm' if arm else 'disarm'}: {ack}"
            break
    else:
        raise AssertionError(f"no ACK for {'arm' if arm else 'disarm'} in {attempts} sends")
    hb = wait_heartbeat(conn, 10.0, lambda m: is_armed(m) == arm)
    assert hb is not None, f"ACK but no {'armed' if arm else 'disarmed'} HEARTBEAT"
    return counts


def send_with_retry(conn, command, params, gap=0.5, wait=1.0):
    """The same COMMAND_LONG (confirmation 0) twice, `gap` s apart; returns the ACK results of
    that command received until `wait` s after the second."""
    p = list(params) + [0.0] * (7 - len(params))
    results = []
    conn.mav.command_long_send(1, 1, command, 0, *p)
    t0 = time.monotonic()
    for until in (t0 + gap, t0 + gap + wait):
        while True:
            left = until - time.monotonic()
            if left <= 0:
                break
            m = recv_until(conn, "COMMAND_ACK", left, lambda m: m.command == command)
            if m is not None:
                results.append(m.result)
        if until == t0 + gap:
            conn.mav.command_long_send(1, 1, command, 0, *p)
    return t0, results


# --------------------------------------------------------------------------- tests

mavsdk = pytest.importorskip("mavsdk")


def test_mavsdk_offboard_flow_over_lossy_link(lossy):
    sitl, relay = lossy(seed=SEED)
    monitor = Monitor(sitl.gcs_url)
    try:
        counts = asyncio.run(asyncio.wait_for(
            mavsdk_offboard_flow(relay.mavsdk_url, monitor), 120.0))
    finally:
        monitor.close()
    print(f"offboard flow: {counts}")
    assert_lossy(relay)


def test_param_download_over_lossy_link(lossy):
    sitl, relay = lossy(seed=SEED + 1)
    conn = connect(relay.url)
    try:
        assert wait_heartbeat(conn, 10.0) is not None, "no HEARTBEAT through the relay"
        lossy_params, counts = param_download(conn)
    finally:
        conn.close()
    print(f"lossy parameter download: {counts}")
    assert counts["re_requests"] > 0, f"nothing was lost? {counts}"
    clean = sitl.connect("gcs")
    clean_params, clean_counts = param_download(clean, quiet=1.0)
    assert clean_counts["re_requests"] == 0, f"the clean link lost parameters: {clean_counts}"
    assert len(lossy_params) == len(clean_params)
    for i, m in clean_params.items():
        assert param_bits(lossy_params[i]) == param_bits(m), \
            f"index {i}: lossy {lossy_params[i]} vs clean {m}"
    assert_lossy(relay)


def test_mission_upload_download_over_lossy_link(lossy):
    sitl, relay = lossy(seed=SEED + 2)
    conn = connect(relay.url)
    try:
        assert wait_heartbeat(conn, 10.0) is not None, "no HEARTBEAT through the relay"
        items = mission_plan()
        counts = mission_round_trip(conn, items)
    finally:
        conn.close()
    print(f"mission round trip over the lossy link: {counts}")
    # And the plan on the vehicle is the one a clean link sees too.
    clean = sitl.connect("gcs")
    # (Its first REQUEST_LIST may meet the lossy client's download still open on the vehicle,
    # when our final MISSION_ACK was lost: the vehicle is busy until its transfer times out.)
    got, clean_counts = mission_download(clean)
    assert_items(got, items)
    print(f"clean download: {clean_counts}")
    assert_lossy(relay)


@pytest.fixture
def duplicating(lossy):
    """A SITL whose API link duplicates every datagram to the vehicle (nothing lost or
    reordered), a pymavlink client on it and a monitor on the clean GCS link."""
    sitl, relay = lossy(loss=0, dup=0, reorder=0, extra=["--to-vehicle-dup", "1"])
    conn = connect(relay.url)
    monitor = Monitor(sitl.gcs_url)
    assert wait_heartbeat(conn, 10.0) is not None, "no HEARTBEAT through the relay"
    yield sitl, relay, conn, monitor
    monitor.close()
    conn.close()


def check_once(conn, monitor, what, command, params, text, state=None, state_timeout=3.0):
    """Sends `command` twice 0.5 s apart (each copy doubled by the relay): 4 ACCEPTED ACKs,
    `text` reported once, and the HEARTBEAT state(mode, armed) reached."""
    t0, results = send_with_retry(conn, command, params)
    assert results == [MAV_RESULT_ACCEPTED] * 4, \
        f"{what}: expected 4 ACCEPTED ACKs (2 sends, each received twice), got {results}"
    if state is not None:
        assert monitor.wait_heartbeat(state, t0, state_timeout) is not None, \
            f"{what}: the vehicle did not reach the expected state"
    time.sleep(0.2)
    texts = monitor.texts_since(t0, text)
    assert len(texts) == 1, f"{what}: '{text}' reported {len(texts)} times: " \
                            f"{monitor.texts_since(t0)}"


def test_duplicated_commands_handled_once(duplicating):
    sitl, relay, conn, monitor = duplicating
    check_once(conn, monitor, "arm", CMD_ARM, (1,), "Armed", lambda m, a: a)
    check_once(conn, monitor, "disarm", CMD_ARM, (0,), "Disarmed", lambda m, a: not a)
    check_once(conn, monitor, "arm again", CMD_ARM, (1,), "Armed", lambda m, a: a)
    t0 = time.monotonic()
    check_once(conn, monitor, "takeoff", CMD_TAKEOFF, (NAN,) * 7, "Mode: TAKEOFF",
               lambda m, a: m == TAKEOFF)
    assert monitor.wait_text("Takeoff complete", t0, 30.0) is not None, "takeoff not complete"
    assert monitor.wait_heartbeat(lambda m, a: m == HOLD, t0, 5.0) is not None
    assert len(monitor.texts_since(t0, "Takeoff complete")) == 1
    check_once(conn, monitor, "DO_SET_MODE POSCTL", CMD_SET_MODE, (1, *POSCTL), "Mode: POSCTL",
               lambda m, a: m == POSCTL)
    check_once(conn, monitor, "DO_SET_MODE HOLD", CMD_SET_MODE, (1, *HOLD), "Mode: HOLD",
               lambda m, a: m == HOLD)
    t0 = time.monotonic()
    check_once(conn, monitor, "land", CMD_LAND, (NAN,) * 7, "Mode: LAND", lambda m, a: m == LAND)
    assert monitor.wait_heartbeat(lambda m, a: not a, t0, 30.0) is not None, "no auto-disarm"
    assert len(monitor.texts_since(t0, "Disarmed")) == 1
    assert len(monitor.texts_since(t0, "Landing detected")) == 1
    stats = relay.stop()
    assert stats["to_vehicle"]["duplicated"] == stats["to_vehicle"]["in"] > 0, stats


def test_duplicated_fly_trajectory_runs_once(duplicating):
    """MAV_CMD_SMH_FLY_TRAJECTORY received again (a network duplicate, a retry after a lost
    ACK) must neither restart the trajectory nor be refused."""
    sitl, relay, conn, monitor = duplicating
    problems = []
    check_once(conn, monitor, "arm", CMD_ARM, (1,), "Armed", lambda m, a: a)
    t0 = time.monotonic()
    check_once(conn, monitor, "takeoff", CMD_TAKEOFF, (NAN,) * 7, "Mode: TAKEOFF")
    assert monitor.wait_text("Takeoff complete", t0, 30.0) is not None, "takeoff not complete"
    time.sleep(1.0)

    # Rest-to-rest 4 m north in 6 s: complete 6 s after the first copy was accepted.
    duration = 6.0
    t0, results = send_with_retry(conn, MAV_CMD_SMH_FLY_TRAJECTORY,
                                  (2, duration, 0, NAN, 4.0, 0.0, -2.5), wait=3.0)
    done = monitor.wait_text("Trajectory complete", t0, duration + 5.0)
    assert done is not None, "rest-to-rest trajectory never completed"
    took = done - t0
    if results != [MAV_RESULT_ACCEPTED] * 4:
        problems.append(f"rest-to-rest: ACK results of the 4 copies {results}, "
                        f"expected 4 x ACCEPTED")
    if not took < duration + 0.25:
        problems.append(f"rest-to-rest of {duration} s completed {took:.2f} s after the first "
                        f"copy: the retry 0.5 s later restarted it")
    starts = monitor.texts_since(t0, "Mode: TRAJECTORY")
    if len(starts) != 1:
        problems.append(f"rest-to-rest: 'Mode: TRAJECTORY' {len(starts)} times")
    time.sleep(0.5)

    # The helix (climbs at once): the retry comes while the vehicle moves.
    t0, results = send_with_retry(conn, MAV_CMD_SMH_FLY_TRAJECTORY, (1,), wait=3.0)
    if results != [MAV_RESULT_ACCEPTED] * 4:
        problems.append(f"helix: MAV_RESULTs of the 4 copies {results} (0 = ACCEPTED, "
                        f"1 = TEMPORARILY_REJECTED), expected 4 x ACCEPTED: a client whose "
                        f"first ACK was lost must not be told its running trajectory was "
                        f"refused (STATUSTEXT: {monitor.texts_since(t0)})")
    conn.mav.command_long_send(1, 1, CMD_SET_MODE, 0, 1, *HOLD, 0, 0, 0, 0)
    conn.mav.command_long_send(1, 1, CMD_LAND, 0, *(NAN,) * 7)
    assert monitor.wait_heartbeat(lambda m, a: not a, t0, 60.0) is not None, "no auto-disarm"
    assert not problems, "SMH_FLY_TRAJECTORY is not idempotent:\n" + "\n".join(problems)


def test_duplicated_mission_item_is_not_answered_twice(sitl_factory):
    """One duplicated MISSION_ITEM_INT (a network duplicate) during an upload: the vehicle
    must not answer the stale copy with a request of its own (the 250 ms timer re-requests
    what is really missing), or every later request and item travels twice (the "Sorcerer's
    Apprentice" of TFTP, RFC 1123 4.2.3.1), and each further duplicate adds another copy.
    Clean link, the client sends item 2 twice and answers every request once."""
    sitl = sitl_factory(speed=1)
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None
    items = mission_plan()
    conn.mav.mission_count_send(1, 1, len(items), mission_type=MISSION_T)
    requests = {}
    acks = []
    deadline = time.monotonic() + 10.0
    duplicated = False
    while time.monotonic() < deadline:
        m = recv_until(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"], 1.0,
                       lambda m: for_me(conn, m))
        if m is None:
            break
        if m.get_type() == "MISSION_ACK":
            acks.append(m.type)
            continue
        requests[m.seq] = requests.get(m.seq, 0) + 1
        send_item(conn, m.seq, items[m.seq])
        if m.seq == 2 and not duplicated:
            duplicated = True
            send_item(conn, m.seq, items[m.seq])
    assert acks and acks[0] == MISSION_ACCEPTED, f"upload not accepted: {acks}"
    twice = sorted(seq for seq, n in requests.items() if n > 1)
    assert not twice, (f"after one duplicated item 2, items {twice} were requested more than "
                       f"once ({sum(requests.values())} requests for {len(items)} items, "
                       f"{len(acks)} final ACKs): the vehicle answers a stale item with an "
                       f"immediate MISSION_REQUEST_INT (firmware/mission/src/protocol.rs "
                       f"on_item, 'seq != u.next')")


def test_log_download_over_lossy_link(lossy):
    """LOG_REQUEST_LIST / LOG_REQUEST_DATA through the relay, as MAVProxy's log module and
    MAVSDK do it (the list asked again after silence, the lost LOG_DATA ranges asked again):
    the log arrives byte for byte."""
    from test_flight_log import download, entries, short_flights
    sitl, relay = lossy(seed=SEED + 6)
    clean = sitl.connect("gcs")
    assert wait_heartbeat(clean, 10.0) is not None
    short_flights(clean, 1)
    files = sorted((sitl.workdir / "sitl-data").glob("log/*/*.ulg"))
    assert len(files) == 1, files
    conn = connect(relay.url)
    try:
        assert wait_heartbeat(conn, 10.0) is not None, "no HEARTBEAT through the relay"
        listed = entries(conn)
        assert [e.size for e in listed] == [files[0].stat().st_size], listed
        t0 = time.monotonic()
        got, rounds = download(conn, listed[0])
        took = time.monotonic() - t0
    finally:
        conn.close()
    print(f"lossy log download: {len(got)} B in {took:.1f} s, {rounds} rounds of re-requests")
    assert got == files[0].read_bytes(), f"{len(got)} of {files[0].stat().st_size} bytes"
    assert rounds > 0, "nothing was lost?"
    assert_lossy(relay, min_in=(50, 5))
