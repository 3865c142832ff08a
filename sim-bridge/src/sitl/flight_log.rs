//! The vehicle's own flight log in SITL: ULog files under the data directory,
//! `log/YYYY-MM-DD/HH_MM_SS.ulg` in UTC, written by the firmware's ULog writer and logger
//! (`smh_firmware::ulog`) from the node itself, when the vehicle's SDLOG_MODE says (PX4's
//! default: a log per flight, from arm to disarm), with the STATUSTEXTs as logged strings. The
//! file is closed on disarm (as the mode says), on a reboot and when the session ends (Ctrl-C
//! included). SDLOG_DIRS_MAX bounds the date directories kept.

use smh_firmware::node::Node;
use smh_firmware::ulog::policy::LogPolicy;
use smh_firmware::ulog::topics::Logger;
use smh_firmware::ulog::{Sink, Writer};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// A buffered file as a ULog sink; the first I/O error is kept and everything after refused.
pub struct FileSink {
    file: BufWriter<File>,
    pub error: Option<std::io::Error>,
}

impl Sink for FileSink {
    fn write(&mut self, bytes: &[u8]) -> bool {
        if self.error.is_some() {
            return false;
        }
        match self.file.write_all(bytes) {
            Ok(()) => true,
            Err(e) => {
                self.error = Some(e);
                false
            }
        }
    }
}

struct OpenLog {
    writer: Writer<FileSink>,
    logger: Logger,
    path: PathBuf,
}

/// Opens a log on arming, writes the topics every tick, closes it on disarming.
pub struct FlightLog {
    dir: PathBuf,
    open: Option<OpenLog>,
    /// What SDLOG_MODE needs to know of the vehicle since boot.
    policy: LogPolicy,
    /// Logs written (closed) this session, for the report and the tests.
    pub written: Vec<PathBuf>,
}

