//! The FTP request handler: one request in, at most one reply out, plus the burst-read
//! stream the host pulls as its send queue has room ([`FtpServer::next_burst`]).

use super::path::{normalize, FtpPath, PathRefused};
use super::{crc32_update, errno, op, EntryKind, FileStore, FsError, Nak};
use super::{HEADER_LEN, MAX_DATA, PAYLOAD_LEN};

/// What the server counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FtpStats {
    pub requests: u32,
    pub naks: u32,
    /// Paths refused because they could leave the root (`..`, a symbolic link, a backslash,
    /// not UTF-8).
    pub paths_refused: u32,
    /// Repeated requests answered with the reply already sent.
    pub resent: u32,
}

/// The header fields of a request or reply.
#[derive(Clone, Copy, Debug, Default)]
struct Header {
    seq: u16,
    session: u8,
    opcode: u8,
    size: u8,
    req_opcode: u8,
    burst_complete: u8,
    offset: u32,
}

impl Header {
    fn read(p: &[u8; PAYLOAD_LEN]) -> Header {
        Header {
            seq: u16::from_le_bytes([p[0], p[1]]),
            session: p[2],
            opcode: p[3],
            size: p[4],
            req_opcode: p[5],
            burst_complete: p[6],
            offset: u32::from_le_bytes([p[8], p[9], p[10], p[11]]),
        }
    }

    fn write(&self, p: &mut [u8; PAYLOAD_LEN]) {
        p[0..2].copy_from_slice(&self.seq.to_le_bytes());
        p[2] = self.session;
        p[3] = self.opcode;
        p[4] = self.size;
        p[5] = self.req_opcode;
        p[6] = self.burst_complete;
        p[7] = 0;
        p[8..12].copy_from_slice(&self.offset.to_le_bytes());
    }
}

/// A session left alone this long is closed by the next open [us] (a client that timed out
/// never terminates it; ArduPilot expires its sessions after a few seconds too).
pub const SESSION_IDLE_US: u64 = 3_000_000;

/// The open file: one at a time, as PX4; its id is the one the client opened it with (PX4
/// answers 0, ArduPilot and MAVProxy's multi-session client use the client's id, and MAVSDK
/// takes whichever the reply carries).
struct Session {
    id: u8,
    /// Last request on it [us].
    used_us: u64,
    path: FtpPath,
    /// At open (reads past it are EOF, as PX4).
    size: u32,
    writable: bool,
}

/// A burst read in progress.
#[derive(Clone, Copy)]
struct Burst {
    offset: u32,
    seq: u16,
}

/// A failed request: the NAK code and, for [`Nak::FailErrno`], the errno.
type Failure = (Nak, u8);

fn nak(n: Nak) -> Failure {
    (n, 0)
}

/// The MAVLink FTP server's state: the session, a burst in progress, the last exchange.
pub struct FtpServer {
    session: Option<Session>,
    burst: Option<Burst>,
    /// The last request answered and its reply: the same request again (its reply was lost)
    /// gets the same reply, not a second execution (a WRITE at an offset twice is harmless,
    /// a CREATE or RENAME twice is not).
    last: Option<([u8; PAYLOAD_LEN], [u8; PAYLOAD_LEN])>,
    pub stats: FtpStats,
}

impl Default for FtpServer {
    fn default() -> Self {
        Self::new()
    }
}

impl FtpServer {
    pub const fn new() -> Self {
        FtpServer {
            session: None,
            burst: None,
            last: None,
            stats: FtpStats {
                requests: 0,
                naks: 0,
                paths_refused: 0,
                resent: 0,
            },
        }
    }

    /// A burst read is streaming ([`FtpServer::next_burst`] has frames to give).
    pub fn bursting(&self) -> bool {
        self.burst.is_some()
    }

