"""MAVLink 2 signing end to end: a real `sim-bridge sitl`, real pymavlink 2.4.50, real MAVProxy
1.8.75 and MAVSDK 4.1.0, over UDP (rules: firmware/src/link/signing.rs, node/signing.rs).

- test_pymavlink_trust_on_first_use: a SETUP_SIGNING to another system (or component) does
  nothing; an unsigned one to the vehicle sets the key; a signed arm is ACCEPTED; from then on
  every frame on both links is signed, verifies with the key, carries the link's id (GCS 0,
  API 1) and a Unix-clock timestamp, strictly increasing per link.
- test_refusals_over_udp: unsigned HEARTBEAT/RADIO_STATUS pass uncounted; unsigned (MAVLink 2
  and 1) and wrong-key clients cannot arm (counted exactly in SYS_STATUS.errors_count1,
  reported by STATUSTEXT at most once a second); a captured signed frame replayed on the
  same link and on the other one; one flipped bit in signature, payload, header (CRC fixed) or
  timestamp (and the intact frame is still accepted afterwards: nothing is learned from a bad
  frame); a forged far-future frame does not lock out the real stream nor move the vehicle's
  clock; a new stream 30 s behind is accepted, 2 min behind is stale; SETUP_SIGNING to another
  system/component; the 16-stream table.
- test_key_change_and_removal: unsigned SETUP_SIGNING while keyed, signed while armed, signed
  with the old key: refused; signed and disarmed: the new key works, the old one does not; the
  all-zero key turns signing off and unsigned clients work again.
- test_mavproxy_signing_setup_and_relay_for_mavsdk: `signing setup` from MAVProxy keys the
  vehicle and MAVProxy arms it while an unsigned client cannot; then a second MAVProxy with
  `signing key` and `--out` relays for MAVSDK (and for an unsigned pymavlink client);
  `signing remove` turns signing off.
- test_tlog_never_holds_setup_signing_or_key: `--log`'s sitl.tlog holds the session but no
  SETUP_SIGNING and not the key bytes, also for a SETUP_SIGNING behind a false start byte in
  its datagram (fails: the tlog writer logs it, see the assertion).

Acceptance of a frame is seen by its COMMAND_ACK (commands 42000+ are unsupported: the ACK
says UNSUPPORTED, but only a frame that passed signing gets one); every "no ACK" wait is
preceded or followed by a positive control on the same path. Refusal STATUSTEXTs are rate
limited to one a second, so each expected one is waited for at least 1.2 s.
"""

import asyncio
import hashlib
import socket
import struct
import time

import pytest

from test_sitl_mavproxy import MavProxy  # MAVProxy driven through a pipe
from conftest import (command_long, command_ok, free_udp_ports, is_armed, recv_until,
                      wait_armed, wait_heartbeat)

EPOCH_UNIX_S = 1_420_070_400
KEY = hashlib.sha256(b"passphrase").digest()
KEY2 = hashlib.sha256(b"second passphrase").digest()
KEY3 = hashlib.sha256(b"third passphrase").digest()
WRONG = hashlib.sha256(b"not the key").digest()
ZERO = bytes(32)
PROBE = 42000  # unsupported command ids: an ACK (UNSUPPORTED) proves the frame was admitted
ARM = 400
SET_MESSAGE_INTERVAL = 511
SIGNING_TEXTS = ("Signing key set", "Signing key changed", "Signing disabled")


def mavlink():
    from pymavlink import mavutil
    return mavutil.mavlink


def signing_now():
    """The signing clock of now: 10 us units since 2015-01-01."""
    return int((time.time() - EPOCH_UNIX_S) * 100_000)


def accept_all(mav, msg_id):
    """allow_unsigned_callback that lets a client see frames under any key (checked by hand)."""
    return True


def frame_signed(buf):
    return len(buf) > 2 and buf[0] == 0xFD and buf[2] & 1 != 0


def frame_ts(buf):
    return int.from_bytes(bytes(buf[-12:-6]), "little")


def signature_ok(key, buf):
    return hashlib.sha256(key + bytes(buf[:-6])).digest()[:6] == bytes(buf[-6:])


def wait_text(conn, text, timeout):
    return recv_until(conn, "STATUSTEXT", timeout, lambda m: text in m.text)


def wait_ack(conn, command, timeout=2.0):
    return recv_until(conn, "COMMAND_ACK", timeout, lambda m: m.command == command)