/// `(year, month, day)` of the civil (proleptic Gregorian) date `days` after 1970-01-01.
pub fn civil_from_days(days: i64) -> (i64, u32, u32) {
    // Eras of 400 years from 0000-03-01 (leap day last in each year counted from March).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

/// `log/YYYY-MM-DD/HH_MM_SS.ulg` for the UTC time `unix_s`.
pub fn log_path(unix_s: u64) -> PathBuf {
    let (y, mo, d) = civil_from_days((unix_s / 86_400) as i64);
    let s = unix_s % 86_400;
    PathBuf::from("log")
        .join(format!("{y:04}-{mo:02}-{d:02}"))
        .join(format!(
            "{:02}_{:02}_{:02}.ulg",
            s / 3600,
            s / 60 % 60,
            s % 60
        ))
}

/// Unix days of the civil date (the inverse of [`civil_from_days`]).
fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let mp = (m as i64 + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The UTC time [s] of a log named by [`log_path`], `log/YYYY-MM-DD/HH_MM_SS[.k].ulg` (0 if
/// the name is not one).
pub fn log_time_utc(path: &Path) -> u32 {
    let day = path
        .parent()
        .and_then(|p| p.file_name())
        .and_then(|n| n.to_str());
    let time = path.file_name().and_then(|n| n.to_str());
    let (Some(day), Some(time)) = (day, time) else {
        return 0;
    };
    let num = |s: &str| s.parse::<i64>().ok();
    let d: Vec<_> = day.split('-').map(num).collect();
    let t: Vec<_> = time.get(..8).unwrap_or("").split('_').map(num).collect();
    match (d.as_slice(), t.as_slice()) {
        ([Some(y), Some(mo), Some(dd)], [Some(h), Some(mi), Some(s)]) => {
            let days = days_from_civil(*y, *mo as u32, *dd as u32);
            u32::try_from(days * 86_400 + h * 3600 + mi * 60 + s).unwrap_or(0)
        }
        _ => 0,
    }
}

impl FlightLog {
    /// Logs under `data_dir/log/`.
    pub fn new(data_dir: &Path) -> Self {
        FlightLog {
            dir: data_dir.to_path_buf(),
            open: None,
            policy: LogPolicy::default(),
            written: Vec::new(),
        }
    }

    pub fn is_open(&self) -> bool {
        self.open.is_some()
    }

    /// The log being written, if any.
    pub fn open_path(&self) -> Option<&Path> {
        self.open.as_ref().map(|l| l.path.as_path())
    }

    /// After a node tick: opens, writes to or closes the log as SDLOG_MODE and the vehicle's
    /// arming say; the STATUSTEXTs sent since the last tick go in as logged strings.
    pub fn update(&mut self, node: &mut Node) -> Result<(), String> {
        let mode = node.settings().logging.mode;
        let wanted = self.policy.wanted(mode, node.flight().armed());
        if wanted && self.open.is_none() {
            self.start(node)?;
        }
        while let Some(t) = node.take_sent_text() {
            if let Some(log) = self.open.as_mut() {
                log.writer.logged_string(t.severity, t.t_us, t.text());
            }
        }
        if let Some(log) = self.open.as_mut() {
            log.logger.tick(&mut log.writer, node);
        }
        if !wanted && self.open.is_some() {
            self.close()?;
        }
        Ok(())
    }

    /// A reboot: the mode starts again from boot.
    pub fn rebooted(&mut self) {
        self.policy = LogPolicy::default();
    }

    /// Removes the oldest date directories under `log/` so that at most `max` remain with
    /// `keep` (the new log's); 0: none removed.
    fn prune(&self, max: u16, keep: &Path) -> Result<(), String> {
        if max == 0 {
            return Ok(());
        }
        let mut dirs: Vec<PathBuf> = std::fs::read_dir(self.dir.join("log"))
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.is_dir() && p.as_path() != keep)
            .collect();
        dirs.sort();
        let excess = (dirs.len() + 1).saturating_sub(max as usize);
        for d in dirs.iter().take(excess) {
            std::fs::remove_dir_all(d)
                .map_err(|e| format!("SDLOG_DIRS_MAX: {}: {e}", d.display()))?;
        }
        Ok(())
    }

    fn start(&mut self, node: &Node) -> Result<(), String> {
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default();
        let mut path = self.dir.join(log_path(now.as_secs()));
        // A second flight within the same second: HH_MM_SS.1.ulg, ...
        let mut k = 1;
        while path.exists() {
            path.set_extension(format!("{k}.ulg"));
            k += 1;
        }
        let what = |e: std::io::Error| format!("flight log {}: {e}", path.display());
        if let Some(parent) = path.parent() {
            self.prune(node.settings().logging.dirs_max, parent)?;
            std::fs::create_dir_all(parent).map_err(what)?;
        }
        let file = File::create(&path).map_err(what)?;
        let sink = FileSink {
            file: BufWriter::new(file),
            error: None,
        };
        let mut writer = Writer::start(sink, node.now_us());
        let mut logger = Logger::new();
        logger.start(&mut writer, node, now.as_micros() as u64);
        self.open = Some(OpenLog {
            writer,
            logger,
            path,
        });
        Ok(())
    }

    /// Closes the open log (flushed), if any.
    pub fn close(&mut self) -> Result<(), String> {
        let Some(log) = self.open.take() else {
            return Ok(());
        };
        let mut sink = log.writer.into_sink();
        let flushed = sink.file.flush();
        self.written.push(log.path.clone());
        match (sink.error, flushed) {
            (Some(e), _) | (None, Err(e)) => Err(format!("flight log {}: {e}", log.path.display())),
            _ => Ok(()),
        }
    }
}

impl Drop for FlightLog {
    fn drop(&mut self) {
        let _ = self.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_and_log_names() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
        // 2026-12-24 07:05:09 UTC.
        let t = 1_798_095_909;
        assert_eq!(
            log_path(t),
            PathBuf::from("log/2026-12-24/07_05_09.ulg"),
            "{:?}",
            civil_from_days(t as i64 / 86_400)
        );
    }

    #[test]
    fn sdlog_dirs_max_keeps_the_newest_date_directories() {
        let dir = std::env::temp_dir().join(format!("smh-dirs-max-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for d in ["2026-12-20", "2026-12-21", "2026-12-22"] {
            std::fs::create_dir_all(dir.join("log").join(d)).unwrap();
            std::fs::write(dir.join("log").join(d).join("10_00_00.ulg"), b"x").unwrap();
        }
        let log = FlightLog::new(&dir);
        let left = || {
            let mut v: Vec<String> = std::fs::read_dir(dir.join("log"))
                .unwrap()
                .map(|e| e.unwrap().file_name().into_string().unwrap())
                .collect();
            v.sort();
            v
        };
        let new = dir.join("log/2026-12-24");
        log.prune(0, &new).unwrap();
        assert_eq!(left().len(), 3, "0 keeps everything");
        log.prune(2, &new).unwrap();
        assert_eq!(left(), ["2026-12-22"], "the newest, beside the new log's");
        // Today's directory, already there, is not removed for today's log.
        std::fs::create_dir_all(&new).unwrap();
        log.prune(1, &new).unwrap();
        assert_eq!(left(), ["2026-12-24"]);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_log_name_gives_back_its_utc_time() {
        for t in [0u64, 951_782_400, 1_798_095_909] {
            assert_eq!(log_time_utc(&log_path(t)) as u64, t);
        }
        assert_eq!(log_time_utc(Path::new("log/junk/x.ulg")), 0);
    }
}