    /// Answers `req`: true when `reply` holds a reply to send now (a burst read that starts
    /// sends nothing here; its data comes from [`FtpServer::next_burst`]).
    pub fn handle(
        &mut self,
        req: &[u8; PAYLOAD_LEN],
        store: &mut dyn FileStore,
        now_us: u64,
        reply: &mut [u8; PAYLOAD_LEN],
    ) -> bool {
        self.stats.requests = self.stats.requests.wrapping_add(1);
        if let Some((last_req, last_reply)) = &self.last {
            if last_req == req {
                *reply = *last_reply;
                self.stats.resent = self.stats.resent.wrapping_add(1);
                return true;
            }
        }
        let h = Header::read(req);
        *reply = [0; PAYLOAD_LEN];
        let (_, data) = reply.split_at_mut(HEADER_LEN);
        let data: &mut [u8; MAX_DATA] = match data.try_into() {
            Ok(d) => d,
            Err(_) => return false,
        };
        let result = if h.size as usize > MAX_DATA {
            Err(nak(Nak::InvalidDataSize))
        } else {
            let req_data = &req[HEADER_LEN..HEADER_LEN + h.size as usize];
            self.work(&h, req_data, store, now_us, data)
        };
        let mut r = Header {
            seq: h.seq.wrapping_add(1),
            session: h.session,
            req_opcode: h.opcode,
            offset: h.offset,
            ..Header::default()
        };
        match result {
            Ok(n) => {
                r.opcode = op::ACK;
                r.size = n as u8;
                if h.opcode == op::BURST_READ_FILE {
                    self.last = None;
                    return false;
                }
            }
            Err((code, e)) => {
                self.stats.naks = self.stats.naks.wrapping_add(1);
                r.opcode = op::NAK;
                *data = [0; MAX_DATA];
                data[0] = code as u8;
                r.size = 1;
                if code == Nak::FailErrno {
                    data[1] = e;
                    r.size = 2;
                }
            }
        }
        r.write(reply);
        self.last = Some((*req, *reply));
        true
    }

    /// The next frame of a burst read into `reply` (false: none, the burst is over).
    pub fn next_burst(&mut self, store: &mut dyn FileStore, reply: &mut [u8; PAYLOAD_LEN]) -> bool {
        let Some(mut b) = self.burst else {
            return false;
        };
        let Some(s) = self.session.as_ref() else {
            self.burst = None;
            return false;
        };
        *reply = [0; PAYLOAD_LEN];
        let mut h = Header {
            seq: b.seq,
            session: s.id,
            opcode: op::ACK,
            req_opcode: op::BURST_READ_FILE,
            offset: b.offset,
            ..Header::default()
        };
        b.seq = b.seq.wrapping_add(1);
        let read = if b.offset >= s.size {
            Err(nak(Nak::Eof))
        } else {
            let mut buf = [0u8; MAX_DATA];
            match store.read(&s.path, b.offset, &mut buf) {
                Ok(0) => Err(nak(Nak::Eof)),
                Ok(n) => {
                    let n = n.min(MAX_DATA);
                    reply[HEADER_LEN..HEADER_LEN + n].copy_from_slice(&buf[..n]);
                    Ok(n)
                }
                Err(e) => Err(fs_failure(e, &mut self.stats)),
            }
        };
        match read {
            Ok(n) => {
                h.size = n as u8;
                b.offset = b.offset.saturating_add(n as u32);
                self.burst = Some(b);
            }
            Err((code, e)) => {
                // The burst ends with a NAK (EOF after the last data, as PX4).
                h.opcode = op::NAK;
                reply[HEADER_LEN] = code as u8;
                h.size = 1;
                if code == Nak::FailErrno {
                    reply[HEADER_LEN + 1] = e;
                    h.size = 2;
                }
                self.burst = None;
            }
        }
        h.write(reply);
        true
    }

    fn path(&mut self, raw: &[u8]) -> Result<FtpPath, Failure> {
        normalize(raw).map_err(|_: PathRefused| {
            self.stats.paths_refused = self.stats.paths_refused.wrapping_add(1);
            nak(Nak::FileProtected)
        })
    }

    /// The open session for a read or write of request `h` at `now_us`.
    fn session(&mut self, h: &Header, now_us: u64) -> Result<&Session, Failure> {
        match &mut self.session {
            Some(s) if h.session == s.id => {
                s.used_us = now_us;
                Ok(s)
            }
            _ => Err(nak(Nak::InvalidSession)),
        }
    }