def expect_refused(conn, send, text, command=None, forbid=None, wait=1.2, tries=3):
    """Calls send() (frames the vehicle must refuse) until the STATUSTEXT `text` is seen on
    conn (at most `tries` sends); after each send it watches conn for `wait` s: a COMMAND_ACK
    for `command`, or a message satisfying forbid, fails. Returns the number of sends."""
    seen = False
    sends = 0
    while not seen and sends < tries:
        send()
        sends += 1
        deadline = time.monotonic() + wait
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            m = conn.recv_match(blocking=True, timeout=min(left, 0.3))
            if m is None:
                continue
            t = m.get_type()
            if t == "COMMAND_ACK" and command is not None and m.command == command:
                pytest.fail(f"frame that must be refused was accepted: {m}")
            if forbid is not None and forbid(m):
                pytest.fail(f"after a frame that must be refused: {m}")
            if t == "STATUSTEXT" and text in m.text:
                seen = True
    assert seen, f"no STATUSTEXT {text!r} after {sends} refused frame(s)"
    return sends


def signing_text(m):
    return m.get_type() == "STATUSTEXT" and any(t in m.text for t in SIGNING_TEXTS)


def drain(conn):
    """Reads away what a client has not read yet (old ACKs and HEARTBEATs)."""
    while conn.recv_match(blocking=False) is not None:
        pass


def refused_count(conn, settle=0.3):
    """SYS_STATUS.errors_count1 (frames refused by signing) from a SYS_STATUS received at
    least `settle` s from now."""
    t = time.monotonic() + settle
    m = recv_until(conn, "SYS_STATUS", settle + 3.0, lambda m: time.monotonic() >= t)
    assert m is not None, "no SYS_STATUS"
    return m.errors_count1


def vehicle_key_check(conn, key, n=5, timeout=3.0):
    """Whether the next n vehicle frames on conn (a client that accepts any signature) are all
    signed and verify with key (True), or none does (False)."""
    results = []
    deadline = time.monotonic() + timeout
    while len(results) < n and time.monotonic() < deadline:
        m = conn.recv_match(blocking=True, timeout=0.3)
        if m is None or m.get_type() == "BAD_DATA" or m.get_srcSystem() != 1:
            continue
        buf = m.get_msgbuf()
        results.append(frame_signed(buf) and signature_ok(key, buf))
    assert len(results) == n, f"only {len(results)} vehicle frames in {timeout} s"
    assert len(set(results)) == 1, f"mixed signatures: {results}"
    return results[0]


def signer(key, link_id, src_component, src_system=255, timestamp=None):
    """A pymavlink MAVLink object that signs what it packs (our own client's stream)."""
    mav = mavlink().MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_now() if timestamp is None else timestamp
    return mav


def command_frame(mav, command, params=(), fresh=True):
    """The bytes of a signed COMMAND_LONG to 1/1 (timestamp moved up to now if fresh)."""
    if fresh:
        mav.signing.timestamp = max(mav.signing.timestamp, signing_now())
    p = list(params) + [0.0] * (7 - len(params))
    return bytes(mav.command_long_encode(1, 1, command, 0, *p).pack(mav))


def setup_signing_frame(mav, key, target_system=1, target_component=1, initial_timestamp=None):
    if initial_timestamp is None:
        initial_timestamp = signing_now()
    return bytes(mav.setup_signing_encode(target_system, target_component, list(key),
                                          initial_timestamp).pack(mav))


def fix_crc(buf):
    """Recomputes the CRC of a (signed) COMMAND_LONG frame in place."""
    n = 10 + buf[1]
    crc = mavlink().x25crc(bytes(buf[1:n]))
    crc.accumulate(bytes([mavlink().MAVLink_command_long_message.crc_extra]))
    buf[n:n + 2] = struct.pack("<H", crc.crc)


class RawUdp:
    """A plain UDP socket sending raw bytes to the vehicle's link sockets."""

    def __init__(self, sitl):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.to = {"gcs": ("127.0.0.1", sitl.gcs_bind), "api": ("127.0.0.1", sitl.api_bind)}

    def send(self, link, data):
        self.sock.sendto(bytes(data), self.to[link])

    def close(self):
        self.sock.close()


def udpout_client(sitl, link, source_component, key=None, link_id=None):
    """A second pymavlink client on a link (udpout to the vehicle's socket: the vehicle
    answers a new peer); unsigned without key; with key it signs and accepts any signature."""
    from pymavlink import mavutil
    port = sitl.api_bind if link == "api" else sitl.gcs_bind
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                      source_component=source_component)
    sitl.conns.append(conn)
    if key is not None:
        conn.setup_signing(key, link_id=link_id, allow_unsigned_callback=accept_all)
    return conn


