"""Bad input against a real `sim-bridge sitl` over UDP (docs/mavlink-wire.md sections 0, 2, 3, 5
and 7): garbage datagrams, bad-CRC / truncated / unknown-id / unknown-incompat-flag frames,
NaN / Inf / out-of-range COMMAND_LONGs, NaN / Inf / absurd setpoints (in flight, in
OFFBOARD), NaN PARAM_SETs and a 10,000-message flood. Afterwards the vehicle still
heartbeats at 1 Hz, still answers commands, and no message received during the whole test
carried a NaN or Inf in any float field.

Runs in real time (speed 1): the heartbeat rate is measured on the wall clock.
"""

import math
import random
import socket
import struct
import time

from conftest import (HOLD, OFFBOARD, FiniteChecker, MAV_RESULT_ACCEPTED, Streamer, arm,
                      command_long, is_armed, mode_of, recv_until, send_position_target,
                      set_mode, takeoff, wait_heartbeat)

NAN, INF = float("nan"), float("inf")


def heartbeat_times(conn, seconds):
    """Receive times of the autopilot's heartbeats during `seconds` of wall time."""
    times = []
    deadline = time.monotonic() + seconds
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return times
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=left)
        if m is not None and m.get_srcComponent() == 1:
            times.append(time.monotonic())


def no_message(conn, types, seconds, cond=lambda m: True):
    """True if no message of `types` satisfying cond arrives within `seconds`."""
    return recv_until(conn, types, seconds, cond) is None


