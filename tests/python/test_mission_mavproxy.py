"""MAVProxy 1.8.75 against a real `sim-bridge sitl` (GCS link, 10x real time): the mission
protocol as MAVProxy's `wp` and `fence` modules drive it, with a pymavlink connection on the
API link watching the vehicle (both links carry everything).

- `wp load` of a QGC WPL 110 file (tests/python/data/mission_takeoff_3wp.waypoints: a takeoff
  and 3 waypoints, frame 3); MAVProxy sends every line, index 0 included, as MISSION_ITEM_INT
  with int(deg * 1e7) (truncated) coordinates, and never sends the final ACK of a download;
- `wp list`: MAVProxy's listing and the vehicle's download on the API link both match the file;
- `arm throttle`, `mode MISSION`: flown to the end (MISSION_ITEM_REACHED 0..3, MISSION_CURRENT
  mission_state 5 on the API link), then `wp clear`;
- `fence load` / `fence list` / `fence clear` of a QGC WPL 110 fence file
  (tests/python/data/fence_square_40m.waypoints: an inclusion square and an exclusion circle).
  MAVProxy 1.8.75's fence module (modules/mavproxy_fence.py) is the MissionItemProtocol one
  (modules/lib/mission_item_protocol.py, pymavlink's mavwp.MissionItemProtocol_Fence): it
  uploads and downloads MISSION_COUNT/REQUEST_INT/ITEM_INT with mission_type 1, and nothing in
  it depends on the autopilot type (the old FENCE_POINT module is only a fallback for an old
  pymavlink), so it works against a PX4 heartbeat and is tested here.

Client bug worked around (not a vehicle failure): `mode MISSION` fails in MAVProxy 1.8.75 +
pymavlink 2.4.50 for PX4 autopilots with "ERROR in command ['MISSION']: required argument is
not a float" (MAVProxy/modules/mavproxy_mode.py passes pymavlink's px4_map tuple to
set_mode(), docs/mavlink-wire.md section 8), before anything is sent. The test sends `mode MISSION`
first and, when exactly that error comes back, sends what px4_map holds for MISSION with
`long DO_SET_MODE 29 4 4`. Any other outcome is checked strictly.

The module list leaves out ftp (MAVProxy would first try MAVFTP for parameters and missions).
COM_DISARM_PRFLT is raised with `param set` first: at 10x its 10 s pre-flight auto-disarm is
one second of wall time.
"""

import math
import time
from pathlib import Path

from conftest import HOLD, MISSION, is_armed, mode_of, recv_until, wait_heartbeat
from test_mission_pymavlink import (COMPLETE, FENCE_T, MISSION_T, NO_MISSION, download,
                                    quiet_telemetry, request_count, same_f32,
                                    without_trailing_repeats)
from test_sitl_mavproxy import MavProxy

import test_sitl_mavproxy

DATA = Path(__file__).resolve().parent / "data"
MISSION_FILE = DATA / "mission_takeoff_3wp.waypoints"
FENCE_FILE = DATA / "fence_square_40m.waypoints"
MODULES = "link,param,wp,mode,cmdlong,arm,fence,misc"
MODE_BUG = "ERROR in command ['MISSION']: required argument is not a float"


def start_mavproxy(master, workdir):
    """test_sitl_mavproxy's MavProxy with this test's module list (its global, restored)."""
    saved = test_sitl_mavproxy.MODULES
    test_sitl_mavproxy.MODULES = MODULES
    try:
        return MavProxy(master, workdir)
    finally:
        test_sitl_mavproxy.MODULES = saved


def read_wpl(path):
    """The items of a QGC WPL 110 file as MAVProxy sends them (x/y int(deg * 1e7))."""
    lines = path.read_text().splitlines()
    assert lines[0].strip() == "QGC WPL 110", f"{path}: not a QGC WPL 110 file"
    items = []
    for line in lines[1:]:
        if not line.strip():
            continue
        a = line.split()
        assert len(a) == 12, f"{path}: {line!r}"
        items.append(dict(seq=int(a[0]), current=int(a[1]), frame=int(a[2]), command=int(a[3]),
                          params=[float(v) for v in a[4:8]], lat=float(a[8]), lon=float(a[9]),
                          x=int(float(a[8]) * 1e7), y=int(float(a[9]) * 1e7), z=float(a[10]),
                          autocontinue=int(a[11])))
    return items


