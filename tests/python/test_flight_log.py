"""The vehicle's own flight log, read as PX4 users read theirs: `sim-bridge sitl --data-dir`
writes a ULog per flight (arm to disarm) under `log/YYYY-MM-DD/HH_MM_SS.ulg`, and pyulog (the
library behind Flight Review and `ulog_info`, `ulog_params`, `ulog2csv`) reads it.

- test_a_flight_writes_one_ulog_pyulog_reads: arm, take off to 2.5 m, land, disarm: one file,
  no pyulog warning, PX4's topics (vehicle_local_position, vehicle_attitude, vehicle_status,
  vehicle_local_position_setpoint, battery_status) and the SMH's (smh_swash, smh_controller)
  at their rates, the take-off in vehicle_local_position.z (NED), the swash positions within
  +-L, every parameter with its value, the information PX4 writes (sys_name, ver_sw, time).
- test_the_main_command_logs_out_of_the_box: no --data-dir, as the README's main command:
  the flight's ULog is under ./sitl-data/log/, with the STATUSTEXTs ("Armed", "Disarmed") as
  logged strings at their levels; SDLOG_MODE 2 then logs from the moment it is set through a
  disarm until the session ends, and SDLOG_MODE -1 logs nothing.
- test_mavproxy_log_list_and_download, test_grpc_log_files_and_ftp: MAVProxy's `log` module
  and MAVSDK's gRPC API (LogFiles, and Ftp on log/) on the same logs, byte for byte.
- test_logs_download_over_mavlink_byte_exact_and_erase: two short flights; LOG_REQUEST_LIST
  lists both with their sizes and UTC times, LOG_REQUEST_DATA downloads one byte for byte
  (pymavlink), MAVSDK's LogFiles lists and downloads the other byte for byte, LOG_ERASE is
  refused while armed and then removes every log.
"""

import asyncio
import contextlib
import datetime
import io
import math
import re
import time
from pathlib import Path

import pytest

from conftest import arm, command_ok, recv_until, takeoff, wait_heartbeat

pyulog = pytest.importorskip("pyulog")

LAND_CMD = 21