def key_by_tofu(sitl, key=KEY, link_id=11, allow_unsigned=None):
    """An API-link client that keys the vehicle by an unsigned SETUP_SIGNING, then signs
    (link id link_id); SYS_STATUS is asked at 10 Hz."""
    conn = sitl.connect("api")
    assert wait_heartbeat(conn, 10.0) is not None, "no HEARTBEAT"
    conn.mav.setup_signing_send(1, 1, list(key), signing_now())
    assert wait_text(conn, "Signing key set", 3.0) is not None, "unsigned SETUP_SIGNING: no key"
    conn.setup_signing(key, link_id=link_id, allow_unsigned_callback=allow_unsigned)
    command_ok(conn, SET_MESSAGE_INTERVAL, (1, 100_000))
    return conn


# --------------------------------------------------------------------------- 1. pymavlink TOFU

def test_pymavlink_trust_on_first_use(sitl):
    api = sitl.connect("api")
    gcs = sitl.connect("gcs")
    assert wait_heartbeat(api, 10.0) is not None and wait_heartbeat(gcs, 10.0) is not None

    # SETUP_SIGNING to system 7, and to component 5 of system 1: nothing happens (no text, the
    # vehicle's frames stay unsigned, an unsigned command is still served).
    api.mav.setup_signing_send(7, 1, list(KEY), signing_now())
    api.mav.setup_signing_send(1, 5, list(KEY), signing_now())
    deadline = time.monotonic() + 1.0
    frames = 0
    while time.monotonic() < deadline:
        m = api.recv_match(blocking=True, timeout=0.2)
        if m is None:
            continue
        assert not signing_text(m), f"SETUP_SIGNING not for the vehicle acted on: {m}"
        if m.get_srcSystem() == 1 and m.get_type() != "BAD_DATA":
            frames += 1
            assert not frame_signed(m.get_msgbuf()), f"signed after a foreign SETUP_SIGNING: {m}"
    assert frames > 5
    api.mav.command_long_send(1, 1, PROBE, 0, 0, 0, 0, 0, 0, 0, 0)
    assert wait_ack(api, PROBE) is not None, "unsigned command refused without a key"

    # Trust on first use: an unsigned SETUP_SIGNING to 1/1 sets the key.
    api.mav.setup_signing_send(1, 1, list(KEY), signing_now())
    assert wait_text(api, "Signing key set", 3.0) is not None
    assert wait_text(gcs, "Signing key set", 3.0) is not None, "GCS link: no 'Signing key set'"

    # From here on, every frame received must be signed with KEY (pymavlink checks it and the
    # stream's timestamps; it makes BAD_DATA of anything else), checked again by hand.
    seen = {"api": [], "gcs": []}
    for name, conn in (("api", api), ("gcs", gcs)):
        conn.message_hooks.append(lambda c, m, name=name: seen[name].append(m))
        conn.setup_signing(KEY, link_id=11 if name == "api" else 12)

    command_ok(api, ARM, (1,))
    assert wait_armed(api, True, 3.0) is not None, "signed ARM accepted but not armed"
    deadline = time.monotonic() + 1.5
    while time.monotonic() < deadline:
        got = False
        for conn in (api, gcs):
            got |= conn.recv_match(blocking=False) is not None
        if not got:
            time.sleep(0.005)
    hb = recv_until(gcs, "HEARTBEAT", 2.0, lambda h: h.get_srcComponent() == 1)
    assert hb is not None and is_armed(hb), f"GCS link: {hb}"

    now = signing_now()
    for name, link_id in (("api", 1), ("gcs", 0)):
        msgs = seen[name]
        assert len(msgs) > 50, f"{name}: only {len(msgs)} messages"
        bad = [m for m in msgs if m.get_type() == "BAD_DATA"]
        assert not bad, f"{name}: {len(bad)} frames not verified by pymavlink, first: {bad[0]}"
        unsigned = [m for m in msgs if not m.get_signed()]
        assert not unsigned, f"{name}: unsigned frames, first: {unsigned[0]}"
        links = {m.get_link_id() for m in msgs}
        assert links == {link_id}, f"{name}: link ids {links}, want {link_id}"
        stamps = []
        for m in msgs:
            buf = m.get_msgbuf()
            assert frame_signed(buf) and signature_ok(KEY, buf), f"{name}: {m}"
            stamps.append(frame_ts(buf))
        assert all(b > a for a, b in zip(stamps, stamps[1:])), f"{name}: not strictly increasing"
        assert abs(stamps[-1] - now) < 5 * 100_000, \
            f"{name}: timestamp {stamps[-1]} not the Unix clock ({now})"
    print(f"signed frames: api {len(seen['api'])}, gcs {len(seen['gcs'])}")


