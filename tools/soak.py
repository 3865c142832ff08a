#!/usr/bin/env python3
"""Soak test of the SITL: a long `sim-bridge sitl --speed max` run under client churn.

While the SITL runs (for --sim-hours of simulated time, --duration), client threads work on
both UDP links, on the wall clock:

- connect/leave: a pymavlink connection (udpin on the link's client port, or udpout to its
  bound port, i.e. a learned peer) sends a HEARTBEAT, waits for the vehicle's (disarmed, HOLD),
  reads a parameter, requests AUTOPILOT_VERSION and the ATTITUDE interval, and leaves;
- parameter churn: PARAM_SET of real parameters to another valid value and back (REAL32 and
  INT32), read-backs, refused invalid sets, a full PARAM_REQUEST_LIST now and then;
- missions: uploads of random waypoint missions, downloads compared item by item, clears;
- bad input: bursts of random bytes, bad-CRC / truncated / unknown-id / bad-flag frames, NaN
  setpoints, NaN commands and parameters, frames for another system; each burst is followed
  by a probe that must be answered.

Meanwhile it samples the SITL's VmRSS / VmHWM (/proc/PID/status). At the end the SITL prints
its JSON report (what it measured on simulated time: HEARTBEATs sent and their largest gap,
ATTITUDE / SYS_STATUS counts, the node's counters) and this script prints the figures.

Exit status 1 (FAIL) when any of these holds:
- RSS grew by more than --rss-bound-kib (default 1024 KiB) over the second half of the run
  (least-squares slope times the half's duration, or end minus mid);
- a gap between two HEARTBEATs > --gap-bound-s (default 1.5 s of simulated time), or fewer
  HEARTBEATs than one per simulated second;
- ATTITUDE (50 Hz) or SYS_STATUS (1 Hz) count off the expected one by > --drift-bound-pct
  (default 0.1 %);
- a node counter beyond 90 % of the u32 range;
- a client operation kind failed --max-consecutive-failures (default 3) times in a row
  (each operation already retries its requests), never succeeded, or never ran;
- the vehicle was seen armed or out of HOLD (nothing here may change its state);
- the SITL did not exit cleanly with its report, or stopped short of the simulated time.

Usage:
  tools/soak.py --sim-hours 10 [--seed 1] [--json soak.json] [--bin target/release/sim-bridge]
  tools/soak.py --report soak.json      # prints the figures of a saved run again

Needs pymavlink (tests/python/requirements.txt).
"""

import argparse
import json
import math
import os
import random
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("common")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAN = float("nan")
U32 = 1 << 32

# The vehicle's defaults (firmware/src/params.rs, node/telemetry.rs).
HEARTBEAT_HZ = 1.0
ATTITUDE_HZ = 50.0
SYS_STATUS_HZ = 1.0
HOLD = (4, 3)
SAFETY_ARMED = 128
# Home (GeoOrigin::default) and the vehicle's spherical conversion.
LAT0, LON0 = 47.3977420, 8.5455940
M_PER_DEG = math.pi / 180.0 * 6371000.0

REAL32, INT32 = 9, 6
# Parameters the churn sets to another valid value and back: (name, type, other value).
CHURN = [
    ("MIS_TAKEOFF_ALT", REAL32, 3.5),
    ("RTL_RETURN_ALT", REAL32, 12.0),
    ("COM_OF_LOSS_T", REAL32, 2.0),
    ("COM_OBL_RC_ACT", INT32, 4),
    ("SMH_KP_X", REAL32, None),  # None: 1.25 times the value read
    ("MPC_XY_CRUISE", REAL32, 3.0),
    ("NAV_ACC_RAD", REAL32, 1.5),
    ("COM_DISARM_LAND", REAL32, 4.0),
]
# Invalid sets (refused, value unchanged).
INVALID = [
    ("MIS_TAKEOFF_ALT", REAL32, NAN),
    ("RTL_RETURN_ALT", REAL32, -5.0),
    ("COM_OBL_RC_ACT", INT32, 77),
    ("COM_OF_LOSS_T", INT32, 3),
]
# Parameters the connecting clients only read (nobody sets them).
READ_ONLY = ["SMH_KP_Y", "SMH_KD_Z", "MPC_XY_VEL_MAX", "COM_DL_LOSS_T", "GF_ACTION",
             "SMH_RATE_ATT", "SMH_RATE_SYS"]

ID = {name: getattr(mavlink2, "MAVLINK_MSG_ID_" + name) for name in (
    "HEARTBEAT", "PARAM_VALUE", "PARAM_ERROR", "COMMAND_ACK", "AUTOPILOT_VERSION",
    "MESSAGE_INTERVAL", "MISSION_COUNT", "MISSION_REQUEST_INT", "MISSION_ITEM_INT",
    "MISSION_ACK")}


def free_udp_ports(n):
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


