"""Shared fixtures and helpers of the Python tests.

SITL end-to-end tests (tests/python/test_sitl_*.py) use:

- `sitl`: starts its own `sim-bridge sitl --quiet` on free loopback UDP ports (default speed)
  and tears it down after the test; `sitl_factory(speed=..., extra=[...])` to start one with
  other options. The object has the ports (`gcs_bind`, `gcs_port`, `api_bind`, `api_port`),
  the client URLs (`api_url`, `gcs_url`: pymavlink `udpin:`; `api_mavsdk_url`: MAVSDK
  `udpin://`), `connect()` for a pymavlink connection on a link, `stop()`, and `log_dir`
  (`--log`: sitl.tlog + sitl.csv, kept in pytest's tmp dir for post-mortems).
- `smh_dialect`: the pymavlink module of the SMH dialect, generated once per session by
  tools/gen_pymavlink.sh (or the one $SMH_PYMAVLINK_DIALECT names: tools/test-all.sh makes it
  once for all its pytest processes) and installed as pymavlink's current dialect, so that every
  connection decodes SMH_ACTUATORS / SMH_CONTROLLER (and checks their floats too).
- helpers (import them with `from conftest import ...`): waiting for messages with deadlines,
  COMMAND_LONG with its ACK, PX4 custom modes, a NaN/Inf checker for every received message.

The binary is `target/release/sim-bridge` (or $SIM_BRIDGE); tools/test-all.sh builds it, and
if it is missing it is built here once per session (`cargo build --release -p sim-bridge`).
"""

import importlib.util
import math
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
GEN_SCRIPT = REPO / "tools" / "gen_pymavlink.sh"
EXAMPLES = REPO / "tools" / "examples"

# PX4 custom modes (main, sub), docs/mavlink-wire.md section 1.
HOLD = (4, 3)
TAKEOFF = (4, 2)
MISSION = (4, 4)
RTL = (4, 5)
LAND = (4, 6)
OFFBOARD = (6, 0)
POSCTL = (3, 0)

MAV_RESULT_ACCEPTED = 0
SAFETY_ARMED = 128
CUSTOM_MODE_ENABLED = 1
MAV_CMD_SMH_FLY_TRAJECTORY = 31100


def custom_mode(main, sub):
    return (main << 16) | (sub << 24)