# --------------------------------------------------------------------------- 2. refusals

def test_refusals_over_udp(sitl):
    obs = key_by_tofu(sitl)
    raw = RawUdp(sitl)
    try:
        refusals_flow(sitl, obs, raw)
    finally:
        raw.close()


def refusals_flow(sitl, obs, raw):
    streams = {(255, 190, 11)}  # signed streams the vehicle has accepted (obs's)
    base = refused_count(obs)

    # An unsigned client (API link). HEARTBEAT and RADIO_STATUS pass unsigned (not counted).
    u = udpout_client(sitl, "api", 191)
    u.mav.heartbeat_send(6, 8, 0, 0, 0)  # makes u a peer of the vehicle
    assert wait_heartbeat(u, 3.0) is not None, "unsigned client hears nothing"
    for _ in range(3):
        u.mav.heartbeat_send(6, 8, 0, 0, 0)
        u.mav.radio_status_send(200, 200, 100, 10, 10, 0, 0)
    n = refused_count(obs)
    assert n == base, f"errors_count1 {base} -> {n} after unsigned HEARTBEAT/RADIO_STATUS"
    # Anything else unsigned: no ACK, the text, the counter, not armed; MAVLink 1 too.
    sends = expect_refused(u, lambda: u.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0),
                           "Signing: unsigned frames refused", command=ARM)
    sends += expect_refused(u, lambda: u.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0,
                                                               force_mavlink1=True),
                            "Signing: unsigned frames refused", command=ARM)
    n = refused_count(obs)
    assert n - base == sends, f"errors_count1 {base} -> {n} after {sends} unsigned frames"
    assert not is_armed(wait_heartbeat(obs, 2.0)), "armed by an unsigned client"

    # The refusal STATUSTEXT at most once a second: 2.5 s of refused frames every 50 ms.
    drain(obs)
    times = []
    end = time.monotonic() + 2.5
    while time.monotonic() < end:
        u.mav.command_long_send(1, 1, PROBE, 0, 0, 0, 0, 0, 0, 0, 0)
        m = recv_until(obs, "STATUSTEXT", 0.05, lambda m: m.text.startswith("Signing:"))
        if m is not None:
            times.append(time.monotonic())
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert 2 <= len(times) <= 3 and all(g > 0.5 for g in gaps), \
        f"refusal texts at {[round(t - times[0], 3) for t in times]} s"
    time.sleep(1.0)

    # A client with the wrong key (GCS link; it accepts any signature, so it would see an ACK).
    w = udpout_client(sitl, "gcs", 192, key=WRONG, link_id=13)
    expect_refused(w, lambda: w.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0),
                   "Signing: bad signatures refused", command=ARM)
    assert wait_heartbeat(w, 2.0) is not None, "wrong-key client hears nothing"
    m = refused_count(obs)
    assert m > n, f"errors_count1 {n} -> {m} after badly signed frames"
    assert not is_armed(wait_heartbeat(obs, 2.0)), "armed by a wrong-key client"

    # Replay: a COMMAND_LONG as the signing client sent it, sent again raw on the same link
    # (API) and on the other one (GCS).
    msg = obs.mav.command_long_encode(1, 1, PROBE + 1, 0, 0, 0, 0, 0, 0, 0, 0)
    obs.mav.send(msg)
    captured = bytes(msg.get_msgbuf())
    assert frame_signed(captured) and signature_ok(KEY, captured)
    assert wait_ack(obs, PROBE + 1) is not None, "the signing client's command not served"
    before = refused_count(obs, 0)
    sends = expect_refused(obs, lambda: raw.send("api", captured),
                           "Signing: replayed frames refused", command=PROBE + 1)
    sends += expect_refused(obs, lambda: raw.send("gcs", captured),
                            "Signing: replayed frames refused", command=PROBE + 1)
    after = refused_count(obs)
    assert after - before == sends, f"errors_count1 {before} -> {after} after {sends} replays"

    # One flipped bit; then the intact frame is accepted (nothing learned from the bad one).
    r = signer(KEY, link_id=21, src_component=193)
    streams.add((255, 193, 21))

    def flip_signature(b):
        b[-1] ^= 0x01

    def flip_payload(b):
        b[10] ^= 0x01
        fix_crc(b)

    def flip_header(b):
        b[4] ^= 0x01  # seq
        fix_crc(b)

    def flip_timestamp(b):
        ts = frame_ts(b)
        bit = next(i for i in range(32, 48) if not (ts >> i) & 1)  # far into the future
        b[-13 + 1 + bit // 8] ^= 1 << (bit % 8)
        assert frame_ts(b) >= ts + 2**32  # >= 12 h ahead

    before = refused_count(obs, 0)
    sends = 0
    for i, flip in enumerate((flip_signature, flip_payload, flip_header, flip_timestamp)):
        cmd = PROBE + 10 + i
        intact = command_frame(r, cmd)
        bad = bytearray(intact)
        flip(bad)
        assert bytes(bad) != intact and len(bad) == len(intact)
        sends += expect_refused(obs, lambda: raw.send("api", bad),
                                "Signing: bad signatures refused", command=cmd)
        raw.send("api", intact)
        assert wait_ack(obs, cmd) is not None, \
            f"intact frame refused after its {flip.__name__} copy: the vehicle learned from it"
    after = refused_count(obs)
    assert after - before == sends, f"errors_count1 {before} -> {after} after {sends} bad frames"

    # A forged frame in obs's own stream with a far-future timestamp and a bad signature, and
    # one opening a new stream: the real client still commands, new streams are not stale,
    # and the vehicle's clock (its outgoing timestamps) did not jump.
    future = signing_now() + 10**10  # ~28 h ahead
    for link, link_id, comp in (("api", 11, 190), ("gcs", 22, 194)):
        forged = signer(WRONG, link_id, comp, timestamp=future)
        raw.send(link, command_frame(forged, PROBE + 20, fresh=False))
    assert wait_ack(obs, PROBE + 20, 1.0) is None, "forged frame accepted"
    ack = command_long(obs, PROBE + 21)
    assert ack is not None, "real client locked out by a forged far-future frame"
    raw.send("api", command_frame(signer(KEY, 23, 195), PROBE + 22))
    streams.add((255, 195, 23))
    assert wait_ack(obs, PROBE + 22) is not None, "new stream refused after a forged frame"
    hb = wait_heartbeat(obs, 2.0)
    assert hb is not None
    assert abs(frame_ts(hb.get_msgbuf()) - signing_now()) < 5 * 100_000, \
        "vehicle's signing clock moved by a forged frame"

    # A new stream 30 s behind the clock is accepted, one 2 minutes behind is stale.
    late = signer(KEY, 25, 197, timestamp=signing_now() - 30 * 100_000)
    raw.send("api", command_frame(late, PROBE + 29, fresh=False))
    streams.add((255, 197, 25))
    assert wait_ack(obs, PROBE + 29) is not None, "new stream 30 s behind refused"
    old = signer(KEY, 24, 196, timestamp=signing_now() - 120 * 100_000)
    expect_refused(obs, lambda: raw.send("api", command_frame(old, PROBE + 30, fresh=False)),
                   "Signing: stale stream refused", command=PROBE + 30)

    # SETUP_SIGNING, signed with the key, to system 7 and to component 5: nothing changes.
    obs.mav.setup_signing_send(7, 1, list(KEY2), signing_now())
    obs.mav.setup_signing_send(1, 5, list(KEY2), signing_now())
    assert recv_until(obs, "STATUSTEXT", 1.0, lambda m: signing_text(m)) is None
    ack = command_long(obs, PROBE + 31)
    assert ack is not None, "key changed by a SETUP_SIGNING to another system"
    assert vehicle_key_check(obs, KEY), "vehicle no longer signs with the key"

    # The stream table: 16 streams, then new ones are refused; known ones still work.
    table = signer(KEY, 30, 0)
    accepted = refused = 0
    for i in range(20):
        table.srcComponent = 200 + i
        cmd = PROBE + 100 + i
        if len(streams) < 16:
            raw.send("api", command_frame(table, cmd))
            assert wait_ack(obs, cmd, 1.0) is not None, \
                f"stream {len(streams) + 1} of 16 refused"
            streams.add((255, 200 + i, 30))
            accepted += 1
        else:
            expect_refused(obs, lambda: raw.send("api", command_frame(table, cmd)),
                           "Signing: stream table full", command=cmd)
            refused += 1
            break
    assert refused == 1 and len(streams) == 16, (accepted, refused, streams)
    assert command_long(obs, PROBE + 200) is not None, "known stream refused with a full table"
    raw.send("api", command_frame(r, PROBE + 201))
    assert wait_ack(obs, PROBE + 201) is not None, "known raw stream refused with a full table"


# --------------------------------------------------------------------------- 3. key change

def test_key_change_and_removal(sitl):
    obs = key_by_tofu(sitl, KEY, allow_unsigned=accept_all)
    u = udpout_client(sitl, "api", 191)
    u.mav.heartbeat_send(6, 8, 0, 0, 0)
    assert wait_heartbeat(u, 3.0) is not None

    # Unsigned SETUP_SIGNING while keyed: refused.
    expect_refused(u, lambda: u.mav.setup_signing_send(1, 1, list(KEY2), signing_now()),
                   "Signing: unsigned frames refused", forbid=signing_text)
    assert command_long(obs, PROBE + 1) is not None
    assert vehicle_key_check(obs, KEY), "key changed by an unsigned SETUP_SIGNING"

    # Signed with the current key, while armed: refused (change and removal).
    command_ok(obs, ARM, (1,))
    assert wait_armed(obs, True, 3.0) is not None
    obs.mav.setup_signing_send(1, 1, list(KEY2), signing_now())
    assert wait_text(obs, "Signing: key change refused while armed", 2.0) is not None
    obs.mav.setup_signing_send(1, 1, list(ZERO), 0)
    assert wait_text(obs, "Signing: key change refused while armed", 2.0) is not None
    assert command_long(obs, PROBE + 2) is not None
    assert vehicle_key_check(obs, KEY), "key changed while armed"
    command_ok(obs, ARM, (0,))
    assert wait_armed(obs, False, 3.0) is not None

    # Disarmed, signed with the current key (target_component 0): changed. The old key no
    # longer works.
    obs.mav.setup_signing_send(1, 0, list(KEY2), signing_now())
    assert wait_text(obs, "Signing key changed", 2.0) is not None
    assert vehicle_key_check(obs, KEY2), "vehicle does not sign with the new key"
    expect_refused(obs, lambda: obs.mav.command_long_send(1, 1, PROBE + 3, 0, 0, 0, 0, 0, 0, 0, 0),
                   "Signing: bad signatures refused", command=PROBE + 3)
    obs.setup_signing(KEY2, link_id=11, allow_unsigned_callback=accept_all)
    assert command_long(obs, PROBE + 4) is not None, "new key refused"

    # Removal signed with the old key: refused.
    raw = RawUdp(sitl)
    try:
        old = signer(KEY, 11, 190)
        expect_refused(obs, lambda: raw.send("api", setup_signing_frame(old, ZERO, 1, 1, 0)),
                       "Signing: bad signatures refused", forbid=signing_text)
    finally:
        raw.close()
    assert vehicle_key_check(obs, KEY2)

    # Removal (all-zero key, as `signing remove`) signed with the current key: signing off.
    obs.mav.setup_signing_send(1, 1, list(ZERO), 0)
    assert wait_text(obs, "Signing disabled", 2.0) is not None
    drain(u)
    ack = command_long(u, ARM, (1,))
    assert ack is not None and ack.result == 0, f"unsigned ARM after removal: {ack}"
    hb = wait_armed(u, True, 3.0)
    assert hb is not None
    assert not frame_signed(hb.get_msgbuf()), "still signing after removal"
    command_ok(u, ARM, (0,))


# --------------------------------------------------------------------------- 4. MAVProxy

async def mavsdk_arm_disarm(url, check, arm_only=False):
    """MAVSDK (native 4.x, a GROUND_STATION: system 245, component 190) arms and disarms;
    check(armed) after each. Returns None, or the ActionError (its result) that arm or disarm
    raised (they raise unless the ACK says ACCEPTED)."""
    from mavsdk_wait import connect
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.plugins.action import ActionError
    sdk, system = await connect(url)
    try:
        action = ActionAsync(system)
        try:
            await action.arm()
            check(True)
            if not arm_only:
                await action.disarm()
                check(False)
        except ActionError as e:
            return e.result
        return None
    finally:
        sdk.destroy()


def test_mavproxy_signing_setup_and_relay_for_mavsdk(sitl, tmp_path):
    pytest.importorskip("mavsdk")
    watch = sitl.connect("api")  # unsigned, no key: sees every frame
    assert wait_heartbeat(watch, 10.0) is not None

    default_port, sdk_port, py_port = free_udp_ports(3)
    mp = MavProxy(sitl.gcs_url, tmp_path / "mavproxy1", [f"--out=udp:127.0.0.1:{default_port}"])
    try:
        mp.expect(r"Detected vehicle 1:1", 20.0)
        mp.send("signing setup passphrase")
        mp.expect(r"Setup signing key", 5.0)
        assert wait_text(watch, "Signing key set", 3.0) is not None, "MAVProxy did not key it"
        hb = wait_heartbeat(watch, 2.0)
        assert frame_signed(hb.get_msgbuf()) and signature_ok(KEY, hb.get_msgbuf()), \
            "key is not sha256(passphrase)"

        # The unsigned client on the API link cannot arm; MAVProxy (signing) can.
        expect_refused(watch,
                       lambda: watch.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0),
                       "Signing: unsigned frames refused", command=ARM)
        assert not is_armed(wait_heartbeat(watch, 2.0))
        mp.send("arm throttle")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 5.0)
        assert wait_armed(watch, True, 3.0) is not None, "MAVProxy's arm: not armed"
        mp.send("disarm")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 5.0)
        assert wait_armed(watch, False, 3.0) is not None

        # MAVSDK through this MAVProxy (its own ids, 255/230, by default): MAVProxy signs and
        # forwards the arm, the vehicle arms, but its ACK is addressed to 255/230 and MAVSDK
        # (245/190) times out.
        drain(watch)
        result = asyncio.run(asyncio.wait_for(
            mavsdk_arm_disarm(f"udpin://127.0.0.1:{default_port}", lambda armed: None,
                              arm_only=True), 60.0))
        ack = recv_until(watch, "COMMAND_ACK", 1.0, lambda m: m.command == ARM)
        assert wait_armed(watch, True, 3.0) is not None, "MAVSDK via MAVProxy: not armed"
        print(f"MAVSDK via MAVProxy with its default ids: {result}; vehicle ACK: {ack}")
        assert result is not None and result.name == "TIMEOUT", result
        assert ack is not None and (ack.target_system, ack.target_component) == (255, 230), ack
        mp.send("disarm")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 5.0)
        assert wait_armed(watch, False, 3.0) is not None
    finally:
        mp.close()
        print("\n".join(mp.transcript))

    # The relay: MAVProxy signs (signing key: the vehicle is already keyed) what comes in on
    # its --out ports unsigned. It re-signs forwarded frames under its own source ids, so it
    # takes MAVSDK's (a GROUND_STATION: 245/190) for MAVSDK to take the ACKs as its own.
    mp = MavProxy(sitl.gcs_url, tmp_path / "mavproxy2",
                  [f"--out=udp:127.0.0.1:{sdk_port}", f"--out=udp:127.0.0.1:{py_port}",
                   "--source-system=245", "--source-component=190"])
    try:
        mp.expect(r"Detected vehicle 1:1", 20.0)
        mp.send("signing key passphrase")
        mp.expect(r"Setup signing key", 5.0)

        def check(armed):
            assert wait_armed(watch, armed, 3.0) is not None, \
                f"MAVSDK via MAVProxy: vehicle not {'armed' if armed else 'disarmed'}"
        result = asyncio.run(asyncio.wait_for(
            mavsdk_arm_disarm(f"udpin://127.0.0.1:{sdk_port}", check), 60.0))
        assert result is None, f"MAVSDK via MAVProxy with MAVSDK's ids: {result}"

        from pymavlink import mavutil
        py = mavutil.mavlink_connection(f"udpin:127.0.0.1:{py_port}", source_system=255,
                                        source_component=191)
        sitl.conns.append(py)
        assert wait_heartbeat(py, 5.0) is not None, "nothing from MAVProxy's --out"
        command_ok(py, ARM, (1,))
        assert wait_armed(watch, True, 3.0) is not None, "pymavlink via MAVProxy: not armed"
        command_ok(py, ARM, (0,))
        assert wait_armed(watch, False, 3.0) is not None

        # `signing remove` (a zero key, signed): signing off, the unsigned client arms.
        mp.send("signing remove")
        mp.expect(r"Removed signing", 5.0)
        assert wait_text(watch, "Signing disabled", 3.0) is not None
        drain(watch)
        command_ok(watch, ARM, (1,))
        assert wait_armed(watch, True, 3.0) is not None
        command_ok(watch, ARM, (0,))
    finally:
        mp.close()
        print("\n".join(mp.transcript))


