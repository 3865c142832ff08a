//! `sim-bridge sitl --data-dir DIR`: the vehicle's parameters and plans kept across restarts,
//! one file per record kind (`params.bin`, `plans.bin`: the firmware's record format,
//! `smh_firmware::storage`), as a board keeps them in flash.
//!
//! - At start, before the links open, every record found is loaded into the node through the
//!   checks PARAM_SET and a mission upload go through. A file that is not a good record (bad
//!   checksum, truncated, another format version, unreadable) is reported on stderr and, by
//!   the node, in a STATUSTEXT; the vehicle boots on its defaults and the file stays as it is
//!   until the data changes. The STATUSTEXT is sent again when the first datagram arrives
//!   (a ground station that connects after boot sees it too).
//! - Once a wall-clock second (and at exit) the records are encoded again and a record that
//!   differs from what is on disk is written: temporary file, fsync, rename over the old one,
//!   fsync of the directory. A crash leaves the old file or the new one, never a mix.
//! - Record kinds come from [`RecordKind::ALL`]: a kind added to the firmware is stored here
//!   without a change to this file.

use crate::simulated::closed_loop::VehicleInput;
use crate::sitl::flight_log::FlightLog;
use crate::sitl::log_server::LogServer;
use crate::vehicle::{InProcess, Vehicle};
use smh_firmware::link::ParserStats;
use smh_firmware::node::failure::Injection;
use smh_firmware::node::{ActuatorOutput, Node, NodeStats};
use smh_firmware::params::{Settings, PARAMS};
use smh_firmware::storage::{RecordKind, Storage, StorageError, MAX_RECORD_LEN};
use smh_firmware::{ReferenceSample, TickOutput, VehicleState};
use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How often the records are compared with what is on disk.
pub const SAVE_PERIOD: Duration = Duration::from_secs(1);

/// The core's [`Storage`] over a directory: `<kind>.bin` per record kind.
#[derive(Debug)]
pub struct FileStorage {
    dir: PathBuf,
    /// The I/O error behind the last [`StorageError::Io`] (the core's error carries none).
    last_io_error: Option<io::Error>,
}

