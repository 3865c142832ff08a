//! MAVLink FTP (FILE_TRANSFER_PROTOCOL) as PX4 serves it: the 12-byte request header, one
//! session, list / open / read / burst read / create / write / remove / rename / truncate /
//! directories / CRC32, PX4's NAK codes, and the last reply sent again for a repeated request
//! (a lost reply makes the client resend the same request). `docs/ftp.md` has the wire
//! details and where this differs from PX4.
//!
//! The files are the host's: a [`FileStore`] (the data directory in SITL, [`NoFiles`] on a
//! board without storage). Every path a client sends goes through [`path::normalize`] first,
//! so a store only ever sees a path relative to its root without `..`: a path that could
//! leave the root is refused here and counted ([`FtpStats::paths_refused`]).

pub mod path;
mod server;

pub use path::{normalize, FtpPath};
pub use server::{FtpServer, FtpStats};

/// FILE_TRANSFER_PROTOCOL's payload [bytes].
pub const PAYLOAD_LEN: usize = 251;
/// The header before the data: seq u16, session, opcode, size, req_opcode, burst_complete,
/// padding, offset u32.
pub const HEADER_LEN: usize = 12;
/// The data a request or a reply carries at most [bytes].
pub const MAX_DATA: usize = PAYLOAD_LEN - HEADER_LEN;

/// Opcodes (PX4's `Opcode`).
pub mod op {
    pub const NONE: u8 = 0;
    pub const TERMINATE_SESSION: u8 = 1;
    pub const RESET_SESSIONS: u8 = 2;
    pub const LIST_DIRECTORY: u8 = 3;
    pub const OPEN_FILE_RO: u8 = 4;
    pub const READ_FILE: u8 = 5;
    pub const CREATE_FILE: u8 = 6;
    pub const WRITE_FILE: u8 = 7;
    pub const REMOVE_FILE: u8 = 8;
    pub const CREATE_DIRECTORY: u8 = 9;
    pub const REMOVE_DIRECTORY: u8 = 10;
    pub const OPEN_FILE_WO: u8 = 11;
    pub const TRUNCATE_FILE: u8 = 12;
    pub const RENAME: u8 = 13;
    pub const CALC_FILE_CRC32: u8 = 14;
    pub const BURST_READ_FILE: u8 = 15;
    pub const ACK: u8 = 128;
    pub const NAK: u8 = 129;
}

/// NAK error codes (PX4's `ErrorCode`), the reply's first data byte.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Nak {
    Fail = 1,
    /// Followed by the errno.
    FailErrno = 2,
    InvalidDataSize = 3,
    InvalidSession = 4,
    NoSessionsAvailable = 5,
    Eof = 6,
    UnknownCommand = 7,
    FileExists = 8,
    FileProtected = 9,
    FileNotFound = 10,
}

/// errno values a store reports (Linux's numbers, which PX4 sends).
pub mod errno {
    pub const EIO: u8 = 5;
    pub const EISDIR: u8 = 21;
    pub const EINVAL: u8 = 22;
    pub const ENOSPC: u8 = 28;
    pub const EROFS: u8 = 30;
    pub const ENOTDIR: u8 = 20;
    pub const ENOTEMPTY: u8 = 39;
}

/// Why a store could not do what was asked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FsError {
    NotFound,
    Exists,
    /// Not to be touched over FTP (a symbolic link, something outside the root).
    Protected,
    /// Any other failure, as an errno ([`errno`]).
    Errno(u8),
}

/// A directory entry as LIST_DIRECTORY reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EntryKind {
    File {
        size: u32,
    },
    Dir,
    /// Neither (a link, a device): sent as 'S' so the entry indices stay the store's.
    Skip,
}

/// The host's files under the FTP root. Paths are [`FtpPath`]s: relative to the root,
/// `/`-separated, no `.`, `..` or empty components; `""` is the root itself.
pub trait FileStore {
    /// The entries of directory `dir` from the `first`-th on, in an order that stays the same
    /// between calls; `emit` returns false when the reply is full (that entry is not taken).
    fn list(
        &mut self,
        dir: &FtpPath,
        first: u32,
        emit: &mut dyn FnMut(&str, EntryKind) -> bool,
    ) -> Result<(), FsError>;
    /// The size of a regular file.
    fn file_size(&mut self, path: &FtpPath) -> Result<u32, FsError>;
    /// Up to `buf.len()` bytes from `offset` (0 at the end).
    fn read(&mut self, path: &FtpPath, offset: u32, buf: &mut [u8]) -> Result<usize, FsError>;
    /// Creates the file if it is missing; `truncate`: and empties it.
    fn create(&mut self, path: &FtpPath, truncate: bool) -> Result<(), FsError>;
    /// Writes `data` at `offset` (the file grows as needed).
    fn write(&mut self, path: &FtpPath, offset: u32, data: &[u8]) -> Result<(), FsError>;
    fn truncate(&mut self, path: &FtpPath, len: u32) -> Result<(), FsError>;
    fn remove_file(&mut self, path: &FtpPath) -> Result<(), FsError>;
    fn create_dir(&mut self, path: &FtpPath) -> Result<(), FsError>;
    fn remove_dir(&mut self, path: &FtpPath) -> Result<(), FsError>;
    fn rename(&mut self, from: &FtpPath, to: &FtpPath) -> Result<(), FsError>;
}

/// A root with nothing in it that cannot be written (a board without file storage).
pub struct NoFiles;

impl FileStore for NoFiles {
    fn list(
        &mut self,
        dir: &FtpPath,
        _first: u32,
        _emit: &mut dyn FnMut(&str, EntryKind) -> bool,
    ) -> Result<(), FsError> {
        if dir.is_root() {
            Ok(())
        } else {
            Err(FsError::NotFound)
        }
    }
    fn file_size(&mut self, _: &FtpPath) -> Result<u32, FsError> {
        Err(FsError::NotFound)
    }
    fn read(&mut self, _: &FtpPath, _: u32, _: &mut [u8]) -> Result<usize, FsError> {
        Err(FsError::NotFound)
    }
    fn create(&mut self, _: &FtpPath, _: bool) -> Result<(), FsError> {
        Err(FsError::Errno(errno::EROFS))
    }
    fn write(&mut self, _: &FtpPath, _: u32, _: &[u8]) -> Result<(), FsError> {
        Err(FsError::Errno(errno::EROFS))
    }
    fn truncate(&mut self, _: &FtpPath, _: u32) -> Result<(), FsError> {
        Err(FsError::NotFound)
    }
    fn remove_file(&mut self, _: &FtpPath) -> Result<(), FsError> {
        Err(FsError::NotFound)
    }
    fn create_dir(&mut self, _: &FtpPath) -> Result<(), FsError> {
        Err(FsError::Errno(errno::EROFS))
    }
    fn remove_dir(&mut self, _: &FtpPath) -> Result<(), FsError> {
        Err(FsError::NotFound)
    }
    fn rename(&mut self, _: &FtpPath, _: &FtpPath) -> Result<(), FsError> {
        Err(FsError::NotFound)
    }
}

/// PX4's CRC32 of CALC_FILE_CRC32 (and MAVSDK's): the reflected 0xEDB88320 polynomial from
/// `crc` with no final inversion (start at 0 for a whole file).
pub fn crc32_update(mut crc: u32, data: &[u8]) -> u32 {
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    crc
}
