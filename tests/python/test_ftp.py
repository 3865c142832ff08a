"""MAVLink FTP against a real `sim-bridge sitl --data-dir DIR`, whose FTP root is DIR:

- MAVSDK's Ftp plugin (native 4.1): list_directory of `/` and of `log/`, download with and
  without burst reads, upload, are_files_identical (PX4's CRC32), rename, create and remove a
  directory, remove a file; every transfer byte for byte against the file on disk;
- MAVProxy's `ftp` module: `ftp list`, `ftp get` (burst reads), `ftp put`;
- pymavlink, raw FILE_TRANSFER_PROTOCOL: every way out of the root this test can think of (a
  test per form) is refused with NAK FileProtected, counted, and touches nothing outside.
"""

import asyncio
import os
import time
import zlib

import pytest

from conftest import Sitl, sim_bridge_binary, wait_heartbeat

# Opcodes and NAK codes (PX4's mavlink_ftp.h).
LIST, OPEN_RO, READ, CREATE, WRITE, REMOVE, MKDIR, RMDIR = 3, 4, 5, 6, 7, 8, 9, 10
OPEN_WO, TRUNCATE, RENAME, CRC32, TERMINATE = 11, 12, 13, 14, 1
ACK, NAK = 128, 129
ERR_EOF, ERR_PROTECTED, ERR_NOT_FOUND = 6, 9, 10

LOG_NAME = "log/2026-12-24/10_00_00.ulg"


def seed_data_dir(data):
    """A data directory with a log (random bytes, 50 kB: many replies) and a secret beside it."""
    (data / "log" / "2026-12-24").mkdir(parents=True)
    payload = os.urandom(50_000)
    (data / LOG_NAME).write_bytes(payload)
    outside = data.parent / "outside"
    outside.mkdir()
    (outside / "secret").write_bytes(b"secret")
    os.symlink(outside, data / "link_out")
    os.symlink(outside / "secret", data / "secret_link")
    return payload


@pytest.fixture(scope="module")
def ftp_sitl(tmp_path_factory, smh_dialect):
    """One SITL for the module (the traversal forms each ask it once)."""
    base = tmp_path_factory.mktemp("ftp")
    data = base / "data"
    payload = seed_data_dir(data)
    workdir = base / "sitl"
    workdir.mkdir()
    s = Sitl(sim_bridge_binary(), workdir, speed=None, extra=["--data-dir", str(data)])
    conn = s.connect(link="gcs")
    assert wait_heartbeat(conn, 10.0) is not None
    yield s, conn, data, payload
    s.stop()


class RawFtp:
    """FILE_TRANSFER_PROTOCOL requests from pymavlink, one at a time."""

    def __init__(self, conn):
        self.conn = conn
        self.seq = 100

    def ask(self, opcode, data=b"", offset=0, timeout=3.0):
        seq = self.seq
        self.seq += 2
        header = seq.to_bytes(2, "little") + bytes([0, opcode, len(data), 0, 0, 0])
        payload = header + offset.to_bytes(4, "little") + data
        payload = list(payload.ljust(251, b"\0"))
        deadline = time.monotonic() + timeout
        self.conn.mav.file_transfer_protocol_send(0, 1, 1, payload)
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=0.5)
            if m is None:
                continue
            p = bytes(m.payload)
            if int.from_bytes(p[0:2], "little") == seq + 1 and p[5] == opcode:
                return p[3], p[12:12 + p[4]]
        raise AssertionError(f"no FTP reply to opcode {opcode} {data!r}")


# Each form: the opcode and the data. The root's parent holds `outside/secret`; `link_out` and
# `secret_link` in the root are symbolic links to them.
ESCAPES = {
    "parent": (LIST, b".."),
    "parent_of_root": (LIST, b"/.."),
    "parent_after_a_name": (LIST, b"log/../.."),
    "parent_to_a_file": (OPEN_RO, b"../outside/secret"),
    "deep_parent": (OPEN_RO, b"/log/2026-12-24/../../../outside/secret"),
    "backslashes": (OPEN_RO, b"..\\outside\\secret"),
    "not_utf8": (OPEN_RO, b"\xc0\xae\xc0\xae/outside/secret"),
    "through_a_dir_link": (OPEN_RO, b"/link_out/secret"),
    "a_file_link": (OPEN_RO, b"/secret_link"),
    "list_a_dir_link": (LIST, b"/link_out"),
    "crc_of_a_link": (CRC32, b"/secret_link"),
    "create_through_a_link": (CREATE, b"/link_out/new"),
    "create_above": (CREATE, b"../new"),
    "write_a_link": (OPEN_WO, b"/secret_link"),
    "truncate_a_link": (TRUNCATE, b"/secret_link"),
    "remove_through_a_link": (REMOVE, b"/link_out/secret"),
    "remove_above": (REMOVE, b"../outside/secret"),
    "mkdir_above": (MKDIR, b"/../made"),
    "rmdir_above": (RMDIR, b"../outside"),
    "rename_out": (RENAME, LOG_NAME.encode() + b"\0../stolen"),
    "rename_in": (RENAME, b"../outside/secret\0here"),
}


