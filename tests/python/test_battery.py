"""The flight battery as PX4 users read it, against a real `sim-bridge sitl`: the simulated 3S
pack (`--battery`) drains with the rotors' power, BATTERY_STATUS and SYS_STATUS report it, and
COM_LOW_BAT_ACT acts as PX4's.

- test_mavsdk_reads_the_battery: MAVSDK's Telemetry battery stream on a fresh pack: about
  12.6 V, 100 %, LiPo, its id.
- test_a_draining_pack_warns_returns_then_lands: an 80 mAh pack (minutes become seconds) drained
  to empty (min_pct=0; PX4's SIM_BAT_MIN_PCT default, 50, is this simulator's too) with
  COM_LOW_BAT_ACT = 3 in the hover: BATTERY_STATUS falls, "Low battery level! Return advised",
  "Critical battery level! Executing RTL" (AUTO.RTL), "Emergency battery level! Landing"
  (AUTO.LAND); the charge state only rises; the current follows the rotors (about 12 A in the
  hover, under 1 A disarmed).
"""

import asyncio
import time

import pytest

from conftest import (LAND, RTL, arm, command_ok, recv_until, wait_heartbeat, wait_mode)
from test_failure_injection import set_int_param

TAKEOFF = (4, 2)
HOLD = (4, 3)


def test_a_draining_pack_warns_returns_then_lands(sitl_factory):
    sitl = sitl_factory(speed=5, extra=["--battery", "capacity_mah=80", "--battery", "min_pct=0"])
    conn = sitl.connect()
    assert wait_heartbeat(conn, 10.0) is not None
    set_int_param(conn, "COM_LOW_BAT_ACT", 3)
    rest = recv_until(conn, "BATTERY_STATUS", 5.0)
    assert rest is not None, "no BATTERY_STATUS"
    assert rest.voltages[3] == 65535 and 4150 <= rest.voltages[0] <= 4200, rest
    assert 0 <= rest.current_battery < 100, f"disarmed: {rest.current_battery} cA"
    arm(conn)
    command_ok(conn, 22, (float("nan"),) * 7)
    assert wait_mode(conn, TAKEOFF, 3.0) is not None, "no AUTO.TAKEOFF"
    texts, samples = [], []
    wanted = ("Low battery level! Return advised", "Critical battery level! Executing RTL",
              "Emergency battery level! Landing")
    deadline = time.monotonic() + 60.0
    modes = []
    while time.monotonic() < deadline and wanted[2] not in texts:
        m = conn.recv_match(type=["STATUSTEXT", "BATTERY_STATUS", "HEARTBEAT"], blocking=True,
                            timeout=1.0)
        if m is None or m.get_srcSystem() != 1:
            continue
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
            modes.append((m.text, None))
        elif m.get_type() == "BATTERY_STATUS":
            samples.append((m.battery_remaining, m.current_battery, m.voltages[0], m.charge_state))
        elif m.get_type() == "HEARTBEAT":
            modes.append((None, (m.custom_mode >> 16 & 0xFF, m.custom_mode >> 24)))
    end = time.monotonic() + 2.5
    while time.monotonic() < end:
        m = recv_until(conn, ["BATTERY_STATUS", "HEARTBEAT"], end - time.monotonic(),
                       lambda m: m.get_srcSystem() == 1)
        if m is not None and m.get_type() == "HEARTBEAT":
            modes.append((None, (m.custom_mode >> 16 & 0xFF, m.custom_mode >> 24)))
        elif m is not None:
            samples.append((m.battery_remaining, m.current_battery, m.voltages[0],
                            m.charge_state))
    print("battery (remaining %, cA, mV a cell, charge state):", samples)
    print("texts:", texts)
    print("modes:", [m for _, m in modes if m][-12:])
    for w in wanted:
        assert w in texts, f"no '{w}': {texts}"
    assert texts.index(wanted[0]) < texts.index(wanted[1]) < texts.index(wanted[2])
    # AUTO.RTL after the critical level, AUTO.LAND after the emergency one.
    after_crit = modes[[t for t, _ in modes].index(wanted[1]):]
    assert (None, RTL) in after_crit, after_crit
    after_emergency = modes[[t for t, _ in modes].index(wanted[2]):]
    assert (None, LAND) in after_emergency, after_emergency
    # The charge read from the load-compensated voltage falls (it recovers a little when the
    # current drops: PX4's compensation is 5 mOhm a cell, the pack's 8); the charge state
    # (the warning level) only rises, OK (1) to EMERGENCY (4).
    remaining = [r for r, *_ in samples]
    assert remaining[0] >= 90 and min(remaining) <= 7, remaining
    states = [c for *_, c in samples]
    assert states == sorted(states) and states[0] == 1 and states[-1] == 4, states
    hover_ca = [c for _, c, *_ in samples[2:len(samples) // 2]]
    assert hover_ca and all(900 <= c <= 1700 for c in hover_ca), hover_ca


mavsdk = pytest.importorskip("mavsdk")
if int(mavsdk.__version__.split(".")[0]) < 4:
    pytest.skip("these tests want the native mavsdk >= 4 package", allow_module_level=True)

from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

from mavsdk_wait import connect, first  # noqa: E402


async def battery_flow(url):
    sdk, system = await connect(url)
    try:
        telemetry = TelemetryAsync(system)
        return await first(telemetry.subscribe_battery, lambda b: b.voltage_v > 0, 10.0,
                           "a battery reading")
    finally:
        del sdk


def test_mavsdk_reads_the_battery(sitl):
    b = asyncio.run(asyncio.wait_for(battery_flow(sitl.api_mavsdk_url), 60))
    print("MAVSDK battery:", b)
    assert 12.4 <= b.voltage_v <= 12.61, b
    assert b.remaining_percent == pytest.approx(100.0, abs=1.0), b
