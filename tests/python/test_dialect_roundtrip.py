"""SMH MAVLink dialect from Python: generate the pymavlink module from the repo's XML
(tools/gen_pymavlink.sh), round-trip every SMH message and MAV_CMD_SMH_FLY_TRAJECTORY, and
decode frames produced by the Rust crate (mav-dialect/src/bin/emit_smh_frames.rs).

Needs the packages in tests/python/requirements.txt, and cargo for the Rust-frame test.
"""

import importlib.util
import math
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
GEN_SCRIPT = REPO / "tools" / "gen_pymavlink.sh"


def f32(x):
    """x rounded to float32, as it travels on the wire."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


@pytest.fixture(scope="module")
def smh(tmp_path_factory):
    out = tmp_path_factory.mktemp("pymavlink_smh")
    env = dict(os.environ, PYTHON=sys.executable)
    subprocess.run(["bash", str(GEN_SCRIPT), str(out)], check=True, env=env,
                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    path = out / "smh.py"
    assert path.is_file()
    spec = importlib.util.spec_from_file_location("smh_dialect_generated", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def new_link(smh, sysid=1, compid=1):
    assert smh.WIRE_PROTOCOL_VERSION == "2.0", "module must be generated for MAVLink 2"
    return smh.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def round_trip(smh, msg):
    """Pack msg into a MAVLink 2 frame and decode it with a fresh parser."""
    frame = bytes(msg.pack(new_link(smh, 42, 1)))
    assert frame[0] == 0xFD
    back = new_link(smh, 2, 2).decode(bytearray(frame))
    assert back.get_type() == msg.get_type()
    assert back.get_srcSystem() == 42 and back.get_srcComponent() == 1
    return back, frame


def test_ids_and_enums(smh):
    assert smh.MAVLINK_MSG_ID_SMH_ACTUATORS == 52800
    assert smh.MAVLINK_MSG_ID_SMH_CONTROLLER == 52801
    assert smh.MAV_CMD_SMH_FLY_TRAJECTORY == 31100
    assert smh.SMH_TRAJECTORY_NONE == 0
    assert smh.SMH_TRAJECTORY_HELIX == 1
    assert smh.SMH_TRAJECTORY_REST_TO_REST == 2
    assert smh.SMH_DECOUPLING_MODE_PAPER == 0
    assert smh.SMH_DECOUPLING_MODE_BODY == 1
    flags = [smh.SMH_LIMIT_FLAGS_THRUST, smh.SMH_LIMIT_FLAGS_TILT, smh.SMH_LIMIT_FLAGS_LX,
             smh.SMH_LIMIT_FLAGS_LY, smh.SMH_LIMIT_FLAGS_YAW_TORQUE,
             smh.SMH_LIMIT_FLAGS_ANTI_WINDUP, smh.SMH_LIMIT_FLAGS_INPUT_FAULT]
    assert flags == [1, 2, 4, 8, 16, 32, 64]
    # generated from the repo's common.xml, not pymavlink's older bundled one
    assert smh.MAVLINK_MSG_ID_HEARTBEAT == 0
    assert smh.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED == 84


def test_smh_actuators_round_trip(smh):
    values = dict(time_boot_ms=4_000_000_001, t1_cmd=21.7, t1=20.0, l_x_cmd=0.031, l_x=0.03,
                  l_y_cmd=-0.042, l_y=-0.04, m_psi_cmd=-0.35, m_psi=-0.3,
                  limits=smh.SMH_LIMIT_FLAGS_THRUST | smh.SMH_LIMIT_FLAGS_YAW_TORQUE
                  | smh.SMH_LIMIT_FLAGS_INPUT_FAULT)
    msg = new_link(smh).smh_actuators_encode(**values)
    back, _ = round_trip(smh, msg)
    for name, value in values.items():
        expected = f32(value) if isinstance(value, float) else value
        assert getattr(back, name) == expected, name
    assert back.limits == 1 | 16 | 64


def test_smh_controller_round_trip(smh):
    values = dict(time_boot_ms=77, zeta=[0.1, -0.2, 0.3, -0.04, 0.05, -0.06],
                  error=[1.0, 2.0, -3.0, 0.1, -0.2, 3.1], phi_ref=0.02, theta_ref=-0.03,
                  psi_ref=-1.2, robust=1, decoupling=smh.SMH_DECOUPLING_MODE_BODY,
                  traj_id=smh.SMH_TRAJECTORY_HELIX, traj_progress=0.25)
    msg = new_link(smh).smh_controller_encode(**values)
    back, _ = round_trip(smh, msg)
    for name, value in values.items():
        got = getattr(back, name)
        if isinstance(value, list):
            assert list(got) == [f32(v) for v in value], name
        elif isinstance(value, float):
            assert got == f32(value), name
        else:
            assert got == value, name


def test_fly_trajectory_command_round_trip(smh):
    msg = new_link(smh).command_long_encode(
        1, 1, smh.MAV_CMD_SMH_FLY_TRAJECTORY, 0,
        smh.SMH_TRAJECTORY_REST_TO_REST,  # param1 trajectory
        8.0,                              # param2 duration [s]
        float("nan"),                     # param3 unused
        1.5,                              # param4 yaw [rad, NED]
        3.0, -2.0, -5.0)                  # param5..7 target x, y, z [m, LOCAL_NED]
    back, _ = round_trip(smh, msg)
    assert back.command == 31100
    assert (back.target_system, back.target_component, back.confirmation) == (1, 1, 0)
    assert back.param1 == 2.0 and back.param2 == 8.0 and math.isnan(back.param3)
    assert (back.param4, back.param5, back.param6, back.param7) == (1.5, 3.0, -2.0, -5.0)


def test_bad_crc_is_rejected(smh):
    msg = new_link(smh).smh_controller_encode(1, [0.0] * 6, [0.0] * 6, 0.0, 0.0, 0.5, 0, 0, 0, 0.0)
    frame = bytearray(msg.pack(new_link(smh)))
    frame[12] ^= 0x01
    with pytest.raises(smh.MAVError, match="CRC"):
        new_link(smh).decode(frame)


def rust_frames():
    built = os.environ.get("SMH_EMIT_FRAMES")  # the example, built by tools/test-all.sh
    if built:
        argv = [built]
    else:
        cargo = shutil.which("cargo")
        if cargo is None:
            pytest.skip("cargo not found")
        argv = [cargo, "run", "-q", "-p", "smh-dialect", "--bin", "emit_smh_frames",
                "--features", "std"]
    proc = subprocess.run(
        argv,
        cwd=REPO, check=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        timeout=1200)
    frames = {}
    for line in proc.stdout.splitlines():
        name, hexframe = line.split()
        frames[name] = bytes.fromhex(hexframe)
    return frames


def test_decode_frames_from_rust(smh):
    frames = rust_frames()
    assert set(frames) == {"SMH_ACTUATORS", "SMH_CONTROLLER"}

    # Feed both frames as one stream through the byte parser, which checks CRC (with
    # CRC_EXTRA) and counts errors.
    link = new_link(smh)
    msgs = link.parse_buffer(frames["SMH_ACTUATORS"] + frames["SMH_CONTROLLER"])
    assert link.total_receive_errors == 0
    assert [m.get_type() for m in msgs] == ["SMH_ACTUATORS", "SMH_CONTROLLER"]
    for m in msgs:
        assert (m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) == (42, 1, 7)
        # decode() raises on a bad CRC
        assert new_link(smh).decode(bytearray(m.get_msgbuf())).get_type() == m.get_type()

    act, ctl = msgs
    # values as set in mav-dialect/src/bin/emit_smh_frames.rs
    assert act.time_boot_ms == 123_456
    assert (act.t1_cmd, act.t1) == (20.5, 20.25)
    assert (act.l_x_cmd, act.l_x, act.l_y_cmd, act.l_y) == (0.125, 0.0625, -0.125, -0.09375)
    assert (act.m_psi_cmd, act.m_psi) == (0.75, 0.5)
    assert act.limits == smh.SMH_LIMIT_FLAGS_LX | smh.SMH_LIMIT_FLAGS_ANTI_WINDUP

    assert ctl.time_boot_ms == 654_321
    assert list(ctl.zeta) == [0.5, -0.25, 1.5, 0.125, -0.0625, 2.0]
    assert list(ctl.error) == [f32(v) for v in (0.01, -0.02, 0.03, -0.004, 0.005, -0.006)]
    assert (ctl.phi_ref, ctl.theta_ref, ctl.psi_ref) == (f32(0.05), f32(-0.1), 1.5)
    assert ctl.robust == 1
    assert ctl.decoupling == smh.SMH_DECOUPLING_MODE_BODY
    assert ctl.traj_id == smh.SMH_TRAJECTORY_HELIX
    assert ctl.traj_progress == 0.375