impl FileStorage {
    /// Opens `dir`, creating it if missing; fails (naming nothing: the caller names the
    /// option) when it cannot be created, is not a directory or is not writable.
    pub fn open(dir: &Path) -> Result<FileStorage, String> {
        fs::create_dir_all(dir).map_err(|e| format!("cannot create the directory: {e}"))?;
        let meta = fs::metadata(dir).map_err(|e| e.to_string())?;
        if !meta.is_dir() {
            return Err("not a directory".into());
        }
        let probe = dir.join(".write-test.tmp");
        File::create(&probe)
            .and_then(|mut f| f.write_all(b"x"))
            .map_err(|e| format!("not writable: {e}"))?;
        let _ = fs::remove_file(&probe);
        Ok(FileStorage {
            dir: dir.to_path_buf(),
            last_io_error: None,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The file of a record kind.
    pub fn path(&self, kind: RecordKind) -> PathBuf {
        self.dir.join(format!("{}.bin", kind.name()))
    }

    /// The I/O error behind the last [`StorageError::Io`].
    pub fn last_io_error(&self) -> Option<&io::Error> {
        self.last_io_error.as_ref()
    }

    /// Reads the file of `kind` into `buf` (`None`: no file). A file longer than `buf` is no
    /// record that fits: [`StorageError::BufferTooSmall`].
    fn read(&mut self, kind: RecordKind, buf: &mut [u8]) -> Result<Option<usize>, StorageError> {
        let io = |this: &mut Self, e: io::Error| {
            this.last_io_error = Some(e);
            StorageError::Io
        };
        let mut f = match File::open(self.path(kind)) {
            Ok(f) => f,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io(self, e)),
        };
        let mut n = 0;
        loop {
            let mut one = [0u8; 1];
            let room = if n < buf.len() {
                &mut buf[n..]
            } else {
                &mut one[..]
            };
            match f.read(room) {
                Ok(0) => return Ok(Some(n)),
                Ok(_) if n >= buf.len() => return Err(StorageError::BufferTooSmall),
                Ok(k) => n += k,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(io(self, e)),
            }
        }
    }

    /// Replaces the file of `kind` with `bytes` atomically: a temporary file in the same
    /// directory, written and fsynced, renamed over the old file, then the directory fsynced
    /// (so the rename itself survives a power cut).
    pub fn write_atomic(&self, kind: RecordKind, bytes: &[u8]) -> io::Result<()> {
        let path = self.path(kind);
        let tmp = self.dir.join(format!(".{}.bin.tmp", kind.name()));
        let result = (|| {
            // Owner-only: the signing record holds the key.
            let mut f = OpenOptions::new()
                .write(true)
                .create(true)
                .truncate(true)
                .mode(0o600)
                .open(&tmp)?;
            f.write_all(bytes)?;
            f.sync_all()?;
            drop(f);
            fs::rename(&tmp, &path)?;
            File::open(&self.dir)?.sync_all()
        })();
        if result.is_err() {
            let _ = fs::remove_file(&tmp);
        }
        result
    }
}

impl Storage for FileStorage {
    fn load(&mut self, kind: RecordKind, buf: &mut [u8]) -> Result<Option<usize>, StorageError> {
        self.read(kind, buf)
    }

    fn save(&mut self, kind: RecordKind, record: &[u8]) -> Result<(), StorageError> {
        self.write_atomic(kind, record).map_err(|e| {
            self.last_io_error = Some(e);
            StorageError::Io
        })
    }
}

/// A data directory in use: the storage, what is on disk, what to report again.
#[derive(Debug)]
pub struct DataDir {
    store: FileStorage,
    /// Per kind ([`RecordKind::ALL`] order) the record as the disk has it (or, after a
    /// refused file, as the node booted: nothing is written until the data changes).
    saved: Vec<Vec<u8>>,
    /// The last save error printed per kind (printed once, not every second).
    save_error: Vec<Option<String>>,
    next_check: Instant,
    /// Records refused at load, reported again at the first datagram.
    refused: Vec<(RecordKind, StorageError)>,
    buf: Vec<u8>,
}

impl DataDir {
    pub fn new(store: FileStorage) -> DataDir {
        let kinds = RecordKind::ALL.len();
        DataDir {
            store,
            saved: vec![Vec::new(); kinds],
            save_error: vec![None; kinds],
            next_check: Instant::now() + SAVE_PERIOD,
            refused: Vec::new(),
            buf: vec![0u8; MAX_RECORD_LEN],
        }
    }

    pub fn store(&self) -> &FileStorage {
        &self.store
    }

    /// Loads every stored record into `node`. Problems go to stderr (and, by the node, to a
    /// STATUSTEXT); with `verbose` a summary goes to stdout. Returns the lines printed.
    pub fn load_into(&mut self, node: &mut Node, verbose: bool) -> Vec<String> {
        let before = *node.settings();
        let mut lines = Vec::new();
        let mut say = |warning: bool, text: String| {
            if warning {
                eprintln!("warning: {text}");
            } else if verbose {
                println!("{text}");
            }
            lines.push(text);
        };
        for kind in RecordKind::ALL {
            let path = self.store.path(kind);
            let what = match kind {
                RecordKind::Params => "on default parameters".to_string(),
                _ => format!("without stored {}", kind.name()),
            };
            match self.store.load(kind, &mut self.buf) {
                Ok(None) => say(false, format!("{}: none stored yet", path.display())),
                Ok(Some(n)) => match node.load_record(kind, &self.buf[..n]) {
                    Ok(loaded) => say(
                        loaded.skipped_any(),
                        format!("{}: loaded {loaded}", path.display()),
                    ),
                    Err(e) => {
                        self.refused.push((kind, e));
                        say(
                            true,
                            format!(
                                "{}: {e}: the vehicle boots {what} (the file is kept until \
                                 the data changes)",
                                path.display()
                            ),
                        );
                    }
                },
                Err(e) => {
                    let detail = match (e, self.store.last_io_error()) {
                        (StorageError::Io, Some(io)) => io.to_string(),
                        (StorageError::BufferTooSmall, _) => "larger than any record".into(),
                        _ => e.to_string(),
                    };
                    node.report_storage_error(kind, e);
                    self.refused.push((kind, e));
                    say(
                        true,
                        format!(
                            "{}: cannot read it ({detail}): the vehicle boots {what}",
                            path.display()
                        ),
                    );
                }
            }
        }
        let changed = changed_params(&before, node.settings());
        if !changed.is_empty() {
            say(
                false,
                format!(
                    "{}: in force, differing from this run's defaults: {}",
                    self.store.path(RecordKind::Params).display(),
                    changed.join(", ")
                ),
            );
        }
        // What is on disk now, as far as saving goes: the node's records as loaded.
        for (i, kind) in RecordKind::ALL.into_iter().enumerate() {
            self.saved[i] = self.encode(node, kind).unwrap_or_default();
        }
        lines
    }

    fn encode(&mut self, node: &Node, kind: RecordKind) -> Option<Vec<u8>> {
        match node.save_record(kind, &mut self.buf) {
            Ok(n) => Some(self.buf[..n].to_vec()),
            Err(e) => {
                eprintln!("error: encoding the {} record: {e}", kind.name());
                None
            }
        }
    }

    /// Writes every record that changed since it was last written; returns how many were
    /// written. A failed write is retried at the next call (the error printed once).
    pub fn save_changed(&mut self, node: &Node) -> usize {
        let mut written = 0;
        for (i, kind) in RecordKind::ALL.into_iter().enumerate() {
            let Some(bytes) = self.encode(node, kind) else {
                continue;
            };
            if bytes == self.saved[i] {
                continue;
            }
            match self.store.write_atomic(kind, &bytes) {
                Ok(()) => {
                    self.saved[i] = bytes;
                    self.save_error[i] = None;
                    written += 1;
                }
                Err(e) => {
                    let msg = format!("{}: cannot save: {e}", self.store.path(kind).display());
                    if self.save_error[i].as_deref() != Some(msg.as_str()) {
                        eprintln!("error: {msg}");
                        self.save_error[i] = Some(msg);
                    }
                }
            }
        }
        written
    }

    /// The session loop's hook: [`DataDir::save_changed`] once per [`SAVE_PERIOD`] of wall
    /// clock.
    pub fn poll(&mut self, node: &Node) {
        let now = Instant::now();
        if now >= self.next_check {
            self.next_check = now + SAVE_PERIOD;
            self.save_changed(node);
        }
    }

    /// The first datagram from a client arrived: the refused records are reported again
    /// (the boot STATUSTEXT went out before anyone listened, or only to the log).
    pub fn on_first_contact(&mut self, node: &mut Node) {
        for (kind, e) in self.refused.drain(..) {
            node.report_storage_error(kind, e);
        }
    }
}

/// The names of the parameters whose values differ between `a` and `b`.
pub fn changed_params(a: &Settings, b: &Settings) -> Vec<&'static str> {
    PARAMS
        .iter()
        .enumerate()
        .filter(|(i, _)| a.get(*i).map(f32::to_bits) != b.get(*i).map(f32::to_bits))
        .map(|(_, p)| p.name)
        .collect()
}

/// The in-process vehicle with a data directory: loads at construction (before the session
/// opens its links), saves what changed once a wall-clock second from its ticks and at drop
/// (the session's end, Ctrl-C included). Every [`Vehicle`] method is passed through to the
/// vehicle inside: a method added to the trait needs its line here too.
pub struct PersistentVehicle {
    vehicle: InProcess,
    data: DataDir,
    contacted: bool,
    /// The vehicle's ULog per flight under `log/` ([`FlightLog`]).
    flight_log: FlightLog,
    /// The last flight-log error printed (once, not every tick).
    log_error: Option<String>,
    /// Log download over MAVLink from `log/` ([`LogServer`]).
    log_server: LogServer,
}

impl PersistentVehicle {
    /// Loads `data` into the vehicle's node (see [`DataDir::load_into`]).
    pub fn load(mut vehicle: InProcess, mut data: DataDir, verbose: bool) -> PersistentVehicle {
        data.load_into(&mut vehicle.node, verbose);
        vehicle.serve_files(data.store.dir());
        let flight_log = FlightLog::new(data.store.dir());
        let log_server = LogServer::new(data.store.dir());
        PersistentVehicle {
            vehicle,
            data,
            contacted: false,
            flight_log,
            log_error: None,
            log_server,
        }
    }

