"""`sim-bridge log stats|dump` on tlogs whose frames pymavlink packed (MAVLink 2, MAVLink 1,
and MAVLink 2 signed with pymavlink's signing; common and SMH messages), written in the tlog
layout MAVProxy writes (8-byte big-endian timestamp [us] + frame):

- test_stats_agree_with_what_pymavlink_wrote: records, versions, signed frames, counts per
  type, frames and sequence losses per (sysid, compid), duration, no damage.
- test_dump_json_agrees_with_pymavlink_and_mavlogdump: every decoded message (type, source,
  timestamp, every field) against the values pymavlink packed and against
  `mavlogdump.py --format json --show-source` (run with the SMH dialect) on the same file.
- test_damage_is_counted_like_the_records_are_kept: a copy with a flipped byte, inserted
  garbage and a cut tail: the damage is counted and the other records are still dumped.
"""

import json
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import sim_bridge_binary

T0_US = 1_766_000_000_000_000
STEP_US = 10_000
KEY = bytes(range(32))
MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"

MAVLOGDUMP_SMH = Path(__file__).resolve().parents[2] / "tools" / "mavlogdump_smh.py"


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


class Written:
    """What the test wrote: one entry per frame."""

    def __init__(self):
        self.frames = []  # (timestamp_us, bytes)
        self.messages = []  # dicts: t_us, sysid, compid, type, version, signed, msg

    def add(self, mav, msg, t_us, mavlink1=False):
        buf = msg.pack(mav, force_mavlink1=mavlink1)
        mav.seq = (mav.seq + 1) % 256  # what MAVLink.send() does after pack()
        self.frames.append((t_us, buf))
        self.messages.append(dict(t_us=t_us, sysid=mav.srcSystem, compid=mav.srcComponent,
                                  type=msg.get_type(), version=1 if mavlink1 else 2,
                                  signed=mav.signing.sign_outgoing and not mavlink1, msg=msg))

    def write(self, path):
        with open(path, "wb") as f:
            for t, buf in self.frames:
                f.write(struct.pack(">Q", t) + buf)


def make_log(d):
    """A flight-like log: a vehicle (1:1, MAVLink 2, with 3 frames lost), an old MAVLink 1
    companion (2:1), a signed ground station (255:190)."""
    vehicle = d.MAVLink(None, srcSystem=1, srcComponent=1)
    companion = d.MAVLink(None, srcSystem=2, srcComponent=1)
    gcs = d.MAVLink(None, srcSystem=255, srcComponent=190)
    gcs.signing.secret_key = KEY
    gcs.signing.link_id = 3
    gcs.signing.sign_outgoing = True
    gcs.signing.timestamp = 123_456_789
    w = Written()
    t = T0_US
    for i in range(60):
        t += STEP_US
        boot = i * 10
        if i % 10 == 0:
            w.add(vehicle, d.MAVLink_heartbeat_message(
                d.MAV_TYPE_HELICOPTER, d.MAV_AUTOPILOT_PX4,
                d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_SAFETY_ARMED,
                (4 << 16) | (3 << 24), d.MAV_STATE_ACTIVE, 3), t)
            w.add(companion, d.MAVLink_heartbeat_message(
                d.MAV_TYPE_ONBOARD_CONTROLLER, d.MAV_AUTOPILOT_INVALID, 0, 0,
                d.MAV_STATE_ACTIVE, 3), t, mavlink1=True)
            w.add(gcs, d.MAVLink_heartbeat_message(
                d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3), t)
        w.add(vehicle, d.MAVLink_local_position_ned_message(
            boot, 0.1 * i, -0.05 * i, -2.5 + 0.01 * i, 1.0, -0.5, 0.1), t)
        w.add(vehicle, d.MAVLink_attitude_message(
            boot, 0.01 * i, -0.02, math.pi - 0.1 * i, 0.1, 0.2, -0.3), t)
        w.add(vehicle, d.MAVLink_smh_actuators_message(
            boot, 11.77 + 0.01 * i, 11.7 + 0.01 * i, 0.001 * i, 0.001 * i, -0.002, -0.002,
            0.0005 * i, 0.0005 * i, 1 if i % 7 == 0 else 0), t)
        if i % 5 == 0:
            w.add(vehicle, d.MAVLink_smh_controller_message(
                boot, [0.1 * k + i for k in range(6)], [-0.01 * k for k in range(6)],
                0.01, -0.02, 0.5, 1, 1, 1, i / 60.0), t)
            w.add(gcs, d.MAVLink_set_position_target_local_ned_message(
                boot, 1, 1, d.MAV_FRAME_LOCAL_NED, 0x09F8, 5.0, -1.0, -2.5,
                0, 0, 0, 0, 0, 0, 0.25, 0), t)
            w.add(companion, d.MAVLink_sys_status_message(
                0x21, 0x21, 0x01, 250, 12000, -1, 80, 0, 0, 0, 0, 0, 0), t, mavlink1=True)
        if i == 30:
            w.add(vehicle, d.MAVLink_statustext_message(d.MAV_SEVERITY_INFO, b"Takeoff", 0, 0),
                  t)
            vehicle.seq = (vehicle.seq + 3) % 256  # three frames never reached the log
    return w


