//! The SITL vehicle's files for MAVLink FTP: the data directory (`--data-dir`) as the root,
//! so the logs (`log/`), the parameter and plan records appear where a PX4 user looks.
//!
//! The core has already refused any `..` ([`smh_firmware::ftp::normalize`]); this side
//! refuses symbolic links on the way down (one could point anywhere on the host) and lists
//! them as skipped entries.

use smh_firmware::ftp::{errno, EntryKind, FileStore, FsError, FtpPath};
use std::fs::{self, File, OpenOptions};
use std::io::{ErrorKind, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

pub struct DirFiles {
    root: PathBuf,
    /// The file the last read or write used, kept open: a download reads one file in
    /// hundreds of 239-byte chunks. Dropped by anything that changes the tree.
    last: Option<OpenFile>,
}

struct OpenFile {
    path: PathBuf,
    write: bool,
    file: File,
}

impl DirFiles {
    pub fn new(root: &Path) -> Self {
        DirFiles {
            root: root.to_path_buf(),
            last: None,
        }
    }

    /// `p` opened for reading or writing, the one kept open if it is the same file: the same
    /// path and still the same inode (the records are replaced by a rename when saved).
    fn opened(&mut self, p: &FtpPath, write: bool) -> Result<&mut File, FsError> {
        let path = self.resolve(p)?;
        let same = matches!(&self.last, Some(o) if o.path == path && o.write == write
            && same_file(&o.file, &path));
        if !same {
            self.last = None;
            let file = self.open(p, write)?;
            self.last = Some(OpenFile { path, write, file });
        }
        match self.last.as_mut() {
            Some(o) => Ok(&mut o.file),
            None => Err(FsError::NotFound),
        }
    }

    /// `p` on the host, checked: no component from the root down is a symbolic link (the
    /// last one may not exist yet, for a create).
    fn resolve(&self, p: &FtpPath) -> Result<PathBuf, FsError> {
        let mut at = self.root.clone();
        for name in p.components() {
            at.push(name);
            match fs::symlink_metadata(&at) {
                Ok(m) if m.file_type().is_symlink() => return Err(FsError::Protected),
                Ok(_) => {}
                Err(e) if e.kind() == ErrorKind::NotFound => {}
                Err(e) => return Err(io_error(&e)),
            }
        }
        Ok(at)
    }

    fn open(&self, p: &FtpPath, write: bool) -> Result<File, FsError> {
        let path = self.resolve(p)?;
        let f = OpenOptions::new()
            .read(!write)
            .write(write)
            .open(&path)
            .map_err(|e| io_error(&e))?;
        if f.metadata().map_err(|e| io_error(&e))?.is_dir() {
            return Err(FsError::Errno(errno::EISDIR));
        }
        Ok(f)
    }
}

#[cfg(unix)]
fn same_file(f: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (f.metadata(), fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_: &File, _: &Path) -> bool {
    false
}

fn io_error(e: &std::io::Error) -> FsError {
    match e.kind() {
        ErrorKind::NotFound => FsError::NotFound,
        ErrorKind::AlreadyExists => FsError::Exists,
        _ => FsError::Errno(
            e.raw_os_error()
                .and_then(|n| u8::try_from(n).ok())
                .unwrap_or(errno::EIO),
        ),
    }
}

impl FileStore for DirFiles {
    fn list(
        &mut self,
        dir: &FtpPath,
        first: u32,
        emit: &mut dyn FnMut(&str, EntryKind) -> bool,
    ) -> Result<(), FsError> {
        let path = self.resolve(dir)?;
        let mut entries: Vec<(String, EntryKind)> = fs::read_dir(&path)
            .map_err(|e| io_error(&e))?
            .flatten()
            .map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let kind = match e.metadata() {
                    Ok(m) if m.file_type().is_symlink() => EntryKind::Skip,
                    Ok(m) if m.is_dir() => EntryKind::Dir,
                    Ok(m) if m.is_file() => EntryKind::File {
                        size: u32::try_from(m.len()).unwrap_or(u32::MAX),
                    },
                    _ => EntryKind::Skip,
                };
                (name, kind)
            })
            .collect();
        // A stable order for the offsets of the next requests.
        entries.sort_by(|a, b| a.0.cmp(&b.0));
        for (name, kind) in entries.iter().skip(first as usize) {
            if !emit(name, *kind) {
                break;
            }
        }
        Ok(())
    }

    fn file_size(&mut self, p: &FtpPath) -> Result<u32, FsError> {
        let m = fs::metadata(self.resolve(p)?).map_err(|e| io_error(&e))?;
        if m.is_dir() {
            return Err(FsError::Errno(errno::EISDIR));
        }
        u32::try_from(m.len()).map_err(|_| FsError::Errno(errno::EINVAL))
    }

    fn read(&mut self, p: &FtpPath, offset: u32, buf: &mut [u8]) -> Result<usize, FsError> {
        let f = self.opened(p, false)?;
        f.seek(SeekFrom::Start(offset as u64))
            .map_err(|e| io_error(&e))?;
        let mut n = 0;
        while n < buf.len() {
            match f.read(&mut buf[n..]) {
                Ok(0) => break,
                Ok(k) => n += k,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(io_error(&e)),
            }
        }
        Ok(n)
    }

    fn create(&mut self, p: &FtpPath, truncate: bool) -> Result<(), FsError> {
        self.last = None;
        let path = self.resolve(p)?;
        if path.is_dir() {
            return Err(FsError::Errno(errno::EISDIR));
        }
        OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(truncate)
            .open(&path)
            .map(|_| ())
            .map_err(|e| io_error(&e))
    }

    fn write(&mut self, p: &FtpPath, offset: u32, data: &[u8]) -> Result<(), FsError> {
        let f = self.opened(p, true)?;
        f.seek(SeekFrom::Start(offset as u64))
            .map_err(|e| io_error(&e))?;
        f.write_all(data).map_err(|e| io_error(&e))
    }

    fn truncate(&mut self, p: &FtpPath, len: u32) -> Result<(), FsError> {
        self.opened(p, true)?
            .set_len(len as u64)
            .map_err(|e| io_error(&e))
    }

    fn remove_file(&mut self, p: &FtpPath) -> Result<(), FsError> {
        self.last = None;
        let path = self.resolve(p)?;
        if path.is_dir() {
            return Err(FsError::Errno(errno::EISDIR));
        }
        fs::remove_file(path).map_err(|e| io_error(&e))
    }

    fn create_dir(&mut self, p: &FtpPath) -> Result<(), FsError> {
        self.last = None;
        fs::create_dir(self.resolve(p)?).map_err(|e| io_error(&e))
    }

    fn remove_dir(&mut self, p: &FtpPath) -> Result<(), FsError> {
        self.last = None;
        if p.is_root() {
            return Err(FsError::Protected);
        }
        let path = self.resolve(p)?;
        if !path.is_dir() {
            return Err(if path.exists() {
                FsError::Errno(errno::ENOTDIR)
            } else {
                FsError::NotFound
            });
        }
        fs::remove_dir(path).map_err(|e| io_error(&e))
    }

    fn rename(&mut self, from: &FtpPath, to: &FtpPath) -> Result<(), FsError> {
        self.last = None;
        fs::rename(self.resolve(from)?, self.resolve(to)?).map_err(|e| io_error(&e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use smh_firmware::ftp::{crc32_update, op, FtpServer, Nak, HEADER_LEN, PAYLOAD_LEN};

    /// An FTP server over a fresh directory.
    struct Rig {
        dir: PathBuf,
        files: DirFiles,
        server: FtpServer,
        seq: u16,
    }

    /// A reply's opcode, size, offset and data.
    #[derive(Debug)]
    struct Reply {
        seq: u16,
        opcode: u8,
        req_opcode: u8,
        offset: u32,
        data: Vec<u8>,
    }

    impl Reply {
        fn parse(p: &[u8; PAYLOAD_LEN]) -> Reply {
            let size = p[4] as usize;
            Reply {
                seq: u16::from_le_bytes([p[0], p[1]]),
                opcode: p[3],
                req_opcode: p[5],
                offset: u32::from_le_bytes([p[8], p[9], p[10], p[11]]),
                data: p[HEADER_LEN..HEADER_LEN + size].to_vec(),
            }
        }
        fn nak(&self) -> Option<u8> {
            (self.opcode == op::NAK).then(|| self.data[0])
        }
        fn u32(&self) -> u32 {
            u32::from_le_bytes(self.data[..4].try_into().unwrap())
        }
    }

    fn request(seq: u16, opcode: u8, offset: u32, data: &[u8]) -> [u8; PAYLOAD_LEN] {
        let mut p = [0u8; PAYLOAD_LEN];
        p[0..2].copy_from_slice(&seq.to_le_bytes());
        p[3] = opcode;
        p[4] = data.len() as u8;
        p[8..12].copy_from_slice(&offset.to_le_bytes());
        p[HEADER_LEN..HEADER_LEN + data.len()].copy_from_slice(data);
        p
    }

    impl Rig {
        fn new(name: &str) -> Rig {
            let dir = std::env::temp_dir().join(format!("smh-ftp-{name}-{}", std::process::id()));
            let _ = fs::remove_dir_all(&dir);
            fs::create_dir_all(dir.join("log/2026-12-24")).unwrap();
            fs::write(dir.join("params.bin"), b"params").unwrap();
            Rig {
                files: DirFiles::new(&dir),
                dir,
                server: FtpServer::new(),
                seq: 0,
            }
        }

        fn ask(&mut self, opcode: u8, offset: u32, data: &[u8]) -> Reply {
            let req = request(self.seq, opcode, offset, data);
            self.seq = self.seq.wrapping_add(2);
            let mut reply = [0u8; PAYLOAD_LEN];
            assert!(self.server.handle(&req, &mut self.files, 0, &mut reply));
            let r = Reply::parse(&reply);
            assert_eq!(
                r.seq,
                self.seq.wrapping_sub(1),
                "the reply's seq is the request's + 1"
            );
            assert_eq!(r.req_opcode, opcode);
            r
        }

        /// The whole listing of `dir`, as a client pages through it.
        fn list(&mut self, dir: &str) -> Result<Vec<String>, u8> {
            let mut all = Vec::new();
            loop {
                let r = self.ask(op::LIST_DIRECTORY, all.len() as u32, dir.as_bytes());
                match r.nak() {
                    Some(code) if code == Nak::Eof as u8 => return Ok(all),
                    Some(code) => return Err(code),
                    None => {}
                }
                for e in r.data.split(|&b| b == 0).filter(|e| !e.is_empty()) {
                    all.push(String::from_utf8(e.to_vec()).unwrap());
                }
            }
        }

        fn download(&mut self, path: &str, burst: bool) -> Result<Vec<u8>, u8> {
            let open = self.ask(op::OPEN_FILE_RO, 0, path.as_bytes());
            if let Some(code) = open.nak() {
                return Err(code);
            }
            let size = open.u32() as usize;
            let mut data = Vec::new();
            if burst {
                let req = request(self.seq, op::BURST_READ_FILE, 0, &[]);
                let mut reply = [0u8; PAYLOAD_LEN];
                assert!(!self.server.handle(&req, &mut self.files, 0, &mut reply));
                while self.server.next_burst(&mut self.files, &mut reply) {
                    let r = Reply::parse(&reply);
                    if r.nak().is_some() {
                        assert_eq!(r.nak(), Some(Nak::Eof as u8));
                        break;
                    }
                    assert_eq!(r.offset as usize, data.len());
                    data.extend_from_slice(&r.data);
                }
            } else {
                while data.len() < size {
                    let r = self.ask(op::READ_FILE, data.len() as u32, &[]);
                    assert_eq!(r.nak(), None);
                    data.extend_from_slice(&r.data);
                }
                assert_eq!(
                    self.ask(op::READ_FILE, data.len() as u32, &[]).nak(),
                    Some(Nak::Eof as u8)
                );
            }
            assert_eq!(self.ask(op::TERMINATE_SESSION, 0, &[]).nak(), None);
            Ok(data)
        }
    }

    impl Drop for Rig {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.dir);
        }
    }

    #[test]
    fn listings_page_through_the_data_directory() {
        let mut rig = Rig::new("list");
        for i in 0..30 {
            fs::write(
                rig.dir.join(format!("log/2026-12-24/{i:02}_00_00.ulg")),
                vec![7u8; i],
            )
            .unwrap();
        }
        assert_eq!(rig.list("/").unwrap(), ["Dlog", "Fparams.bin\t6"]);
        let logs = rig.list("/log/2026-12-24").unwrap();
        assert_eq!(logs.len(), 30, "more than one reply's worth");
        assert_eq!(logs[0], "F00_00_00.ulg\t0");
        assert_eq!(logs[29], "F29_00_00.ulg\t29");
        assert_eq!(rig.list("/nothing"), Err(Nak::FileNotFound as u8));
    }

    #[test]
    fn downloads_uploads_and_crc_round_trip() {
        let mut rig = Rig::new("rw");
        let content: Vec<u8> = (0..5000u32).map(|i| (i * 7 + i / 251) as u8).collect();
        // Upload: create, write in chunks, terminate.
        assert_eq!(rig.ask(op::CREATE_FILE, 0, b"/up.bin").nak(), None);
        for (k, chunk) in content.chunks(239).enumerate() {
            let r = rig.ask(op::WRITE_FILE, (k * 239) as u32, chunk);
            assert_eq!(r.nak(), None);
            assert_eq!(r.u32() as usize, chunk.len());
        }
        assert_eq!(rig.ask(op::TERMINATE_SESSION, 0, &[]).nak(), None);
        assert_eq!(fs::read(rig.dir.join("up.bin")).unwrap(), content);
        assert_eq!(rig.download("up.bin", false).unwrap(), content);
        assert_eq!(rig.download("/up.bin", true).unwrap(), content);
        let crc = rig.ask(op::CALC_FILE_CRC32, 0, b"/up.bin");
        assert_eq!(crc.u32(), crc32_update(0, &content));
        // CREATE_FILE on an existing file empties it, as PX4's O_TRUNC.
        assert_eq!(rig.ask(op::CREATE_FILE, 0, b"/up.bin").u32(), 0);
        assert_eq!(fs::metadata(rig.dir.join("up.bin")).unwrap().len(), 0);
        // Rename, truncate, directories, remove.
        fs::write(rig.dir.join("a.txt"), b"0123456789").unwrap();
        assert_eq!(rig.ask(op::RENAME, 0, b"/a.txt\0/b.txt").nak(), None);
        assert_eq!(rig.ask(op::TRUNCATE_FILE, 4, b"/b.txt").nak(), None);
        assert_eq!(fs::read(rig.dir.join("b.txt")).unwrap(), b"0123");
        assert_eq!(rig.ask(op::CREATE_DIRECTORY, 0, b"/d").nak(), None);
        assert_eq!(
            rig.ask(op::CREATE_DIRECTORY, 0, b"/d").nak(),
            Some(Nak::FileExists as u8)
        );
        assert_eq!(rig.ask(op::REMOVE_DIRECTORY, 0, b"/d").nak(), None);
        assert_eq!(rig.ask(op::REMOVE_FILE, 0, b"/b.txt").nak(), None);
        assert_eq!(
            rig.ask(op::REMOVE_FILE, 0, b"/b.txt").nak(),
            Some(Nak::FileNotFound as u8)
        );
    }

    #[test]
    fn a_file_replaced_on_disk_is_read_anew() {
        // The file kept open between chunks must not outlive a replacement: the records are
        // saved by writing a new file and renaming it over the old one.
        let mut rig = Rig::new("replaced");
        fs::write(rig.dir.join("rec.bin"), b"old contents").unwrap();
        assert_eq!(rig.download("rec.bin", false).unwrap(), b"old contents");
        fs::write(rig.dir.join("rec.tmp"), b"new").unwrap();
        fs::rename(rig.dir.join("rec.tmp"), rig.dir.join("rec.bin")).unwrap();
        assert_eq!(rig.download("rec.bin", false).unwrap(), b"new");
        assert_eq!(rig.download("rec.bin", true).unwrap(), b"new");
    }

    #[test]
    fn sessions_and_sizes_are_checked() {
        let mut rig = Rig::new("session");
        assert_eq!(
            rig.ask(op::READ_FILE, 0, &[]).nak(),
            Some(Nak::InvalidSession as u8)
        );
        assert_eq!(
            rig.ask(op::TERMINATE_SESSION, 0, &[]).nak(),
            Some(Nak::InvalidSession as u8)
        );
        assert_eq!(rig.ask(op::OPEN_FILE_RO, 0, b"/params.bin").u32(), 6);
        assert_eq!(
            rig.ask(op::WRITE_FILE, 0, b"x").nak(),
            Some(Nak::FailErrno as u8),
            "a read-only session is not written"
        );
        assert_eq!(rig.ask(op::READ_FILE, 6, &[]).nak(), Some(Nak::Eof as u8));
        assert_eq!(rig.ask(op::RESET_SESSIONS, 0, &[]).nak(), None);
        assert_eq!(
            rig.ask(op::READ_FILE, 0, &[]).nak(),
            Some(Nak::InvalidSession as u8)
        );
        assert_eq!(rig.ask(200, 0, &[]).nak(), Some(Nak::UnknownCommand as u8));
        let mut bad = request(rig.seq, op::LIST_DIRECTORY, 0, b"/");
        bad[4] = 240;
        let mut reply = [0u8; PAYLOAD_LEN];
        assert!(rig.server.handle(&bad, &mut rig.files, 0, &mut reply));
        assert_eq!(Reply::parse(&reply).nak(), Some(Nak::InvalidDataSize as u8));
        assert_eq!(
            rig.ask(op::OPEN_FILE_RO, 0, b"/log").nak(),
            Some(Nak::FailErrno as u8),
            "a directory is not opened as a file"
        );
    }

    #[test]
    fn a_second_client_waits_for_the_session_unless_it_was_left_idle() {
        let mut rig = Rig::new("two");
        let mut reply = [0u8; PAYLOAD_LEN];
        let mut open = |rig: &mut Rig, seq: u16, session: u8, now_us: u64| {
            let mut req = request(seq, op::OPEN_FILE_RO, 0, b"/params.bin");
            req[2] = session;
            assert!(rig.server.handle(&req, &mut rig.files, now_us, &mut reply));
            (Reply::parse(&reply).nak(), reply[2])
        };
        // MAVProxy's session ids: the reply carries the client's.
        assert_eq!(open(&mut rig, 1, 7, 0), (None, 7));
        assert_eq!(
            open(&mut rig, 3, 8, 1_000_000),
            (Some(Nak::NoSessionsAvailable as u8), 8),
            "another client's session is in use"
        );
        assert_eq!(
            open(&mut rig, 5, 7, 1_500_000),
            (None, 7),
            "the same client again"
        );
        assert_eq!(
            open(&mut rig, 7, 8, 4_600_000),
            (None, 8),
            "left idle for 3 s"
        );
        let mut read = request(9, op::READ_FILE, 0, &[]);
        read[2] = 7;
        assert!(rig
            .server
            .handle(&read, &mut rig.files, 4_700_000, &mut reply));
        assert_eq!(Reply::parse(&reply).nak(), Some(Nak::InvalidSession as u8));
        read[2] = 8;
        assert!(rig
            .server
            .handle(&read, &mut rig.files, 4_700_000, &mut reply));
        assert_eq!(Reply::parse(&reply).data, b"params");
    }

    #[test]
    fn a_repeated_request_gets_the_same_reply_and_is_not_done_twice() {
        let mut rig = Rig::new("resend");
        fs::write(rig.dir.join("a"), b"x").unwrap();
        let req = request(10, op::RENAME, 0, b"a\0b");
        let mut first = [0u8; PAYLOAD_LEN];
        let mut again = [0u8; PAYLOAD_LEN];
        assert!(rig.server.handle(&req, &mut rig.files, 0, &mut first));
        assert_eq!(Reply::parse(&first).nak(), None);
        // The reply was lost: the client sends the same request again.
        assert!(rig.server.handle(&req, &mut rig.files, 0, &mut again));
        assert_eq!(
            first, again,
            "not a NAK for the rename that already happened"
        );
        assert_eq!(rig.server.stats.resent, 1);
    }

    #[test]
    fn no_path_leaves_the_root() {
        let mut rig = Rig::new("escape");
        let outside = rig.dir.with_extension("outside");
        fs::create_dir_all(&outside).unwrap();
        fs::write(outside.join("secret"), b"secret").unwrap();
        std::os::unix::fs::symlink(&outside, rig.dir.join("link")).unwrap();
        std::os::unix::fs::symlink(outside.join("secret"), rig.dir.join("file_link")).unwrap();
        let protected = Some(Nak::FileProtected as u8);
        let mut refused = 0;
        for (opcode, data) in [
            (op::LIST_DIRECTORY, &b"/.."[..]),
            (op::LIST_DIRECTORY, b"../"),
            (op::LIST_DIRECTORY, b"log/../.."),
            (op::OPEN_FILE_RO, b"../smh-ftp-escape.outside/secret"),
            (op::OPEN_FILE_RO, b"/log/2026-12-24/../../../etc/passwd"),
            (op::OPEN_FILE_RO, b"..\\..\\etc\\passwd"),
            (op::OPEN_FILE_RO, b"/link/secret"),
            (op::OPEN_FILE_RO, b"/file_link"),
            (op::LIST_DIRECTORY, b"/link"),
            (op::CALC_FILE_CRC32, b"/file_link"),
            (op::CREATE_FILE, b"/link/new"),
            (op::CREATE_FILE, b"../new"),
            (op::OPEN_FILE_WO, b"/file_link"),
            (op::REMOVE_FILE, b"/link/secret"),
            (op::REMOVE_FILE, b"../smh-ftp-escape.outside/secret"),
            (op::CREATE_DIRECTORY, b"/../d"),
            (op::REMOVE_DIRECTORY, b"/link/.."),
            (op::TRUNCATE_FILE, b"/file_link"),
            (op::RENAME, b"params.bin\0../stolen"),
            (op::RENAME, b"../smh-ftp-escape.outside/secret\0here"),
            (op::RENAME, b"/link/secret\0here"),
            (op::OPEN_FILE_RO, b"\xc0\xaf"),
        ] {
            let r = rig.ask(opcode, 0, data);
            assert_eq!(
                r.nak(),
                protected,
                "{opcode} {:?}",
                String::from_utf8_lossy(data)
            );
            refused += 1;
        }
        assert_eq!(rig.server.stats.paths_refused, refused);
        // An absolute host path is read inside the root: not found, not the host's file.
        assert_eq!(
            rig.ask(
                op::OPEN_FILE_RO,
                0,
                outside.join("secret").to_str().unwrap().as_bytes()
            )
            .nak(),
            Some(Nak::FileNotFound as u8)
        );
        // The links show as skipped entries; nothing outside changed.
        let root = rig.list("/").unwrap();
        assert_eq!(
            root,
            ["S", "S", "Dlog", "Fparams.bin\t6"],
            "file_link, link, log, ..."
        );
        assert_eq!(fs::read(outside.join("secret")).unwrap(), b"secret");
        assert!(!rig.dir.with_file_name("stolen").exists());
        fs::remove_dir_all(&outside).ok();
    }
}