    pub fn node(&self) -> &Node {
        &self.vehicle.node
    }

    /// The flight logs closed so far.
    pub fn flight_logs(&self) -> &[std::path::PathBuf] {
        &self.flight_log.written
    }

    pub fn node_mut(&mut self) -> &mut Node {
        &mut self.vehicle.node
    }

    /// Writes what changed now (the session also does it once a second and at drop).
    pub fn save_changed(&mut self) -> usize {
        self.data.save_changed(&self.vehicle.node)
    }
}

impl Vehicle for PersistentVehicle {
    fn receive(&mut self, link: usize, datagram: &[u8], now_us: u64) {
        self.vehicle.receive(link, datagram, now_us);
        if !self.contacted {
            self.contacted = true;
            self.data.on_first_contact(&mut self.vehicle.node);
        }
    }

    fn tick(&mut self, input: &VehicleInput) -> Result<ActuatorOutput, String> {
        let out = self.vehicle.tick(input);
        self.data.poll(&self.vehicle.node);
        if let Err(e) = self.flight_log.update(&mut self.vehicle.node) {
            if self.log_error.as_ref() != Some(&e) {
                eprintln!("{e}");
                self.log_error = Some(e);
            }
        }
        self.log_server
            .serve(&mut self.vehicle.node, self.flight_log.open_path());
        out
    }