LIST_LINE = (r"^(\d+) (\d+) (-?[\d.]+) (-?[\d.]+) (-?[\d.]+) p1=(-?[\d.]+) p2=(-?[\d.]+) "
             r"p3=(-?[\d.]+) p4=(-?[\d.]+) cur=(\d) auto=(\d)")


def expect_listing(mp, n, what):
    """MAVProxy's `wp list` / `fence list` output: n item lines; returns them parsed."""
    mp.expect(rf"Requesting {n} {what}", 10.0)
    rows = []
    for _ in range(n):
        m = mp.expect(LIST_LINE, 10.0)
        g = m.groups()
        rows.append(dict(command=int(g[0]), frame=int(g[1]), lat=float(g[2]), lon=float(g[3]),
                         z=float(g[4]), params=[float(v) for v in g[5:9]], cur=int(g[9]),
                         auto=int(g[10])))
    mp.expect(rf"Saved {n} {what} to ", 5.0)
    return rows


def check_listing(rows, items, what):
    assert len(rows) == len(items)
    for i, (r, e) in enumerate(zip(rows, items)):
        where = f"MAVProxy {what} list line {i}: {r} vs file {e}"
        assert (r["command"], r["frame"], r["auto"]) == \
            (e["command"], e["frame"], e["autocontinue"]), where
        assert abs(r["lat"] - e["x"] * 1e-7) < 2e-7 and abs(r["lon"] - e["y"] * 1e-7) < 2e-7, where
        assert abs(r["z"] - e["z"]) < 1e-4, where
        assert all(abs(a - b) < 0.05 for a, b in zip(r["params"], e["params"])), where


def check_download(watch, items, mission_type, what):
    """The vehicle's plan (downloaded on the API link) equals the file, field by field."""
    count, got = download(watch, mission_type)
    assert count.count == len(items), f"{what}: vehicle holds {count.count} items: {count}"
    assert count.opaque_id != 0, count
    for g, e in zip(got, items):
        where = f"{what} item {e['seq']}: vehicle {g} vs file {e}"
        assert (g.seq, g.command, g.frame, g.autocontinue, g.mission_type) == \
            (e["seq"], e["command"], e["frame"], e["autocontinue"], mission_type), where
        assert (g.x, g.y) == (e["x"], e["y"]), where
        assert same_f32(g.z, e["z"]), where
        for k, name in enumerate(("param1", "param2", "param3", "param4")):
            assert same_f32(getattr(g, name), e["params"][k]), where
    return count


