"""Parameters over MAVLink against a real `sim-bridge sitl` (docs/mavlink-wire.md section 5):
PARAM_REQUEST_LIST complete and consistent, PARAM_REQUEST_READ by name and by index,
PARAM_SET of a REAL32 and of an INT32 (PX4 bytewise encoding) with read-back, invalid sets
refused (PARAM_ERROR and/or an unchanged echo), and a takeoff that climbs to the new
MIS_TAKEOFF_ALT. Runs at 4x real time (only vehicle-side timing matters here).
"""

import math
import struct

from conftest import HOLD, arm, recv_until, takeoff, wait_heartbeat

REAL32 = 9
INT32 = 6


def int_bits(value):
    """An INT32 parameter's value as PX4 puts it into the float field (bytewise)."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def as_int(param_value):
    return struct.unpack("<i", struct.pack("<f", param_value))[0]


def fetch_all(conn, timeout=20.0):
    """PARAM_REQUEST_LIST; returns {index: PARAM_VALUE} once param_count values arrived."""
    conn.mav.param_request_list_send(1, 1)
    got, count = {}, None
    while count is None or len(got) < count:
        m = recv_until(conn, "PARAM_VALUE", timeout)
        assert m is not None, f"list stalled at {len(got)} of {count}"
        if count is None:
            count = m.param_count
        assert m.param_count == count, f"param_count changed: {m}"
        assert 0 <= m.param_index < count, f"index out of range: {m}"
        assert m.param_index not in got or got[m.param_index].param_id == m.param_id, m
        got[m.param_index] = m
    return got


def read(conn, name=None, index=-1, timeout=2.0):
    conn.mav.param_request_read_send(1, 1, (name or "").encode(), index)
    # PARAM_VALUE only: a PARAM_ERROR about name may still be in flight from a refused set.
    if name is not None:
        return recv_until(conn, "PARAM_VALUE", timeout, lambda m: m.param_id == name)
    return recv_until(conn, "PARAM_VALUE", timeout, lambda m: m.param_index == index)


def set_param(conn, name, value, ptype, timeout=2.0):
    """PARAM_SET; returns the first PARAM_VALUE or PARAM_ERROR about that name."""
    conn.mav.param_set_send(1, 1, name.encode(), value, ptype)
    return recv_until(conn, ["PARAM_VALUE", "PARAM_ERROR"], timeout,
                      lambda m: m.param_id == name)


def test_parameters_list_set_read_back_and_takeoff_altitude(sitl_factory):
    sitl = sitl_factory(speed=4)
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None

    params = fetch_all(conn)
    count = len(params)
    names = [params[i].param_id for i in range(count)]
    assert len(set(names)) == count, "duplicate parameter names"
    assert all(0 < len(n) <= 16 for n in names)
    by_name = {p.param_id: p for p in params.values()}
    for required in ["MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT",
                     "COM_DISARM_LAND", "COM_DISARM_PRFLT", "SMH_KP_X"]:
        assert required in by_name, f"{required} missing from the list"
    for p in params.values():
        assert p.param_type in (REAL32, INT32), f"unexpected type: {p}"
        if p.param_type == REAL32:
            assert math.isfinite(p.param_value), f"non-finite value: {p}"
    assert by_name["MIS_TAKEOFF_ALT"].param_type == REAL32
    assert by_name["MIS_TAKEOFF_ALT"].param_value == 2.5
    assert by_name["RTL_RETURN_ALT"].param_value == 10.0
    assert by_name["COM_OF_LOSS_T"].param_value == 1.0
    assert by_name["COM_OBL_RC_ACT"].param_type == INT32
    assert as_int(by_name["COM_OBL_RC_ACT"].param_value) == 5  # Hold

    # Read by name and by index agree with the list.
    alt = read(conn, "MIS_TAKEOFF_ALT")
    assert alt is not None and alt.get_type() == "PARAM_VALUE"
    assert (alt.param_index, alt.param_value, alt.param_count) == (
        by_name["MIS_TAKEOFF_ALT"].param_index, 2.5, count)
    for index in (0, count - 1, by_name["COM_OBL_RC_ACT"].param_index):
        m = read(conn, index=index)
        assert m is not None and m.param_id == params[index].param_id, f"index {index}: {m}"
        assert m.param_value == params[index].param_value or (
            math.isnan(m.param_value) and math.isnan(params[index].param_value))

    # Unknown name: silence or PARAM_ERROR, never another parameter.
    conn.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    m = recv_until(conn, ["PARAM_VALUE", "PARAM_ERROR"], 1.5)
    assert m is None or (m.get_type() == "PARAM_ERROR" and m.param_id == "NO_SUCH_PARAM"), \
        f"unknown name answered with: {m}"

    # REAL32 set + echo with the same name, type, index, count.
    echo = set_param(conn, "MIS_TAKEOFF_ALT", 4.0, REAL32)
    assert echo is not None and echo.get_type() == "PARAM_VALUE", f"set: {echo}"
    assert (echo.param_value, echo.param_type, echo.param_index, echo.param_count) == (
        4.0, REAL32, by_name["MIS_TAKEOFF_ALT"].param_index, count)
    assert read(conn, "MIS_TAKEOFF_ALT").param_value == 4.0

    # INT32 bytewise: COM_OBL_RC_ACT = 4 (Land), then back to 5 (Hold).
    for value in (4, 5):
        echo = set_param(conn, "COM_OBL_RC_ACT", int_bits(value), INT32)
        assert echo is not None and echo.get_type() == "PARAM_VALUE", f"set: {echo}"
        assert echo.param_type == INT32 and as_int(echo.param_value) == value, f"echo: {echo}"
        back = read(conn, "COM_OBL_RC_ACT")
        assert back.param_type == INT32 and as_int(back.param_value) == value, f"read: {back}"

    # Invalid sets: refused, value unchanged.
    invalid = [
        ("MIS_TAKEOFF_ALT", float("nan"), REAL32),
        ("MIS_TAKEOFF_ALT", float("inf"), REAL32),
        ("MIS_TAKEOFF_ALT", -3.0, REAL32),          # below the ground
        ("MIS_TAKEOFF_ALT", 1e9, REAL32),           # absurd
        ("MIS_TAKEOFF_ALT", int_bits(3), INT32),    # wrong type
        ("COM_OBL_RC_ACT", int_bits(77), INT32),    # not an action
        ("COM_OBL_RC_ACT", 4.0, REAL32),            # wrong type
        ("COM_OF_LOSS_T", float("nan"), REAL32),
    ]
    for name, value, ptype in invalid:
        before = read(conn, name)
        assert before is not None and before.get_type() == "PARAM_VALUE"
        reply = set_param(conn, name, value, ptype)
        assert reply is not None, f"no answer to an invalid PARAM_SET {name}={value}/{ptype}"
        if reply.get_type() == "PARAM_VALUE":
            assert reply.param_type == before.param_type and \
                struct.pack("<f", reply.param_value) == struct.pack("<f", before.param_value), \
                f"invalid PARAM_SET {name}={value}/{ptype} changed it: {reply}"
        after = read(conn, name)
        assert after is not None and after.get_type() == "PARAM_VALUE"
        assert after.param_type == before.param_type and \
            struct.pack("<f", after.param_value) == struct.pack("<f", before.param_value), \
            f"invalid PARAM_SET {name}={value}/{ptype}: {before} -> {after}"
    reply = set_param(conn, "NO_SUCH_PARAM", 1.0, REAL32)
    assert reply is None or reply.get_type() == "PARAM_ERROR", f"unknown set: {reply}"

    # The list is unchanged in shape, with the new values.
    again = fetch_all(conn)
    assert [again[i].param_id for i in range(len(again))] == names
    assert {p.param_id: p for p in again.values()}["MIS_TAKEOFF_ALT"].param_value == 4.0

    # Takeoff climbs to the new MIS_TAKEOFF_ALT.
    arm(conn)
    pos = takeoff(conn, 4.0)
    hb = wait_heartbeat(conn, 3.0)
    assert hb is not None and (hb.custom_mode >> 16 & 0xFF, hb.custom_mode >> 24) == HOLD
    m = recv_until(conn, "LOCAL_POSITION_NED", 2.0)
    assert abs(m.z + 4.0) < 0.1, f"not holding 4 m: {m} (reached {pos})"