    /// Does request `h` (data `req`), writing the reply's data into `out`: its length.
    fn work(
        &mut self,
        h: &Header,
        req: &[u8],
        store: &mut dyn FileStore,
        now_us: u64,
        out: &mut [u8; MAX_DATA],
    ) -> Result<usize, Failure> {
        match h.opcode {
            op::NONE => Ok(0),
            op::TERMINATE_SESSION => {
                self.session(h, now_us)?;
                self.session = None;
                self.burst = None;
                Ok(0)
            }
            op::RESET_SESSIONS => {
                self.session = None;
                self.burst = None;
                Ok(0)
            }
            op::LIST_DIRECTORY => {
                let dir = self.path(req)?;
                let n =
                    list(store, &dir, h.offset, out).map_err(|e| fs_failure(e, &mut self.stats))?;
                // Nothing (more) to list: EOF, which every client takes as the end.
                if n == 0 {
                    Err(nak(Nak::Eof))
                } else {
                    Ok(n)
                }
            }
            op::OPEN_FILE_RO | op::OPEN_FILE_WO | op::CREATE_FILE => {
                let path = self.path(req)?;
                // One session, as PX4: another client (MAVProxy runs a parameter fetch beside
                // a download) waits and retries. The same session id again, or a session left
                // idle, is a client that lost track of its own: that one is replaced.
                if let Some(s) = &self.session {
                    let idle = now_us.saturating_sub(s.used_us) >= SESSION_IDLE_US;
                    if s.id != h.session && !idle {
                        return Err(nak(Nak::NoSessionsAvailable));
                    }
                }
                let writable = h.opcode != op::OPEN_FILE_RO;
                if writable {
                    // CREATE_FILE empties an existing file (PX4 opens it O_TRUNC).
                    store
                        .create(&path, h.opcode == op::CREATE_FILE)
                        .map_err(|e| fs_failure(e, &mut self.stats))?;
                }
                let size = store
                    .file_size(&path)
                    .map_err(|e| fs_failure(e, &mut self.stats))?;
                self.burst = None;
                self.session = Some(Session {
                    id: h.session,
                    used_us: now_us,
                    path,
                    size,
                    writable,
                });
                out[..4].copy_from_slice(&size.to_le_bytes());
                Ok(4)
            }
            op::READ_FILE => {
                let s = self.session(h, now_us)?;
                if h.offset >= s.size {
                    return Err(nak(Nak::Eof));
                }
                match store.read(&s.path, h.offset, out) {
                    Ok(0) => Err(nak(Nak::Eof)),
                    Ok(n) => Ok(n.min(MAX_DATA)),
                    Err(e) => Err(fs_failure(e, &mut self.stats)),
                }
            }
            op::BURST_READ_FILE => {
                self.session(h, now_us)?;
                self.burst = Some(Burst {
                    offset: h.offset,
                    seq: h.seq.wrapping_add(1),
                });
                Ok(0)
            }
            op::WRITE_FILE => {
                let s = self.session(h, now_us)?;
                if !s.writable {
                    return Err((Nak::FailErrno, errno::EINVAL));
                }
                store
                    .write(&s.path, h.offset, req)
                    .map_err(|e| fs_failure(e, &mut self.stats))?;
                out[..4].copy_from_slice(&(req.len() as u32).to_le_bytes());
                Ok(4)
            }
            op::REMOVE_FILE => {
                let p = self.path(req)?;
                store
                    .remove_file(&p)
                    .map_err(|e| fs_failure(e, &mut self.stats))?;
                Ok(0)
            }
            op::CREATE_DIRECTORY => {
                let p = self.path(req)?;
                store
                    .create_dir(&p)
                    .map_err(|e| fs_failure(e, &mut self.stats))?;
                Ok(0)
            }
            op::REMOVE_DIRECTORY => {
                let p = self.path(req)?;
                store
                    .remove_dir(&p)
                    .map_err(|e| fs_failure(e, &mut self.stats))?;
                Ok(0)
            }
            op::TRUNCATE_FILE => {
                let p = self.path(req)?;
                store
                    .truncate(&p, h.offset)
                    .map_err(|e| fs_failure(e, &mut self.stats))?;
                Ok(0)
            }
            op::RENAME => {
                // "old\0new": both paths in the data.
                let split = req.iter().position(|&b| b == 0);
                let (from, to) = match split {
                    Some(i) if i + 1 < req.len() => (&req[..i], &req[i + 1..]),
                    _ => return Err((Nak::FailErrno, errno::EINVAL)),
                };
                let from = self.path(from)?;
                let to = self.path(to)?;
                if from.is_root() || to.is_root() {
                    return Err((Nak::FailErrno, errno::EINVAL));
                }
                store
                    .rename(&from, &to)
                    .map_err(|e| fs_failure(e, &mut self.stats))?;
                Ok(0)
            }
            op::CALC_FILE_CRC32 => {
                let p = self.path(req)?;
                let size = store
                    .file_size(&p)
                    .map_err(|e| fs_failure(e, &mut self.stats))?;
                let mut crc = 0u32;
                let mut at = 0u32;
                while at < size {
                    let n = store
                        .read(&p, at, out)
                        .map_err(|e| fs_failure(e, &mut self.stats))?;
                    if n == 0 {
                        break;
                    }
                    crc = crc32_update(crc, &out[..n.min(MAX_DATA)]);
                    at = at.saturating_add(n as u32);
                }
                *out = [0; MAX_DATA];
                out[..4].copy_from_slice(&crc.to_le_bytes());
                Ok(4)
            }
            _ => Err(nak(Nak::UnknownCommand)),
        }
    }
}

