"""The mission, geofence and rally-point protocol (docs/missions.md) with raw
pymavlink against a real `sim-bridge sitl`, each test on its own SITL, PX4 conventions:

- transfers: upload/download round trip of mixed items (MISSION_ITEM_INT, every field), the
  legacy MISSION_ITEM / MISSION_REQUEST, downloads served in any order, a dropped item
  re-requested every 250 ms (wall clock), an upload abandoned after 5 s of silence with the old
  plan kept, bad items refused with their MAV_MISSION_RESULT and the old plan kept, NO_SPACE,
  busy for a second client, the repeated last item re-acked, MISSION_CLEAR_ALL and COUNT 0;
- execution: MISSION_START / DO_SET_MODE AUTO.MISSION without a mission denied with a
  STATUSTEXT, MISSION_START to completion with MISSION_CURRENT progress (climb to
  MIS_TAKEOFF_ALT first, a fly-through corner, DO_CHANGE_SPEED, NAV_DELAY), a zig-zag repeated by
  DO_JUMP, pause (HOLD) and resume, DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT, an RTL item
  that lands at the nearest rally point;
- geofence: fence and rally round trips, a mission with a waypoint or a leg outside the fence
  (zones or GF_MAX_VER_DIST) denied, an offboard setpoint outside refused, a predicted breach
  that holds inside (GF_ACTION 2);
- the GCS link-loss failsafe (NAV_DLL_ACT) and the capabilities in AUTOPILOT_VERSION /
  PROTOCOL_VERSION.

Every wait has a deadline. The re-request period, the 5 s upload timeout and the link-loss
timeout are wall-clock contracts; everything else only depends on vehicle time, so the SITLs
run at 10x real time except the link-loss one (real time). In the flying tests the heavy
telemetry streams are turned down (SMH_RATE_* parameters) so that the client keeps up at 10x.

Geometry: local NED offsets from PX4 SITL's default home (47.3977420, 8.5455940, 488 m) become
latitude/longitude on a sphere of R = 6371 km (111194.9 m per degree of latitude, cos(lat0)
for longitude), as the vehicle converts them.
"""

import math
import struct
import time
from collections import namedtuple

import os

import pytest

from conftest import (HOLD, MISSION, MAV_CMD_SMH_FLY_TRAJECTORY, MAV_RESULT_ACCEPTED, OFFBOARD,
                      RTL, Streamer, arm, command_long, command_ok, is_armed, mode_of,
                      recv_until, set_mode, wait_armed, wait_heartbeat, wait_mode,
                      wait_position)

NAN = float("nan")
INF = float("inf")

# Home (PX4 SITL default) and the vehicle's spherical conversion.
LAT0, LON0, ALT0 = 47.3977420, 8.5455940, 488.0
M_PER_DEG = math.pi / 180.0 * 6371000.0  # 111194.93 m per degree of latitude

# MAV_MISSION_TYPE
MISSION_T, FENCE_T, RALLY_T, ALL_T = 0, 1, 2, 255
# MAV_MISSION_RESULT
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE = 0, 1, 2, 3, 4
INVALID_PARAM1, INVALID_PARAM2, INVALID_PARAM3, INVALID_PARAM4 = 6, 7, 8, 9
INVALID_PARAM5_X, INVALID_PARAM6_Y, INVALID_PARAM7, INVALID_SEQUENCE = 10, 11, 12, 13
# MISSION_CURRENT.mission_state
NO_MISSION, NOT_STARTED, ACTIVE, PAUSED, COMPLETE = 1, 2, 3, 4, 5
# MAV_FRAME
F_GLOBAL, F_LOCAL_NED, F_MISSION, F_REL, F_GLOBAL_INT, F_REL_INT = 0, 1, 2, 3, 5, 6
# MAV_CMD
WAYPOINT, LOITER_UNLIM, LOITER_TIME, RTL_CMD, LAND, TAKEOFF = 16, 17, 19, 20, 21, 22
DELAY, DO_JUMP, DO_CHANGE_SPEED, DO_SET_MISSION_CURRENT, MISSION_START = 93, 177, 178, 224, 300
FENCE_POLY_INC, FENCE_POLY_EXC, FENCE_CIRCLE_INC, FENCE_CIRCLE_EXC = 5001, 5002, 5003, 5004
RALLY_POINT = 5100
REQUEST_MESSAGE = 512
# MAV_RESULT
DENIED, UNSUPPORTED_CMD, FAILED = 2, 3, 4
# PARAM_SET types
REAL32, INT32 = 9, 6

CAPACITY = {MISSION_T: 100, FENCE_T: 64, RALLY_T: 16}

Item = namedtuple("Item", "command frame p1 p2 p3 p4 x y z autocontinue")


def item(command, frame=F_MISSION, p=(0.0, 0.0, 0.0, 0.0), x=0, y=0, z=0.0, autocontinue=1):
    return Item(command, frame, *p, x, y, z, autocontinue)


def geo(north, east):
    """(lat, lon) in degrees of a local NED offset from home."""
    lat = LAT0 + north / M_PER_DEG
    lon = LON0 + east / (M_PER_DEG * math.cos(math.radians(LAT0)))
    return lat, lon


def geo_e7(north, east):
    lat, lon = geo(north, east)
    return round(lat * 1e7), round(lon * 1e7)


def wp(north, east, alt, hold=0.0, radius=0.0, yaw=NAN, frame=F_REL_INT, command=WAYPOINT,
       autocontinue=1):
    """A position item at a local offset; alt is above home for frames 3/6, else AMSL."""
    x, y = geo_e7(north, east)
    return item(command, frame, (hold, radius, 0.0, yaw), x, y, alt, autocontinue)


def f32(v):
    return struct.unpack("<f", struct.pack("<f", v))[0]


def same_f32(got, expected):
    e = f32(expected)
    return (math.isnan(got) and math.isnan(e)) or got == e