def int_bits(value):
    """An INT32 parameter's value as PX4 puts it into the float field (bytewise)."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def as_int(param_value):
    return struct.unpack("<i", struct.pack("<f", param_value))[0]


def f32(v):
    return struct.unpack("<f", struct.pack("<f", v))[0]


def geo_e7(north, east):
    lat = LAT0 + north / M_PER_DEG
    lon = LON0 + east / (M_PER_DEG * math.cos(math.radians(LAT0)))
    return round(lat * 1e7), round(lon * 1e7)


def frames_of(data, wanted):
    """(frame, end offset) of the MAVLink 2 frames of a datagram whose message id is in
    `wanted` (the vehicle sends whole v2 frames; decoding only these keeps a Python client up
    with a fast SITL)."""
    i, n = 0, len(data)
    while i + 12 <= n:
        if data[i] != 0xFD:
            i += 1
            continue
        total = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        if (data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)) in wanted:
            yield data[i:i + total], i + total
        i += total


# --------------------------------------------------------------------------- clients

# A classic BPF socket filter (offsets from the UDP header; the payload starts at 8) that
# keeps a datagram only if one of its first MAX_FILTER_FRAMES MAVLink 2 frames is one the
# clients wait for (FILTER_IDS), or if it holds anything but MAVLink 2 frames: it drops the
# vehicle's 50 Hz telemetry datagrams, which would otherwise cost the Python clients a
# recvfrom each and slow everything on a small machine.
FILTER_IDS = sorted(set(ID.values()))
MAX_FILTER_FRAMES = 24
SO_ATTACH_FILTER = 26


def telemetry_filter():
    """The filter program as (code, jt, jf, k) tuples."""
    prog = []  # (code, jt label, jf label, k, own label)

    def ins(code, k=0, jt=None, jf=None, label=None):
        prog.append([code, jt, jf, k, label])

    ins(0x01, 0)  # X = 0: offset of the current frame in the payload
    for b in range(MAX_FILTER_FRAMES):
        acc, adv, low = f"acc{b}", f"adv{b}", f"low{b}"
        ins(0x50, 8)                          # A = magic (out of the datagram: drop)
        ins(0x15, 0xFD, jt=None, jf=acc)      # not MAVLink 2: keep
        ins(0x48, 16)                         # A = msgid bytes 1..2
        ins(0x15, 0, jt=low, jf=None)
        high = [i for i in FILTER_IDS if i > 255]
        assert len(high) <= 1, "one id above 255 (A is reloaded for its low byte)"
        for n, i in enumerate(high):
            last = n == len(high) - 1
            ins(0x15, ((i >> 8) & 0xFF) << 8 | (i >> 16), jt=f"h{b}_{n}", jf=adv if last else None)
            ins(0x50, 15, label=f"h{b}_{n}")
            ins(0x15, i & 0xFF, jt=acc, jf=adv if last else None)
        if not high:
            ins(0x05, 0, jt=adv)
        lows = [i for i in FILTER_IDS if i <= 255]
        ins(0x50, 15, label=low)
        for n, i in enumerate(lows):
            ins(0x15, i, jt=acc, jf=adv if n == len(lows) - 1 else None)
        ins(0x50, 9, label=adv)               # A = payload length
        ins(0x04, 12)                         # + header and CRC
        ins(0x0C)                             # + X
        ins(0x07)                             # X = A: the next frame
        ins(0x05, 0, jt=f"next{b}")           # over the keep below
        ins(0x06, 0xFFFF, label=acc)
        prog.append([None, None, None, None, f"next{b}"])  # a label only
    ins(0x06, 0)                              # none of the first frames wanted: drop
    labels, out, pos = {}, [], 0
    for p in prog:
        if p[4] is not None:
            labels[p[4]] = pos
        if p[0] is not None:
            pos += 1
    pos = 0
    for code, jt, jf, k, _ in prog:
        if code is None:
            continue
        if code == 0x05:  # ja: k is the offset
            k = labels[jt] - pos - 1 if jt else k
            out.append((code, 0, 0, k))
        elif code == 0x15:
            t = labels[jt] - pos - 1 if jt else 0
            f = labels[jf] - pos - 1 if jf else 0
            assert 0 <= t < 256 and 0 <= f < 256, (t, f)
            out.append((code, t, f, k))
        else:
            out.append((code, 0, 0, k))
        pos += 1
    return out


def attach_telemetry_filter(sock):
    """Attaches telemetry_filter() (Linux); without it the clients only work harder."""
    try:
        import ctypes
        prog = telemetry_filter()
        raw = b"".join(struct.pack("HBBI", *i) for i in prog)
        buf = ctypes.create_string_buffer(raw, len(raw))
        sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER,
                        struct.pack("HL", len(prog), ctypes.addressof(buf)))
        return True
    except (OSError, ImportError, AttributeError):
        return False


class Client:
    """A pymavlink connection on one link that reads only while it waits for something."""

    def __init__(self, link, mode, sysid, compid):
        self.vehicle = ("127.0.0.1", link["bind"])
        if mode == "udpin":
            url = f"udpin:127.0.0.1:{link['port']}"
        else:
            url = f"udpout:127.0.0.1:{link['bind']}"
        self.conn = mavutil.mavlink_connection(url, source_system=sysid,
                                               source_component=compid, dialect="common")
        if mode == "udpin":
            # pymavlink's udpin answers the addresses it heard from: it has heard nobody yet.
            self.conn.clients.add(self.vehicle)
            self.conn.clients_last_alive[self.vehicle] = time.time()
        try:
            self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        except OSError:
            pass
        attach_telemetry_filter(self.conn.port)
        self.mav = self.conn.mav
        self.sysid, self.compid = sysid, compid
        self.pending = []  # datagrams (or their unread ends) not looked at yet

    def close(self):
        try:
            self.conn.close()
        except OSError:
            pass

    def drain(self):
        """Discards what arrived while we were not listening."""
        self.pending = []
        sock = self.conn.port
        while True:
            try:
                sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ECONNREFUSED of an earlier send
                continue

    def heartbeat(self):
        self.mav.heartbeat_send(6, 8, 0, 0, 4)  # GCS, MAV_AUTOPILOT_INVALID, active

    def wait(self, names, timeout, cond=None):
        """The first vehicle message of `names` satisfying cond, or None at the deadline.
        The rest of the datagram it came in is kept for the next call."""
        wanted = {ID[n] for n in names}
        sock = self.conn.port
        deadline = time.monotonic() + timeout
        while True:
            while self.pending:
                data = self.pending.pop(0)
                for frame, end in frames_of(data, wanted):
                    try:
                        m = self.mav.decode(bytearray(frame))
                    except Exception:
                        continue
                    if m.get_srcSystem() != 1 or m.get_srcComponent() != 1:
                        continue
                    if cond is None or cond(m):
                        if end < len(data):
                            self.pending.insert(0, data[end:])
                        return m
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            r, _, _ = select.select([sock], [], [], left)
            if not r:
                continue
            while True:
                try:
                    data, _ = sock.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    continue
                self.pending.append(data)

    def for_me(self, m):
        return m.target_system == self.sysid and m.target_component == self.compid

    def request(self, send, names, cond, timeout=2.0, tries=3, stats=None):
        """send() then wait for an answer; repeats up to `tries` times."""
        for i in range(tries):
            if i and stats is not None:
                stats.retry()
            self.drain()
            send()
            m = self.wait(names, timeout, cond)
            if m is not None:
                return m
        return None

    def command(self, command, params=(), timeout=2.0, tries=3, stats=None):
        p = list(params) + [0.0] * (7 - len(params))
        return self.request(lambda: self.mav.command_long_send(1, 1, command, 0, *p),
                            ["COMMAND_ACK"],
                            lambda m: m.command == command and self.for_me(m),
                            timeout, tries, stats)

    def read_param(self, name, stats=None):
        return self.request(lambda: self.mav.param_request_read_send(1, 1, name.encode(), -1),
                            ["PARAM_VALUE"], lambda m: m.param_id == name, stats=stats)


# --------------------------------------------------------------------------- bookkeeping

class Op:
    """Counters of one kind of client operation."""

    def __init__(self, name):
        self.name = name
        self.attempted = self.succeeded = self.failed = self.retries = 0
        self.consecutive = self.max_consecutive = 0
        self.last_error = None
        self.lock = threading.Lock()

    def retry(self):
        with self.lock:
            self.retries += 1

    def done(self, ok, error=None):
        with self.lock:
            self.attempted += 1
            if ok:
                self.succeeded += 1
                self.consecutive = 0
            else:
                self.failed += 1
                self.consecutive += 1
                self.max_consecutive = max(self.max_consecutive, self.consecutive)
                self.last_error = error

    def figures(self):
        return {"attempted": self.attempted, "succeeded": self.succeeded, "failed": self.failed,
                "retries": self.retries, "max_consecutive_failures": self.max_consecutive,
                "last_error": self.last_error}


class Soak:
    def __init__(self, links, seed, stop):
        self.links = links
        self.seed = seed
        self.stop = stop
        self.ops = {n: Op(n) for n in (
            "connect", "param_read", "param_set", "param_invalid", "param_list",
            "mission_upload", "mission_download", "mission_clear", "burst")}
        self.state_violations = []
        self.ready_s = 0.0  # wall time from the start to the vehicle's first answer
        self.thread_errors = []

    def run_op(self, name, fn):
        """Runs one operation; a failure once the SITL is stopping is not counted."""
        try:
            err = fn()
        except Exception as e:  # a client bug must show, not kill the thread
            err = f"{type(e).__name__}: {e}"
        if err is not None and self.stop.is_set():
            return
        self.ops[name].done(err is None, err)

    def pause(self, rng, lo, hi):
        self.stop.wait(rng.uniform(lo, hi))

    def check_state(self, hb, who):
        mode = ((hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF)
        if hb.base_mode & SAFETY_ARMED or mode != HOLD:
            if len(self.state_violations) < 20:
                self.state_violations.append(f"{who}: armed={bool(hb.base_mode & SAFETY_ARMED)} "
                                             f"mode={mode}")
            return False
        return True

    def thread(self, name, body):
        def wrapped():
            try:
                body()
            except Exception as e:
                self.thread_errors.append(f"{name}: {type(e).__name__}: {e}")
        t = threading.Thread(target=wrapped, name=name, daemon=True)
        t.start()
        return t

    # ----------------------------------------------------------------- connect / leave

    def connect_loop(self):
        rng = random.Random(self.seed * 1000 + 1)
        n = 0
        while not self.stop.is_set():
            n += 1
            link = self.links[n % 2]
            mode = "udpin" if rng.random() < 0.4 else "udpout"
            self.run_op("connect", lambda: self.connect_once(link, mode, rng, 100 + n % 50))
            self.pause(rng, 0.2, 0.8)

    def connect_once(self, link, mode, rng, compid):
        c = Client(link, mode, 255, compid)
        try:
            stats = self.ops["connect"]
            hb = c.request(c.heartbeat, ["HEARTBEAT"], None, 1.5, 3, stats)
            if hb is None:
                return f"no HEARTBEAT ({mode} on {link['name']})"
            if not self.check_state(hb, f"connect {mode} {link['name']}"):
                return "vehicle not disarmed in HOLD"
            name = rng.choice(READ_ONLY)
            ok = c.read_param(name, stats=self.ops["param_read"])
            self.ops["param_read"].done(ok is not None, None if ok else f"no PARAM_VALUE {name}")
            if ok is None:
                return f"no PARAM_VALUE for {name}"
            ack = c.command(512, (148,), stats=stats)
            if ack is None or ack.result != 0:
                return f"REQUEST_MESSAGE AUTOPILOT_VERSION: {ack}"
            ack = c.command(510, (30,), stats=stats)
            if ack is None or ack.result != 0:
                return f"GET_MESSAGE_INTERVAL ATTITUDE: {ack}"
            c.heartbeat()
            return None
        finally:
            c.close()

    # ----------------------------------------------------------------- parameters

    def param_loop(self):
        rng = random.Random(self.seed * 1000 + 2)
        c = Client(self.links[1], "udpout", 255, 191)
        original = {}
        try:
            i = 0
            while not self.stop.is_set():
                i += 1
                c.heartbeat()
                name, ptype, other = CHURN[i % len(CHURN)]
                self.run_op("param_set", lambda: self.churn_one(c, name, ptype, other, original))
                if i % 5 == 0:
                    name, ptype, value = INVALID[(i // 5) % len(INVALID)]
                    self.run_op("param_invalid", lambda: self.invalid_one(c, name, ptype, value))
                if i % 40 == 0:
                    self.run_op("param_list", lambda: self.list_all(c))
                self.pause(rng, 0.02, 0.1)
        finally:
            c.close()

    @staticmethod
    def same(ptype, got, want):
        if ptype == INT32:
            return as_int(got) == want
        return abs(got - f32(want)) <= 1e-6 * max(1.0, abs(want))

    def set_param(self, c, name, ptype, value):
        wire = int_bits(value) if ptype == INT32 else float(value)
        return c.request(lambda: c.mav.param_set_send(1, 1, name.encode(), wire, ptype),
                         ["PARAM_VALUE"],
                         lambda m: m.param_id == name and self.same(ptype, m.param_value, value),
                         stats=self.ops["param_set"])

    def churn_one(self, c, name, ptype, other, original):
        if name not in original:
            m = c.read_param(name, stats=self.ops["param_read"])
            self.ops["param_read"].done(m is not None, None if m else f"no PARAM_VALUE {name}")
            if m is None:
                return f"no PARAM_VALUE for {name}"
            original[name] = as_int(m.param_value) if ptype == INT32 else m.param_value
        base = original[name]
        new = other if other is not None else base * 1.25
        for value in (new, base):
            if self.set_param(c, name, ptype, value) is None:
                return f"PARAM_SET {name}={value}: no echo with the value"
        return None

    def invalid_one(self, c, name, ptype, value):
        before = c.read_param(name)
        if before is None:
            return f"no PARAM_VALUE for {name}"
        wire = int_bits(value) if ptype == INT32 else float(value)
        reply = c.request(lambda: c.mav.param_set_send(1, 1, name.encode(), wire, ptype),
                          ["PARAM_ERROR", "PARAM_VALUE"], lambda m: m.param_id == name,
                          stats=self.ops["param_invalid"])
        if reply is None:
            return f"no answer to the invalid PARAM_SET {name}={value}"
        after = c.read_param(name)
        if after is None or struct.pack("<f", after.param_value) != \
                struct.pack("<f", before.param_value):
            return f"invalid PARAM_SET {name}={value} changed it: {before} -> {after}"
        return None

    def list_all(self, c):
        for _ in range(3):
            c.drain()
            c.mav.param_request_list_send(1, 1)
            got, count = set(), None
            while count is None or len(got) < count:
                m = c.wait(["PARAM_VALUE"], 1.0)
                if m is None:
                    break
                count = m.param_count
                got.add(m.param_index)
            if count is not None and len(got) == count:
                return None
            self.ops["param_list"].retry()
        return f"PARAM_REQUEST_LIST incomplete: {len(got)} of {count}"

    # ----------------------------------------------------------------- missions

    def mission_loop(self):
        rng = random.Random(self.seed * 1000 + 3)
        c = Client(self.links[0], "udpout", 255, 192)
        try:
            i = 0
            while not self.stop.is_set():
                i += 1
                c.heartbeat()
                if i % 7 == 0:
                    self.run_op("mission_clear", lambda: self.clear(c))
                else:
                    items = [self.random_wp(rng, s) for s in range(rng.randint(1, 40))]
                    self.run_op("mission_upload", lambda: self.upload(c, items))
                    self.run_op("mission_download", lambda: self.download(c, items))
                self.pause(rng, 0.05, 0.3)
        finally:
            c.close()

    @staticmethod
    def random_wp(rng, seq):
        x, y = geo_e7(rng.uniform(-50, 50), rng.uniform(-50, 50))
        # WAYPOINT, GLOBAL_RELATIVE_ALT_INT, hold, acceptance radius, pass radius, yaw.
        return (16, 6, float(rng.choice((0, 1, 2))), 0.0, 0.0, NAN, x, y,
                float(round(rng.uniform(3, 20), 2)))

    def upload(self, c, items):
        c.drain()
        c.mav.mission_count_send(1, 1, len(items), 0)
        last = None
        deadline = time.monotonic() + 15.0
        silent = 0
        while time.monotonic() < deadline:
            m = c.wait(["MISSION_REQUEST_INT", "MISSION_ACK"], 1.0,
                       lambda m: c.for_me(m) and m.mission_type == 0)
            if m is None:
                silent += 1
                if silent > 4:
                    return f"upload of {len(items)} stalled after seq {last}"
                self.ops["mission_upload"].retry()
                if last is None:
                    c.mav.mission_count_send(1, 1, len(items), 0)
                else:
                    self.send_item(c, last, items[last])
                continue
            silent = 0
            if m.get_type() == "MISSION_ACK":
                return None if m.type == 0 else f"upload refused: {m}"
            if not 0 <= m.seq < len(items):
                return f"request out of range: {m}"
            last = m.seq
            self.send_item(c, m.seq, items[m.seq])
        return f"upload of {len(items)} items took over 15 s"

    @staticmethod
    def send_item(c, seq, it):
        cmd, frame, p1, p2, p3, p4, x, y, z = it
        c.mav.mission_item_int_send(1, 1, seq, frame, cmd, 1 if seq == 0 else 0, 1,
                                    p1, p2, p3, p4, x, y, z, 0)

    def download(self, c, items):
        stats = self.ops["mission_download"]
        count = c.request(lambda: c.mav.mission_request_list_send(1, 1, 0), ["MISSION_COUNT"],
                          lambda m: c.for_me(m) and m.mission_type == 0, stats=stats)
        if count is None:
            return "no MISSION_COUNT"
        if count.count != len(items):
            return f"{count.count} items on the vehicle, {len(items)} uploaded"
        for seq, it in enumerate(items):
            m = c.request(lambda: c.mav.mission_request_int_send(1, 1, seq, 0),
                          ["MISSION_ITEM_INT"],
                          lambda m: c.for_me(m) and m.mission_type == 0 and m.seq == seq,
                          stats=stats)
            if m is None:
                return f"no MISSION_ITEM_INT {seq}"
            cmd, frame, p1, p2, p3, p4, x, y, z = it
            if (m.command, m.frame, m.x, m.y) != (cmd, frame, x, y) or \
                    m.param1 != f32(p1) or m.z != f32(z) or not math.isnan(m.param4):
                return f"item {seq} differs: {m} vs {it}"
        c.mav.mission_ack_send(1, 1, 0, 0)
        return None

    def clear(self, c):
        ack = c.request(lambda: c.mav.mission_clear_all_send(1, 1, 0), ["MISSION_ACK"],
                        lambda m: c.for_me(m) and m.mission_type == 0,
                        stats=self.ops["mission_clear"])
        if ack is None or ack.type != 0:
            return f"MISSION_CLEAR_ALL: {ack}"
        count = c.request(lambda: c.mav.mission_request_list_send(1, 1, 0), ["MISSION_COUNT"],
                          lambda m: c.for_me(m) and m.mission_type == 0,
                          stats=self.ops["mission_clear"])
        if count is None or count.count != 0:
            return f"after MISSION_CLEAR_ALL: {count}"
        c.mav.mission_ack_send(1, 1, 0, 0)
        return None

    # ----------------------------------------------------------------- bad input

    def burst_loop(self):
        rng = random.Random(self.seed * 1000 + 4)
        clients = [None, None]
        try:
            i = 0
            while not self.stop.is_set():
                i += 1
                k = i % 2
                if clients[k] is None or i % 20 == 0:  # now and then from a new address
                    if clients[k] is not None:
                        clients[k].close()
                    clients[k] = Client(self.links[k], "udpout", 255, 195)
                self.run_op("burst", lambda: self.burst(clients[k], rng))
                self.pause(rng, 0.1, 0.5)
        finally:
            for c in clients:
                if c is not None:
                    c.close()

    def bad_frames(self, c, rng):
        mav = c.mav
        out = []
        for _ in range(rng.randint(5, 20)):
            data = bytearray(rng.getrandbits(8) for _ in range(rng.randint(1, 300)))
            data[0] = rng.choice((0xFD, 0xFE, data[0]))
            out.append(bytes(data))
        arm = mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        for v1 in (False, True):
            good = bytes(arm.pack(mav, force_mavlink1=v1))
            out.append(good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]]))  # bad CRC
            out.append(good[:12] + bytes([good[12] ^ 0x10]) + good[13:])  # flipped payload bit
            out.append(good[:rng.randint(1, len(good) - 1)])  # truncated
        for msgid in (12345, 60000, 0xFFFFFF, 52899):  # unknown ids, valid framing
            payload = bytes(rng.getrandbits(8) for _ in range(20))
            hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 7, 255, 195,
                              msgid & 0xFFFF, msgid >> 16)
            crc = mavlink2.x25crc(hdr[1:] + payload)
            out.append(hdr + payload + struct.pack("<H", crc.crc))
        flagged = bytearray(arm.pack(mav))
        flagged[2] = 0x02  # an unknown incompat flag, with a valid CRC
        crc = mavlink2.x25crc(bytes(flagged[1:-2]))
        crc.accumulate(struct.pack("B", arm.crc_extra))
        flagged[-2:] = struct.pack("<H", crc.crc)
        out.append(bytes(flagged))
        valid_bad = [
            # NaN setpoints (position + yaw)
            mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0x09F8, NAN, 0, -3, 0, 0, 0,
                                                     0, 0, 0, 0, 0),
            mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0x09F8, 0, 0, -3, 0, 0, 0,
                                                     0, 0, 0, NAN, 0),
            # NaN / out-of-range commands: refused
            mav.command_long_encode(1, 1, 400, 0, NAN, 0, 0, 0, 0, 0, 0),
            mav.command_long_encode(1, 1, 176, 0, 1, NAN, 3, 0, 0, 0, 0),
            mav.command_long_encode(1, 1, 22, 0, NAN, NAN, NAN, NAN, NAN, NAN, NAN),
            # NaN parameter (nobody else touches it)
            mav.param_set_encode(1, 1, b"SMH_KD_Z", NAN, REAL32),
            # for another system: ignored
            mav.command_long_encode(42, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        ]
        out += [bytes(m.pack(mav)) for m in valid_bad]
        rng.shuffle(out)
        return out

    def burst(self, c, rng):
        sock = c.conn.port
        for data in self.bad_frames(c, rng):
            try:
                sock.sendto(data, c.vehicle)
            except OSError:
                pass
        # Probe: an unsupported command must still be answered UNSUPPORTED (3).
        ack = c.command(9999, (1, 2, 3), stats=self.ops["burst"])
        if ack is None or ack.result != 3:
            return f"probe after a burst: {ack}"
        hb = c.request(c.heartbeat, ["HEARTBEAT"], None, 1.5, 3, self.ops["burst"])
        if hb is None:
            return "no HEARTBEAT after a burst"
        if not self.check_state(hb, "burst"):
            return "vehicle state changed by bad input"
        return None


# --------------------------------------------------------------------------- RSS

def proc_status(pid):
    """(VmRSS, VmHWM, threads) in KiB / count, or None once the process is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            text = f.read()
    except OSError:
        return None
    v = {}
    for line in text.splitlines():
        k, _, rest = line.partition(":")
        if k in ("VmRSS", "VmHWM", "Threads"):
            v[k] = int(rest.split()[0])
    if "VmRSS" not in v:  # a zombie
        return None
    try:
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        fds = None
    return v["VmRSS"], v.get("VmHWM"), v.get("Threads"), fds