/// A store's failure as PX4 reports it (EEXIST and ENOENT have codes of their own).
fn fs_failure(e: FsError, stats: &mut FtpStats) -> Failure {
    match e {
        FsError::NotFound => nak(Nak::FileNotFound),
        FsError::Exists => nak(Nak::FileExists),
        FsError::Protected => {
            stats.paths_refused = stats.paths_refused.wrapping_add(1);
            nak(Nak::FileProtected)
        }
        FsError::Errno(e) => (Nak::FailErrno, e),
    }
}

/// LIST_DIRECTORY's data: entries from the `first`-th, each `F<name>\t<size>\0`,
/// `D<name>\0` or `S\0`, as many as fit. Its length.
fn list(
    store: &mut dyn FileStore,
    dir: &FtpPath,
    first: u32,
    out: &mut [u8; MAX_DATA],
) -> Result<usize, FsError> {
    let mut len = 0usize;
    store.list(dir, first, &mut |name, kind| {
        let mut entry = [0u8; MAX_DATA];
        let n = match entry_text(name, kind, &mut entry) {
            Some(n) => n,
            // A name too long for any reply: skipped, its index kept.
            None => entry_text("", EntryKind::Skip, &mut entry).unwrap_or(0),
        };
        // The entry and its NUL.
        if len + n + 1 > MAX_DATA {
            return false;
        }
        out[len..len + n].copy_from_slice(&entry[..n]);
        out[len + n] = 0;
        len += n + 1;
        true
    })?;
    Ok(len)
}

/// One entry's text (without its NUL) into `buf`: its length, or None if it does not fit.
fn entry_text(name: &str, kind: EntryKind, buf: &mut [u8; MAX_DATA]) -> Option<usize> {
    let mut w = Writer { buf, len: 0 };
    match kind {
        EntryKind::File { size } => {
            w.put(b"F")?;
            w.put(name.as_bytes())?;
            w.put(b"\t")?;
            let mut digits = [0u8; 10];
            w.put(decimal(size, &mut digits))?;
        }
        EntryKind::Dir => {
            w.put(b"D")?;
            w.put(name.as_bytes())?;
        }
        EntryKind::Skip => w.put(b"S")?,
    }
    // Room for the NUL after it.
    (w.len < MAX_DATA).then_some(w.len)
}

struct Writer<'a> {
    buf: &'a mut [u8; MAX_DATA],
    len: usize,
}

impl Writer<'_> {
    fn put(&mut self, b: &[u8]) -> Option<()> {
        let end = self.len.checked_add(b.len()).filter(|&e| e <= MAX_DATA)?;
        self.buf[self.len..end].copy_from_slice(b);
        self.len = end;
        Some(())
    }
}

/// `v` in decimal, in the end of `buf`.
fn decimal(mut v: u32, buf: &mut [u8; 10]) -> &[u8] {
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (v % 10) as u8;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    &buf[i..]
}