# --------------------------------------------------------------------------- 5. the tlog

def test_tlog_never_holds_setup_signing_or_key(sitl):
    # accept_all: "Signing key changed" comes signed with the new key.
    obs = key_by_tofu(sitl, KEY, allow_unsigned=accept_all)
    assert command_long(obs, PROBE + 1) is not None
    obs.mav.setup_signing_send(1, 1, list(KEY2), signing_now())
    assert wait_text(obs, "Signing key changed", 2.0) is not None
    obs.setup_signing(KEY2, link_id=11, allow_unsigned_callback=accept_all)
    assert command_long(obs, PROBE + 2) is not None
    obs.mav.setup_signing_send(1, 1, list(ZERO), 0)
    assert wait_text(obs, "Signing disabled", 2.0) is not None

    # Trust on first use again, the SETUP_SIGNING behind a false start byte in its datagram
    # (a 0xFD whose header length spans the real frame, as garbage on a link can be): the
    # vehicle's parser skips the false start and takes the key.
    mav = mavlink().MAVLink(None, srcSystem=255, srcComponent=190)
    frame = bytes(mav.setup_signing_encode(1, 1, list(KEY3), signing_now()).pack(mav))
    false_start = bytes([0xFD, len(frame) + 3 - 12, 0x00])
    raw = RawUdp(sitl)
    raw.send("api", false_start + frame)
    raw.close()
    assert wait_text(obs, "Signing key set", 2.0) is not None, \
        "SETUP_SIGNING behind a false start byte not taken"
    sitl.stop()

    tlog = sitl.log_dir / "sitl.tlog"
    data = tlog.read_bytes()
    for path in (sitl.log_dir / "sitl.csv", sitl.stdout_path, sitl.stderr_path):
        if path.is_file():
            text = path.read_bytes()
            for key in (KEY, KEY2, KEY3):
                assert key not in text and key.hex().encode() not in text, path

    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog))
    types = {}
    probes = set()
    texts = set()
    while True:
        m = log.recv_match()
        if m is None:
            break
        t = m.get_type()
        types[t] = types.get(t, 0) + 1
        if t == "COMMAND_LONG" and m.get_srcSystem() == 255:
            probes.add(m.command)
        if t == "STATUSTEXT":
            texts.add(m.text)
    assert "SETUP_SIGNING" not in types, f"SETUP_SIGNING in the tlog: {types}"
    # The log is the session's: incoming signed frames and the vehicle's answers are there.
    assert {PROBE + 1, PROBE + 2} <= probes, f"incoming commands missing: {probes}"
    assert {"Signing key set", "Signing key changed", "Signing disabled"} <= texts, texts
    print(f"tlog: {len(data)} bytes, {sum(types.values())} messages")
    for key in (KEY, KEY2):
        assert key not in data, "a key's 32 bytes are in sitl.tlog"
    at = data.find(KEY3)
    assert at < 0, (
        "VEHICLE BUG: the key of a SETUP_SIGNING sent behind a false start byte is in "
        f"sitl.tlog at offset {at}: the tlog writer (sim-bridge/src/sitl/tlog.rs split_frames) "
        "logs the false frame whole, SETUP_SIGNING inside, while the vehicle's parser "
        "resynchronises and applies it; record (timestamp, false start, frame): "
        f"{data[max(0, at - 31):at + 40].hex()}")


