//! `ftp`: MAVLink FTP requests (every opcode and some that are none, sessions right and wrong,
//! sizes up to past the limit, repeated requests, bursts pulled between requests) with paths
//! built from the pieces that break path handling (`..`, `.`, empty components, backslashes,
//! NULs, non-UTF-8 bytes, long names), against a model store.
//!
//! Checked: the store only ever sees paths the core promises (relative, no empty, `.` or `..`
//! component, no backslash or control character); every reply answers its request (seq + 1,
//! req_opcode), carries at most 239 data bytes and a known NAK code; a listing is well-formed
//! NUL-terminated entries; a download through READ or a burst gives the model's bytes.

use crate::input::Input;
use smh_firmware::ftp::{
    op, EntryKind, FileStore, FsError, FtpPath, FtpServer, HEADER_LEN, MAX_DATA, PAYLOAD_LEN,
};
use std::collections::BTreeMap;

const MAX_OPS: usize = 64;

/// A small tree: files by path, directories as a set of paths.
#[derive(Default)]
struct Model {
    files: BTreeMap<String, Vec<u8>>,
    dirs: Vec<String>,
}

/// The core's promise about every path a store is given.
fn check(p: &FtpPath) -> String {
    let s = p.as_str();
    assert!(!s.starts_with('/') && !s.ends_with('/'), "{s:?}");
    for c in s.split('/').filter(|_| !s.is_empty()) {
        assert!(
            !c.is_empty() && c != "." && c != "..",
            "component {c:?} in {s:?}"
        );
    }
    assert!(!s.chars().any(|c| c == '\\' || c.is_control()), "{s:?}");
    s.to_string()
}

impl Model {
    fn is_dir(&self, p: &str) -> bool {
        p.is_empty() || self.dirs.iter().any(|d| d == p)
    }
    fn parent_ok(&self, p: &str) -> bool {
        self.is_dir(p.rsplit_once('/').map_or("", |(d, _)| d))
    }
}

impl FileStore for Model {
    fn list(
        &mut self,
        dir: &FtpPath,
        first: u32,
        emit: &mut dyn FnMut(&str, EntryKind) -> bool,
    ) -> Result<(), FsError> {
        let d = check(dir);
        if !self.is_dir(&d) {
            return Err(FsError::NotFound);
        }
        let prefix = if d.is_empty() {
            d.clone()
        } else {
            format!("{d}/")
        };
        let child = |p: &String| {
            p.strip_prefix(&prefix)
                .filter(|rest| !rest.is_empty() && !rest.contains('/'))
                .map(str::to_string)
        };
        let mut entries: Vec<(String, EntryKind)> = self
            .dirs
            .iter()
            .filter_map(|p| child(p).map(|n| (n, EntryKind::Dir)))
            .chain(self.files.iter().filter_map(|(p, c)| {
                child(p).map(|n| {
                    (
                        n,
                        EntryKind::File {
                            size: c.len() as u32,
                        },
                    )
                })
            }))
            .collect();
        entries.sort_by(|a, b| a.0.cmp(&b.0));
        for (n, k) in entries.iter().skip(first as usize) {
            if !emit(n, *k) {
                break;
            }
        }
        Ok(())
    }
    fn file_size(&mut self, p: &FtpPath) -> Result<u32, FsError> {
        let p = check(p);
        self.files
            .get(&p)
            .map(|c| c.len() as u32)
            .ok_or(FsError::NotFound)
    }
    fn read(&mut self, p: &FtpPath, offset: u32, buf: &mut [u8]) -> Result<usize, FsError> {
        let c = self.files.get(&check(p)).ok_or(FsError::NotFound)?;
        let rest = c.get(offset as usize..).unwrap_or(&[]);
        let n = rest.len().min(buf.len());
        buf[..n].copy_from_slice(&rest[..n]);
        Ok(n)
    }
    fn create(&mut self, p: &FtpPath, truncate: bool) -> Result<(), FsError> {
        let p = check(p);
        if p.is_empty() || self.is_dir(&p) || !self.parent_ok(&p) {
            return Err(FsError::Errno(21));
        }
        let f = self.files.entry(p).or_default();
        if truncate {
            f.clear();
        }
        Ok(())
    }
    fn write(&mut self, p: &FtpPath, offset: u32, data: &[u8]) -> Result<(), FsError> {
        let f = self.files.get_mut(&check(p)).ok_or(FsError::NotFound)?;
        // A model, not a disk: offsets far out are refused rather than allocated.
        let end = offset as usize + data.len();
        if end > 1 << 16 {
            return Err(FsError::Errno(28));
        }
        if f.len() < end {
            f.resize(end, 0);
        }
        f[offset as usize..end].copy_from_slice(data);
        Ok(())
    }
    fn truncate(&mut self, p: &FtpPath, len: u32) -> Result<(), FsError> {
        let f = self.files.get_mut(&check(p)).ok_or(FsError::NotFound)?;
        f.resize((len as usize).min(1 << 16), 0);
        Ok(())
    }
    fn remove_file(&mut self, p: &FtpPath) -> Result<(), FsError> {
        self.files
            .remove(&check(p))
            .map(|_| ())
            .ok_or(FsError::NotFound)
    }
    fn create_dir(&mut self, p: &FtpPath) -> Result<(), FsError> {
        let p = check(p);
        if self.is_dir(&p) || self.files.contains_key(&p) {
            return Err(FsError::Exists);
        }
        if !self.parent_ok(&p) || self.dirs.len() >= 16 {
            return Err(FsError::NotFound);
        }
        self.dirs.push(p);
        Ok(())
    }
    fn remove_dir(&mut self, p: &FtpPath) -> Result<(), FsError> {
        let p = check(p);
        let before = self.dirs.len();
        self.dirs.retain(|d| *d != p);
        if before == self.dirs.len() {
            return Err(FsError::NotFound);
        }
        Ok(())
    }
    fn rename(&mut self, from: &FtpPath, to: &FtpPath) -> Result<(), FsError> {
        let (from, to) = (check(from), check(to));
        let c = self.files.remove(&from).ok_or(FsError::NotFound)?;
        self.files.insert(to, c);
        Ok(())
    }
}