def mode_of(hb):
    """(main, sub) of a PX4 HEARTBEAT.custom_mode."""
    return ((hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF)


def is_armed(hb):
    return bool(hb.base_mode & SAFETY_ARMED)


# --------------------------------------------------------------------------- sim-bridge binary

_built = set()


def cargo_binary(name, env_var, package="sim-bridge"):
    """Path of the binary `name` of the cargo `package` (target/release/NAME, or $ENV_VAR);
    cargo brings it up to date once per session (a no-op when it is: a stale binary would
    test old code)."""
    env = os.environ.get(env_var)
    if env:
        return Path(env)
    path = REPO / "target" / "release" / name
    if name not in _built:
        _built.add(name)
        cargo = shutil.which("cargo")
        if cargo is None and not path.is_file():
            pytest.skip(f"target/release/{name} missing and cargo not found")
        if cargo is not None:
            subprocess.run([cargo, "build", "--release", "-p", package, "--bin", name],
                           cwd=REPO, check=True, timeout=1800)
    if not path.is_file():
        pytest.fail(f"{path} not found (cargo build --release -p {package})")
    return path


def sim_bridge_binary():
    """Path of the sim-bridge binary; builds it once per session if it is missing."""
    return cargo_binary("sim-bridge", "SIM_BRIDGE")


def free_udp_ports(n):
    """n distinct free UDP ports on 127.0.0.1 (bound together, then closed)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


# --------------------------------------------------------------------------- dialect

_dialect = {}


def install_smh_dialect(outdir):
    """Generates the SMH dialect module into outdir and makes it pymavlink's dialect."""
    if "module" in _dialect:
        return _dialect["module"]
    made = os.environ.get("SMH_PYMAVLINK_DIALECT")  # generated once by tools/test-all.sh
    if made and Path(made).is_file():
        outdir = Path(made).parent
    else:
        env = dict(os.environ, PYTHON=sys.executable)
        subprocess.run(["bash", str(GEN_SCRIPT), str(outdir)], check=True, env=env,
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=300)
    spec = importlib.util.spec_from_file_location("pymavlink.dialects.v20.smh",
                                                  Path(outdir) / "smh.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["pymavlink.dialects.v20.smh"] = module
    spec.loader.exec_module(module)
    import pymavlink.dialects.v20 as v20
    v20.smh = module
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    mavutil.set_dialect("smh")
    _dialect["module"] = module
    return module


@pytest.fixture(scope="session")
def smh_dialect(tmp_path_factory):
    return install_smh_dialect(tmp_path_factory.mktemp("smh_dialect"))


# --------------------------------------------------------------------------- NaN checker

def non_finite_fields(msg):
    """Names of the float fields of msg that hold NaN or +-Inf."""
    bad = []
    for name in msg.get_fieldnames():
        value = getattr(msg, name, None)
        values = value if isinstance(value, (list, tuple)) else [value]
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                bad.append(name)
                break
    return bad


class FiniteChecker:
    """Message hook: records every received message with a NaN/Inf float field."""

    def __init__(self):
        self.count = 0
        self.by_type = {}
        self.offenders = []

    def __call__(self, conn, msg):
        t = msg.get_type()
        self.count += 1
        self.by_type[t] = self.by_type.get(t, 0) + 1
        if t == "BAD_DATA":
            return
        bad = non_finite_fields(msg)
        if bad and len(self.offenders) < 50:
            self.offenders.append((t, bad, str(msg)))

    def assert_clean(self):
        assert self.count > 0, "no message received"
        kinds = sorted({(t, tuple(fields)) for t, fields, _ in self.offenders})
        assert not self.offenders, (
            f"messages with NaN/Inf floats ({kinds}; first ones):\n"
            + "\n".join(f"{t} {fields}: {text}" for t, fields, text in self.offenders[:5]))


# --------------------------------------------------------------------------- waiting helpers

def recv_until(conn, types, timeout, cond=None):
    """The first message of one of `types` (str or list) satisfying cond, or None at the
    deadline."""
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        msg = conn.recv_match(type=types, blocking=True, timeout=min(left, 0.5))
        if msg is not None and (cond is None or cond(msg)):
            return msg


def wait_heartbeat(conn, timeout=10.0, cond=None):
    """A HEARTBEAT from the autopilot (compid 1) satisfying cond."""
    return recv_until(
        conn, "HEARTBEAT", timeout,
        lambda m: m.get_srcComponent() == 1 and (cond is None or cond(m)))


def wait_mode(conn, mode, timeout=5.0):
    return wait_heartbeat(conn, timeout, lambda m: mode_of(m) == tuple(mode))


def wait_armed(conn, armed=True, timeout=5.0):
    return wait_heartbeat(conn, timeout, lambda m: is_armed(m) == armed)


def command_long(conn, command, params=(), timeout=2.0, target_system=1, target_component=1):
    """Sends COMMAND_LONG (missing params 0) and returns its COMMAND_ACK, or None."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(target_system, target_component, command, 0, *p)
    return recv_until(conn, "COMMAND_ACK", timeout, lambda m: m.command == command)


def command_ok(conn, command, params=(), timeout=2.0):
    ack = command_long(conn, command, params, timeout)
    assert ack is not None, f"no COMMAND_ACK for command {command} {list(params)}"
    assert ack.result == MAV_RESULT_ACCEPTED, f"command {command} {list(params)}: {ack}"
    return ack


def set_mode(conn, mode, timeout=2.0):
    """DO_SET_MODE(1, main, sub); returns the ACK (or None)."""
    return command_long(conn, 176, (CUSTOM_MODE_ENABLED, mode[0], mode[1]), timeout)


def arm(conn, timeout=2.0):
    command_ok(conn, 400, (1,), timeout)
    hb = wait_armed(conn, True, 3.0)
    assert hb is not None, "ARM accepted but no armed HEARTBEAT"
    return hb


def wait_position(conn, cond, timeout):
    """The first LOCAL_POSITION_NED satisfying cond, or None."""
    return recv_until(conn, "LOCAL_POSITION_NED", timeout, cond)


def wait_param(conn, name, timeout=2.0):
    return recv_until(conn, "PARAM_VALUE", timeout, lambda m: m.param_id == name)


def takeoff(conn, alt=2.5, timeout=60.0, tol=0.1):
    """NAV_TAKEOFF (all NaN -> MIS_TAKEOFF_ALT) and wait until z is -alt and HOLD."""
    nan = float("nan")
    command_ok(conn, 22, (nan,) * 7)
    pos = wait_position(conn, lambda m: abs(m.z + alt) < tol and abs(m.vz) < 0.1, timeout)
    assert pos is not None, f"takeoff did not reach {alt} m within {timeout} s"
    hb = wait_mode(conn, HOLD, 10.0)
    assert hb is not None, "not in HOLD after takeoff"
    return pos


def send_position_target(conn, x, y, z, yaw=0.0, vel=None, acc=None, type_mask=None):
    """SET_POSITION_TARGET_LOCAL_NED in LOCAL_NED; position + yaw (2552) by default."""
    if type_mask is None:
        type_mask = 0x09F8
        if vel is not None:
            type_mask &= ~0x38
        if acc is not None:
            type_mask &= ~0x1C0
    vx, vy, vz = vel or (0.0, 0.0, 0.0)
    ax, ay, az = acc or (0.0, 0.0, 0.0)
    conn.mav.set_position_target_local_ned_send(
        int(time.monotonic() * 1000) & 0xFFFFFFFF, 1, 1, 1, type_mask,
        x, y, z, vx, vy, vz, ax, ay, az, yaw, 0.0)


class Streamer:
    """Sends a setpoint every `period` seconds while pumping received messages into a
    callback, without sleeping blindly: it blocks on the socket until the next send time."""

    def __init__(self, conn, period=0.05):
        self.conn = conn
        self.period = period
        self.next_send = time.monotonic()

    def run(self, setpoint, until, timeout, on_msg=None):
        """Streams setpoint() (a tuple for send_position_target, or None = send nothing)
        until until(msg) is true for a received message; returns that message, or None at
        the deadline."""
        deadline = time.monotonic() + timeout
        while True:
            now = time.monotonic()
            if now >= deadline:
                return None
            if now >= self.next_send:
                sp = setpoint()
                if sp is not None:
                    send_position_target(self.conn, *sp[0], **sp[1])
                self.next_send += self.period
                if self.next_send < now:
                    self.next_send = now + self.period
            wait = max(0.0, min(self.next_send, deadline) - time.monotonic())
            msg = self.conn.recv_match(blocking=True, timeout=wait) if wait > 0 else \
                self.conn.recv_match(blocking=False)
            if msg is not None:
                if on_msg is not None:
                    on_msg(msg)
                if until(msg):
                    return msg


# --------------------------------------------------------------------------- SITL process

class Sitl:
    def __init__(self, binary, workdir, speed=None, extra=()):
        self.gcs_bind, self.gcs_port, self.api_bind, self.api_port = free_udp_ports(4)
        self.speed = speed
        self.workdir = Path(workdir)
        self.log_dir = self.workdir / "sitl-log"
        self.api_url = f"udpin:127.0.0.1:{self.api_port}"
        self.gcs_url = f"udpin:127.0.0.1:{self.gcs_port}"
        self.api_mavsdk_url = f"udpin://127.0.0.1:{self.api_port}"
        # $SMH_VEHICLE=hil runs the same tests against a Cortex-M4F image under QEMU
        # (`sim-bridge hil --qemu`): every SITL client must work unchanged against HIL.
        # $SMH_BOARD picks the board (mps2-an386, the default, or stm32f405).
        mode = ["sitl"]
        if os.environ.get("SMH_VEHICLE") == "hil":
            mode = ["hil", "--qemu", "--board", os.environ.get("SMH_BOARD", "mps2-an386"),
                    "--reply-timeout", "5000"]
        # $SMH_STATE=truth|estimated overrides the vehicle's state source (default: estimated).
        if os.environ.get("SMH_STATE"):
            mode += ["--state", os.environ["SMH_STATE"]]
        # No web view unless asked for: parallel SITLs would all ask for its default port
        # (test_web.py gives its own).
        web = [] if "--web" in extra else ["--no-web"]
        self.cmd = [str(binary), *mode, "--quiet", *web,
                    "--gcs", f"{self.gcs_bind}:127.0.0.1:{self.gcs_port}",
                    "--api", f"{self.api_bind}:127.0.0.1:{self.api_port}",
                    "--log", str(self.log_dir)]
        if speed is not None:
            self.cmd += ["--speed", str(speed)]
        self.cmd += list(extra)
        self.stdout_path = self.workdir / "sitl.stdout"
        self.stderr_path = self.workdir / "sitl.stderr"
        self._out = open(self.stdout_path, "wb")
        self._err = open(self.stderr_path, "wb")
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.DEVNULL, stdout=self._out,
                                     stderr=self._err, cwd=self.workdir)
        self.conns = []

    def connect(self, link="api", checker=None, source_system=255, source_component=190):
        """A pymavlink connection listening on the link's client port (the vehicle sends
        there first); checker (a FiniteChecker) is attached as a message hook."""
        from pymavlink import mavutil
        url = self.api_url if link == "api" else self.gcs_url
        conn = mavutil.mavlink_connection(url, source_system=source_system,
                                          source_component=source_component)
        if checker is not None:
            conn.message_hooks.append(checker)
        self.conns.append(conn)
        return conn

    def alive(self):
        return self.proc.poll() is None

    def stop(self, timeout=10.0):
        """Terminates the SITL (SIGTERM, then SIGKILL after timeout); returns its exit code."""
        if self.proc.poll() is not None and self.proc.returncode != 0:
            print(f"sim-bridge exited early with {self.proc.returncode}: {self.stderr()[-2000:]}")
        for c in self.conns:
            try:
                c.close()
            except Exception:
                pass
        self.conns = []
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        for f in (self._out, self._err):
            if not f.closed:
                f.close()
        return self.proc.returncode

    def stderr(self):
        try:
            return self.stderr_path.read_text(errors="replace")
        except OSError:
            return ""


@pytest.fixture
def sitl_factory(tmp_path, smh_dialect):
    started = []

    def start(speed=None, extra=()):
        workdir = tmp_path / f"sitl{len(started)}"
        workdir.mkdir()
        s = Sitl(sim_bridge_binary(), workdir, speed=speed, extra=extra)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


@pytest.fixture
def sitl(sitl_factory):
    """A SITL at the speed in $SMH_SITL_SPEED (default 1: real time)."""
    return sitl_factory(speed=os.environ.get("SMH_SITL_SPEED"))