    fn transmit(&mut self, out: &mut [u8]) -> usize {
        let n = self.vehicle.node.transmit(out);
        if n == 0 && self.vehicle.take_due_reboot() {
            // A clean shutdown's records, then the new node boots on them (as PX4 SITL keeps
            // its parameters across `reboot`).
            self.vehicle.node.prepare_shutdown();
            self.data.save_changed(&self.vehicle.node);
            let _ = self.flight_log.close();
            self.flight_log.rebooted();
            self.vehicle.reboot();
            self.data.load_into(&mut self.vehicle.node, false);
            self.contacted = false;
        }
        n
    }

    fn reseal(&mut self, link: usize, frames: &[u8], out: &mut [u8]) -> usize {
        self.vehicle.reseal(link, frames, out)
    }

    fn counters(&self) -> Option<(NodeStats, ParserStats)> {
        self.vehicle.counters()
    }

    fn signals(&self) -> Option<(ReferenceSample, TickOutput)> {
        self.vehicle.signals()
    }

    fn estimate(&self) -> Option<VehicleState> {
        self.vehicle.estimate()
    }

    fn lockstep_bytes(&self) -> Option<u64> {
        self.vehicle.lockstep_bytes()
    }
    fn inject_failure(&mut self, injection: &Injection) -> Result<(), String> {
        self.vehicle.inject_failure(injection)
    }
}

impl Drop for PersistentVehicle {
    fn drop(&mut self) {
        self.vehicle.node.prepare_shutdown();
        self.data.save_changed(&self.vehicle.node);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use smh_firmware::node::GeoOrigin;

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("smh-store-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn file_storage_writes_atomically_and_reads_back() {
        let dir = temp_dir("files");
        let mut s = FileStorage::open(&dir.join("nested")).unwrap();
        let mut buf = [0u8; 64];
        assert_eq!(s.load(RecordKind::Params, &mut buf), Ok(None));
        s.save(RecordKind::Params, b"first").unwrap();
        s.save(RecordKind::Params, b"second").unwrap();
        assert_eq!(s.load(RecordKind::Params, &mut buf), Ok(Some(6)));
        assert_eq!(&buf[..6], b"second");
        assert_eq!(
            s.load(RecordKind::Params, &mut buf[..5]),
            Err(StorageError::BufferTooSmall)
        );
        let names: Vec<_> = fs::read_dir(s.dir())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names, ["params.bin"], "no temporary file left behind");
        fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn an_unusable_directory_is_refused() {
        let dir = temp_dir("file");
        fs::create_dir_all(&dir).unwrap();
        let file = dir.join("plain");
        fs::write(&file, b"x").unwrap();
        assert!(FileStorage::open(&file).is_err());
        assert!(FileStorage::open(&file.join("below")).is_err());
        fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn changes_are_saved_once_and_survive_a_restart() {
        let dir = temp_dir("restart");
        let settings = Settings::default();
        let mut v = PersistentVehicle::load(
            InProcess::new(1, GeoOrigin::default(), settings),
            DataDir::new(FileStorage::open(&dir).unwrap()),
            false,
        );
        assert_eq!(v.save_changed(), 0, "nothing changed, nothing written");
        assert!(!dir.join("params.bin").exists());
        let i = smh_firmware::params::find(b"SMH_KP_X").unwrap();
        let mut s = *v.node().settings();
        s.set(i, 3.5, smh_firmware::params::MAV_PARAM_TYPE_REAL32)
            .unwrap();
        // Through the node as PARAM_SET would: a record with the new value, loaded.
        let other = Node::new(1, GeoOrigin::default(), s);
        let mut buf = vec![0u8; MAX_RECORD_LEN];
        let n = other.save_params(&mut buf).unwrap();
        v.node_mut().load_params(&buf[..n]).unwrap();
        assert_eq!(v.save_changed(), 1);
        assert_eq!(v.save_changed(), 0);
        drop(v);
        let mut again = PersistentVehicle::load(
            InProcess::new(1, GeoOrigin::default(), settings),
            DataDir::new(FileStorage::open(&dir).unwrap()),
            false,
        );
        assert_eq!(again.node().settings().get(i), Some(3.5));
        assert_eq!(again.save_changed(), 0);
        fs::remove_dir_all(&dir).ok();
    }
}