@pytest.mark.parametrize("form", sorted(ESCAPES))
def test_no_path_leaves_the_root(ftp_sitl, form):
    _sitl, conn, data, _payload = ftp_sitl
    opcode, path = ESCAPES[form]
    reply, body = RawFtp(conn).ask(opcode, path)
    assert (reply, body[:1]) == (NAK, bytes([ERR_PROTECTED])), (form, reply, body)
    outside = data.parent / "outside"
    assert sorted(p.name for p in outside.iterdir()) == ["secret"], "something changed outside"
    assert (outside / "secret").read_bytes() == b"secret"
    assert not (data.parent / "stolen").exists() and not (data.parent / "made").exists()


def test_an_absolute_host_path_is_read_inside_the_root(ftp_sitl):
    _sitl, conn, data, _payload = ftp_sitl
    secret = data.parent / "outside" / "secret"
    reply, body = RawFtp(conn).ask(OPEN_RO, str(secret).encode())
    assert (reply, body[:1]) == (NAK, bytes([ERR_NOT_FOUND])), "not the host's file"
    reply, body = RawFtp(conn).ask(OPEN_RO, b"/etc/passwd")
    assert (reply, body[:1]) == (NAK, bytes([ERR_NOT_FOUND]))


def test_listing_shows_links_as_skipped_and_reads_page_by_page(ftp_sitl):
    _sitl, conn, _data, payload = ftp_sitl
    ftp = RawFtp(conn)
    reply, body = ftp.ask(LIST, b"/")
    assert reply == ACK
    entries = [e for e in body.split(b"\0") if e]
    assert entries == [b"S", b"Dlog", b"S"], entries  # link_out, log, secret_link
    reply, body = ftp.ask(LIST, b"/", offset=3)
    assert (reply, body[:1]) == (NAK, bytes([ERR_EOF]))
    reply, body = ftp.ask(OPEN_RO, LOG_NAME.encode())
    assert reply == ACK and int.from_bytes(body[:4], "little") == len(payload)
    got = bytearray()
    while len(got) < len(payload):
        reply, body = ftp.ask(READ, offset=len(got))
        assert reply == ACK, body
        got += body
    assert bytes(got) == payload
    reply, _ = ftp.ask(TERMINATE)
    assert reply == ACK
    reply, body = ftp.ask(CRC32, LOG_NAME.encode())
    # PX4's CRC32 has no final inversion (zlib's has both).
    want = zlib.crc32(payload, 0xFFFFFFFF) ^ 0xFFFFFFFF
    assert reply == ACK and int.from_bytes(body[:4], "little") == want


mavsdk = pytest.importorskip("mavsdk")


async def mavsdk_session(url, work, payload):
    from mavsdk_wait import connect
    from mavsdk.asyncio.plugins.ftp import FilesystemEntry, FtpAsync, FtpError
    sdk, system = await connect(url)
    try:
        ftp = FtpAsync(system)
        root = await ftp.list_directory("/")
        names = {(e.name, e.entry_type) for e in root.entries}
        assert ("log", FilesystemEntry.EntryType.DIRECTORY) in names, names
        logs = await ftp.list_directory("/log/2026-12-24")
        assert [(e.name, e.size_bytes) for e in logs.entries] == [("10_00_00.ulg", len(payload))]

        for burst in (False, True):
            into = work / f"burst{int(burst)}"
            into.mkdir()
            t0 = time.monotonic()
            async for _progress in ftp.download("/" + LOG_NAME, str(into), burst):
                pass
            took = time.monotonic() - t0
            got = (into / "10_00_00.ulg").read_bytes()
            assert got == payload, f"download (burst {burst}) differs"
            print(f"MAVSDK download, burst {burst}: {len(got)} B in {took:.2f} s")

        local = work / "upload.bin"
        local.write_bytes(os.urandom(20_000))
        async for _progress in ftp.upload(str(local), "/"):
            pass
        assert await ftp.are_files_identical(str(local), "/upload.bin")
        local.write_bytes(b"changed")
        assert not await ftp.are_files_identical(str(local), "/upload.bin")

        await ftp.rename("/upload.bin", "/renamed.bin")
        await ftp.create_directory("/made")
        listed = {e.name for e in (await ftp.list_directory("/")).entries}
        assert {"renamed.bin", "made", "log"} <= listed, listed
        await ftp.remove_directory("/made")
        await ftp.remove_file("/renamed.bin")
        with pytest.raises(FtpError):
            await ftp.remove_file("/renamed.bin")
        with pytest.raises(FtpError):
            await ftp.list_directory("/../")
    finally:
        del sdk