def sample_rss(proc, t0, period, samples, stop):
    while not stop.is_set() and proc.poll() is None:
        s = proc_status(proc.pid)
        if s is not None:
            samples.append((time.monotonic() - t0, *s))
        stop.wait(period)


def slope(points):
    """Least-squares slope of (x, y) points (0 with fewer than two)."""
    n = len(points)
    if n < 2:
        return 0.0
    mx = sum(p[0] for p in points) / n
    my = sum(p[1] for p in points) / n
    sxx = sum((p[0] - mx) ** 2 for p in points)
    if sxx == 0:
        return 0.0
    return sum((p[0] - mx) * (p[1] - my) for p in points) / sxx


# --------------------------------------------------------------------------- figures

def stream_figures(s, window_s, hz):
    expected = window_s * hz + 1 if window_s > 0 else 0
    drift = 100.0 * (s["count"] - expected) / expected if expected else None
    return {"count": s["count"], "expected": round(expected, 3), "drift_pct": drift,
            "max_gap_ms": s["max_gap_us"] / 1000.0,
            "min_gap_ms": None if s["min_gap_us"] is None else s["min_gap_us"] / 1000.0}


def figures(args, report, samples, soak, wall_s, exit_code):
    f = {"args": {"sim_hours": args.sim_hours, "seed": args.seed, "speed": args.speed,
                  "rss_bound_kib": args.rss_bound_kib, "gap_bound_s": args.gap_bound_s,
                  "drift_bound_pct": args.drift_bound_pct,
                  "max_consecutive_failures": args.max_consecutive_failures},
         "sitl_exit_code": exit_code, "wall_seconds": wall_s, "sitl": report}
    if report:
        f["sim_hours"] = report["sim_seconds"] / 3600.0
        f["achieved_speed"] = report["achieved_speed"]
    # RSS
    samples = [s for s in samples if s[0] >= soak.ready_s] or samples
    if samples:
        t_end = samples[-1][0]
        mid = min(samples, key=lambda s: abs(s[0] - t_end / 2))
        second = [(s[0], s[1]) for s in samples if s[0] >= t_end / 2]
        k = slope(second)  # KiB per wall second
        speed = report["achieved_speed"] if report else 0.0
        f["rss"] = {
            "samples": len(samples),
            "start_kib": samples[0][1], "mid_kib": mid[1], "end_kib": samples[-1][1],
            "max_kib": max(s[1] for s in samples),
            "hwm_end_kib": samples[-1][2],
            "threads_end": samples[-1][3],
            "fds_start": samples[0][4], "fds_end": samples[-1][4],
            "fds_max": max((s[4] for s in samples if s[4] is not None), default=None),
            "slope_kib_per_wall_min": k * 60.0,
            "slope_kib_per_sim_hour": k * 3600.0 / speed if speed else None,
            "second_half_growth_kib": k * (t_end - t_end / 2),
            "end_minus_mid_kib": samples[-1][1] - mid[1],
        }
    if report:
        w = 0.0
        if report.get("served_from_us") is not None and report.get("served_to_us") is not None:
            w = (report["served_to_us"] - report["served_from_us"]) / 1e6
        st = report["streams"]
        f["window_s"] = w
        hb = stream_figures(st["heartbeat"], w, HEARTBEAT_HZ)
        node = report.get("node") or {}
        hb["early_allowance"] = node.get("commands", 0)
        f["heartbeat"] = hb
        f["attitude"] = stream_figures(st["attitude"], w, ATTITUDE_HZ)
        f["sys_status"] = stream_figures(st["sys_status"], w, SYS_STATUS_HZ)
        counters = {}
        hours = f["sim_hours"] or 1.0
        wall_h = report["wall_seconds"] / 3600.0 or 1.0
        for name, v in node.items():
            per_h, per_wall_h = v / hours, v / wall_h
            counters[name] = {
                "value": v, "pct_of_u32": 100.0 * v / U32,
                "sim_hours_to_wrap": (U32 - v) / per_h if per_h else None,
                # The clients' traffic runs on the wall clock: at real time, this is when the
                # counter would wrap under the soak's load.
                "wall_hours_to_wrap": (U32 - v) / per_wall_h if per_wall_h else None}
        f["counters"] = counters
    f["ops"] = {n: op.figures() for n, op in soak.ops.items()}
    f["state_violations"] = soak.state_violations
    f["thread_errors"] = soak.thread_errors
    f["failures"] = verdict(args, f)
    f["ok"] = not f["failures"]
    return f