def int_bits(value):
    """An INT32 parameter's value as PX4 puts it into the float field (bytewise)."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


# --------------------------------------------------------------------------- protocol helpers

def for_me(conn, m):
    return m.target_system == conn.mav.srcSystem and m.target_component == conn.mav.srcComponent


def send_item(conn, seq, it, mission_type=MISSION_T, legacy=False, target_component=1,
              current=None):
    cur = (1 if seq == 0 else 0) if current is None else current
    if legacy:
        if it.frame in (F_GLOBAL, F_REL, F_GLOBAL_INT, F_REL_INT):
            x, y = it.x * 1e-7, it.y * 1e-7
        else:
            x, y = float(it.x), float(it.y)
        conn.mav.mission_item_send(1, target_component, seq, it.frame, it.command, cur,
                                   it.autocontinue, it.p1, it.p2, it.p3, it.p4, x, y, it.z,
                                   mission_type)
    else:
        conn.mav.mission_item_int_send(1, target_component, seq, it.frame, it.command, cur,
                                       it.autocontinue, it.p1, it.p2, it.p3, it.p4, it.x, it.y,
                                       it.z, mission_type)


def mission_reply(conn, types, mission_type, timeout, cond=None):
    """The next mission message of `types` addressed to this client for `mission_type`."""
    return recv_until(conn, types, timeout,
                      lambda m: for_me(conn, m) and m.mission_type == mission_type
                      and (cond is None or cond(m)))


def upload(conn, items, mission_type=MISSION_T, legacy=False, target_component=1, timeout=10.0):
    """Uploads items; returns (MISSION_ACK, [requested seqs]). Fails if it stalls."""
    conn.mav.mission_count_send(1, target_component, len(items), mission_type)
    requests = []
    deadline = time.monotonic() + timeout
    while True:
        m = mission_reply(conn, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                          mission_type, deadline - time.monotonic())
        assert m is not None, (f"upload of {len(items)} items (type {mission_type}) stalled "
                               f"after requests {requests} (last seen: "
                               f"{conn.messages.get('MISSION_REQUEST_INT')}, "
                               f"{conn.messages.get('MISSION_ACK')})")
        if m.get_type() == "MISSION_ACK":
            return m, requests
        assert m.get_type() == "MISSION_REQUEST_INT", f"vehicle sent a legacy request: {m}"
        requests.append(m.seq)
        assert 0 <= m.seq < len(items), f"request out of range: {m}"
        send_item(conn, m.seq, items[m.seq], mission_type, legacy, target_component)


def in_order(requests, n):
    """The requests asked for 0..n-1 in order (a timer re-request may repeat one)."""
    return sorted(set(requests)) == list(range(n)) and requests == sorted(requests)


def upload_ok(conn, items, mission_type=MISSION_T, **kw):
    ack, requests = upload(conn, items, mission_type, **kw)
    assert ack.type == ACCEPTED, f"upload of {len(items)} items refused: {ack}"
    assert ack.opaque_id != 0, f"ACCEPTED without an opaque_id: {ack}"
    return ack


def request_count(conn, mission_type=MISSION_T, target_component=1):
    conn.mav.mission_request_list_send(1, target_component, mission_type)
    m = mission_reply(conn, "MISSION_COUNT", mission_type, 3.0)
    assert m is not None, (f"no MISSION_COUNT to us for REQUEST_LIST type {mission_type} "
                           f"(last MISSION_COUNT seen: {conn.messages.get('MISSION_COUNT')})")
    return m


def request_item(conn, seq, mission_type=MISSION_T, legacy=False):
    """One item by MISSION_REQUEST_INT (or the legacy MISSION_REQUEST)."""
    if legacy:
        conn.mav.mission_request_send(1, 1, seq, mission_type)
    else:
        conn.mav.mission_request_int_send(1, 1, seq, mission_type)
    m = mission_reply(conn, ["MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"], mission_type,
                      3.0, lambda m: m.get_type() == "MISSION_ACK" or m.seq == seq)
    name = "MISSION_REQUEST" if legacy else "MISSION_REQUEST_INT"
    assert m is not None, (f"no answer to {name} seq {seq} type {mission_type} (last seen: "
                           f"{conn.messages.get('MISSION_ITEM_INT')}, "
                           f"{conn.messages.get('MISSION_ITEM')}, "
                           f"{conn.messages.get('MISSION_ACK')})")
    want = "MISSION_ITEM" if legacy else "MISSION_ITEM_INT"
    assert m.get_type() == want, f"request seq {seq} (legacy={legacy}): expected {want}, got {m}"
    return m


def download(conn, mission_type=MISSION_T, legacy=False):
    """REQUEST_LIST, every item in order, final ACK; returns (MISSION_COUNT, [items])."""
    count = request_count(conn, mission_type)
    got = [request_item(conn, seq, mission_type, legacy) for seq in range(count.count)]
    conn.mav.mission_ack_send(1, 1, ACCEPTED, mission_type, count.opaque_id)
    return count, got


def assert_item(got, exp, seq, mission_type=MISSION_T, current=None):
    """A downloaded MISSION_ITEM_INT equals the uploaded item in every field."""
    where = f"type {mission_type} item {seq}: {got}"
    assert got.get_type() == "MISSION_ITEM_INT", where
    assert got.seq == seq, where
    assert got.mission_type == mission_type, where
    assert (got.target_system, got.target_component) == (255, 190), where
    assert got.command == exp.command, f"command {exp.command} expected; {where}"
    assert got.frame == exp.frame, f"frame {exp.frame} expected; {where}"
    assert got.autocontinue == exp.autocontinue, f"autocontinue {exp.autocontinue}; {where}"
    for name in ("p1", "p2", "p3", "p4"):
        field = "param" + name[1]
        assert same_f32(getattr(got, field), getattr(exp, name)), \
            f"{field} {getattr(exp, name)} expected; {where}"
    assert (got.x, got.y) == (exp.x, exp.y), f"x/y {(exp.x, exp.y)} expected; {where}"
    assert same_f32(got.z, exp.z), f"z {exp.z} expected; {where}"
    if current is not None:
        assert got.current == current, f"current {current} expected; {where}"


def assert_plan(conn, items, mission_type=MISSION_T, opaque_id=None, what="plan"):
    """Downloads the plan of mission_type and checks it equals items (and its opaque id)."""
    count, got = download(conn, mission_type)
    assert count.count == len(items), f"{what}: {count.count} items, expected {len(items)}: {count}"
    if opaque_id is not None:
        assert count.opaque_id == opaque_id, f"{what}: opaque_id changed: {count} vs {opaque_id}"
    for seq, (g, e) in enumerate(zip(got, items)):
        assert_item(g, e, seq, mission_type)
    return count


def command_and_reply(conn, command, params, reply_type, timeout=2.0):
    """COMMAND_LONG; returns (COMMAND_ACK, first reply_type message). The reply may come
    before the ACK (PX4 sends a requested message, or a refusal's STATUSTEXT, first)."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, command, 0, *p)
    ack = reply = None
    deadline = time.monotonic() + timeout
    while (ack is None or reply is None) and time.monotonic() < deadline:
        m = recv_until(conn, ["COMMAND_ACK", reply_type], deadline - time.monotonic())
        if m is None:
            break
        if m.get_type() == "COMMAND_ACK":
            if m.command == command and ack is None:
                ack = m
        elif reply is None:
            reply = m
    return ack, reply


def wait_current(conn, cond, timeout):
    return recv_until(conn, "MISSION_CURRENT", timeout, cond)


def set_param(conn, name, value, ptype=REAL32):
    wire = int_bits(value) if ptype == INT32 else float(value)
    for _ in range(3):
        conn.mav.param_set_send(1, 1, name.encode(), wire, ptype)
        m = recv_until(conn, "PARAM_VALUE", 1.0, lambda m: m.param_id == name)
        if m is not None:
            got = m.param_value if ptype == REAL32 else \
                struct.unpack("<i", struct.pack("<f", m.param_value))[0]
            assert got == pytest.approx(value), f"PARAM_SET {name}={value}: echo {m}"
            return m
    pytest.fail(f"no PARAM_VALUE echo for {name}")


def quiet_telemetry(conn, lpos_hz=10.0):
    """Turns the high-rate streams down so the client keeps up with a 10x SITL."""
    for name in ("SMH_RATE_ATT", "SMH_RATE_ACT", "SMH_RATE_CTRL", "SMH_RATE_PTGT"):
        set_param(conn, name, 0.0)
    set_param(conn, "SMH_RATE_LPOS", lpos_hz)


def sitl_conn(sitl_factory, speed=10):
    sitl = sitl_factory(speed=speed)
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None, "no HEARTBEAT from the vehicle"
    return sitl, conn


class Recorder:
    """Message hook: keeps what the flying tests check afterwards."""

    def __init__(self):
        self.reached = []
        self.currents = []
        self.texts = []
        self.positions = []
        self.reached_ms = []  # (seq, time_boot_ms of the last LOCAL_POSITION_NED before it)

    def __call__(self, conn, m):
        t = m.get_type()
        if t == "MISSION_ITEM_REACHED":
            self.reached.append(m.seq)
            self.reached_ms.append((m.seq, self.positions[-1][0] if self.positions else 0))
        elif t == "MISSION_CURRENT":
            self.currents.append((m.seq, m.total, m.mission_state, m.mission_mode))
        elif t == "STATUSTEXT":
            self.texts.append((time.monotonic(), m.text))
        elif t == "LOCAL_POSITION_NED":
            self.positions.append((m.time_boot_ms, m.x, m.y, m.z, m.vx, m.vy, m.vz))


def record(conn):
    r = Recorder()
    conn.message_hooks.append(r)
    return r


def closest(positions, north, east, down):
    """(distance, speed) of the recorded sample closest to the point."""
    best = min(positions, key=lambda p: math.dist(p[1:4], (north, east, down)))
    return math.dist(best[1:4], (north, east, down)), math.hypot(*best[4:7])


def at_rest_near(conn, north, east, down, tol, timeout):
    return wait_position(conn, lambda m: math.dist((m.x, m.y, m.z), (north, east, down)) < tol
                         and math.hypot(m.vx, m.vy, m.vz) < 0.05, timeout)


def without_trailing_repeats(seqs):
    """PX4 repeats the last MISSION_ITEM_REACHED; drop repeats of the final seq only."""
    out = list(seqs)
    while len(out) >= 2 and out[-1] == out[-2]:
        out.pop()
    return out


# A plan with every kind of item and frame the vehicle accepts (docs/missions.md section 6).
MIXED = [
    wp(0, 0, 3.0, frame=F_REL, command=TAKEOFF),
    wp(5, 0, 4.0, radius=1.5),
    item(DO_CHANGE_SPEED, p=(1.0, 3.0, -1.0, 0.0)),
    wp(5, 5, ALT0 + 5.5, hold=2.0, yaw=90.0, frame=F_GLOBAL_INT, autocontinue=0),
    wp(0, 5, ALT0 + 4.0, hold=3.0, frame=F_GLOBAL, command=LOITER_TIME),
    item(DELAY, p=(1.5, -1.0, -1.0, -1.0)),
    item(DO_JUMP, p=(1.0, 2.0, NAN, NAN)),
    item(MAV_CMD_SMH_FLY_TRAJECTORY, p=(1.0, NAN, NAN, NAN)),
    wp(2, 2, 4.0, command=LOITER_UNLIM),
    item(RTL_CMD),
    item(LAND, F_REL_INT, (0.0, 0.0, 0.0, NAN), 0, 0, 0.0),
]

PLAN_A = [wp(3, 0, 3.0), wp(3, 3, 3.0, radius=0.5), wp(0, 3, 3.5, hold=1.0)]


# --------------------------------------------------------------------------- transfers

# Under `SMH_VEHICLE=hil` the board's timers run on its own clock, the simulation's (in lockstep
# it is the only clock the board has; on a real board it is real time). The tests that time the
# vehicle with the wall clock therefore run the session at real time there (`--speed 1`, which
# the board keeps up with on its estimator: docs/hil.md), where its clock is the wall's; SITL
# keeps its timers on the wall clock at any speed.
WALL_CLOCK_SPEED = 1 if os.environ.get("SMH_VEHICLE") == "hil" else 10


def test_upload_download_round_trip_mixed_items(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    mc = wait_current(conn, None, 3.0)
    assert mc is not None, "no MISSION_CURRENT"
    assert (mc.total, mc.mission_state) == (65535, NO_MISSION), f"without a mission: {mc}"
    count, _ = download(conn)
    assert count.count == 0, f"fresh vehicle has a mission: {count}"

    ack, requests = upload(conn, MIXED)
    assert ack.type == ACCEPTED, f"mixed plan refused: {ack}"
    assert ack.opaque_id != 0, ack
    assert in_order(requests, len(MIXED)), f"requests not 0..n-1 in order: {requests}"
    opaque = ack.opaque_id

    count = assert_plan(conn, MIXED, opaque_id=opaque, what="mixed plan")
    # current = 1 exactly on the current item (0: not started).
    got = [request_item(conn, seq) for seq in range(len(MIXED))]
    assert [m.current for m in got] == [1] + [0] * (len(MIXED) - 1), [m.current for m in got]

    mc = wait_current(conn, lambda m: m.total == len(MIXED), 3.0)
    assert mc is not None, "MISSION_CURRENT does not show the new plan"
    assert (mc.seq, mc.mission_state, mc.mission_mode) == (0, NOT_STARTED, 2), mc
    assert mc.mission_id == opaque, f"MISSION_CURRENT.mission_id {mc.mission_id} != {opaque}"

    # The same plan again (items addressed to MAV_COMP_ID_MISSIONPLANNER): the same id; a
    # changed plan: another id.
    assert upload_ok(conn, MIXED, target_component=190).opaque_id == opaque, \
        "identical re-upload changed the opaque_id"
    changed = MIXED[:1] + [MIXED[1]._replace(z=4.5)] + MIXED[2:]
    other = upload_ok(conn, changed, target_component=0).opaque_id
    assert other != opaque, "a changed plan kept the opaque_id"
    assert_plan(conn, changed, opaque_id=other, what="changed plan")


def test_legacy_mission_item_upload_and_legacy_request_download(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    plan = [
        wp(4, -2, 3.0, frame=F_REL),
        item(DO_CHANGE_SPEED, p=(1.0, 2.5, -1.0, 0.0)),
        wp(-3, 6, ALT0 + 4.0, hold=1.0, frame=F_GLOBAL),
        item(LAND, F_REL, (0.0, 0.0, 0.0, NAN), 0, 0, 0.0),
    ]
    ack, requests = upload(conn, plan, legacy=True, target_component=0)
    assert ack.type == ACCEPTED and ack.opaque_id != 0, f"legacy upload: {ack}"
    assert in_order(requests, 4), f"legacy upload requests: {requests}"

    # As MISSION_ITEM_INT: lat/lon from the float32 degrees, rounded to 1e-7 deg.
    count, got = download(conn)
    assert count.count == len(plan) and count.opaque_id == ack.opaque_id, count
    for seq, (g, e) in enumerate(zip(got, plan)):
        if e.frame == F_MISSION:
            assert_item(g, e, seq)
            continue
        lat32, lon32 = f32(e.x * 1e-7), f32(e.y * 1e-7)
        assert abs(g.x - lat32 * 1e7) <= 1 and abs(g.y - lon32 * 1e7) <= 1, \
            f"item {seq}: x/y {g.x}/{g.y} vs float32 degrees {lat32}/{lon32}"
        assert_item(g, e._replace(x=g.x, y=g.y), seq)

    # Legacy MISSION_REQUEST -> legacy MISSION_ITEM with float degrees.
    for seq, e in enumerate(plan):
        m = request_item(conn, seq, legacy=True)
        assert (m.seq, m.command, m.frame, m.mission_type) == (seq, e.command, e.frame, 0), m
        assert m.autocontinue == e.autocontinue, m
        for name in ("p1", "p2", "p3", "p4"):
            assert same_f32(getattr(m, "param" + name[1]), getattr(e, name)), f"{name}: {m}"
        assert same_f32(m.z, e.z), m
        if e.frame == F_MISSION:
            assert (m.x, m.y) == (0.0, 0.0), m
        else:
            assert abs(m.x - e.x * 1e-7) < 5e-6 and abs(m.y - e.y * 1e-7) < 2e-6, \
                f"legacy item {seq} lat/lon {m.x}/{m.y}, expected {e.x * 1e-7}/{e.y * 1e-7}"
    # LAND with 0/0 stays 0/0 (land where the vehicle is).
    assert (got[3].x, got[3].y) == (0, 0), got[3]


def test_download_serves_any_order_and_repeats_and_refuses_out_of_range(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    plan = [wp(i, i, 3.0 + i) for i in range(5)]
    opaque = upload_ok(conn, plan).opaque_id
    count = request_count(conn)
    assert (count.count, count.opaque_id) == (5, opaque), count
    for seq in [3, 0, 4, 4, 1, 2, 0, 2]:
        assert_item(request_item(conn, seq), plan[seq], seq)
    for seq in [5, 99, 65535]:
        conn.mav.mission_request_int_send(1, 1, seq, MISSION_T)
        m = mission_reply(conn, ["MISSION_ITEM_INT", "MISSION_ACK"], MISSION_T, 2.0)
        assert m is not None, f"no answer to MISSION_REQUEST_INT seq {seq} of 5"
        assert m.get_type() == "MISSION_ACK" and m.type == INVALID_SEQUENCE, \
            f"seq {seq} out of range: expected MISSION_ACK INVALID_SEQUENCE (13), got {m}"
    # A download never finished with an ACK (MAVProxy) does not block the next upload.
    request_count(conn)
    request_item(conn, 1)
    upload_ok(conn, plan[:2])
    assert_plan(conn, plan[:2])


def test_dropped_item_is_re_requested_every_250_ms(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory, speed=WALL_CLOCK_SPEED)
    plan = [wp(1, 0, 3.0), wp(2, 0, 3.0), wp(3, 0, 3.0)]
    conn.mav.mission_count_send(1, 1, 3, MISSION_T)
    stamps = []
    deadline = time.monotonic() + 3.0
    while len(stamps) < 6 and time.monotonic() < deadline:
        m = mission_reply(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"], MISSION_T,
                          deadline - time.monotonic())
        if m is None:
            break
        assert m.get_type() == "MISSION_REQUEST_INT" and m.seq == 0, \
            f"while item 0 is missing: {m}"
        stamps.append(time.monotonic())
    assert len(stamps) == 6, f"only {len(stamps)} requests for item 0 within 3 s"
    periods = [b - a for a, b in zip(stamps, stamps[1:])]
    print("re-request periods [s]:", ", ".join(f"{p:.3f}" for p in periods))
    mean = sum(periods) / len(periods)
    assert 0.2 <= mean <= 0.3, f"mean re-request period {mean:.3f} s, expected 0.25 s: {periods}"
    assert all(0.15 <= p <= 0.4 for p in periods), f"re-request periods: {periods}"

    # Item 0, then an item from the future: re-requests item 1 at once; a stale duplicate of
    # item 0 is not answered (each answer would be duplicated in turn on a duplicating link):
    # the 250 ms timer asks for item 1 again.
    send_item(conn, 0, plan[0])
    m = mission_reply(conn, "MISSION_REQUEST_INT", MISSION_T, 1.0, lambda m: m.seq != 0)
    assert m is not None and m.seq == 1, f"after item 0: {m}"
    for wrong, at_once in ((2, True), (0, False)):
        t0 = time.monotonic()
        send_item(conn, wrong, plan[wrong])
        m = mission_reply(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"], MISSION_T, 1.0)
        assert m is not None and m.get_type() == "MISSION_REQUEST_INT" and m.seq == 1, \
            f"after a wrong-seq item {wrong}: expected a request for 1, got {m}"
        if at_once:
            assert time.monotonic() - t0 < 0.2, "item from the future not answered at once"
    send_item(conn, 1, plan[1])
    m = mission_reply(conn, "MISSION_REQUEST_INT", MISSION_T, 1.0, lambda m: m.seq == 2)
    assert m is not None, "no request for item 2"
    send_item(conn, 2, plan[2])
    ack = mission_reply(conn, "MISSION_ACK", MISSION_T, 1.0)
    assert ack is not None and ack.type == ACCEPTED, f"final ACK: {ack}"
    assert_plan(conn, plan, opaque_id=ack.opaque_id)


def test_half_finished_upload_abandoned_after_5_s_old_plan_kept(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory, speed=WALL_CLOCK_SPEED)
    old = upload_ok(conn, PLAN_A).opaque_id
    new = [wp(9, 9, 5.0)] * 4
    conn.mav.mission_count_send(1, 1, 4, MISSION_T)
    for seq in (0, 1):
        m = mission_reply(conn, "MISSION_REQUEST_INT", MISSION_T, 1.0, lambda m: m.seq == seq)
        assert m is not None, f"no request for item {seq}"
        send_item(conn, seq, new[seq])
    last_item = time.monotonic()
    re_requests = 0
    ack = None
    texts = []
    deadline = last_item + 8.0
    while time.monotonic() < deadline:
        m = recv_until(conn, ["MISSION_REQUEST_INT", "MISSION_ACK", "STATUSTEXT"],
                       deadline - time.monotonic(),
                       lambda m: m.get_type() == "STATUSTEXT" or for_me(conn, m))
        if m is None:
            break
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        elif m.get_type() == "MISSION_REQUEST_INT":
            assert m.seq == 2, f"while item 2 is missing: {m}"
            re_requests += 1
        else:
            ack = m
            elapsed = time.monotonic() - last_item
            break
    assert ack is not None, f"no MISSION_ACK within 8 s of silence ({re_requests} re-requests)"
    print(f"upload abandoned {elapsed:.2f} s after the last item, {re_requests} re-requests")
    assert ack.type == ERROR and ack.mission_type == MISSION_T, \
        f"timeout: expected MISSION_ACK ERROR (1), got {ack}"
    assert 4.7 <= elapsed <= 6.0, f"abandoned after {elapsed:.2f} s, expected 5 s"
    assert re_requests >= 10, f"only {re_requests} re-requests in 5 s (expected ~20)"
    t = recv_until(conn, "STATUSTEXT", 1.0, lambda m: "timeout" in m.text)
    texts += [t.text] if t is not None else []
    assert any(x.startswith("Mission upload timeout: old plan kept") for x in texts), \
        f"STATUSTEXT after the timeout: {texts}"
    assert_plan(conn, PLAN_A, opaque_id=old, what="plan after the abandoned upload")
    mc = wait_current(conn, None, 3.0)
    assert mc.total == len(PLAN_A) and mc.mission_id == old, f"after the timeout: {mc}"
    # The late item 2 starts nothing; a new upload works.
    send_item(conn, 2, new[2])
    assert mission_reply(conn, ["MISSION_ACK", "MISSION_REQUEST_INT"], MISSION_T, 0.6) is None
    upload_ok(conn, new)
    assert_plan(conn, new)


BAD_ITEMS = [
    ("unknown command 999", item(999), UNSUPPORTED),
    ("waypoint in LOCAL_NED (frame 1)", wp(3, 3, 3.0)._replace(frame=F_LOCAL_NED, x=300, y=300),
     UNSUPPORTED_FRAME),
    ("waypoint with a negative hold time", wp(3, 3, 3.0, hold=-1.0), INVALID_PARAM1),
    ("waypoint acceptance radius +Inf", wp(3, 3, 3.0, radius=INF), INVALID_PARAM2),
    ("waypoint param3 -Inf", wp(3, 3, 3.0)._replace(p3=-INF), INVALID_PARAM3),
    ("waypoint yaw +Inf", wp(3, 3, 3.0, yaw=INF), INVALID_PARAM4),
    ("waypoint latitude 91 deg", wp(3, 3, 3.0)._replace(x=910000000), INVALID_PARAM5_X),
    ("waypoint longitude 181 deg", wp(3, 3, 3.0)._replace(y=1810000000), INVALID_PARAM6_Y),
    ("waypoint altitude NaN", wp(3, 3, NAN), INVALID_PARAM7),
    ("NAV_DELAY without a delay (NaN)", item(DELAY, p=(NAN, -1.0, -1.0, -1.0)), INVALID_PARAM1),
    ("LOITER_TIME without a time (NaN)", wp(3, 3, 3.0, hold=NAN, command=LOITER_TIME),
     INVALID_PARAM1),
    ("DO_CHANGE_SPEED without a speed (NaN)", item(DO_CHANGE_SPEED, p=(1.0, NAN, -1.0, 0.0)),
     INVALID_PARAM2),
    ("DO_JUMP with a target NaN", item(DO_JUMP, p=(NAN, 1.0, 0.0, 0.0)), INVALID_PARAM1),
    ("fence vertex in a mission", wp(3, 3, 0.0, hold=4.0, frame=F_GLOBAL_INT,
                                     command=FENCE_POLY_INC), ERROR),
    ("fence circle in a mission", wp(3, 3, 0.0, hold=10.0, frame=F_GLOBAL_INT,
                                     command=FENCE_CIRCLE_INC), ERROR),
    ("rally point in a mission", wp(3, 3, 3.0, command=RALLY_POINT), ERROR),
]


def test_bad_items_refused_with_their_code_and_old_plan_kept(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    old = upload_ok(conn, PLAN_A).opaque_id
    failures = []
    for what, bad, code in BAD_ITEMS:
        for position in (0, 2):
            plan = [wp(1, 1, 3.0), wp(2, 2, 3.0), wp(3, 1, 3.0)]
            plan[position] = bad
            ack, requests = upload(conn, plan)
            if ack.type != code:
                failures.append(f"{what} at seq {position}: expected MISSION_ACK {code}, "
                                f"got {ack.type} ({ack})")
            elif not in_order(requests, position + 1):
                failures.append(f"{what} at seq {position}: requests {requests}")
    assert not failures, "\n".join(failures)
    assert_plan(conn, PLAN_A, opaque_id=old, what="plan after the refused uploads")
    mc = wait_current(conn, None, 3.0)
    assert mc.total == len(PLAN_A) and mc.mission_id == old, mc

    # NaN in unused parameters is accepted (MAVSDK sends it).
    nan_plan = [wp(1, 1, 3.0)._replace(p1=NAN, p2=NAN, p3=NAN, p4=NAN),
                item(DO_CHANGE_SPEED, p=(NAN, 2.0, NAN, NAN)),
                item(RTL_CMD, p=(NAN, NAN, NAN, NAN))]
    ack, _ = upload(conn, nan_plan)
    assert ack.type == ACCEPTED, f"NaN in unused params refused: {ack}"
    assert_plan(conn, nan_plan, opaque_id=ack.opaque_id)

    # Messages for another system or another component are ignored.
    for ts, tc in ((2, 1), (1, 2)):
        conn.mav.mission_count_send(ts, tc, 2, MISSION_T)
        m = mission_reply(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"], MISSION_T, 0.6)
        assert m is None, f"COUNT to {ts}/{tc} answered: {m}"


def test_no_space(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    old = upload_ok(conn, PLAN_A).opaque_id
    for mission_type, cap in CAPACITY.items():
        conn.mav.mission_count_send(1, 1, cap + 1, mission_type)
        ack = mission_reply(conn, ["MISSION_ACK", "MISSION_REQUEST_INT"], mission_type, 2.0)
        assert ack is not None and ack.get_type() == "MISSION_ACK" and ack.type == NO_SPACE, \
            f"COUNT {cap + 1} for type {mission_type}: expected MISSION_ACK NO_SPACE (4), got {ack}"
    assert_plan(conn, PLAN_A, opaque_id=old)
    # Exactly the capacity fits.
    full = [wp(i % 10, i // 10, 3.0) for i in range(100)]
    ack = upload_ok(conn, full)
    count = request_count(conn)
    assert (count.count, count.opaque_id) == (100, ack.opaque_id), count
    assert_item(request_item(conn, 99), full[99], 99)


def test_busy_for_a_second_client(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    other = sitl.connect("gcs", source_system=254, source_component=190)
    assert wait_heartbeat(other, 10.0) is not None
    plan = [wp(1, 0, 3.0), wp(2, 0, 3.0), wp(3, 0, 3.0)]

    conn.mav.mission_count_send(1, 1, 3, MISSION_T)
    m = mission_reply(conn, "MISSION_REQUEST_INT", MISSION_T, 1.0)
    assert m is not None and m.seq == 0, m
    send_item(conn, 0, plan[0])
    m = mission_reply(conn, "MISSION_REQUEST_INT", MISSION_T, 1.0, lambda m: m.seq == 1)
    assert m is not None, "no request for item 1"

    # Another system, then another component of our system, on the other link: busy.
    for sysid, compid in ((254, 190), (255, 191)):
        other.mav.srcSystem, other.mav.srcComponent = sysid, compid
        other.mav.mission_count_send(1, 1, 2, MISSION_T)
        ack = mission_reply(other, ["MISSION_ACK", "MISSION_REQUEST_INT"], MISSION_T, 1.0)
        assert ack is not None and ack.get_type() == "MISSION_ACK" and ack.type == ERROR, \
            f"COUNT from {sysid}/{compid} during an upload: expected MISSION_ACK ERROR, got {ack}"
    # The first upload goes on, addressed to its own client only.
    send_item(conn, 1, plan[1])
    m = mission_reply(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"], MISSION_T, 1.0,
                      lambda m: m.get_type() == "MISSION_ACK" or m.seq == 2)
    assert m is not None and m.get_type() == "MISSION_REQUEST_INT", \
        f"first upload disturbed by the second client: {m}"
    send_item(conn, 2, plan[2])
    ack = mission_reply(conn, "MISSION_ACK", MISSION_T, 1.0)
    assert ack is not None and ack.type == ACCEPTED, f"first upload: {ack}"
    assert_plan(conn, plan, opaque_id=ack.opaque_id)

    # Idle again: the second client uploads; requests and ack go to 254/190.
    other.mav.srcSystem, other.mav.srcComponent = 254, 190
    plan2 = [wp(5, 5, 4.0), wp(6, 5, 4.0)]
    ack2 = upload_ok(other, plan2)
    assert ack2.opaque_id != ack.opaque_id
    assert_plan(conn, plan2, opaque_id=ack2.opaque_id)


def test_repeated_last_item_is_acked_again(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    ack = upload_ok(conn, PLAN_A)
    for _ in range(2):
        send_item(conn, 2, PLAN_A[2])
        again = mission_reply(conn, ["MISSION_ACK", "MISSION_REQUEST_INT"], MISSION_T, 1.0)
        assert again is not None, "no answer to the repeated last item"
        assert again.get_type() == "MISSION_ACK" and again.type == ACCEPTED, \
            f"repeated last item: expected MISSION_ACK ACCEPTED, got {again}"
        assert again.opaque_id == ack.opaque_id, f"{again} vs {ack}"
    assert_plan(conn, PLAN_A, opaque_id=ack.opaque_id)


FENCE = [
    # Inclusion square +-30 m (GLOBAL_INT), exclusion circle, exclusion triangle (GLOBAL),
    # inclusion circle 50 m.
    *[wp(n, e, 0.0, hold=4.0, frame=F_GLOBAL_INT, command=FENCE_POLY_INC)
      for n, e in ((30, -30), (30, 30), (-30, 30), (-30, -30))],
    wp(10, 10, 0.0, hold=5.0, frame=F_GLOBAL_INT, command=FENCE_CIRCLE_EXC),
    *[wp(n, e, 0.0, hold=3.0, frame=F_GLOBAL, command=FENCE_POLY_EXC)
      for n, e in ((-10, -10), (-10, -15), (-15, -10))],
    wp(0, 0, 0.0, hold=50.0, frame=F_GLOBAL_INT, command=FENCE_CIRCLE_INC),
]
RALLY = [wp(8, -6, 0.0, command=RALLY_POINT),
         wp(-20, 20, ALT0 + 2.0, frame=F_GLOBAL, command=RALLY_POINT)]


def test_clear_all_and_count_zero(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    upload_ok(conn, PLAN_A)
    fence_id = upload_ok(conn, FENCE, FENCE_T).opaque_id
    rally_id = upload_ok(conn, RALLY, RALLY_T).opaque_id

    conn.mav.mission_clear_all_send(1, 1, MISSION_T)
    ack = mission_reply(conn, "MISSION_ACK", MISSION_T, 2.0)
    assert ack is not None and ack.type == ACCEPTED, f"CLEAR_ALL mission: {ack}"
    assert request_count(conn).count == 0, "mission not cleared"
    assert_plan(conn, FENCE, FENCE_T, fence_id, "fence after clearing the mission")
    assert_plan(conn, RALLY, RALLY_T, rally_id, "rally after clearing the mission")
    mc = wait_current(conn, lambda m: m.total == 65535, 3.0)
    assert mc is not None and mc.mission_state == NO_MISSION, f"after CLEAR_ALL: {mc}"

    upload_ok(conn, PLAN_A)
    conn.mav.mission_clear_all_send(1, 1, ALL_T)
    ack = mission_reply(conn, "MISSION_ACK", ALL_T, 2.0)
    assert ack is not None and ack.type == ACCEPTED, f"CLEAR_ALL 255: {ack}"
    for t in (MISSION_T, FENCE_T, RALLY_T):
        assert request_count(conn, t).count == 0, f"type {t} not cleared by CLEAR_ALL 255"
    mc = wait_current(conn, lambda m: m.total == 65535, 3.0)
    assert mc is not None and (mc.mission_state, mc.fence_id, mc.rally_points_id) == \
        (NO_MISSION, 0, 0), f"after CLEAR_ALL 255: {mc}"

    # COUNT 0 clears one type.
    upload_ok(conn, PLAN_A)
    upload_ok(conn, RALLY, RALLY_T)
    conn.mav.mission_count_send(1, 1, 0, MISSION_T)
    ack = mission_reply(conn, ["MISSION_ACK", "MISSION_REQUEST_INT"], MISSION_T, 2.0)
    assert ack is not None and ack.get_type() == "MISSION_ACK" and ack.type == ACCEPTED, \
        f"COUNT 0: {ack}"
    assert request_count(conn).count == 0, "COUNT 0 did not clear the mission"
    assert request_count(conn, RALLY_T).count == len(RALLY), "COUNT 0 (mission) cleared rally"


def test_fence_and_rally_round_trips(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    fence = upload_ok(conn, FENCE, FENCE_T)
    assert fence.mission_type == FENCE_T
    assert_plan(conn, FENCE, FENCE_T, fence.opaque_id, "fence")
    rally = upload_ok(conn, RALLY, RALLY_T)
    assert rally.mission_type == RALLY_T
    assert_plan(conn, RALLY, RALLY_T, rally.opaque_id, "rally")
    assert request_count(conn).count == 0, "fence/rally uploads created a mission"
    mc = wait_current(conn, lambda m: m.fence_id != 0 and m.rally_points_id != 0, 3.0)
    assert mc is not None and (mc.fence_id, mc.rally_points_id, mc.total) == \
        (fence.opaque_id, rally.opaque_id, 65535), f"MISSION_CURRENT ids: {mc}"

    # A polygon of 2 vertices: ERROR, fence kept.
    two = [wp(n, e, 0.0, hold=2.0, frame=F_GLOBAL_INT, command=FENCE_POLY_INC)
           for n, e in ((5, 5), (-5, 5))]
    ack, _ = upload(conn, two, FENCE_T)
    assert ack.type == ERROR and ack.mission_type == FENCE_T, \
        f"2-vertex polygon: expected MISSION_ACK ERROR, got {ack}"
    assert_plan(conn, FENCE, FENCE_T, fence.opaque_id, "fence after a refused polygon")


# --------------------------------------------------------------------------- execution

def arm_position(conn):
    pos = recv_until(conn, "LOCAL_POSITION_NED", 3.0)
    assert pos is not None and math.hypot(pos.x, pos.y) < 0.05 and abs(pos.z) < 0.05, pos
    return pos


def test_mission_start_without_a_mission_denied(sitl_factory):
    """docs/missions.md section 7: DENIED with a STATUSTEXT ("No valid mission"), for
    MISSION_START as pymavlink's set_mode_auto() sends it (p1 = 0), with p1 NaN (MAVSDK) and
    for DO_SET_MODE AUTO.MISSION; nothing armed, the mode unchanged."""
    sitl, conn = sitl_conn(sitl_factory)
    failures = []
    for what, command, params in (("MISSION_START p1=0", MISSION_START, (0, 0)),
                                  ("MISSION_START p1=NaN", MISSION_START, (NAN, NAN)),
                                  ("DO_SET_MODE 1/4/4", 176, (1, MISSION[0], MISSION[1]))):
        ack, txt = command_and_reply(conn, command, params, "STATUSTEXT")
        if ack is None or ack.result != DENIED:
            failures.append(f"{what}: expected COMMAND_ACK DENIED (2), got {ack}")
        if txt is None or not txt.text.startswith("Denied"):
            failures.append(f"{what}: expected a STATUSTEXT 'Denied: ...', got {txt}")
        hb = wait_heartbeat(conn, 2.0)
        if mode_of(hb) != HOLD or is_armed(hb):
            failures.append(f"{what}: after the refusal {hb}")
    assert not failures, "\n".join(failures)


def test_mission_start_flies_to_completion(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    quiet_telemetry(conn, lpos_hz=20.0)
    arm_position(conn)
    plan = [wp(6, 0, 4.0, radius=1.0), item(DO_CHANGE_SPEED, p=(1.0, 1.5, -1.0, 0.0)),
            wp(6, 6, 5.0), item(DELAY, p=(1.0, -1.0, -1.0, -1.0)), wp(0, 6, 4.0)]
    opaque = upload_ok(conn, plan).opaque_id
    mc = wait_current(conn, lambda m: m.total == len(plan), 3.0)
    assert mc is not None and (mc.seq, mc.mission_state, mc.mission_mode, mc.mission_id) == \
        (0, NOT_STARTED, 2, opaque), f"before the start: {mc}"

    rec = record(conn)
    ack = command_long(conn, MISSION_START, (0, 0))
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"MISSION_START: {ack}"
    hb = wait_heartbeat(conn, 3.0, lambda h: mode_of(h) == MISSION and is_armed(h))
    assert hb is not None, "MISSION_START did not switch to AUTO.MISSION armed"
    done = wait_current(conn, lambda m: m.mission_state == COMPLETE, 60.0)
    assert done is not None, (f"mission not complete within 60 s; reached {rec.reached}, "
                              f"last MISSION_CURRENT {rec.currents[-3:]}")
    assert (done.seq, done.total, done.mission_mode) == (4, 5, 1), f"at the end: {done}"
    end = at_rest_near(conn, 0, 6, -4, 0.2, 20.0)
    assert end is not None, \
        f"not holding at the last waypoint: {conn.messages['LOCAL_POSITION_NED']}"
    hb = wait_heartbeat(conn, 2.0)
    assert mode_of(hb) == MISSION and is_armed(hb), f"after completion: {hb}"
    mc = wait_current(conn, None, 2.0)
    assert mc.mission_state == COMPLETE, f"completion not kept: {mc}"

    assert without_trailing_repeats(rec.reached) == [0, 1, 2, 3, 4], \
        f"MISSION_ITEM_REACHED order: {rec.reached}"
    active = [c for c in rec.currents if c[2] == ACTIVE]
    assert active, f"no MISSION_CURRENT with state ACTIVE: {rec.currents[:5]}"
    assert all(c[3] == 1 for c in active), f"mission_mode not 1 while active: {active[:3]}"
    seqs = [c[0] for c in rec.currents if c[2] in (ACTIVE, COMPLETE)]
    assert seqs == sorted(seqs), f"MISSION_CURRENT seq not monotonic: {seqs}"
    assert set(seqs) >= {0, 2, 4}, f"MISSION_CURRENT did not show the progress: {sorted(set(seqs))}"

    # Climb on the spot to MIS_TAKEOFF_ALT (2.5 m) first, then the legs.
    pos = rec.positions
    first_high = next(i for i, p in enumerate(pos) if -p[3] > 2.4)
    drift = max(math.hypot(p[1], p[2]) for p in pos[:first_high])
    assert drift < 0.3, f"moved {drift:.2f} m horizontally before reaching 2.4 m"
    # Fly-through corner within its acceptance radius without stopping; stops on the others.
    d, v = closest(pos, 6, 0, -4)
    assert d < 1.0 + 0.2 and v > 0.3, f"corner 0: closest {d:.2f} m at {v:.2f} m/s"
    d, v = closest(pos, 6, 6, -5)
    assert d < 0.2, f"waypoint 2 (before NAV_DELAY) missed by {d:.2f} m"
    # DO_CHANGE_SPEED 1.5 m/s from the corner on (cruise 2 m/s before it).
    t = dict(rec.reached_ms)
    hspeed = lambda a, b: max(math.hypot(p[4], p[5]) for p in pos if a <= p[0] <= b)
    first, second = hspeed(0, t[0]), hspeed(t[1], t[2])
    print(f"max horizontal speed: {first:.2f} m/s on leg 0, {second:.2f} m/s after DO_CHANGE_SPEED")
    assert first > 1.8, f"leg 0 at most {first:.2f} m/s (MPC_XY_CRUISE 2)"
    assert second < 1.5 * 1.1, f"after DO_CHANGE_SPEED 1.5 m/s: {second:.2f} m/s"
    # NAV_DELAY 1 s: held at waypoint 2 for 1 s of vehicle time.
    assert t[3] - t[2] >= 1000 - 60, f"NAV_DELAY 1 s lasted {t[3] - t[2]} ms (vehicle time)"


def test_do_jump_zig_zag_repeated(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    quiet_telemetry(conn, lpos_hz=20.0)
    arm_position(conn)
    corners = [(5, 0), (0, 2), (5, 4)]
    plan = [wp(n, e, 3.0, radius=0.8) for n, e in corners] + \
        [item(DO_JUMP, p=(1.0, 1.0, 0.0, 0.0)), wp(0, 6, 3.0)]
    upload_ok(conn, plan)
    rec = record(conn)
    command_ok(conn, MISSION_START, (0, 0))
    done = wait_current(conn, lambda m: m.mission_state == COMPLETE, 60.0)
    assert done is not None, (f"zig-zag not complete within 60 s; reached {rec.reached}, "
                              f"MISSION_CURRENT {rec.currents[-3:]}")
    assert at_rest_near(conn, 0, 6, -3, 0.2, 20.0) is not None, "not holding at the end"
    print(f"MISSION_ITEM_REACHED: {rec.reached}")
    assert without_trailing_repeats(rec.reached) == [0, 1, 2, 3, 1, 2, 3, 4], \
        f"MISSION_ITEM_REACHED with a DO_JUMP repeat 1: {rec.reached}"
    # Corner 1 and 2 were flown twice: two separate passes within the acceptance radius.
    for k in (1, 2):
        n, e = corners[k]
        passes = count_passes(rec.positions, (n, e, -3), 0.8 + 0.2)
        assert passes == 2, f"corner {k} passed {passes} times, expected 2"
    d, v = closest(rec.positions, 5, 0, -3)
    assert d < 1.0 and v > 0.3, f"corner 0 not flown through: {d:.2f} m at {v:.2f} m/s"


def count_passes(positions, point, radius, leave=2.5):
    """Separate visits within radius of point (a visit ends beyond `leave` m)."""
    passes, inside = 0, False
    for p in positions:
        d = math.dist(p[1:4], point)
        if not inside and d < radius:
            passes, inside = passes + 1, True
        elif inside and d > leave:
            inside = False
    return passes


def test_pause_and_resume(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    quiet_telemetry(conn)
    arm_position(conn)
    plan = [wp(10, 0, 4.0), wp(10, 10, 4.0), wp(0, 10, 4.0)]
    upload_ok(conn, plan)
    rec = record(conn)
    arm(conn)
    ack = set_mode(conn, MISSION)
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"DO_SET_MODE 4/4: {ack}"
    assert wait_mode(conn, MISSION, 3.0) is not None
    mc = wait_current(conn, lambda m: m.seq == 1 and m.mission_state == ACTIVE, 40.0)
    assert mc is not None, f"never on item 1; MISSION_CURRENT {rec.currents[-3:]}"

    ack = set_mode(conn, HOLD)
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"HOLD: {ack}"
    assert wait_mode(conn, HOLD, 2.0) is not None
    mc = wait_current(conn, lambda m: m.mission_state != ACTIVE, 2.0)
    assert mc is not None and (mc.seq, mc.mission_state, mc.mission_mode) == (1, PAUSED, 2), \
        f"paused: {mc}"
    rest = wait_position(conn, lambda m: math.hypot(m.vx, m.vy, m.vz) < 0.05, 20.0)
    assert rest is not None, "did not stop in HOLD"
    assert math.dist((rest.x, rest.y), (10, 10)) > 3.0, f"flew on to item 1: {rest}"
    reached_at_pause = list(rec.reached)
    # Stays put (3 s of vehicle time).
    t_end = rest.time_boot_ms + 3000
    m = wait_position(conn, lambda m: m.time_boot_ms >= t_end, 10.0)
    assert m is not None and math.dist((m.x, m.y, m.z), (rest.x, rest.y, rest.z)) < 0.1, \
        f"moved while paused: {rest} -> {m}"
    assert rec.reached == reached_at_pause, f"items reached while paused: {rec.reached}"
    assert wait_current(conn, None, 2.0).mission_state == PAUSED

    ack = set_mode(conn, MISSION)
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"resume: {ack}"
    mc = wait_current(conn, lambda m: m.mission_state != PAUSED, 2.0)
    assert mc is not None and (mc.seq, mc.mission_state, mc.mission_mode) == (1, ACTIVE, 1), \
        f"resumed: {mc}"
    done = wait_current(conn, lambda m: m.mission_state == COMPLETE, 60.0)
    assert done is not None, f"not complete after the resume; reached {rec.reached}"
    assert at_rest_near(conn, 0, 10, -4, 0.2, 20.0) is not None, "not at the last waypoint"
    print(f"MISSION_ITEM_REACHED: {rec.reached}, paused at {rest}")
    assert without_trailing_repeats(rec.reached) == [0, 1, 2], \
        f"MISSION_ITEM_REACHED with a pause: {rec.reached}"


def test_set_mission_current(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    quiet_telemetry(conn)
    arm_position(conn)
    plan = [wp(5, 0, 3.0), wp(5, 5, 3.0), wp(-5, 5, 3.0), wp(-3, 0, 3.0)]
    upload_ok(conn, plan)

    ack = command_long(conn, DO_SET_MISSION_CURRENT, (2,))
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"set current 2: {ack}"
    mc = wait_current(conn, None, 2.0)
    assert mc is not None and mc.seq == 2, f"after DO_SET_MISSION_CURRENT 2: {mc}"
    hb = wait_heartbeat(conn, 2.0)
    assert mode_of(hb) == HOLD and not is_armed(hb), f"mode changed: {hb}"
    for bad in (4, 100):
        ack = command_long(conn, DO_SET_MISSION_CURRENT, (bad,))
        assert ack is not None and ack.result == FAILED, \
            f"DO_SET_MISSION_CURRENT {bad} of 4 items: expected FAILED (4), got {ack}"
    mc = wait_current(conn, None, 2.0)
    assert mc.seq == 2, f"a refused set changed the current item: {mc}"

    conn.mav.mission_set_current_send(1, 1, 1)
    mc = wait_current(conn, lambda m: m.seq != 2, 2.0)
    assert mc is not None and mc.seq == 1, f"after MISSION_SET_CURRENT 1: {mc}"

    # Flown from item 1; while on item 2, skip to 3.
    rec = record(conn)
    arm(conn)
    assert set_mode(conn, MISSION).result == MAV_RESULT_ACCEPTED
    mc = wait_current(conn, lambda m: m.seq == 2 and m.mission_state == ACTIVE, 40.0)
    assert mc is not None, f"never on item 2; reached {rec.reached}"
    ack = command_long(conn, DO_SET_MISSION_CURRENT, (3,))
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"set current 3 in flight: {ack}"
    mc = wait_current(conn, None, 2.0)
    assert mc.seq == 3, f"in flight after DO_SET_MISSION_CURRENT 3: {mc}"
    hb = wait_heartbeat(conn, 2.0)
    assert mode_of(hb) == MISSION, f"DO_SET_MISSION_CURRENT changed the mode: {hb}"
    done = wait_current(conn, lambda m: m.mission_state == COMPLETE, 60.0)
    assert done is not None, f"not complete; reached {rec.reached}"
    assert at_rest_near(conn, -3, 0, -3, 0.2, 20.0) is not None, "not at item 3"
    print(f"MISSION_ITEM_REACHED: {rec.reached}")
    assert without_trailing_repeats(rec.reached) == [1, 3], \
        f"MISSION_ITEM_REACHED after starting at 1 and skipping 2: {rec.reached}"


def test_rtl_item_lands_at_the_nearest_rally_point(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    quiet_telemetry(conn)
    arm_position(conn)
    upload_ok(conn, RALLY, RALLY_T)
    plan = [wp(10, -5, 4.0), item(RTL_CMD)]
    upload_ok(conn, plan)
    rec = record(conn)
    command_ok(conn, MISSION_START, (0, 0))
    hb = wait_heartbeat(conn, 60.0, lambda h: mode_of(h) == RTL)
    assert hb is not None, f"no RTL after the RTL item; reached {rec.reached}"
    hb = wait_armed(conn, False, 90.0)
    assert hb is not None, "no landing and disarm after RTL"
    pos = recv_until(conn, "LOCAL_POSITION_NED", 2.0)
    rally_n, rally_e = 8.0, -6.0
    d = math.hypot(pos.x - rally_n, pos.y - rally_e)
    print(f"landed at ({pos.x:.2f}, {pos.y:.2f}, {pos.z:.2f}), {d:.2f} m from the rally point")
    assert d < 1.0, f"landed {d:.2f} m from the nearest rally point (8, -6): {pos}"
    assert abs(pos.z) < 0.3, f"disarmed above the ground: {pos}"
    assert without_trailing_repeats(rec.reached) == [0, 1], f"reached: {rec.reached}"
    mc = wait_current(conn, None, 2.0)
    assert mc.mission_state == COMPLETE, f"after the RTL item: {mc}"


# --------------------------------------------------------------------------- geofence

def test_geofence_mission_denied_setpoint_refused_breach_holds(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    quiet_telemetry(conn, lpos_hz=20.0)
    arm_position(conn)
    # Inclusion circle of 12 m around home, exclusion circle of 2 m at (5, 0).
    fence = [wp(0, 0, 0.0, hold=12.0, frame=F_GLOBAL_INT, command=FENCE_CIRCLE_INC),
             wp(5, 0, 0.0, hold=2.0, frame=F_GLOBAL_INT, command=FENCE_CIRCLE_EXC)]
    upload_ok(conn, fence, FENCE_T)

    set_param(conn, "GF_MAX_VER_DIST", 6.0)
    for what, plan in (("waypoint outside", [wp(3, -4, 3.0), wp(20, 0, 3.0)]),
                       ("leg through the exclusion", [wp(3, -3, 3.0), wp(7, 3, 3.0)]),
                       ("waypoint above GF_MAX_VER_DIST", [wp(3, -3, 3.0), wp(-3, -3, 7.0)])):
        upload_ok(conn, plan)
        ack, txt = command_and_reply(conn, MISSION_START, (0, 0), "STATUSTEXT")
        assert ack is not None and ack.result == DENIED, f"MISSION_START with a {what}: {ack}"
        assert txt is not None and txt.text.startswith("Denied: outside the geofence"), \
            f"{what}: STATUSTEXT {txt}"
        hb = wait_heartbeat(conn, 2.0)
        assert mode_of(hb) == HOLD and not is_armed(hb), f"after the denied start: {hb}"
    # Inside every limit: accepted and flown.
    upload_ok(conn, [wp(3, -3, 3.0), wp(-3, -3, 5.0)])
    ack = command_long(conn, MISSION_START, (0, 0))
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"mission inside: {ack}"
    done = wait_current(conn, lambda m: m.mission_state == COMPLETE, 60.0)
    assert done is not None, "mission inside the fence not completed"
    assert at_rest_near(conn, -3, -3, -5, 0.2, 20.0) is not None, "not at the last waypoint"
    assert set_mode(conn, HOLD).result == MAV_RESULT_ACCEPTED

    # As PX4, a position target 60 m beyond the fence (south) is a setpoint like any other:
    # OFFBOARD starts with it, and the breach prediction holds the vehicle inside the fence.
    streamer = Streamer(conn, 0.05)
    outside = [((-72.0, -3.0, -5.0), {})]
    streamer.run(lambda: outside[0], lambda m: False, 0.5)
    rec = record(conn)
    conn.mav.command_long_send(1, 1, 176, 0, 1, OFFBOARD[0], OFFBOARD[1], 0, 0, 0, 0)
    ack = streamer.run(lambda: outside[0],
                       lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176, 2.0)
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, \
        f"OFFBOARD with a target beyond the fence: {ack}"
    hb = streamer.run(lambda: outside[0], lambda m: m.get_type() == "HEARTBEAT"
                      and m.get_srcComponent() == 1 and mode_of(m) != OFFBOARD, 30.0)
    assert hb is not None and mode_of(hb) == HOLD, f"no fence action toward the target: {hb}"
    rest = wait_position(conn, lambda m: math.hypot(m.vx, m.vy, m.vz) < 0.05, 20.0)
    assert rest is not None, "did not stop after the breach prediction"
    far = max(math.hypot(p[1], p[2]) for p in rec.positions + [(0, rest.x, rest.y)])
    print(f"target beyond the fence: stopped {math.hypot(rest.x, rest.y):.2f} m from home "
          f"(max {far:.2f}, fence radius 12 m)")
    assert 11.0 <= far < 12.0, f"went {far:.2f} m from home, fence radius 12 m"
    assert any(t.startswith("Geofence breach predicted") for _, t in rec.texts), rec.texts

    # Velocity north toward the boundary: a predicted breach holds inside the fence.
    vel = [((0.0, -5.0, -2.5), dict(yaw=0.0))]
    streamer.run(lambda: vel[0], lambda m: False, 0.5)
    conn.mav.command_long_send(1, 1, 176, 0, 1, OFFBOARD[0], OFFBOARD[1], 0, 0, 0, 0)
    ack = streamer.run(lambda: vel[0],
                       lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176, 2.0)
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"OFFBOARD inside: {ack}"
    streamer.run(lambda: vel[0], lambda m: m.get_type() == "LOCAL_POSITION_NED"
                 and abs(m.y + 5.0) < 0.3 and math.hypot(m.vx, m.vy) < 0.1, 30.0)
    rec = record(conn)
    vel[0] = ((0.0, 0.0, 0.0), dict(yaw=0.0, vel=(0.0, -2.0, 0.0), type_mask=0x09C7))
    hb = streamer.run(lambda: vel[0], lambda m: m.get_type() == "HEARTBEAT"
                      and m.get_srcComponent() == 1 and mode_of(m) != OFFBOARD, 30.0)
    assert hb is not None, f"no fence action while flying west at 2 m/s; texts {rec.texts}"
    assert mode_of(hb) == HOLD, f"GF_ACTION 2: expected HOLD, got {hb}"
    assert any(t.startswith("Geofence breach predicted") for _, t in rec.texts), \
        f"no 'Geofence breach predicted' STATUSTEXT: {rec.texts}"
    rest = wait_position(conn, lambda m: math.hypot(m.vx, m.vy, m.vz) < 0.05, 20.0)
    assert rest is not None, "did not stop after the breach prediction"
    far = max(math.hypot(p[1], p[2]) for p in rec.positions + [(0, rest.x, rest.y)])
    assert far < 12.0, f"went {far:.2f} m from home, fence radius 12 m"
    print(f"breach hold: stopped {math.hypot(rest.x, rest.y):.2f} m from home (max {far:.2f})")


# --------------------------------------------------------------------------- link loss

def test_gcs_link_loss_failsafe_holds(sitl_factory):
    """Real time: COM_DL_LOSS_T is counted on the wall clock as well."""
    sitl, conn = sitl_conn(sitl_factory, speed=1)
    quiet_telemetry(conn)
    set_param(conn, "NAV_DLL_ACT", 1, INT32)
    set_param(conn, "COM_DL_LOSS_T", 2.0)
    upload_ok(conn, [wp(30, 0, 3.0)])
    rec = record(conn)

    last_hb = [0.0]

    def pump(until, timeout, heartbeats=True):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if heartbeats and time.monotonic() - last_hb[0] >= 0.5:
                conn.mav.heartbeat_send(6, 8, 0, 0, 0)
                last_hb[0] = time.monotonic()
            m = conn.recv_match(blocking=True, timeout=0.1)
            if m is not None and until(m):
                return m
        return None

    pump(lambda m: False, 1.0)
    command_ok(conn, MISSION_START, (0, 0))
    # Heartbeats for 3.5 s (> COM_DL_LOSS_T) in the air: no failsafe.
    m = pump(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -2.0, 15.0)
    assert m is not None, "did not climb above 2 m"
    pump(lambda m: False, 3.5)
    hb = conn.messages["HEARTBEAT"]
    assert mode_of(hb) == MISSION, f"failsafe with heartbeats flowing: {hb}; {rec.texts}"
    assert not any("link lost" in t for _, t in rec.texts), rec.texts

    stopped = last_hb[0]
    txt = pump(lambda m: m.get_type() == "STATUSTEXT" and "link lost" in m.text, 8.0,
               heartbeats=False)
    assert txt is not None, f"no link-loss STATUSTEXT 8 s after the last heartbeat: {rec.texts}"
    delay = time.monotonic() - stopped
    print(f"link loss reported {delay:.2f} s after the last GCS heartbeat")
    assert txt.text.startswith("Failsafe: GCS data link lost"), txt
    assert 1.9 <= delay <= 3.0, f"link loss after {delay:.2f} s, COM_DL_LOSS_T = 2 s"
    hb = wait_heartbeat(conn, 2.0, lambda h: mode_of(h) != MISSION)
    assert hb is not None, "still AUTO.MISSION after the link loss"
    assert mode_of(hb) == HOLD and is_armed(hb), f"NAV_DLL_ACT 1: expected HOLD armed, got {hb}"
    rest = wait_position(conn, lambda m: math.hypot(m.vx, m.vy, m.vz) < 0.05, 10.0)
    assert rest is not None and rest.x < 25.0 and rest.z < -2.0, f"after the failsafe: {rest}"


# --------------------------------------------------------------------------- capabilities

def test_autopilot_version_capabilities_and_protocol_version(sitl_factory):
    sitl, conn = sitl_conn(sitl_factory)
    ack, av = command_and_reply(conn, REQUEST_MESSAGE, (148,), "AUTOPILOT_VERSION")
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"REQUEST_MESSAGE 148: {ack}"
    assert av is not None, "no AUTOPILOT_VERSION"
    caps = av.capabilities
    for bit, name in ((1, "MISSION_FLOAT"), (4, "MISSION_INT"), (16384, "MISSION_FENCE"),
                      (32768, "MISSION_RALLY")):
        assert caps & bit, f"capability {name} ({bit}) missing: {caps:#x}"

    ack, pv = command_and_reply(conn, REQUEST_MESSAGE, (300,), "PROTOCOL_VERSION")
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"REQUEST_MESSAGE 300: {ack}"
    assert pv is not None, "no PROTOCOL_VERSION"
    assert pv.version == 200 and pv.min_version <= 200 <= pv.max_version, pv

    for msg_id in (395, 397):
        ack = command_long(conn, REQUEST_MESSAGE, (msg_id,))
        assert ack is not None and ack.result == UNSUPPORTED_CMD, \
            f"REQUEST_MESSAGE {msg_id}: expected UNSUPPORTED (3), got {ack}"
