"""`sim-bridge sitl --data-dir DIR` with raw pymavlink: a mission, a geofence and rally points
uploaded and a parameter set survive a restart on the same folder and download equal; a
corrupt plans file boots without plans and says so in a STATUSTEXT and on stderr.

SITL only (with HIL the data lives on the board: `hil` refuses --data-dir). Every wait has a
deadline.
"""

import math
import os
import struct

import pytest

from conftest import recv_until, wait_heartbeat, wait_param

pytestmark = pytest.mark.skipif(os.environ.get("SMH_VEHICLE") == "hil",
                                reason="--data-dir is for sitl; a HIL board keeps its own data")

NAN = float("nan")
LAT0, LON0 = 47.3977420, 8.5455940
M_PER_DEG = math.pi / 180.0 * 6371000.0
MISSION_T, FENCE_T, RALLY_T = 0, 1, 2
F_MISSION, F_REL_INT = 2, 6
ACCEPTED = 0


def ll(north, east):
    lat = LAT0 + north / M_PER_DEG
    lon = LON0 + east / (M_PER_DEG * math.cos(math.radians(LAT0)))
    return round(lat * 1e7), round(lon * 1e7)


def item(cmd, frame, p, north=0.0, east=0.0, z=0.0, xy=None):
    x, y = xy if xy is not None else ll(north, east)
    return (cmd, frame, tuple(p), x, y, z)


def plans():
    mission = [
        item(22, F_REL_INT, (NAN, NAN, NAN, NAN), 0, 0, 3.0),
        item(16, F_REL_INT, (0.0, 0.5, 0.0, NAN), 5, 0, 3.0),
        item(178, F_MISSION, (1.0, 1.5, -1.0, NAN), xy=(0, 0)),
        item(16, F_REL_INT, (2.0, 0.5, 0.0, 90.0), 5, 5, 4.0),
        item(177, F_MISSION, (1.0, 2.0, NAN, NAN), xy=(0, 0)),
        item(21, F_REL_INT, (NAN, NAN, NAN, NAN), 0, 0, 0.0),
    ]
    square = [(-30, -30), (-30, 30), (30, 30), (30, -30)]
    fence = [item(5001, F_REL_INT, (4.0, 0.0, 0.0, 0.0), n, e) for n, e in square]
    fence.append(item(5004, F_REL_INT, (3.0, 0.0, 0.0, 0.0), 10, 10))
    rally = [item(5100, F_REL_INT, (0.0, 0.0, 0.0, 0.0), 8, 0, 5.0),
             item(5100, F_REL_INT, (0.0, 0.0, 0.0, 0.0), -8, 2, 6.0)]
    return {MISSION_T: mission, FENCE_T: fence, RALLY_T: rally}


def upload(conn, t, items, timeout=10.0):
    conn.mav.mission_count_send(1, 1, len(items), t)
    while True:
        msg = recv_until(conn, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                         timeout, lambda m: m.mission_type == t)
        assert msg is not None, f"upload of type {t} stalled"
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        cmd, frame, p, x, y, z = items[msg.seq]
        conn.mav.mission_item_int_send(1, 1, msg.seq, frame, cmd, 0, 1, *p, x, y, z, t)


def download(conn, t, timeout=5.0):
    conn.mav.mission_request_list_send(1, 1, t)
    count = recv_until(conn, "MISSION_COUNT", timeout, lambda m: m.mission_type == t)
    assert count is not None, f"no MISSION_COUNT for type {t}"
    out = []
    for seq in range(count.count):
        conn.mav.mission_request_int_send(1, 1, seq, t)
        it = recv_until(conn, "MISSION_ITEM_INT", timeout,
                        lambda m, s=seq: m.seq == s and m.mission_type == t)
        assert it is not None, f"no item {seq} of type {t}"
        out.append(item(it.command, it.frame, (it.param1, it.param2, it.param3, it.param4),
                        z=it.z, xy=(it.x, it.y)))
    return count.opaque_id, out


def bits(items):
    """Items with every float as its bit pattern (NaN == NaN)."""
    f = lambda v: struct.pack("<f", v)
    return [(c, fr, tuple(f(v) for v in p), x, y, f(z)) for c, fr, p, x, y, z in items]


def param_set(conn, name, value):
    conn.mav.param_set_send(1, 1, name.encode(), value, 9)
    echo = wait_param(conn, name, 3.0)
    assert echo is not None and echo.param_value == pytest.approx(value), echo


def param_read(conn, name):
    conn.mav.param_request_read_send(1, 1, name.encode(), -1)
    m = wait_param(conn, name, 3.0)
    assert m is not None, f"no PARAM_VALUE {name}"
    return m.param_value


def test_plans_and_parameters_survive_a_restart(sitl_factory, tmp_path):
    data = tmp_path / "vehicle-data"
    first = sitl_factory(speed=1, extra=["--data-dir", str(data)])
    conn = first.connect("gcs")
    assert wait_heartbeat(conn) is not None
    want = plans()
    for t, items in want.items():
        assert upload(conn, t, items) == ACCEPTED, f"type {t}"
    ids = {t: download(conn, t)[0] for t in want}
    param_set(conn, "MPC_XY_CRUISE", 3.25)
    assert first.stop() == 0, first.stderr()
    assert (data / "params.bin").is_file() and (data / "plans.bin").is_file()

    second = sitl_factory(speed=1, extra=["--data-dir", str(data)])
    conn = second.connect("gcs")
    assert wait_heartbeat(conn) is not None
    for t, items in want.items():
        opaque_id, got = download(conn, t)
        assert bits(got) == bits(items), f"type {t}"
        assert opaque_id == ids[t] != 0, f"type {t}: the same plan, the same opaque id"
    assert param_read(conn, "MPC_XY_CRUISE") == pytest.approx(3.25)
    assert second.stop() == 0, second.stderr()


def test_a_corrupt_plans_file_boots_without_plans_and_says_so(sitl_factory, tmp_path):
    data = tmp_path / "vehicle-data"
    first = sitl_factory(speed=1, extra=["--data-dir", str(data)])
    conn = first.connect("gcs")
    assert wait_heartbeat(conn) is not None
    assert upload(conn, MISSION_T, plans()[MISSION_T]) == ACCEPTED
    assert first.stop() == 0
    path = data / "plans.bin"
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0x01
    path.write_bytes(bytes(raw))

    second = sitl_factory(speed=1, extra=["--data-dir", str(data)])
    conn = second.connect("gcs")
    assert wait_heartbeat(conn) is not None
    conn.mav.heartbeat_send(6, 8, 0, 0, 4)  # a GCS speaks: the warning is sent again
    text = recv_until(conn, "STATUSTEXT", 5.0, lambda m: m.text.startswith("Stored plans"))
    assert text is not None, "no STATUSTEXT about the stored plans"
    assert text.text == "Stored plans bad (bad checksum): defaults"
    assert download(conn, MISSION_T) == (0, [])
    assert second.stop() == 0
    err = second.stderr()
    assert "plans.bin" in err and "bad checksum" in err, err
    assert path.read_bytes() == bytes(raw), "the corrupt file is kept until the data changes"