def verdict(args, f):
    bad = []
    r = f.get("sitl")
    if f["sitl_exit_code"] != 0 or not r:
        bad.append(f"SITL exited with {f['sitl_exit_code']} / no JSON report")
        return bad
    if r["sim_seconds"] < args.sim_hours * 3600.0 * 0.999:
        bad.append(f"SITL stopped at {r['sim_seconds']:.0f} s of {args.sim_hours * 3600:.0f}")
    rss = f.get("rss")
    if not rss:
        bad.append("no RSS sample")
    else:
        for key in ("second_half_growth_kib", "end_minus_mid_kib"):
            if rss[key] > args.rss_bound_kib:
                bad.append(f"RSS {key} {rss[key]:.0f} KiB > {args.rss_bound_kib} KiB")
    hb = f["heartbeat"]
    if hb["max_gap_ms"] > args.gap_bound_s * 1000.0:
        bad.append(f"HEARTBEAT gap {hb['max_gap_ms']:.0f} ms > {args.gap_bound_s * 1000:.0f} ms")
    if hb["count"] < hb["expected"] - 1:
        bad.append(f"HEARTBEATs {hb['count']} < {hb['expected']:.0f} expected")
    for name in ("attitude", "sys_status"):
        d = f[name]["drift_pct"]
        if d is None or abs(d) > args.drift_bound_pct:
            bad.append(f"{name.upper()} drift {d} % beyond {args.drift_bound_pct} %")
    for name, c in f["counters"].items():
        if c["pct_of_u32"] > 90.0:
            bad.append(f"counter {name} at {c['pct_of_u32']:.1f} % of u32")
    for name, op in f["ops"].items():
        if op["attempted"] == 0:
            bad.append(f"{name}: never ran (run too short?)")
        elif op["succeeded"] == 0:
            bad.append(f"{name}: never succeeded ({op['last_error']})")
        elif op["max_consecutive_failures"] >= args.max_consecutive_failures:
            bad.append(f"{name}: {op['max_consecutive_failures']} failures in a row "
                       f"({op['last_error']})")
    if f["state_violations"]:
        bad.append(f"vehicle state changed: {f['state_violations'][:3]}")
    if f["thread_errors"]:
        bad.append(f"client thread errors: {f['thread_errors'][:3]}")
    return bad