def test_mavsdk_ftp_lists_downloads_uploads_byte_exact(sitl_factory, tmp_path):
    data = tmp_path / "data"
    payload = seed_data_dir(data)
    sitl = sitl_factory(extra=["--data-dir", str(data)])
    work = tmp_path / "mavsdk"
    work.mkdir()
    asyncio.run(asyncio.wait_for(mavsdk_session(sitl.api_mavsdk_url, work, payload), 120))
    uploaded = work / "upload.bin"
    assert not (data / "upload.bin").exists() and not (data / "renamed.bin").exists()
    assert uploaded.read_bytes() == b"changed"


def test_mavproxy_ftp_list_get_and_put(sitl_factory, tmp_path):
    from test_sitl_mavproxy import MavProxy
    data = tmp_path / "data"
    payload = seed_data_dir(data)
    sitl = sitl_factory(extra=["--data-dir", str(data)])
    mp = MavProxy(sitl.gcs_url, tmp_path / "mavproxy")
    try:
        mp.expect(r"Detected vehicle 1:1", 20.0)
        mp.send("module load ftp")
        mp.expect(r"Loaded module ftp", 10.0)
        mp.send("ftp list /log/2026-12-24")
        m = mp.expect(r"10_00_00\.ulg\s+(\d+)", 15.0)
        assert int(m.group(1)) == len(payload)
        got = tmp_path / "got.ulg"
        mp.send(f"ftp get /{LOG_NAME} {got}")
        m = mp.expect(r"Wrote (\d+) bytes", 30.0)
        assert int(m.group(1)) == len(payload)
        # MAVProxy prints before it closes the file: its last write may not be there yet.
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and got.stat().st_size < len(payload):
            time.sleep(0.1)
        assert got.read_bytes() == payload
        local = tmp_path / "put.bin"
        local.write_bytes(os.urandom(9_000))
        mp.send(f"ftp put {local} /put.bin")
        mp.expect(r"Sent file of length 9000", 30.0)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not (data / "put.bin").exists():
            time.sleep(0.1)
        time.sleep(0.5)
        assert (data / "put.bin").read_bytes() == local.read_bytes()
    finally:
        mp.close()


def test_a_vehicle_without_files_answers_with_an_empty_read_only_root(sitl_factory):
    """`--no-data-dir` (and a board under HIL, which has no file system): the listing ends at
    once, reads find nothing, writes are refused; nothing times out."""
    hil = os.environ.get("SMH_VEHICLE") == "hil"
    sitl = sitl_factory(extra=[] if hil else ["--no-data-dir"])
    conn = sitl.connect(link="gcs")
    assert wait_heartbeat(conn, 20.0) is not None
    ftp = RawFtp(conn)
    reply, body = ftp.ask(LIST, b"/", timeout=5.0)
    assert (reply, body[:1]) == (NAK, bytes([ERR_EOF])), (reply, body)
    reply, body = ftp.ask(OPEN_RO, b"/log/x.ulg", timeout=5.0)
    assert (reply, body[:1]) == (NAK, bytes([ERR_NOT_FOUND]))
    reply, body = ftp.ask(CREATE, b"/new", timeout=5.0)
    assert reply == NAK and body[0] == 2 and body[1] == 30, "FailErrno EROFS"
    reply, body = ftp.ask(OPEN_RO, b"../x", timeout=5.0)
    assert (reply, body[:1]) == (NAK, bytes([ERR_PROTECTED]))