const PIECES: &[&[u8]] = &[
    b"log",
    b"a",
    b"b.bin",
    b"..",
    b".",
    b"",
    b"/",
    b"//",
    b"\\",
    b"\0",
    b"\xff",
    b"\xc0\xae",
    b"\n",
    b"...",
    b"2026-12-24",
    b"x y",
];

fn path(inp: &mut Input, out: &mut Vec<u8>) {
    if inp.bool() {
        out.push(b'/');
    }
    for i in 0..inp.below(6) {
        if i > 0 {
            out.push(b'/');
        }
        if inp.below(8) == 0 {
            let n = inp.below(12);
            out.extend_from_slice(inp.bytes(n));
        } else {
            out.extend_from_slice(inp.pick(PIECES));
        }
    }
}

const OPCODES: &[u8] = &[
    0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 128, 129, 255,
];

/// Checks a reply to `req` (burst frames: `req_opcode` BURST_READ_FILE).
fn check_reply(reply: &[u8; PAYLOAD_LEN], req_seq: Option<u16>, req_opcode: u8) {
    let size = reply[4] as usize;
    assert!(size <= MAX_DATA, "reply data {size}");
    if let Some(seq) = req_seq {
        assert_eq!(
            u16::from_le_bytes([reply[0], reply[1]]),
            seq.wrapping_add(1)
        );
    }
    assert_eq!(reply[5], req_opcode);
    match reply[3] {
        op::ACK => {
            if req_opcode == op::LIST_DIRECTORY {
                let data = &reply[HEADER_LEN..HEADER_LEN + size];
                assert_eq!(data.last(), Some(&0), "listing not NUL-terminated");
                for e in data[..size - 1].split(|&b| b == 0) {
                    assert!(matches!(e.first(), Some(b'F' | b'D' | b'S')), "entry {e:?}");
                }
            }
        }
        op::NAK => assert!((1..=10).contains(&reply[HEADER_LEN]), "NAK {}", reply[12]),
        other => panic!("reply opcode {other}"),
    }
}