def land_and_stop(conn, sitl):
    """NAV_LAND, wait for the disarm (which closes the ULog), stop the SITL cleanly."""
    command_ok(conn, LAND_CMD, (0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan")))
    disarmed = recv_until(conn, "HEARTBEAT", 60.0,
                          lambda m: m.get_srcSystem() == 1 and not m.base_mode & 128)
    assert disarmed is not None, "not disarmed after the landing"
    time.sleep(0.5)
    assert sitl.stop() == 0, sitl.stderr()[-2000:]


def test_the_log_has_the_sticks_and_the_mission_result(sitl_factory, tmp_path):
    """manual_control_setpoint is the last MANUAL_CONTROL in PX4's ranges, and
    mission_result follows a two-waypoint mission to its end (ids, items reached, finished)."""
    from test_mission_pymavlink import (COMPLETE, MISSION, MISSION_START, LAND as LAND_ITEM,
                                        arm_position, upload_ok, wait_current, wp)
    from conftest import command_long, mode_of
    assert LAND_ITEM == LAND_CMD
    data = tmp_path / "data"
    sitl = sitl_factory(speed=5, extra=["--data-dir", str(data)])
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None
    arm_position(conn)
    opaque = upload_ok(conn, [wp(3, 0, 3.0), wp(3, 3, 3.0)]).opaque_id
    arm(conn)
    # Sticks in AUTO only keep the loss watch fed: pitch 0.3, roll -0.2, throttle 0.5, yaw 0.1.
    for _ in range(5):
        conn.mav.manual_control_send(1, 300, -200, 500, 100, 0)
        time.sleep(0.05)
    ack = command_long(conn, MISSION_START, (0, 0))
    assert ack is not None and ack.result == 0, f"MISSION_START: {ack}"
    assert wait_heartbeat(conn, 3.0, lambda h: mode_of(h) == MISSION) is not None
    assert wait_current(conn, lambda m: m.mission_state == COMPLETE, 60.0) is not None
    land_and_stop(conn, sitl)

    (log,) = sorted(data.glob("log/*/*.ulg"))
    topics = {d.name: d.data for d in pyulog.ULog(str(log)).data_list}
    sticks = topics["manual_control_setpoint"]
    first = {k: sticks[k][0] for k in ("roll", "pitch", "yaw", "throttle", "valid", "data_source")}
    assert first == pytest.approx({"roll": -0.2, "pitch": 0.3, "yaw": 0.1, "throttle": 0.0,
                                   "valid": 1, "data_source": 2}), first
    assert all(sticks["timestamp_sample"] <= sticks["timestamp"])
    assert sticks["valid"][-1] == 0, "still valid long after the last MANUAL_CONTROL"
    m = topics["mission_result"]
    assert set(m["mission_id"]) == {opaque} and set(m["seq_total"]) == {2}, m["mission_id"]
    assert m["valid"][0] == 1 and m["finished"][0] == 0 and m["seq_reached"][0] == -1
    assert m["finished"][-1] == 1 and m["seq_reached"][-1] == 1 and m["seq_current"][-1] == 1


def test_a_flight_writes_one_ulog_pyulog_reads(sitl_factory, tmp_path):
    data = tmp_path / "data"
    sitl = sitl_factory(speed=5, extra=["--data-dir", str(data)])
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None
    arm(conn)
    takeoff(conn)
    land_and_stop(conn, sitl)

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
              "smh_controller", "vehicle_land_detected", "estimator_status",
              "vehicle_attitude_setpoint", "actuator_outputs", "sensor_combined"):
        assert t in topics, f"no {t}: {sorted(topics)}"
    landed = list(topics["vehicle_land_detected"].data["landed"])
    assert landed[0] == 1 and 0 in landed and landed[-1] == 1, "on the ground, flying, landed"
    pwm = topics["actuator_outputs"].data
    assert pwm["noutputs"][0] == 4 and max(pwm["output[0]"]) > 1000, "the PWM pulses"
    acc_z = list(topics["sensor_combined"].data["accelerometer_m_s2[2]"])
    assert -10.5 < acc_z[0] < -9.0, f"at rest the accelerometer reads -g (FRD): {acc_z[0]}"
    est = topics["estimator_status"].data
    assert max(est["solution_status_flags"]) > 0, "the estimator's solution flags"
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
    log_tools_read_the_ulog_as_pyulog(logs[0], ulog, tmp_path)


def log_tools_read_the_ulog_as_pyulog(path, ulog, tmp_path):
    """`sim-bridge log stats / dump / plot` on the ULog: the same topics, samples and values
    as pyulog's."""
    import json
    import subprocess
    from conftest import sim_bridge_binary
    run = lambda *a: subprocess.run([str(sim_bridge_binary()), "log", *a], capture_output=True,
                                    text=True, timeout=60, check=True).stdout
    st = json.loads(run("stats", "--json", str(path)))
    # pyulog lists only topics with samples; `log stats` also shows a subscription that got
    # none (manual_control_setpoint in a flight without sticks) with 0.
    ours = {t["name"]: t["samples"] for t in st["topics"]}
    assert {k: v for k, v in ours.items() if v} == \
        {d.name: len(d.data["timestamp"]) for d in ulog.data_list}, ours
    assert st["parameters"] == len(ulog.initial_parameters) and st["dropouts"] == 0
    assert st["logged_strings"].get("INFO", 0) == sum(
        m.log_level_str() == "INFO" for m in ulog.logged_messages)
    assert st["info"]["sys_name"] == "SMH" and st["info"]["time_ref_utc"] == ulog.msg_info_dict["time_ref_utc"]
    rows = [json.loads(line) for line in run("dump", "--types", "vehicle_local_position",
                                             "--format", "json", str(path)).splitlines()]
    lp = ulog.get_dataset("vehicle_local_position").data
    assert [r["timestamp"] for r in rows] == list(lp["timestamp"])
    assert all(r["z"] == pytest.approx(float(z), abs=1e-6) for r, z in zip(rows, lp["z"]))
    svg = tmp_path / "ulog.svg"
    run("plot", str(path), "--out", str(svg))
    assert svg.stat().st_size > 10_000 and "vehicle_local_position" in svg.read_text()


def read_ulog(path):
    said = io.StringIO()
    with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
        ulog = pyulog.ULog(str(path))
    assert said.getvalue() == "", f"pyulog: {said.getvalue()}"
    return ulog


def test_the_main_command_logs_out_of_the_box(sitl_factory):
    from test_failure_injection import set_int_param
    sitl = sitl_factory(speed=2)
    conn = sitl.connect(link="gcs")
    assert wait_heartbeat(conn, 10.0) is not None
    data = sitl.workdir / "sitl-data"
    short_flights(conn, 1)
    first = sorted(data.glob("log/*/*.ulg"))
    assert len(first) == 1, f"no log in the default data directory: {first}"
    texts = [(m.log_level_str(), m.message) for m in read_ulog(first[0]).logged_messages]
    assert ("INFO", "Armed") in texts and ("INFO", "Disarmed") in texts, texts

    # SDLOG_MODE 2 (boot to shutdown): a log opens now and a disarm does not close it.
    set_int_param(conn, "SDLOG_MODE", 2)
    time.sleep(0.5)
    short_flights(conn, 1)
    set_int_param(conn, "SDLOG_MODE", -1)
    time.sleep(0.5)
    short_flights(conn, 1)
    assert sitl.stop() == 0, sitl.stderr()[-2000:]
    logs = sorted(data.glob("log/*/*.ulg"))
    assert len(logs) == 2, f"SDLOG_MODE 2 should give one log, -1 none: {logs}"
    second = read_ulog([p for p in logs if p != first[0]][0])
    status = second.get_dataset("vehicle_status").data
    states = list(status["arming_state"])
    assert states[0] == 1 and 2 in states and states[-1] == 1, "disarmed, armed, disarmed"
    assert second.initial_parameters["SDLOG_MODE"] == 2


def short_flights(conn, n):
    """`n` flights of about a second on the ground: arm, wait, disarm (a ULog each)."""
    for _ in range(n):
        arm(conn)
        time.sleep(0.4)
        command_ok(conn, 400, (0,))
        off = recv_until(conn, "HEARTBEAT", 5.0,
                         lambda m: m.get_srcSystem() == 1 and not m.base_mode & 128)
        assert off is not None, "not disarmed"
        # One flight a second at most gets its own HH_MM_SS name; 1.1 s apart they differ.
        time.sleep(1.1)


def download(conn, entry):
    """The log `entry` over LOG_REQUEST_DATA, reassembled by offset. Datagrams the client's
    socket dropped (the vehicle streams up to 24 a tick) are asked for again, range by range,
    as MAVProxy's log module and MAVSDK do; returns the bytes and the re-requests made."""
    got = {}
    wanted = [(0, entry.size)]
    rerequests = -1
    deadline = time.monotonic() + 30.0
    while wanted and time.monotonic() < deadline:
        rerequests += 1
        for ofs, count in wanted:
            conn.mav.log_request_data_send(1, 1, entry.id, ofs, count)
        while (m := recv_until(conn, "LOG_DATA", 0.5, lambda m: m.id == entry.id)) is not None:
            if m.count:
                got[m.ofs] = bytes(m.data[:m.count])
        wanted, at = [], 0
        for ofs in sorted(got):
            if ofs > at:
                wanted.append((at, ofs - at))
            at = max(at, ofs + len(got[ofs]))
        if at < entry.size:
            wanted.append((at, entry.size - at))
    conn.mav.log_request_end_send(1, 1)
    return b"".join(got[k] for k in sorted(got)), rerequests


def entries(conn):
    """Every LOG_ENTRY, asking again after 1.5 s of silence (up to five times), as MAVSDK and
    MAVProxy retry: under load a client drains a backlog of telemetry before the reply."""
    for _ in range(5):
        conn.mav.log_request_list_send(1, 1, 0, 0xFFFF)
        first = recv_until(conn, "LOG_ENTRY", 1.5)
        if first is None:
            continue
        out = {first.id: first}
        while len(out) < first.num_logs:
            m = recv_until(conn, "LOG_ENTRY", 1.5)
            if m is None:
                break
            out[m.id] = m
        if len(out) >= first.num_logs:
            return [out[k] for k in sorted(out)] if first.num_logs else []
    raise AssertionError("no complete LOG_ENTRY list after five requests")


def test_logs_download_over_mavlink_byte_exact_and_erase(sitl_factory, tmp_path):
    """pymavlink's LOG_* and MAVSDK's LogFiles: the entries with their sizes and UTC dates, a
    download identical to the file on disk, LOG_ERASE refused while armed, then erasing all."""
    data = tmp_path / "data"
    # Real time: at --speed 5 a loaded machine's client falls seconds behind the telemetry.
    sitl = sitl_factory(speed=1, extra=["--data-dir", str(data)])
    conn = sitl.connect(link="gcs")
    assert wait_heartbeat(conn, 10.0) is not None
    assert entries(conn) == [], "logs on a fresh data directory"
    short_flights(conn, 2)
    files = sorted(data.glob("log/*/*.ulg"))
    assert len(files) == 2, files
    listed = entries(conn)
    assert [e.id for e in listed] == [0, 1] and all(e.num_logs == 2 for e in listed), listed
    for e, f in zip(listed, files):
        assert e.size == f.stat().st_size, (e, f)
        stamp = datetime.datetime.strptime(f"{f.parent.name} {f.name[:8]}", "%Y-%m-%d %H_%M_%S")
        assert e.time_utc == int(stamp.replace(tzinfo=datetime.timezone.utc).timestamp()), e
    t0 = time.monotonic()
    got, rerequests = download(conn, listed[1])
    took = time.monotonic() - t0
    assert got == files[1].read_bytes(), f"{len(got)} of {listed[1].size} bytes, or different"
    print(f"pymavlink: {len(got)} B in {took:.2f} s, {rerequests} rounds of re-requests")

    # MAVSDK's LogFiles on the API link.
    mav_entries, mav_bytes = asyncio.run(asyncio.wait_for(
        mavsdk_download(sitl.api_mavsdk_url, tmp_path / "mavsdk.ulg"), 60))
    print("MAVSDK entries:", [(e.id, e.date, e.size_bytes) for e in mav_entries])
    assert [e.size_bytes for e in mav_entries] == [f.stat().st_size for f in files]
    assert mav_bytes == files[0].read_bytes(), "MAVSDK's download differs from the file"

    # Armed: LOG_ERASE is refused; disarmed it removes every log.
    arm(conn)
    conn.mav.log_erase_send(1, 1)
    t = recv_until(conn, "STATUSTEXT", 3.0, lambda m: "erase refused" in m.text)
    assert t is not None, "no refusal of LOG_ERASE while armed"
    command_ok(conn, 400, (0,))
    recv_until(conn, "HEARTBEAT", 5.0, lambda m: m.get_srcSystem() == 1 and not m.base_mode & 128)
    time.sleep(0.5)
    assert len(list(data.glob("log/*/*.ulg"))) == 3, "the armed erase removed logs"
    conn.mav.log_erase_send(1, 1)
    time.sleep(1.0)
    assert list(data.glob("log/*/*.ulg")) == []
    assert entries(conn) == []


mavsdk = pytest.importorskip("mavsdk")


async def mavsdk_download(url, path):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=15.0)
        assert system is not None
        logs = LogFilesAsync(system)
        got = await logs.get_entries()
        # (NEXT, progress)... then (SUCCESS, ...); an error raises.
        async for _result, _progress in logs.download_log_file(got[0], str(path)):
            pass
        return got, path.read_bytes()
    finally:
        del sdk


