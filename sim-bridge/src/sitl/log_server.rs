//! The SITL vehicle's log store for MAVLink log download: the ULogs under `DATA_DIR/log/`
//! ([`super::flight_log`]), listed oldest first as ids `0..n` (PX4's order), their UTC time
//! from the file name, served to the requests the node queues
//! (`smh_firmware::node::LogRequest`) as fast as the node's queue takes them.

use crate::sitl::flight_log::log_time_utc;
use smh_firmware::node::{LogEntry, LogRequest, Node, LOG_DATA_LEN};
use std::path::{Path, PathBuf};

/// One log on disk.
struct Stored {
    path: PathBuf,
    size: u32,
    time_utc: u32,
}

/// A LOG_DATA transfer in progress (of the log in [`LogServer::loaded`]).
struct Transfer {
    id: u16,
    ofs: u32,
    end: u32,
}

pub struct LogServer {
    dir: PathBuf,
    /// LOG_ENTRY replies still to send (the queue takes a few a tick).
    entries: Vec<(LogEntry, u16)>,
    transfer: Option<Transfer>,
    /// The log last read, kept for the next request: clients download in chunks (MAVSDK asks
    /// 46 kB at a time), and a log read per request would be read size / 46 kB times.
    loaded: Option<(PathBuf, Vec<u8>)>,
}

impl LogServer {
    pub fn new(data_dir: &Path) -> Self {
        LogServer {
            dir: data_dir.join("log"),
            entries: Vec::new(),
            transfer: None,
            loaded: None,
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
                let time_utc = log_time_utc(&path);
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
            let data = self.loaded.as_ref().map_or(&[][..], |(_, d)| d.as_slice());
            let chunk = data.get(from..to).unwrap_or(&[]);
            node.send_log_data(t.id, t.ofs, chunk);
            room -= 1;
            t.ofs = to as u32;
            if t.ofs >= t.end {
                self.transfer = None;
            }
        }
    }

    /// The bytes of log `id` (read once, then kept while it stays the log asked for).
    fn load(&mut self, id: u16, open: Option<&Path>) -> Option<&[u8]> {
        let path = self.logs(open).into_iter().nth(id as usize)?.path;
        if self.loaded.as_ref().is_none_or(|(p, _)| *p != path) {
            self.loaded = Some((path.clone(), std::fs::read(&path).ok()?));
        }
        self.loaded.as_ref().map(|(_, d)| d.as_slice())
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
                let size = self.load(id, open).map(|d| d.len() as u32);
                self.transfer = Some(match size {
                    // A log that is not there: one empty LOG_DATA (count 0, as at the end of a
                    // log; an offset past the end gets the same).
                    None => Transfer { id, ofs, end: ofs },
                    Some(size) => {
                        let start = ofs.min(size);
                        Transfer {
                            id,
                            ofs: start,
                            end: start.saturating_add(count).min(size),
                        }
                    }
                });
            }
            LogRequest::Erase => {
                self.transfer = None;
                self.loaded = None;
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