def test_bad_input_then_still_alive(sitl, smh_dialect):
    checker = FiniteChecker()
    conn = sitl.connect(checker=checker)
    try:
        conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    except OSError:
        pass
    hb = wait_heartbeat(conn, 10.0)
    assert hb is not None, "no HEARTBEAT"
    vehicle = ("127.0.0.1", sitl.api_bind)
    sock = conn.port  # the vehicle answers the peer it heard from: use our own socket
    packer = smh_dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    rng = random.Random(20240)

    def frame(msg, v1=False):
        return bytes(msg.pack(packer, force_mavlink1=v1))

    arm_msg = packer.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)

    # 1. 500 garbage datagrams (some start like MAVLink frames), from two sockets.
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    for i in range(500):
        n = rng.randint(1, 300)
        data = bytearray(rng.getrandbits(8) for _ in range(n))
        if i % 3 == 0:
            data[0] = 0xFD
        elif i % 3 == 1:
            data[0] = 0xFE
        (sock if i % 2 else other).sendto(bytes(data), vehicle)
    other.close()

    # 2. Bad CRC: ARM frames (v2 and v1) with a flipped checksum or a flipped payload bit.
    for v1 in (False, True):
        good = frame(arm_msg, v1)
        for bad in (good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]]),
                    good[:-1] + bytes([good[-1] ^ 0x01]),
                    good[:12] + bytes([good[12] ^ 0x10]) + good[13:]):
            sock.sendto(bad, vehicle)
    # 3. Truncated ARM frames: cut in the header, the payload and the checksum.
    good = frame(arm_msg)
    for cut in (1, 5, 9, 11, 20, len(good) - 3, len(good) - 1):
        sock.sendto(good[:cut], vehicle)
    # 4. Unknown message ids (valid framing), and an unknown incompat flag on a valid ARM.
    for msgid in (12345, 60000, 0xFFFFFF, 52899):
        payload = bytes(rng.getrandbits(8) for _ in range(20))
        hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 7, 255, 190,
                          msgid & 0xFFFF, msgid >> 16)
        crc = smh_dialect.x25crc(hdr[1:] + payload)
        sock.sendto(hdr + payload + struct.pack("<H", crc.crc), vehicle)
    flagged = bytearray(frame(arm_msg))
    flagged[2] = 0x02  # incompat_flags: unknown bit -> the frame must be dropped
    crc = smh_dialect.x25crc(bytes(flagged[1:-2]))
    crc.accumulate(struct.pack("B", arm_msg.crc_extra))
    flagged[-2:] = struct.pack("<H", crc.crc)
    sock.sendto(bytes(flagged), vehicle)

    # None of the above armed the vehicle or was acknowledged.
    assert no_message(conn, "COMMAND_ACK", 1.0), "a corrupted ARM was acknowledged"
    hb = wait_heartbeat(conn, 3.0)
    assert hb is not None, "no HEARTBEAT after the garbage"
    assert not is_armed(hb) and mode_of(hb) == HOLD, f"state changed by garbage: {hb}"

    # 5. NaN / Inf / out-of-range COMMAND_LONGs: never ACCEPTED, state unchanged.
    refused = [
        (400, (NAN,)), (400, (INF,)), (400, (-INF,)), (400, (2.0,)), (400, (1e9,)),
        (176, (1, NAN, 3)), (176, (1, INF, 0)), (176, (1, 99, 0)), (176, (NAN, 4, 3)),
        (176, (0, 4, 3)),  # p1 without CUSTOM_MODE_ENABLED
        (22, (NAN,) * 7),  # takeoff while disarmed
        (511, (32, NAN)), (511, (32, -5.0)), (511, (32, 1e12)), (511, (NAN, 1e5)),
        (511, (99999, 1e5)),
        (512, (NAN,)), (512, (INF,)), (512, (99999,)),
        (31100, (NAN, 4, NAN, NAN, 1, 1, -3)), (31100, (2, INF, NAN, NAN, 1, 1, -3)),
        (31100, (2, 4, NAN, NAN, INF, 1, -3)),
    ]
    for cmd, params in refused:
        ack = command_long(conn, cmd, params, timeout=2.0)
        assert ack is not None, f"no ACK for COMMAND_LONG {cmd} {params}"
        assert ack.result != MAV_RESULT_ACCEPTED, f"COMMAND_LONG {cmd} {params}: {ack}"
    ack = command_long(conn, 9999, (1, 2, 3))
    assert ack is not None and ack.result == 3, f"unknown command: {ack} (want UNSUPPORTED)"
    # Addressed to another system: ignored, no ACK.
    conn.mav.command_long_send(42, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    assert no_message(conn, "COMMAND_ACK", 1.0), "answered a command for system 42"
    hb = wait_heartbeat(conn, 3.0)
    assert not is_armed(hb) and mode_of(hb) == HOLD, f"state changed by bad commands: {hb}"

    # 6. NaN PARAM_SETs: refused, value unchanged.
    for name, value in (("MIS_TAKEOFF_ALT", NAN), ("MIS_TAKEOFF_ALT", INF),
                        ("COM_OF_LOSS_T", NAN), ("SMH_KP_X", -INF)):
        conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        before = recv_until(conn, "PARAM_VALUE", 2.0, lambda m: m.param_id == name)
        assert before is not None
        conn.mav.param_set_send(1, 1, name.encode(), value, 9)
        reply = recv_until(conn, ["PARAM_VALUE", "PARAM_ERROR"], 2.0,
                           lambda m: m.param_id == name)
        assert reply is not None, f"no answer to PARAM_SET {name}={value}"
        conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        after = recv_until(conn, "PARAM_VALUE", 2.0, lambda m: m.param_id == name)
        assert after is not None and after.param_value == before.param_value, \
            f"PARAM_SET {name}={value}: {before} -> {after}"

    # 7. NaN / Inf / absurd setpoints are no proof of life: OFFBOARD still refused.
    bad_setpoints = [
        ((NAN, 0.0, -3.0), {}), ((0.0, INF, -3.0), {}), ((0.0, 0.0, -INF), {}),
        ((1e7, 0.0, -3.0), {}), ((0.0, 0.0, -3.0), dict(yaw=NAN)),
        ((0.0, 0.0, -3.0), dict(vel=(NAN, 0.0, 0.0))), ((0.0, 0.0, -3.0), dict(vel=(1e3, 0, 0))),
        ((0.0, 0.0, -3.0), dict(acc=(0.0, INF, 0.0))),
    ]
    for sp in bad_setpoints * 3:
        send_position_target(conn, *sp[0], **sp[1])
    ack = set_mode(conn, OFFBOARD)
    assert ack is not None and ack.result != MAV_RESULT_ACCEPTED, \
        f"OFFBOARD accepted after invalid setpoints only: {ack}"

    # In flight, in OFFBOARD on a valid stream, interleaved invalid setpoints change nothing.
    arm(conn)
    start = takeoff(conn, 2.5)
    target = (start.x + 0.5, start.y, -3.0)
    streamer = Streamer(conn, 0.05)
    i = [0]

    def mixed():
        i[0] += 1
        if i[0] % 2:
            return (target, {})
        return bad_setpoints[(i[0] // 2) % len(bad_setpoints)]
    streamer.run(lambda: (target, {}), lambda m: False, 0.3)
    conn.mav.command_long_send(1, 1, 176, 0, 1, OFFBOARD[0], OFFBOARD[1], 0, 0, 0, 0)
    ack = streamer.run(mixed, lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176, 2.0)
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"OFFBOARD: {ack}"
    targets = []
    streamer.run(mixed, lambda m: False, 6.0,
                 on_msg=lambda m: targets.append(m)
                 if m.get_type() == "POSITION_TARGET_LOCAL_NED" else None)
    assert len(targets) >= 10, "too few POSITION_TARGET_LOCAL_NED"
    for t in targets:
        vals = (t.x, t.y, t.z, t.vx, t.vy, t.vz, t.afx, t.afy, t.afz, t.yaw)
        assert all(math.isfinite(v) for v in vals), f"non-finite target: {t}"
        assert math.dist((t.x, t.y, t.z), target) < 1.0 and abs(t.x) < 10, f"target: {t}"
    pos = conn.messages["LOCAL_POSITION_NED"]
    assert math.dist((pos.x, pos.y, pos.z), target) < 0.2, f"not at the valid target: {pos}"
    # Only invalid setpoints from now on: the loss failsafe fires as with no setpoints.
    t0 = time.monotonic()
    hb = streamer.run(lambda: bad_setpoints[rng.randrange(len(bad_setpoints))],
                      lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                      and mode_of(m) != OFFBOARD, 5.0)
    assert hb is not None, "still OFFBOARD on invalid setpoints only"
    assert mode_of(hb) == HOLD and is_armed(hb), f"loss action: {hb}"
    assert time.monotonic() - t0 < 1.8, f"loss failsafe after {time.monotonic() - t0:.2f} s"

    # 8. Flood: 10,000 datagrams, as fast as the vehicle takes them: requests that each get
    # one answer (PARAM_REQUEST_READ -> PARAM_VALUE; COMMAND_LONG GET_MESSAGE_INTERVAL,
    # unsupported 9999, ARM NaN -> COMMAND_ACK) and garbage, with at most WINDOW requests
    # unanswered (the kernel would otherwise drop most of a blind burst before the vehicle
    # reads it); after 1 s without an answer the window is forgiven.
    requests = [
        frame(packer.param_request_read_encode(1, 1, b"", 0)),
        frame(packer.param_request_read_encode(1, 1, b"MIS_TAKEOFF_ALT", -1)),
        frame(packer.command_long_encode(1, 1, 510, 0, 0, 0, 0, 0, 0, 0, 0)),
        frame(packer.command_long_encode(1, 1, 9999, 0, 0, 0, 0, 0, 0, 0, 0)),
        frame(packer.command_long_encode(1, 1, 400, 0, NAN, 0, 0, 0, 0, 0, 0)),
    ]
    junk = bytes(rng.getrandbits(8) for _ in range(64))
    window = 64
    counts = {"answers": 0, "hb": []}

    def count(m):
        t = m.get_type()
        if t in ("PARAM_VALUE", "COMMAND_ACK"):
            counts["answers"] += 1
            if t == "COMMAND_ACK" and m.command == 400:
                assert m.result != MAV_RESULT_ACCEPTED, f"ARM NaN accepted in the flood: {m}"
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            counts["hb"].append(time.monotonic())
    hook = lambda c, m: count(m)  # noqa: E731
    conn.message_hooks.append(hook)
    t_flood = time.monotonic()
    sent = expected = forgiven = 0
    last_progress = t_flood
    while sent < 10_000 and time.monotonic() - t_flood < 60.0:
        if expected - forgiven - counts["answers"] < window:
            if sent % 10 == 9:
                data = junk
            else:
                data = requests[sent % len(requests)]
                expected += 1
            try:
                sock.sendto(data, vehicle)
                sent += 1
            except BlockingIOError:
                if data is not junk:
                    expected -= 1
            continue
        before = counts["answers"]
        conn.recv_match(blocking=True, timeout=0.2)
        if counts["answers"] > before:
            last_progress = time.monotonic()
        elif time.monotonic() - last_progress > 1.0:
            forgiven = expected - counts["answers"]
            last_progress = time.monotonic()
    flood_s = time.monotonic() - t_flood
    assert sent == 10_000, f"sent only {sent} flood datagrams in 60 s"
    # Collect the last answers (bounded).
    deadline = time.monotonic() + 3.0
    while counts["answers"] < expected and time.monotonic() < deadline:
        conn.recv_match(blocking=True, timeout=0.2)
    conn.message_hooks.remove(hook)
    hb_during = list(counts["hb"])
    print(f"flood: {sent} datagrams ({expected} requests) in {flood_s:.2f} s, "
          f"{counts['answers']} answers ({100.0 * counts['answers'] / expected:.1f} %)")
    assert counts["answers"] >= 0.9 * expected, \
        f"only {counts['answers']} of {expected} flood requests answered"

    # Drain the answers, then measure the heartbeat for 5 s.
    hb_after = heartbeat_times(conn, 2.0)
    beats = [t_flood] + sorted(set(hb_during + hb_after))
    gaps_during = [b - a for a, b in zip(beats, beats[1:])]
    assert max(gaps_during) < 3.0, f"heartbeat gap {max(gaps_during):.2f} s around the flood"
    times = heartbeat_times(conn, 5.0)
    print(f"heartbeats in 5 s after the flood: {len(times)}")
    assert 4 <= len(times) <= 6, f"{len(times)} heartbeats in 5 s after the flood"
    assert sitl.alive(), "sim-bridge died"

    # Still answers commands: a mode change and an (idempotent) ARM.
    ack = command_long(conn, 400, (1,))
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"ARM after the flood: {ack}"
    ack = set_mode(conn, HOLD)
    assert ack is not None and ack.result == MAV_RESULT_ACCEPTED, f"HOLD after the flood: {ack}"
    hb = wait_heartbeat(conn, 3.0)
    assert is_armed(hb) and mode_of(hb) == HOLD
    pos = recv_until(conn, "LOCAL_POSITION_NED", 2.0)
    assert pos is not None and abs(pos.z + 3.0) < 0.5, f"altitude after all that: {pos}"

    print(f"messages checked for NaN/Inf: {checker.count} "
          f"({len(checker.by_type)} types: {sorted(checker.by_type)})")
    checker.assert_clean()