def print_figures(f, out=sys.stdout):
    p = lambda *a: print(*a, file=out)  # noqa: E731
    r = f.get("sitl") or {}
    p("SITL soak")
    if r:
        p(f"  simulated        {f['sim_hours']:.3f} h ({r['sim_seconds']:.0f} s, "
          f"{r['ticks']} ticks)")
        p(f"  wall             {r['wall_seconds']:.1f} s (script {f['wall_seconds']:.1f} s)")
        p(f"  speed            {r['achieved_speed']:.1f}x real time (--speed "
          f"{f['args']['speed']})")
        p(f"  datagrams        in {r['datagrams_in']}, out {r['datagrams_out']}, send errors "
          f"{r['send_errors']}, recv errors {r['recv_errors']}")
        p(f"  peers            learned {r['peers_learned']}, forgotten {r['peers_forgotten']}, "
          f"evicted {r['peers_evicted']}")
    rss = f.get("rss")
    if rss:
        p(f"  RSS              start {rss['start_kib']} KiB, mid {rss['mid_kib']} KiB, end "
          f"{rss['end_kib']} KiB, max {rss['max_kib']} KiB, VmHWM {rss['hwm_end_kib']} KiB "
          f"({rss['samples']} samples)")
        sh = rss["slope_kib_per_sim_hour"]
        p(f"  RSS 2nd half     slope {rss['slope_kib_per_wall_min']:+.2f} KiB/wall-min"
          f" ({'-' if sh is None else f'{sh:+.3f}'} KiB/sim-h), growth "
          f"{rss['second_half_growth_kib']:+.1f} KiB, end-mid {rss['end_minus_mid_kib']:+d} KiB"
          f" (bound {f['args']['rss_bound_kib']} KiB)")
        p(f"  threads / fds    {rss['threads_end']} threads, fds start {rss['fds_start']} "
          f"end {rss['fds_end']} max {rss['fds_max']}")
    if r:
        p(f"  window           {f['window_s']:.2f} s of simulated time with the links served")
        hb = f["heartbeat"]
        p(f"  HEARTBEAT        sent {hb['count']}, expected {hb['expected']:.0f} at 1 Hz "
          f"(+ up to {hb['early_allowance']} early, one per command), largest gap "
          f"{hb['max_gap_ms']:.1f} ms sim (bound {f['args']['gap_bound_s'] * 1000:.0f} ms)")
        for name, hz in (("attitude", ATTITUDE_HZ), ("sys_status", SYS_STATUS_HZ)):
            s = f[name]
            p(f"  {name.upper():16} {s['count']} vs {s['expected']:.0f} expected at {hz:g} Hz: "
              f"drift {s['drift_pct']:+.5f} % (bound {f['args']['drift_bound_pct']} %), gaps "
              f"{s['min_gap_ms']}..{s['max_gap_ms']} ms")
        p(f"  SYS_STATUS.errors_comm last sent {r['sys_status_errors_comm']}"
          + (" (saturated at 65535)" if r["sys_status_errors_comm"] == 65535 else ""))
        p("  node counters (u32):")
        p("    (wraps in: at this rate per simulated hour / per wall hour of client load)")
        for name, c in f["counters"].items():
            wrap, wall = c["sim_hours_to_wrap"], c.get("wall_hours_to_wrap")
            p(f"    {name:24} {c['value']:>12}  {c['pct_of_u32']:9.5f} % of u32  "
              + ("never wraps" if wrap is None else
                 f"wraps in {wrap:,.0f} sim-h / {wall:,.1f} wall-h")
              + ("  NEAR WRAP" if c["pct_of_u32"] > 90 else ""))
    p("  client operations       attempted succeeded failed retries max-in-a-row")
    for name, op in f["ops"].items():
        p(f"    {name:21} {op['attempted']:9} {op['succeeded']:9} {op['failed']:6} "
          f"{op['retries']:7} {op['max_consecutive_failures']:12}"
          + (f"  last error: {op['last_error']}" if op["last_error"] else ""))
    if f["state_violations"]:
        p(f"  vehicle state violations: {f['state_violations']}")
    p("PASS" if f["ok"] else "FAIL:\n  " + "\n  ".join(f["failures"]))


