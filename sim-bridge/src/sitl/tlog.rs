//! Telemetry logs (`.tlog`) as written by MAVProxy and QGroundControl and read by pymavlink's
//! `mavlogdump.py`: for each MAVLink frame, an 8-byte big-endian timestamp in microseconds since
//! the Unix epoch, then the frame's raw bytes.
//!
//! Framing: pymavlink reads one timestamp, then exactly the bytes of **one** frame, then the
//! next timestamp, so a datagram holding several frames cannot be written whole after one
//! timestamp (the second frame's first 8 bytes would be taken for a timestamp). The writer
//! therefore splits every datagram into frames with [`split_frames`], using only the header
//! lengths (MAVLink 2: magic 0xFD, total `12 + len`, plus 13 if `incompat_flags & 1`
//! (signed); MAVLink 1: magic 0xFE, total `8 + len`), and writes one timestamp per frame.
//! CRCs are not checked: the log is a record of the wire. Bytes that are not part of a whole
//! frame (garbage before a magic byte, a truncated frame at the end of a datagram) are
//! **skipped** and counted ([`TlogWriter::skipped_bytes`]); writing them would break the
//! timestamp/frame alignment of everything after them for the reader. SETUP_SIGNING frames
//! are left out: they carry the signing key, which is never logged. Nothing here panics on
//! any input.

use crate::vehicle::unix_now_us;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

/// The first byte of a MAVLink 2 frame.
pub const MAGIC_V2: u8 = 0xFD;
/// The first byte of a MAVLink 1 frame.
pub const MAGIC_V1: u8 = 0xFE;

/// SETUP_SIGNING's message id (MAVLink 2 only).
const SETUP_SIGNING_ID: u32 = 256;

/// Whether a whole frame is a SETUP_SIGNING (which carries the secret key).
fn is_setup_signing(frame: &[u8]) -> bool {
    frame.len() >= 10
        && frame[0] == MAGIC_V2
        && u32::from_le_bytes([frame[7], frame[8], frame[9], 0]) == SETUP_SIGNING_ID
}

/// `datagram` with the key field of every SETUP_SIGNING header found anywhere in it zeroed:
/// a SETUP_SIGNING behind a false start byte sits inside another "frame" of the split, and the
/// vehicle's parser, which re-scans, still applies it. Borrowed when there is none.
fn redact_keys(datagram: &[u8]) -> std::borrow::Cow<'_, [u8]> {
    // The key is payload bytes 10..42, after the 10-byte MAVLink 2 header.
    const KEY: std::ops::Range<usize> = 20..52;
    let hits: Vec<usize> = (0..datagram.len())
        .filter(|&i| is_setup_signing(&datagram[i..]))
        .collect();
    if hits.is_empty() {
        return std::borrow::Cow::Borrowed(datagram);
    }
    let mut copy = datagram.to_vec();
    for i in hits {
        let end = (i + KEY.end).min(copy.len());
        let start = (i + KEY.start).min(end);
        copy[start..end].fill(0);
    }
    std::borrow::Cow::Owned(copy)
}

/// Length of the frame starting at `bytes[0]` if it is a MAVLink 1/2 magic byte and the
/// header is there (the frame itself may be longer than `bytes`).
pub fn frame_len(bytes: &[u8]) -> Option<usize> {
    match *bytes {
        [MAGIC_V2, len, incompat, ..] => {
            Some(12 + len as usize + if incompat & 1 != 0 { 13 } else { 0 })
        }
        [MAGIC_V1, len, ..] => Some(8 + len as usize),
        _ => None,
    }
}

/// A piece of a datagram: a whole frame, or bytes that are not part of one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Chunk<'a> {
    Frame(&'a [u8]),
    Skipped(&'a [u8]),
}

/// Splits a datagram into [`Chunk`]s: runs of bytes up to the next magic byte are skipped, a
/// magic byte starts a frame of the length its header gives, and a frame that does not fit in
/// the rest of the datagram is skipped whole.
pub fn split_frames(datagram: &[u8]) -> SplitFrames<'_> {
    SplitFrames { rest: datagram }
}

/// Iterator returned by [`split_frames`].
#[derive(Clone, Debug)]
pub struct SplitFrames<'a> {
    rest: &'a [u8],
}

impl<'a> Iterator for SplitFrames<'a> {
    type Item = Chunk<'a>;

    fn next(&mut self) -> Option<Chunk<'a>> {
        let rest = self.rest;
        if rest.is_empty() {
            return None;
        }
        let start = rest
            .iter()
            .position(|&b| b == MAGIC_V2 || b == MAGIC_V1)
            .unwrap_or(rest.len());
        if start > 0 {
            self.rest = &rest[start..];
            return Some(Chunk::Skipped(&rest[..start]));
        }
        match frame_len(rest) {
            Some(n) if n <= rest.len() => {
                self.rest = &rest[n..];
                Some(Chunk::Frame(&rest[..n]))
            }
            // Truncated frame (or a magic byte with no header after it).
            _ => {
                self.rest = &[];
                Some(Chunk::Skipped(rest))
            }
        }
    }
}

