#!/usr/bin/env python3
"""Parameter get/set example for the SMH (pymavlink, PX4 conventions): list all parameters,
read one, set one and read it back. INT32 parameters (e.g. COM_OBL_RC_ACT) travel PX4-style,
their int bits copied bytewise into PARAM_VALUE's float field; this script converts.

Usage:
  python3 tools/examples/params.py [--url udpin:0.0.0.0:14540] list
  python3 tools/examples/params.py get MIS_TAKEOFF_ALT
  python3 tools/examples/params.py set MIS_TAKEOFF_ALT 4.0
  python3 tools/examples/params.py set COM_OBL_RC_ACT 4        (4 = land, 5 = hold)
Exit status 0 on success; 1 on failure (no vehicle, unknown name, set refused).
"""

import argparse
import math
import os
import struct
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

DEFAULT_URL = "udpin:0.0.0.0:14540"  # the PX4 SITL API port, where sim-bridge sends
INT32, REAL32 = 6, 9


class Failure(Exception):
    pass


def decode(m):
    if m.param_type == INT32:
        return struct.unpack("<i", struct.pack("<f", m.param_value))[0]
    return m.param_value


def encode(value, ptype):
    if ptype == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


class Params:
    def __init__(self, url, timeout):
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        if self.conn.wait_heartbeat(timeout=timeout) is None:
            raise Failure(f"no HEARTBEAT on {url} within {timeout} s")

    def recv(self, types, timeout, cond):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=types, blocking=True,
                                     timeout=min(0.5, deadline - time.monotonic()))
            if m is not None and cond(m):
                return m
        return None

    def list(self, timeout=20.0):
        self.conn.mav.param_request_list_send(1, 1)
        got, count = {}, None
        while count is None or len(got) < count:
            m = self.recv("PARAM_VALUE", timeout, lambda m: True)
            if m is None:
                raise Failure(f"list incomplete: {len(got)} of {count}")
            count = m.param_count
            got[m.param_index] = m
        return [got[i] for i in range(count)]

    def get(self, name, tries=3):
        for _ in range(tries):
            self.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
            m = self.recv(["PARAM_VALUE", "PARAM_ERROR"], 1.0, lambda m: m.param_id == name)
            if m is not None and m.get_type() == "PARAM_ERROR":
                raise Failure(f"{name}: PARAM_ERROR {m.error}")
            if m is not None:
                return m
        raise Failure(f"no answer for {name}")

    def set(self, name, value):
        current = self.get(name)  # for the type
        wire = encode(value, current.param_type)
        self.conn.mav.param_set_send(1, 1, name.encode(), wire, current.param_type)
        m = self.recv(["PARAM_VALUE", "PARAM_ERROR"], 2.0, lambda m: m.param_id == name)
        if m is None:
            raise Failure(f"no answer to PARAM_SET {name}")
        if m.get_type() == "PARAM_ERROR":
            raise Failure(f"PARAM_SET {name} = {value} refused (PARAM_ERROR {m.error})")
        if struct.pack("<f", m.param_value) != struct.pack("<f", wire):
            raise Failure(f"PARAM_SET {name} = {value} refused (still {decode(m)})")
        return self.get(name)


def show(m):
    kind = "INT32" if m.param_type == INT32 else "REAL32"
    v = decode(m)
    text = f"{v}" if m.param_type == INT32 else f"{v:.6g}"
    return f"[{m.param_index:3d}/{m.param_count}] {m.param_id:<16} {text:>12}  {kind}"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default=DEFAULT_URL,
                        help=f"pymavlink connection string (default {DEFAULT_URL})")
    parser.add_argument("--timeout", type=float, default=15.0)
    sub = parser.add_subparsers(dest="action", required=True)
    sub.add_parser("list")
    g = sub.add_parser("get")
    g.add_argument("name")
    s = sub.add_parser("set")
    s.add_argument("name")
    s.add_argument("value", type=float)
    args = parser.parse_args()
    if args.action == "set" and not math.isfinite(args.value):
        parser.error("value must be finite")
    try:
        p = Params(args.url, args.timeout)
        if args.action == "list":
            for m in p.list():
                print(show(m))
        elif args.action == "get":
            print(show(p.get(args.name)))
        else:
            print("before: " + show(p.get(args.name)))
            print("after:  " + show(p.set(args.name, args.value)))
    except Failure as e:
        print(f"FAILED: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