# --------------------------------------------------------------------------- main

def wait_ready(link, timeout=20.0):
    """Waits until the vehicle answers on a link (the SITL is up)."""
    c = Client(link, "udpout", 255, 199)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if c.request(c.heartbeat, ["HEARTBEAT"], None, 0.5, 1) is not None:
                return True
        return False
    finally:
        c.close()


def run(args):
    binary = args.bin or os.environ.get("SIM_BRIDGE") or os.path.join(
        REPO, "target", "release", "sim-bridge")
    if not os.path.isfile(binary):
        sys.exit(f"{binary} not found (cargo build --release -p sim-bridge)")
    gcs_bind, gcs_port, api_bind, api_port = free_udp_ports(4)
    links = [{"name": "gcs", "bind": gcs_bind, "port": gcs_port},
             {"name": "api", "bind": api_bind, "port": api_port}]
    sim_s = args.sim_hours * 3600.0
    cmd = [binary, "sitl", "--speed", str(args.speed), "--quiet", "--no-data-dir", "--no-web", "--json",
           "--duration", f"{sim_s:.3f}",
           "--gcs", f"{gcs_bind}:127.0.0.1:{gcs_port}",
           "--api", f"{api_bind}:127.0.0.1:{api_port}"]
    out = tempfile.TemporaryFile()
    err = tempfile.TemporaryFile()
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=err)
    stop = threading.Event()
    samples = []
    sampler = threading.Thread(target=sample_rss, args=(proc, t0, args.sample_s, samples, stop),
                               daemon=True)
    sampler.start()
    soak = Soak(links, args.seed, stop)
    threads = []
    interrupted = []

    def on_signal(signum, _frame):
        interrupted.append(signum)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # the SITL stops and prints its report
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if wait_ready(links[1]):
            soak.ready_s = time.monotonic() - t0
            threads = [soak.thread("connect", soak.connect_loop),
                       soak.thread("params", soak.param_loop),
                       soak.thread("missions", soak.mission_loop),
                       soak.thread("bursts", soak.burst_loop)]
        elif proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        deadline = t0 + args.max_wall_s
        while proc.poll() is None:
            if time.monotonic() > deadline:
                print(f"wall limit {args.max_wall_s:.0f} s reached: stopping the SITL",
                      file=sys.stderr)
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                break
            time.sleep(0.1)
        proc.wait()
    finally:
        stop.set()
        for s, h in old.items():
            signal.signal(s, h)
    wall_s = time.monotonic() - t0
    for t in threads:
        t.join(10)
    sampler.join(5)
    out.seek(0)
    err.seek(0)
    report = None
    for line in out.read().decode(errors="replace").splitlines():
        try:
            report = json.loads(line)
        except ValueError:
            continue
    stderr = err.read().decode(errors="replace")
    if stderr.strip():
        print(f"sim-bridge stderr:\n{stderr[-2000:]}", file=sys.stderr)
    f = figures(args, report, samples, soak, wall_s, proc.returncode)
    f["command"] = cmd
    f["rss_samples"] = [list(s) for s in samples[:: max(1, len(samples) // 400)]]
    if interrupted:
        f["failures"].append(f"interrupted by signal {interrupted[0]}")
        f["ok"] = False
    return f


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-hours", type=float, help="simulated hours to run (e.g. 10)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    ap.add_argument("--report", metavar="FILE", help="print the figures of a saved --json run")
    ap.add_argument("--bin", help="sim-bridge binary (default target/release/sim-bridge)")
    ap.add_argument("--speed", default="max", help="--speed of the SITL (default max)")
    ap.add_argument("--rss-bound-kib", type=float, default=1024.0)
    ap.add_argument("--gap-bound-s", type=float, default=1.5)
    ap.add_argument("--drift-bound-pct", type=float, default=0.1)
    ap.add_argument("--max-consecutive-failures", type=int, default=3)
    ap.add_argument("--sample-s", type=float, default=0.25, help="RSS sampling period [s]")
    ap.add_argument("--max-wall-s", type=float, default=None,
                    help="stop the SITL after this wall time (default: 1 h + 1 s per sim-min)")
    args = ap.parse_args()
    if args.report:
        with open(args.report) as fh:
            f = json.load(fh)
        print_figures(f)
        return 0 if f["ok"] else 1
    if not args.sim_hours or args.sim_hours <= 0:
        ap.error("--sim-hours H (> 0) is required")
    if args.max_wall_s is None:
        args.max_wall_s = 3600.0 + args.sim_hours * 60.0
    f = run(args)
    print_figures(f)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(f, fh, indent=1, default=str)
    return 0 if f["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