/// Buffered `.tlog` writer (see the module docs). Call [`TlogWriter::flush`] before reading the
/// file while the simulator runs; dropping the writer flushes too (ignoring errors).
#[derive(Debug)]
pub struct TlogWriter<W: Write> {
    out: BufWriter<W>,
    frames: u64,
    skipped_bytes: u64,
    redacted: u64,
}

impl TlogWriter<File> {
    /// Creates (truncates) a `.tlog` file.
    pub fn create(path: impl AsRef<Path>) -> io::Result<Self> {
        let path = path.as_ref();
        let f = File::create(path).map_err(|e| {
            io::Error::new(e.kind(), format!("cannot create {}: {e}", path.display()))
        })?;
        Ok(TlogWriter::new(f))
    }
}

impl<W: Write> TlogWriter<W> {
    pub fn new(out: W) -> Self {
        TlogWriter {
            out: BufWriter::new(out),
            frames: 0,
            skipped_bytes: 0,
            redacted: 0,
        }
    }

    /// Writes every whole frame of `datagram` with timestamp `unix_us` (microseconds since the
    /// Unix epoch); returns how many frames were written.
    pub fn write_datagram(&mut self, unix_us: u64, datagram: &[u8]) -> io::Result<usize> {
        let mut n = 0;
        let datagram = redact_keys(datagram);
        for chunk in split_frames(&datagram) {
            match chunk {
                // SETUP_SIGNING carries the signing key: never logged (counted as redacted).
                Chunk::Frame(f) if is_setup_signing(f) => self.redacted += 1,
                Chunk::Frame(f) => {
                    self.out.write_all(&unix_us.to_be_bytes())?;
                    self.out.write_all(f)?;
                    self.frames += 1;
                    n += 1;
                }
                Chunk::Skipped(s) => self.skipped_bytes += s.len() as u64,
            }
        }
        Ok(n)
    }

    /// SETUP_SIGNING frames left out of the log (they carry the signing key).
    pub fn redacted(&self) -> u64 {
        self.redacted
    }

    /// [`TlogWriter::write_datagram`] stamped with the system clock.
    pub fn write_datagram_now(&mut self, datagram: &[u8]) -> io::Result<usize> {
        self.write_datagram(unix_now_us(), datagram)
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Bytes of input that were not part of a whole frame and were not written.
    pub fn skipped_bytes(&self) -> u64 {
        self.skipped_bytes
    }

    /// Flushes and returns the underlying writer.
    pub fn into_inner(self) -> io::Result<W> {
        self.out.into_inner().map_err(|e| e.into_error())
    }
}

/// Reads a `.tlog` back: `(timestamp_us, frame)` records, or an error naming the byte offset
/// of the first record that is not a timestamp followed by a whole frame.
pub fn parse_tlog(bytes: &[u8]) -> Result<Vec<(u64, &[u8])>, String> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let rest = &bytes[at..];
        let bad = || format!("tlog: no whole record at byte {at}");
        let (ts, frame) = rest.split_at_checked(8).ok_or_else(bad)?;
        let n = frame_len(frame)
            .filter(|&n| n <= frame.len())
            .ok_or_else(bad)?;
        let ts = u64::from_be_bytes(ts.try_into().expect("8 bytes"));
        out.push((ts, &frame[..n]));
        at += 8 + n;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use smh_dialect::smh::{
        MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
    };
    use smh_dialect::{write_v1_msg, write_v2_msg, MavHeader};