def test_mavproxy_wp_load_list_fly_clear_and_fence(sitl_factory, tmp_path):
    sitl = sitl_factory(speed=10)
    watch = sitl.connect("api")
    assert wait_heartbeat(watch, 10.0) is not None
    quiet_telemetry(watch, lpos_hz=10.0)
    reached = []
    currents = []

    def hook(conn, m):
        if m.get_type() == "MISSION_ITEM_REACHED":
            reached.append(m.seq)
        elif m.get_type() == "MISSION_CURRENT":
            currents.append((m.seq, m.total, m.mission_state))
    watch.message_hooks.append(hook)

    items = read_wpl(MISSION_FILE)
    assert [i["command"] for i in items] == [22, 16, 16, 16], "data file: takeoff + 3 waypoints"
    fence_items = read_wpl(FENCE_FILE)

    mp = start_mavproxy(sitl.gcs_url, tmp_path)
    try:
        mp.expect(r"Detected vehicle 1:1", 20.0)
        mp.expect(r"Received \d+ parameters", 30.0)
        mp.send("param set COM_DISARM_PRFLT 120")
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            watch.mav.param_request_read_send(1, 1, b"COM_DISARM_PRFLT", -1)
            p = recv_until(watch, "PARAM_VALUE", 1.0, lambda p: p.param_id == "COM_DISARM_PRFLT")
            if p is not None and p.param_value == 120.0:
                break
        else:
            raise AssertionError("MAVProxy's param set COM_DISARM_PRFLT 120 not applied")

        # wp load: the vehicle requests every item, MAVProxy reports the ACK.
        mp.send(f"wp load {MISSION_FILE}")
        mp.expect(r"Loaded 4 waypoints from ", 5.0)
        mp.expect(r"Sent all 4 waypoints", 10.0)
        mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 5.0)
        count = check_download(watch, items, MISSION_T, "mission after wp load")
        mc = recv_until(watch, "MISSION_CURRENT", 3.0, lambda m: m.total == 4)
        assert mc is not None and mc.mission_id == count.opaque_id, f"MISSION_CURRENT: {mc}"

        # wp list: MAVProxy's own download, printed line by line.
        mp.send("wp list")
        rows = expect_listing(mp, 4, "waypoints")
        check_listing(rows, items, "wp")
        assert [r["cur"] for r in rows] == [1, 0, 0, 0], f"current flags: {rows}"

        # Arm and start the mission.
        mp.send("arm throttle")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 5.0)
        assert wait_heartbeat(watch, 3.0, is_armed) is not None, "API link: not armed"
        mp.send("mode MISSION")
        m = mp.expect(r"Mode MISSION|ERROR in command \['MISSION'\].*", 5.0)
        if m.group(0) == MODE_BUG:
            print(f"MAVProxy client bug: {MODE_BUG!r}; sending long DO_SET_MODE 29 4 4")
            mp.send("long DO_SET_MODE 29 4 4")
            mp.expect(r"DO_SET_MODE: ACCEPTED", 5.0)
            mp.expect(r"Mode MISSION", 5.0)
        else:
            assert m.group(0) == "Mode MISSION", f"mode MISSION: {m.group(0)}"
        hb = wait_heartbeat(watch, 3.0, lambda h: mode_of(h) == MISSION)
        assert hb is not None and is_armed(hb), "API link: not in AUTO.MISSION armed"
        done = recv_until(watch, "MISSION_CURRENT", 90.0, lambda m: m.mission_state == COMPLETE)
        assert done is not None, f"mission not complete; reached {reached}, last {currents[-3:]}"
        assert (done.seq, done.total) == (3, 4), f"at the end: {done}"
        assert without_trailing_repeats(reached) == [0, 1, 2, 3], \
            f"MISSION_ITEM_REACHED: {reached}"
        last = items[3]
        north = (last["x"] * 1e-7 - 47.3977420) * math.pi / 180 * 6371000.0
        east = (last["y"] * 1e-7 - 8.5455940) * math.pi / 180 * 6371000.0 * \
            math.cos(math.radians(47.3977420))
        pos = recv_until(watch, "LOCAL_POSITION_NED", 20.0,
                         lambda p: math.dist((p.x, p.y, p.z), (north, east, -last["z"])) < 0.2
                         and math.hypot(p.vx, p.vy, p.vz) < 0.05)
        assert pos is not None, (f"not holding at the last waypoint ({north:.2f}, {east:.2f}, "
                                 f"{-last['z']}): {watch.messages.get('LOCAL_POSITION_NED')}")
        hb = wait_heartbeat(watch, 2.0)
        assert mode_of(hb) == MISSION and is_armed(hb), f"after the mission: {hb}"

        # wp clear: no mission any more.
        mp.send("wp clear")
        mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 5.0)
        assert request_count(watch, MISSION_T).count == 0, "wp clear left a mission"
        mc = recv_until(watch, "MISSION_CURRENT", 3.0, lambda m: m.total == 65535)
        assert mc is not None and mc.mission_state == NO_MISSION, f"after wp clear: {mc}"
        hb = wait_heartbeat(watch, 3.0, lambda h: mode_of(h) != MISSION)
        assert hb is not None and mode_of(hb) == HOLD, f"clearing the flown plan: {hb}"

        # Fence: load, list, vehicle's download, clear.
        mp.send(f"fence load {FENCE_FILE}")
        mp.expect(r"Loaded 5 fence items from ", 5.0)
        mp.expect(r"Sent all 5 fence items", 10.0)
        mp.expect(r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED", 5.0)
        fcount = check_download(watch, fence_items, FENCE_T, "fence after fence load")
        mc = recv_until(watch, "MISSION_CURRENT", 3.0, lambda m: m.fence_id != 0)
        assert mc is not None and mc.fence_id == fcount.opaque_id, f"fence_id: {mc}"
        mp.send("fence list")
        rows = expect_listing(mp, 5, "fence items")
        check_listing(rows, fence_items, "fence")
        mp.send("fence clear")
        mp.expect(r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED", 5.0)
        assert request_count(watch, FENCE_T).count == 0, "fence clear left a fence"
    finally:
        exited = mp.close()
        print("\n".join(mp.transcript))
    assert exited, "MAVProxy did not exit after stdin was closed"
