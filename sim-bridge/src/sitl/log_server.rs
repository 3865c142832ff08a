//! The SITL vehicle's log store for MAVLink log download: the ULogs under `DATA_DIR/log/`
//! ([`super::flight_log`]), listed oldest first as ids `0..n` (PX4's order), their UTC time
//! from the file name, served to the requests the node queues
//! (`smh_firmware::node::LogRequest`) as fast as the node's queue takes them.

use smh_firmware::node::{LogEntry, LogRequest, Node, LOG_DATA_LEN};
use std::path::{Path, PathBuf};

/// One log on disk.
struct Stored {
    path: PathBuf,
    size: u32,
    time_utc: u32,
}

/// A LOG_DATA transfer in progress.
struct Transfer {
    id: u16,
    data: Vec<u8>,
    ofs: u32,
    end: u32,
}

pub struct LogServer {
    dir: PathBuf,
    /// LOG_ENTRY replies still to send (the queue takes a few a tick).
    entries: Vec<(LogEntry, u16)>,
    transfer: Option<Transfer>,
}

/// Unix days of the civil date (the inverse of `flight_log::civil_from_days`).
fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let mp = (m as i64 + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The UTC time of `log/YYYY-MM-DD/HH_MM_SS[.k].ulg` (0 if the name is not one).
fn time_of(path: &Path) -> u32 {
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

impl LogServer {
    pub fn new(data_dir: &Path) -> Self {
        LogServer {
            dir: data_dir.join("log"),
            entries: Vec::new(),
            transfer: None,
        }
    }

    /// The closed logs, oldest first (`open`: the one being written, left out).
    fn logs(&self, open: Option<&Path>) -> Vec<Stored> {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(&self.dir)
            .into_iter()
            .flatten()
            .flatten()
            .filter(|d| d.path().is_dir())
            .flat_map(|d| std::fs::read_dir(d.path()).into_iter().flatten().flatten())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "ulg") && Some(p.as_path()) != open)
            .collect();
        paths.sort();
        paths
            .into_iter()
            .take(u16::MAX as usize)
            .filter_map(|path| {
                let size = u32::try_from(std::fs::metadata(&path).ok()?.len()).ok()?;
                let time_utc = time_of(&path);
                Some(Stored {
                    path,
                    size,
                    time_utc,
                })
            })
            .collect()
    }

    /// Serves the node's requests and continues a transfer, as far as its queue has room.
    pub fn serve(&mut self, node: &mut Node, open: Option<&Path>) {
        while let Some(r) = node.take_log_request() {
            self.request(r, open);
        }
        let mut room = node.log_room();
        while room > 0 && !self.entries.is_empty() {
            let (e, n) = self.entries.remove(0);
            node.send_log_entry(&e, n);
            room -= 1;
        }
        while room > 0 {
            let Some(t) = self.transfer.as_mut() else {
                break;
            };
            let from = t.ofs as usize;
            let to = (from + LOG_DATA_LEN).min(t.end as usize);
            let chunk = t.data.get(from..to).unwrap_or(&[]);
            node.send_log_data(t.id, t.ofs, chunk);
            room -= 1;
            t.ofs = to as u32;
            if t.ofs >= t.end {
                self.transfer = None;
            }
        }
    }

    fn request(&mut self, r: LogRequest, open: Option<&Path>) {
        match r {
            LogRequest::List { start, end } => {
                let logs = self.logs(open);
                let n = logs.len() as u16;
                self.entries.clear();
                if n == 0 {
                    // "No logs": one LOG_ENTRY with num_logs 0 (the MAVLink log protocol).
                    let none = LogEntry {
                        id: 0,
                        size: 0,
                        time_utc: 0,
                    };
                    self.entries.push((none, 0));
                    return;
                }
                for (i, l) in logs.iter().enumerate() {
                    let id = i as u16;
                    if id >= start && id <= end {
                        let e = LogEntry {
                            id,
                            size: l.size,
                            time_utc: l.time_utc,
                        };
                        self.entries.push((e, n));
                    }
                }
            }
            LogRequest::Data { id, ofs, count } => {
                let logs = self.logs(open);
                let data = logs
                    .get(id as usize)
                    .and_then(|l| std::fs::read(&l.path).ok());
                self.transfer = match data {
                    // A log that is not there: one empty LOG_DATA (count 0, as at the end of a
                    // log; an offset past the end gets the same below).
                    None => Some(Transfer {
                        id,
                        data: Vec::new(),
                        ofs,
                        end: ofs,
                    }),
                    Some(data) => {
                        let size = data.len() as u32;
                        let start = ofs.min(size);
                        let end = start.saturating_add(count).min(size);
                        Some(Transfer {
                            id,
                            data,
                            ofs: start,
                            end,
                        })
                    }
                };
            }
            LogRequest::Erase => {
                self.transfer = None;
                for l in self.logs(open) {
                    let _ = std::fs::remove_file(&l.path);
                }
            }
            LogRequest::End => {
                self.transfer = None;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sitl::flight_log::log_path;

    #[test]
    fn a_log_name_gives_back_its_utc_time() {
        for t in [0u64, 951_782_400, 1_798_095_909] {
            assert_eq!(time_of(&log_path(t)) as u64, t);
        }
        assert_eq!(time_of(Path::new("log/junk/x.ulg")), 0);
    }
}