    fn heartbeat(seq: u8, v1: bool) -> Vec<u8> {
        let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_HELICOPTER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        });
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        };
        let mut wire = Vec::new();
        if v1 {
            write_v1_msg(&mut wire, header, &msg).unwrap();
        } else {
            write_v2_msg(&mut wire, header, &msg).unwrap();
        }
        wire
    }

    #[test]
    fn setup_signing_is_never_logged_even_behind_a_false_start() {
        let key = [0xC3u8; 32];
        let msg = MavMessage::SETUP_SIGNING(smh_dialect::smh::SETUP_SIGNING_DATA {
            initial_timestamp: 7,
            target_system: 1,
            target_component: 1,
            secret_key: key,
        });
        let mut frame = Vec::new();
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        write_v2_msg(&mut frame, h, &msg).unwrap();
        let contains_key = |log: &[u8]| log.windows(32).any(|w| w == key);
        for prefix in [
            vec![],
            vec![0xFD, (frame.len() + 3 - 12) as u8, 0],
            vec![0xFE, 40],
        ] {
            let mut datagram = prefix.clone();
            datagram.extend_from_slice(&frame);
            datagram.extend_from_slice(&heartbeat(1, false));
            let mut w = TlogWriter::new(Vec::new());
            w.write_datagram(1, &datagram).unwrap();
            let log = w.out.into_inner().unwrap();
            assert!(!contains_key(&log), "key logged with prefix {prefix:02x?}");
            assert!(
                log.windows(2).any(|p| p == [0xFD, 9]),
                "the heartbeat is logged"
            );
        }
    }

    #[test]
    fn frame_lengths() {
        let v2 = heartbeat(0, false);
        assert_eq!(frame_len(&v2), Some(v2.len()));
        let v1 = heartbeat(0, true);
        assert_eq!(frame_len(&v1), Some(v1.len()));
        assert_eq!(v1.len(), 8 + 9);
        // Signed MAVLink 2: 13 bytes of signature after the CRC.
        assert_eq!(frame_len(&[0xFD, 9, 0x01]), Some(12 + 9 + 13));
        assert_eq!(frame_len(&[0xFD, 0, 0]), Some(12));
        assert_eq!(frame_len(&[0xFD]), None);
        assert_eq!(frame_len(&[0x00, 9]), None);
        assert_eq!(frame_len(&[]), None);
    }

    #[test]
    fn one_timestamp_per_frame_of_a_datagram() {
        let mut datagram = heartbeat(0, false);
        datagram.extend(heartbeat(1, false));
        datagram.extend(heartbeat(2, true));
        let mut w = TlogWriter::new(Vec::new());
        assert_eq!(
            w.write_datagram(1_700_000_000_000_001, &datagram).unwrap(),
            3
        );
        assert_eq!(
            w.write_datagram(1_700_000_000_000_002, &heartbeat(3, false))
                .unwrap(),
            1
        );
        assert_eq!((w.frames(), w.skipped_bytes()), (4, 0));
        let bytes = w.into_inner().unwrap();
        let recs = parse_tlog(&bytes).unwrap();
        let ts: Vec<u64> = recs.iter().map(|r| r.0 - 1_700_000_000_000_000).collect();
        assert_eq!(ts, [1, 1, 1, 2]);
        assert_eq!(recs[0].1, &heartbeat(0, false)[..]);
        assert_eq!(recs[2].1, &heartbeat(2, true)[..]);
        assert_eq!(recs[3].1, &heartbeat(3, false)[..]);
        assert_eq!(recs[3].1[4], 3, "sequence number");
    }

    #[test]
    fn odd_input_is_skipped_not_written() {
        let hb = heartbeat(7, false);
        let mut w = TlogWriter::new(Vec::new());
        // Garbage, a frame, a truncated frame.
        let mut d = vec![0x00, 0x55, 0x13];
        d.extend(&hb);
        d.extend(&hb[..5]);
        assert_eq!(w.write_datagram(5, &d).unwrap(), 1);
        assert_eq!(w.write_datagram(6, &[]).unwrap(), 0);
        assert_eq!(w.write_datagram(7, &[0xFD]).unwrap(), 0);
        assert_eq!(w.write_datagram(8, &[0xFE, 0xFF]).unwrap(), 0);
        assert_eq!(w.skipped_bytes(), 3 + 5 + 1 + 2);
        let bytes = w.into_inner().unwrap();
        let recs = parse_tlog(&bytes).unwrap();
        assert_eq!(recs, [(5, &hb[..])]);
    }

    #[test]
    fn split_never_panics() {
        // Every prefix and suffix of a mixed stream.
        let mut s = heartbeat(1, false);
        s.extend([0xFE, 0x02, 0xFD, 0xFD, 0xFF, 0x00]);
        s.extend(heartbeat(2, true));
        for i in 0..=s.len() {
            for part in [&s[..i], &s[i..]] {
                let total: usize = split_frames(part)
                    .map(|c| match c {
                        Chunk::Frame(f) | Chunk::Skipped(f) => f.len(),
                    })
                    .sum();
                assert_eq!(total, part.len());
            }
        }
    }

    #[test]
    fn parse_rejects_a_cut_file() {
        let mut w = TlogWriter::new(Vec::new());
        w.write_datagram(1, &heartbeat(0, false)).unwrap();
        let bytes = w.into_inner().unwrap();
        assert!(parse_tlog(&bytes[..bytes.len() - 1]).is_err());
        assert!(parse_tlog(&bytes[..4]).is_err());
        assert_eq!(parse_tlog(&[]).unwrap(), []);
    }

    #[test]
    fn file_round_trip() {
        let path = std::env::temp_dir().join(format!("smh-tlog-test-{}.tlog", std::process::id()));
        let mut w = TlogWriter::create(&path).unwrap();
        for i in 0..5 {
            w.write_datagram(unix_now_us(), &heartbeat(i, false))
                .unwrap();
        }
        w.flush().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).ok();
        let recs = parse_tlog(&bytes).unwrap();
        assert_eq!(recs.len(), 5);
        assert!(recs.windows(2).all(|r| r[0].0 <= r[1].0));
        assert!(recs[0].0 > 1_600_000_000_000_000);
    }
}