pub fn ftp(data: &[u8]) {
    let mut inp = Input::new(data);
    let mut model = Model::default();
    model.dirs.push("log".into());
    model
        .files
        .insert("log/a".into(), (0..700u32).map(|i| i as u8).collect());
    let mut server = FtpServer::new();
    let mut now_us = 0u64;
    let mut last_req = [0u8; PAYLOAD_LEN];
    let mut reply = [0u8; PAYLOAD_LEN];
    for _ in 0..MAX_OPS {
        if inp.is_empty() {
            break;
        }
        now_us += u64::from(inp.u16()) * 100;
        match inp.below(8) {
            // A request again, byte for byte: the same reply.
            0 => {
                let mut first = [0u8; PAYLOAD_LEN];
                if server.handle(&last_req, &mut model, now_us, &mut first) {
                    let mut again = [0u8; PAYLOAD_LEN];
                    assert!(server.handle(&last_req, &mut model, now_us, &mut again));
                    assert_eq!(first, again, "a repeated request got another reply");
                }
            }
            // Pull burst frames.
            1 => {
                for _ in 0..inp.below(40) {
                    if !server.next_burst(&mut model, &mut reply) {
                        break;
                    }
                    check_reply(&reply, None, op::BURST_READ_FILE);
                }
            }
            _ => {
                let mut req = [0u8; PAYLOAD_LEN];
                let seq = inp.u16();
                let opcode = inp.pick(OPCODES);
                req[0..2].copy_from_slice(&seq.to_le_bytes());
                req[2] = if inp.below(4) == 0 { inp.u8() } else { 0 };
                req[3] = opcode;
                req[8..12].copy_from_slice(&(inp.u32() % 2000).to_le_bytes());
                let mut d = Vec::new();
                match inp.below(4) {
                    0 => {
                        let n = inp.below(MAX_DATA + 1);
                        d.extend_from_slice(inp.bytes(n));
                    }
                    1 if opcode == op::RENAME => {
                        path(&mut inp, &mut d);
                        d.push(0);
                        path(&mut inp, &mut d);
                    }
                    _ => path(&mut inp, &mut d),
                }
                d.truncate(MAX_DATA);
                req[HEADER_LEN..HEADER_LEN + d.len()].copy_from_slice(&d);
                req[4] = if inp.below(16) == 0 {
                    inp.u8()
                } else {
                    d.len() as u8
                };
                if server.handle(&req, &mut model, now_us, &mut reply) {
                    check_reply(&reply, Some(seq), opcode);
                } else {
                    assert_eq!(
                        opcode,
                        op::BURST_READ_FILE,
                        "only a burst start goes unanswered"
                    );
                }
                last_req = req;
            }
        }
    }
    fresh_download_is_exact(&mut server, &mut model, now_us);
}

/// Whatever happened before, a new client's download of the model's file is exact (the old
/// session, if any, is left idle long enough to be replaced).
fn fresh_download_is_exact(server: &mut FtpServer, model: &mut Model, now_us: u64) {
    let mut reply = [0u8; PAYLOAD_LEN];
    let mut req = [0u8; PAYLOAD_LEN];
    req[0] = 1;
    req[2] = 200;
    req[3] = op::OPEN_FILE_RO;
    req[4] = 5;
    req[HEADER_LEN..HEADER_LEN + 5].copy_from_slice(b"log/a");
    let want = model.files.get("log/a").cloned();
    let opened = server.handle(&req, model, now_us + 10_000_000, &mut reply);
    assert!(opened);
    if let Some(want) = want {
        assert_eq!(reply[3], op::ACK, "a session left idle is replaced");
        req[3] = op::BURST_READ_FILE;
        req[0] = 3;
        req[4] = 0;
        assert!(!server.handle(&req, model, now_us + 10_000_000, &mut reply));
        let mut got = Vec::new();
        while server.next_burst(model, &mut reply) {
            if reply[3] == op::NAK {
                break;
            }
            got.extend_from_slice(&reply[HEADER_LEN..HEADER_LEN + reply[4] as usize]);
        }
        assert_eq!(got, want, "a burst of the model's file differs");
    }
}