# --------------------------------------------------------------------------- 6. restart

def test_a_restart_on_the_same_data_dir_keeps_the_key_and_refuses_old_frames(sitl_factory,
                                                                            tmp_path):
    data = tmp_path / "vehicle-data"
    first = sitl_factory(extra=["--data-dir", str(data)])
    conn = key_by_tofu(first)
    raw = RawUdp(first)
    try:
        mav = signer(KEY, 31, 196)
        captured = command_frame(mav, PROBE + 300)
        raw.send("api", captured)
        assert wait_ack(conn, PROBE + 300) is not None, "signed probe before the restart"
    finally:
        raw.close()
    assert first.stop() == 0
    assert (data / "signing.bin").is_file(), "no signing record written"
    assert (data / "signing.bin").stat().st_mode & 0o077 == 0, "the key file is not 0600"

    second = sitl_factory(extra=["--data-dir", str(data)])
    # Key kept: the vehicle signs with it from the start.
    watcher = second.connect("api")
    watcher.setup_signing(KEY, link_id=32, allow_unsigned_callback=accept_all)
    assert wait_heartbeat(watcher, 10.0) is not None
    assert vehicle_key_check(watcher, KEY), "frames after the restart not signed with the key"
    raw = RawUdp(second)
    try:
        # The frame captured before the restart: refused (stale: its stream is new again).
        expect_refused(watcher, lambda: raw.send("api", captured), "stale stream refused",
                       command=PROBE + 300)
        # Unsigned: refused.
        plain = udpout_client(second, "api", 198)
        expect_refused(watcher, lambda: plain.mav.command_long_send(1, 1, PROBE + 301, 0,
                                                                    0, 0, 0, 0, 0, 0, 0),
                       "unsigned frames refused", command=PROBE + 301)
        # A client on the real clock gets through.
        raw.send("api", command_frame(signer(KEY, 33, 199), PROBE + 302))
        assert wait_ack(watcher, PROBE + 302) is not None, "a fresh signed client refused"
    finally:
        raw.close()