def sim(*args):
    return subprocess.run([str(sim_bridge_binary()), "log", *map(str, args)],
                          capture_output=True, text=True, timeout=120)


@pytest.fixture
def log(smh_dialect, tmp_path):
    w = make_log(smh_dialect)
    path = tmp_path / "pymavlink.tlog"
    w.write(path)
    return w, path


def test_stats_agree_with_what_pymavlink_wrote(log):
    w, path = log
    out = sim("stats", "--json", path)
    assert out.returncode == 0, out.stderr
    st = json.loads(out.stdout)
    msgs = w.messages
    assert st["records"] == len(msgs)
    assert st["bytes"] == path.stat().st_size
    assert st["v1"] == sum(m["version"] == 1 for m in msgs)
    assert st["v2"] == sum(m["version"] == 2 for m in msgs)
    assert st["signed"] == sum(m["signed"] for m in msgs) > 0
    assert st["unknown_id"] == 0
    assert st["damage"] == {"bad_crc": 0, "truncated_tail": 0, "garbage_runs": 0,
                            "skipped_bytes": 0}
    want = {}
    for m in msgs:
        want[m["type"]] = want.get(m["type"], 0) + 1
    assert {t["name"]: t["count"] for t in st["types"]} == want
    hb = next(t for t in st["types"] if t["name"] == "HEARTBEAT")
    # 18 heartbeats, 6 per 100 ms from the 3 components, over 500 ms: (18 - 1) / 0.5 s.
    assert hb["rate_hz"] == pytest.approx(17 / 0.5)
    comps = {(c["sysid"], c["compid"]): c for c in st["components"]}
    assert set(comps) == {(1, 1), (2, 1), (255, 190)}
    for key, c in comps.items():
        assert c["frames"] == sum((m["sysid"], m["compid"]) == key for m in msgs)
    assert comps[(1, 1)]["seq_losses"] == 3
    assert comps[(2, 1)]["seq_losses"] == 0
    assert comps[(255, 190)]["seq_losses"] == 0
    assert st["first_us"] == msgs[0]["t_us"] and st["last_us"] == msgs[-1]["t_us"]
    assert st["duration_s"] == pytest.approx((msgs[-1]["t_us"] - msgs[0]["t_us"]) * 1e-6)
    assert st["max_gap_s"] == pytest.approx(STEP_US * 1e-6)


def expected_value(d, msg, name, value):
    """A field as `log dump` shows it: enum names, bitmasks as `A | B`, floats as f32."""
    enum = msg.fieldenums_by_name.get(name)
    if enum is not None:
        entries = d.enums[enum]
        if msg.fielddisplays_by_name.get(name) == "bitmask":
            return {entries[b].name for b in entries if b and b & (b - 1) == 0 and value & b}
        return entries[value].name
    if isinstance(value, float):
        return f32(value)
    if isinstance(value, (list, tuple)):
        return [f32(v) if isinstance(v, float) else v for v in value]
    if isinstance(value, bytes):
        return value.decode()
    return value


def ours_value(expected, got):
    """A `log dump` JSON value in the form of `expected` (its floats are the shortest f32
    text, e.g. 0.1: read back as f32)."""
    if isinstance(expected, set):
        return set(got.split(" | ")) if got else set()
    if isinstance(expected, float):
        return f32(got)
    if isinstance(expected, list) and isinstance(got, list) and len(got) == len(expected):
        return [f32(g) if isinstance(e, float) else g for e, g in zip(expected, got)]
    return got