def test_mavproxy_log_list_and_download(sitl_factory, tmp_path):
    """MAVProxy's `log` module, unmodified: `log list` shows both flights with their sizes,
    `log download 1 FILE` writes the second byte for byte."""
    from test_sitl_mavproxy import MavProxy
    data = tmp_path / "data"
    sitl = sitl_factory(speed=1, extra=["--data-dir", str(data)])
    conn = sitl.connect(link="api")
    assert wait_heartbeat(conn, 10.0) is not None
    short_flights(conn, 2)
    files = sorted(data.glob("log/*/*.ulg"))
    assert len(files) == 2, files
    mp = MavProxy(sitl.gcs_url, tmp_path / "mavproxy")
    try:
        mp.expect(r"Detected vehicle 1:1", 20.0)
        mp.send("module load log")
        mp.expect(r"Loaded module log", 10.0)
        mp.send("log list")
        sizes = {}
        while len(sizes) < 2:
            m = mp.expect(r"Log (\d+)\s+numLogs (\d+) lastLog (\d+) size (\d+)", 15.0)
            assert int(m.group(2)) == 2 and int(m.group(3)) == 1, m.group(0)
            sizes[int(m.group(1))] = int(m.group(4))
        assert sizes == {0: files[0].stat().st_size, 1: files[1].stat().st_size}, sizes
        got = tmp_path / "mavproxy.ulg"
        mp.send(f"log download 1 {got}")
        m = mp.expect(r"Finished downloading \S+ \((\d+) bytes", 60.0)
        assert int(m.group(1)) == files[1].stat().st_size
        assert got.read_bytes() == files[1].read_bytes(), "MAVProxy's download differs"
    finally:
        mp.close()


