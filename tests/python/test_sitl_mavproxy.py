"""MAVProxy against a real `sim-bridge sitl` (GCS link), driven without a terminal.

MAVProxy quirks (docs/mavlink-wire.md section 8, checked with MAVProxy 1.8.75): `--cmd` runs
before the vehicle is detected, and `--daemon` / `--non-interactive` do not read stdin at
all. So MAVProxy runs in its normal mode with stdin from a pipe (a FIFO works the same), the
test waits for "Detected vehicle" on its stdout before typing commands, and closing stdin
makes it exit. `mode POSCTL`/`mode OFFBOARD` are broken for PX4 in this version, so mode
changes use `long DO_SET_MODE 1 <main> <sub>`. The ftp module is left out of the module list
(it would first try MAVFTP for the parameter download).

A separate pymavlink connection on the API link watches the vehicle: both links carry the
telemetry.
"""

import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import HOLD, LAND, TAKEOFF, is_armed, mode_of, recv_until, wait_heartbeat

MODULES = "link,signing,param,arm,mode,cmdlong,misc"


def mavproxy_command():
    exe = Path(sys.executable).parent / "mavproxy.py"
    if exe.is_file():
        return [sys.executable, str(exe)]
    found = shutil.which("mavproxy.py")
    if found:
        return [sys.executable, found]
    pytest.skip("mavproxy.py not installed (pip install MAVProxy)")


class MavProxy:
    def __init__(self, master, workdir, extra=()):
        """MAVProxy on `master` with state in `workdir` (created); `extra`: more options
        (e.g. `--out=...`, `--source-system=...`)."""
        Path(workdir).mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("DISPLAY", None)
        self.proc = subprocess.Popen(
            mavproxy_command() + [f"--master={master}", "--state-basedir", str(workdir),
                                  "--default-modules", MODULES, *extra],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, cwd=workdir, env=env)
        self.lines = queue.Queue()
        self.transcript = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def send(self, line):
        self.transcript.append(">> " + line)
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern, timeout):
        """The match of the first output line matching pattern; fails at the deadline."""
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                pytest.fail(f"MAVProxy: no line matching {pattern!r} within {timeout} s; "
                            "output:\n" + "\n".join(self.transcript[-40:]))
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            self.transcript.append(line)
            m = rx.search(line)
            if m:
                return m

    def close(self, timeout=15.0):
        """Closes stdin (MAVProxy then exits), kills it at the deadline."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
            return False
        return True


def test_mavproxy_arm_mode_change_and_parameter_download(sitl, tmp_path):
    watch = sitl.connect("api")
    assert wait_heartbeat(watch, 10.0) is not None
    watch.mav.param_request_read_send(1, 1, b"", 0)
    first = recv_until(watch, "PARAM_VALUE", 3.0)
    assert first is not None
    count = first.param_count

    mp = MavProxy(sitl.gcs_url, tmp_path)
    try:
        mp.expect(r"Detected vehicle 1:1", 20.0)
        # MAVProxy downloads the parameters on connect.
        m = mp.expect(r"Received (\d+) parameters", 30.0)
        assert int(m.group(1)) == count

        mp.send("arm throttle")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 5.0)
        assert wait_heartbeat(watch, 3.0, is_armed) is not None, "API link: not armed"

        # AUTO.TAKEOFF by mode change; it climbs and ends in Hold (LOITER for MAVProxy).
        mp.send("long DO_SET_MODE 1 4 2")
        mp.expect(r"DO_SET_MODE: ACCEPTED", 5.0)
        assert wait_heartbeat(watch, 3.0, lambda h: mode_of(h) == TAKEOFF) is not None
        mp.expect(r"Mode TAKEOFF", 5.0)
        pos = recv_until(watch, "LOCAL_POSITION_NED", 30.0,
                         lambda p: abs(p.z + 2.5) < 0.1 and abs(p.vz) < 0.1)
        assert pos is not None, "takeoff by DO_SET_MODE did not reach 2.5 m"
        assert wait_heartbeat(watch, 10.0, lambda h: mode_of(h) == HOLD) is not None
        mp.expect(r"Mode LOITER", 10.0)

        # Disarm in the air without force: refused.
        mp.send("disarm")
        mp.expect(r"COMPONENT_ARM_DISARM: (DENIED|TEMPORARILY_REJECTED|FAILED)", 5.0)
        assert is_armed(wait_heartbeat(watch, 3.0))

        # Explicit parameter download and a set seen from the other link.
        mp.send("param fetch")
        m = mp.expect(r"Received (\d+) parameters", 30.0)
        assert int(m.group(1)) == count
        mp.send("param set MIS_TAKEOFF_ALT 3.5")
        deadline = time.monotonic() + 10.0
        value = None
        while time.monotonic() < deadline:
            watch.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
            p = recv_until(watch, "PARAM_VALUE", 1.0, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
            value = p.param_value if p else None
            if value == 3.5:
                break
        assert value == 3.5, f"MIS_TAKEOFF_ALT after MAVProxy's param set: {value}"

        # Land by mode change with the MAV_CMD_ prefixed name; auto-disarm on the ground.
        mp.send("long MAV_CMD_DO_SET_MODE 1 4 6")
        mp.expect(r"DO_SET_MODE: ACCEPTED", 5.0)
        assert wait_heartbeat(watch, 3.0, lambda h: mode_of(h) == LAND) is not None
        assert wait_heartbeat(watch, 40.0, lambda h: not is_armed(h)) is not None, \
            "no auto-disarm after LAND"
        mp.expect(r"DISARMED", 10.0)
    finally:
        exited = mp.close()
        print("\n".join(mp.transcript))
    assert exited, "MAVProxy did not exit after stdin was closed"
