"""The vehicle's own flight log, read as PX4 users read theirs: `sim-bridge sitl --data-dir`
writes a ULog per flight (arm to disarm) under `log/YYYY-MM-DD/HH_MM_SS.ulg`, and pyulog (the
library behind Flight Review and `ulog_info`, `ulog_params`, `ulog2csv`) reads it.

- test_a_flight_writes_one_ulog_pyulog_reads: arm, take off to 2.5 m, land, disarm: one file,
  no pyulog warning, PX4's topics (vehicle_local_position, vehicle_attitude, vehicle_status,
  vehicle_local_position_setpoint, battery_status) and the SMH's (smh_swash, smh_controller)
  at their rates, the take-off in vehicle_local_position.z (NED), the swash positions within
  +-L, every parameter with its value, the information PX4 writes (sys_name, ver_sw, time).
"""

import contextlib
import datetime
import io
import math
import re
import time

import pytest

from conftest import (arm, command_ok, recv_until, takeoff, wait_heartbeat, wait_param)
from test_failure_injection import set_int_param

pyulog = pytest.importorskip("pyulog")

LAND_CMD = 21


def test_a_flight_writes_one_ulog_pyulog_reads(sitl_factory, tmp_path):
    data = tmp_path / "data"
    sitl = sitl_factory(speed=5, extra=["--data-dir", str(data)])
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None
    arm(conn)
    takeoff(conn)
    command_ok(conn, LAND_CMD, (0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan")))
    disarmed = recv_until(conn, "HEARTBEAT", 60.0,
                          lambda m: m.get_srcSystem() == 1 and not m.base_mode & 128)
    assert disarmed is not None, "not disarmed after the landing"
    time.sleep(0.5)
    assert sitl.stop() == 0, sitl.stderr()[-2000:]

    logs = sorted(data.glob("log/*/*.ulg"))
    assert len(logs) == 1, logs
    day, name = logs[0].parent.name, logs[0].name
    assert re.fullmatch(r"\d{4}-\d\d-\d\d", day) and re.fullmatch(r"\d\d_\d\d_\d\d\.ulg", name)
    stamp = datetime.datetime.strptime(f"{day} {name[:8]}", "%Y-%m-%d %H_%M_%S")
    age = datetime.datetime.utcnow() - stamp
    assert datetime.timedelta(0) <= age < datetime.timedelta(minutes=5), (stamp, age)

    said = io.StringIO()
    with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
        ulog = pyulog.ULog(str(logs[0]))
    assert said.getvalue() == "", f"pyulog: {said.getvalue()}"
    size = logs[0].stat().st_size
    topics = {d.name: d for d in ulog.data_list}
    print(f"{logs[0].name}: {size} B, {len(ulog.initial_parameters)} parameters, topics",
          {k: len(v.data["timestamp"]) for k, v in topics.items()})
    assert not ulog.has_data_appended and ulog.dropouts == [], ulog.dropouts
    assert ulog.msg_info_dict["sys_name"] == "SMH"
    assert "ver_sw" in ulog.msg_info_dict and ulog.msg_info_dict["time_ref_utc"] > 0
    for t in ("vehicle_local_position", "vehicle_attitude", "vehicle_status",
              "vehicle_local_position_setpoint", "battery_status", "smh_swash",
              "smh_controller"):
        assert t in topics, f"no {t}: {sorted(topics)}"
    params = ulog.initial_parameters
    assert params["COM_LOW_BAT_ACT"] == 0 and params["MPC_LAND_SPEED"] > 0, params
    assert len(params) > 50

    lp = topics["vehicle_local_position"].data
    ts = lp["timestamp"]
    duration = (ts[-1] - ts[0]) * 1e-6
    rate = (len(ts) - 1) / duration
    assert 9.0 <= rate <= 11.0, f"vehicle_local_position at {rate:.1f} Hz"
    assert min(lp["z"]) < -2.3, f"no take-off to 2.5 m in z: {min(lp['z'])}"
    assert abs(lp["z"][0]) < 0.1 and abs(lp["z"][-1]) < 0.15, (lp["z"][0], lp["z"][-1])
    sw = topics["smh_swash"].data
    rate = (len(sw["timestamp"]) - 1) / ((sw["timestamp"][-1] - sw["timestamp"][0]) * 1e-6)
    assert 95.0 <= rate <= 105.0, f"smh_swash at {rate:.1f} Hz"
    limit = sw["stroke_limit"][0]
    assert limit == pytest.approx(0.2)
    assert all(abs(x) <= limit + 1e-6 for x in list(sw["l_x"]) + list(sw["l_y"]))
    q = topics["vehicle_attitude"].data
    norms = [math.sqrt(sum(q[f"q[{i}]"][k] ** 2 for i in range(4))) for k in range(len(q["timestamp"]))]
    assert all(abs(n - 1.0) < 1e-4 for n in norms)
    status = topics["vehicle_status"].data
    assert status["arming_state"][0] == 2 and 17 in set(status["nav_state"]), status
    print(f"bytes per flight-second: {size / duration:.0f}")