def dump_json(path):
    out = sim("dump", "--format", "json", path)
    assert out.returncode == 0, out.stderr
    return [json.loads(line) for line in out.stdout.splitlines()], out.stderr


def mavlogdump_json(d, path):
    env = dict(os.environ, MAVLINK20="1")
    out = subprocess.run([sys.executable, str(MAVLOGDUMP_SMH), d.__file__, str(MAVLOGDUMP),
                          "--dialect", "smh", "--format", "json", "--show-source", str(path)],
                         capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]


def test_dump_json_agrees_with_pymavlink_and_mavlogdump(log, smh_dialect):
    d = smh_dialect
    w, path = log
    ours, err = dump_json(path)
    assert len(ours) == len(w.messages)
    assert f"{len(w.messages)} messages written" in err
    for got, m in zip(ours, w.messages):
        msg = m["msg"]
        assert got["type"] == m["type"]
        assert (got["sysid"], got["compid"]) == (m["sysid"], m["compid"])
        assert (got["version"], got["signed"]) == (m["version"], m["signed"])
        assert got["timestamp"] == pytest.approx(m["t_us"] * 1e-6, abs=1e-6)
        names = msg.get_fieldnames()
        assert set(got["fields"]) == set(names), m["type"]
        for name in names:
            want = expected_value(d, msg, name, getattr(msg, name))
            assert ours_value(want, got["fields"][name]) == want, (m["type"], name)

    theirs = mavlogdump_json(d, path)
    theirs = [t for t in theirs if t["meta"]["type"] != "BAD_DATA"]
    assert len(theirs) == len(ours)
    for got, t in zip(ours, theirs):
        meta = t["meta"]
        assert got["type"] == meta["type"]
        assert (got["sysid"], got["compid"]) == (meta["srcSystem"], meta["srcComponent"])
        assert got["timestamp"] == pytest.approx(meta["timestamp"], abs=1e-6)
        cls = d.mavlink_map[d.__dict__[f"MAVLINK_MSG_ID_{meta['type']}"]]
        for name, value in t["data"].items():
            want = expected_value(d, cls, name, value)
            assert ours_value(want, got["fields"][name]) == want, (meta["type"], name)


def test_damage_is_counted_like_the_records_are_kept(log, tmp_path):
    w, path = log
    raw = bytearray(path.read_bytes())
    sizes = [8 + len(buf) for _, buf in w.frames]
    offsets = [sum(sizes[:i]) for i in range(len(sizes))]
    k = len(sizes) // 2
    raw[offsets[k] + 8 + 11] ^= 0xFF  # inside frame k (its payload or CRC)
    del raw[-4:]  # the last record is cut
    g = len(sizes) // 3
    raw[offsets[g]:offsets[g]] = b"\xfe\x09garbage\xfd\x00\x00"  # garbage before record g
    bad = tmp_path / "damaged.tlog"
    bad.write_bytes(bytes(raw))
    out = sim("stats", "--json", bad)
    assert out.returncode == 0, out.stderr
    st = json.loads(out.stdout)
    assert st["records"] == len(w.frames) - 2
    assert st["damage"]["bad_crc"] == 1
    assert st["damage"]["garbage_runs"] == 1
    assert st["damage"]["truncated_tail"] == 1
    assert st["damage"]["skipped_bytes"] == sizes[k] + 12 + sizes[-1] - 4
    ours, err = dump_json(bad)
    kept = [m for i, m in enumerate(w.messages) if i not in (k, len(w.messages) - 1)]
    assert [(o["type"], o["timestamp"]) for o in ours] == \
        [(m["type"], pytest.approx(m["t_us"] * 1e-6, abs=1e-6)) for m in kept]
    assert "3 damaged records" in err


def test_bad_arguments_are_named(log):
    _, path = log
    out = sim("dump", path, "--types", "ATTITUDE,NOT_A_MESSAGE")
    assert out.returncode == 2
    assert "NOT_A_MESSAGE" in out.stderr
    out = sim("stats", path.parent / "missing.tlog")
    assert out.returncode == 1
    assert "missing.tlog" in out.stderr