async def grpc_logs_and_ftp(url, files, work):
    """MAVSDK's gRPC API (mavsdk-grpc, its mavsdk_server): LogFiles lists and downloads, Ftp
    lists log/ and downloads the same file."""
    from mavsdk_wait import connect_grpc
    drone = await connect_grpc(url)
    entries = await drone.log_files.get_entries()
    assert [e.size_bytes for e in entries] == [f.stat().st_size for f in files], entries
    got = work / "grpc_log.ulg"
    async for _progress in drone.log_files.download_log_file(entries[-1], str(got)):
        pass
    assert got.read_bytes() == files[-1].read_bytes(), "gRPC LogFiles download differs"
    day = files[-1].parent.name
    listing = await drone.ftp.list_directory(f"/log/{day}")
    names = sorted(e.name for e in listing.entries)
    assert names == sorted(f.name for f in files), names
    into = work / "grpc_ftp"
    into.mkdir()
    async for _progress in drone.ftp.download(f"/log/{day}/{files[0].name}", str(into), True):
        pass
    assert (into / files[0].name).read_bytes() == files[0].read_bytes(), "gRPC Ftp differs"


def test_grpc_log_files_and_ftp(sitl_factory, tmp_path):
    import importlib.util
    spec = importlib.util.find_spec("mavsdk_grpc")
    if spec is None or not (Path(spec.origin).parent / "bin" / "mavsdk_server").is_file():
        pytest.skip("mavsdk-grpc (with its mavsdk_server) not installed")
    data = tmp_path / "data"
    sitl = sitl_factory(speed=1, extra=["--data-dir", str(data)])
    conn = sitl.connect(link="gcs")
    assert wait_heartbeat(conn, 10.0) is not None
    short_flights(conn, 2)
    files = sorted(data.glob("log/*/*.ulg"))
    assert len(files) == 2, files
    asyncio.run(asyncio.wait_for(grpc_logs_and_ftp(sitl.api_mavsdk_url, files, tmp_path), 90))
