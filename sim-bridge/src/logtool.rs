//! Flight-log tools for `.tlog` files (the SITL's `--log DIR/sitl.tlog`, MAVProxy's, QGC's):
//! `sim-bridge log stats|dump|plot`.
//!
//! A tlog is, for each MAVLink frame, an 8-byte big-endian timestamp [us since the Unix epoch]
//! and the frame's raw bytes (see [`crate::sitl::tlog`]). [`TlogReader`] yields CRC-checked
//! [`Record`]s borrowed from the file's bytes (MAVLink 1 and 2, signed or not; CRC_EXTRA from
//! the project's dialect) and counts what it had to skip ([`Damage`]):
//!
//! - a frame whose CRC does not match (`bad_crc`): skipped by its length when a record follows;
//! - a frame whose message id the dialect does not know (`unknown_id`): its CRC cannot be
//!   checked, so it is a record only when it sits where the previous record ended and a frame
//!   follows it; it is counted apart and still yielded;
//! - bytes that are no record (`garbage_runs`): the reader resynchronises on the next position
//!   holding a timestamp near the last good one, a magic byte, a whole header and a frame with
//!   a valid CRC;
//! - a record cut by the end of the file (`truncated_tail`).
//!
//! Nothing here panics on any input.

use crate::runs::report::{bounds, line_panel, Line, PlotResult};
use crate::sitl::tlog::{frame_len, MAGIC_V1, MAGIC_V2};
use plotters::prelude::*;
use serde::Serialize;
use smh_dialect::smh::MavMessage;
use smh_dialect::smh::{
    ATTITUDE_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, POSITION_TARGET_LOCAL_NED_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA, SMH_ACTUATORS_DATA, SMH_CONTROLLER_DATA,
};
use smh_dialect::{MavlinkVersion, Message, MessageData};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::Path;

/// Timestamp before each frame.
const TS_LEN: usize = 8;
/// A resynchronisation candidate's timestamp must be this close to the last good one [us].
const RESYNC_WINDOW_US: u64 = 86_400_000_000;

// --------------------------------------------------------------------------- reading

/// One record of a tlog: its timestamp and a MAVLink frame, borrowed from the file's bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Record<'a> {
    /// Microseconds since the Unix epoch, as the logger stamped the frame.
    pub timestamp_us: u64,
    /// 1 or 2.
    pub version: u8,
    pub signed: bool,
    pub sysid: u8,
    pub compid: u8,
    pub seq: u8,
    pub msgid: u32,
    pub payload: &'a [u8],
    /// The 13 signature bytes (link id, 48-bit timestamp, 48-bit signature) of a signed frame.
    pub signature: Option<&'a [u8]>,
    /// The dialect knows `msgid` (and the CRC was checked); false: an unknown id.
    pub known: bool,
    /// The whole frame, magic byte to the end of the signature.
    pub frame: &'a [u8],
}

impl Record<'_> {
    pub fn mavlink_version(&self) -> MavlinkVersion {
        if self.version == 1 {
            MavlinkVersion::V1
        } else {
            MavlinkVersion::V2
        }
    }

    /// The decoded message (mavlink-core deserialization; None for an unknown id or a payload
    /// the dialect rejects, e.g. an enum value it does not define).
    pub fn decode(&self) -> Option<MavMessage> {
        if !self.known {
            return None;
        }
        MavMessage::parse(self.mavlink_version(), self.msgid, self.payload).ok()
    }
}

/// What the reader skipped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Damage {
    /// Frames of a known message id whose CRC did not match.
    pub bad_crc: u64,
    /// A record cut by the end of the file (0 or 1).
    pub truncated_tail: u64,
    /// Runs of bytes that were no record, resynchronised over.
    pub garbage_runs: u64,
    /// Every byte not part of a yielded record.
    pub skipped_bytes: u64,
}

impl Damage {
    pub fn records(&self) -> u64 {
        self.bad_crc + self.truncated_tail + self.garbage_runs
    }
}

/// CRC-16/MCRF4XX (MAVLink's X.25 checksum: reflected polynomial 0x8408, initial 0xFFFF)
/// tables for 4 bytes per step ("slicing by 4": the CRC is the time `stats` spends):
/// `CRC_TABLES[k][i]` is the CRC change of byte `i` followed by `k` zero bytes.
const CRC_TABLES: [[u16; 256]; 4] = {
    let mut t = [[0u16; 256]; 4];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u16;
        let mut bit = 0;
        while bit < 8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0x8408
            } else {
                c >> 1
            };
            bit += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut k = 1;
    while k < 4 {
        let mut i = 0;
        while i < 256 {
            let p = t[k - 1][i];
            t[k][i] = (p >> 8) ^ t[0][(p & 0xFF) as usize];
            i += 1;
        }
        k += 1;
    }
    t
};

/// MAVLink's checksum of `data`, then `extra` (CRC_EXTRA).
pub fn mavlink_crc(data: &[u8], extra: u8) -> u16 {
    let t = &CRC_TABLES;
    let mut crc: u16 = 0xFFFF;
    let mut quads = data.chunks_exact(4);
    for q in &mut quads {
        let x0 = q[0] ^ crc as u8;
        let x1 = q[1] ^ (crc >> 8) as u8;
        crc = t[3][x0 as usize] ^ t[2][x1 as usize] ^ t[1][q[2] as usize] ^ t[0][q[3] as usize];
    }
    let step = |crc: u16, b: u8| (crc >> 8) ^ t[0][((crc ^ b as u16) & 0xFF) as usize];
    step(
        quads.remainder().iter().fold(crc, |c, &b| step(c, b)),
        extra,
    )
}

/// Name of a message id in the project's dialect.
pub fn message_name(id: u32) -> Option<&'static str> {
    MavMessage::default_message_from_id(id).map(|m| m.message_name())
}

/// CRC_EXTRA of each message id seen, looked up once per id (the dialect's own lookup is a
/// match over ~236 ids, too slow per frame).
#[derive(Debug)]
struct ExtraCrcs {
    /// ids below 65536: 0 = not looked up, 1 = unknown, 2 + crc = known.
    small: Vec<u16>,
    large: HashMap<u32, Option<u8>>,
}

impl ExtraCrcs {
    fn new() -> Self {
        ExtraCrcs {
            small: vec![0; 1 << 16],
            large: HashMap::new(),
        }
    }

    fn lookup(id: u32) -> Option<u8> {
        MavMessage::default_message_from_id(id).map(|_| MavMessage::extra_crc(id))
    }

    #[inline]
    fn get(&mut self, id: u32) -> Option<u8> {
        if let Some(slot) = self.small.get_mut(id as usize) {
            if *slot == 0 {
                *slot = Self::lookup(id).map_or(1, |c| 2 + c as u16);
            }
            return (*slot >= 2).then(|| (*slot - 2) as u8);
        }
        *self.large.entry(id).or_insert_with(|| Self::lookup(id))
    }
}

/// The frame a record at some offset holds, checked.
enum Check<'a> {
    Valid(Record<'a>),
    Unknown(Record<'a>),
    /// A whole frame of a known id with a wrong CRC; the record's length.
    BadCrc(usize),
    /// A magic byte whose header or frame goes past the end of the file.
    Truncated,
    /// No magic byte after the timestamp.
    NoFrame,
}

/// Reads a tlog's records from its bytes (see the module docs); the counters are final once
/// the iterator returned None.
#[derive(Debug)]
pub struct TlogReader<'a> {
    buf: &'a [u8],
    /// The next record's offset: the start of the file, or where the previous record (or a
    /// bad-CRC frame followed by a record) ended.
    at: usize,
    /// The last yielded record's timestamp.
    last_ts: Option<u64>,
    crcs: ExtraCrcs,
    pub damage: Damage,
    /// Records with a message id the dialect does not know (yielded, CRC unchecked).
    pub unknown_id: u64,
}

impl<'a> TlogReader<'a> {
    pub fn new(buf: &'a [u8]) -> Self {
        TlogReader {
            buf,
            at: 0,
            last_ts: None,
            crcs: ExtraCrcs::new(),
            damage: Damage::default(),
            unknown_id: 0,
        }
    }

    fn check(&mut self, p: usize) -> Check<'a> {
        let buf = self.buf;
        let Some(frame) = buf.get(p + TS_LEN..) else {
            return Check::Truncated;
        };
        let (v2, header) = match frame.first() {
            Some(&MAGIC_V2) => (true, 10),
            Some(&MAGIC_V1) => (false, 6),
            Some(_) => return Check::NoFrame,
            None => return Check::Truncated,
        };
        if frame.len() < header {
            return Check::Truncated;
        }
        let len = frame[1] as usize;
        let signed = v2 && frame[2] & 1 != 0;
        let Some(frame) = frame_len(frame).and_then(|n| frame.get(..n)) else {
            return Check::Truncated;
        };
        let (seq, sysid, compid, msgid) = if v2 {
            let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
            (frame[4], frame[5], frame[6], id)
        } else {
            (frame[2], frame[3], frame[4], frame[5] as u32)
        };
        let ts = u64::from_be_bytes([
            buf[p],
            buf[p + 1],
            buf[p + 2],
            buf[p + 3],
            buf[p + 4],
            buf[p + 5],
            buf[p + 6],
            buf[p + 7],
        ]);
        let crc_at = header + len;
        let record = |known| Record {
            timestamp_us: ts,
            version: if v2 { 2 } else { 1 },
            signed,
            sysid,
            compid,
            seq,
            msgid,
            payload: &frame[header..crc_at],
            signature: signed.then(|| &frame[crc_at + 2..]),
            known,
            frame,
        };
        match self.crcs.get(msgid) {
            None => Check::Unknown(record(false)),
            Some(extra) => {
                let crc = u16::from_le_bytes([frame[crc_at], frame[crc_at + 1]]);
                if mavlink_crc(&frame[1..crc_at], extra) == crc {
                    Check::Valid(record(true))
                } else {
                    Check::BadCrc(TS_LEN + frame.len())
                }
            }
        }
    }

    /// `p` is the end of the file or holds a valid record.
    fn starts_record(&mut self, p: usize) -> bool {
        p == self.buf.len() || matches!(self.check(p), Check::Valid(_))
    }

    /// The end of the file, or a magic byte after the timestamp at `p` (an unknown id's
    /// weaker plausibility: a record of an unknown id may follow).
    fn may_start_record(&self, p: usize) -> bool {
        p == self.buf.len() || matches!(self.buf.get(p + TS_LEN), Some(&(MAGIC_V1 | MAGIC_V2)))
    }

    /// The first offset after `from` holding a valid record with a plausible timestamp.
    fn resync(&mut self, from: usize) -> Option<(usize, Record<'a>)> {
        let buf = self.buf;
        let mut q = from + TS_LEN;
        while q < buf.len() {
            let i = buf[q..]
                .iter()
                .position(|&b| b == MAGIC_V1 || b == MAGIC_V2)?;
            let p = q + i - TS_LEN;
            q += i + 1;
            if let Check::Valid(r) = self.check(p) {
                let near = self
                    .last_ts
                    .is_none_or(|t| t.abs_diff(r.timestamp_us) <= RESYNC_WINDOW_US);
                if near {
                    return Some((p, r));
                }
            }
        }
        None
    }

    fn take(&mut self, r: Record<'a>) -> Record<'a> {
        self.at += TS_LEN + r.frame.len();
        self.last_ts = Some(r.timestamp_us);
        r
    }
}

impl<'a> Iterator for TlogReader<'a> {
    type Item = Record<'a>;

    fn next(&mut self) -> Option<Record<'a>> {
        loop {
            let at = self.at;
            if at >= self.buf.len() {
                return None;
            }
            let failed = match self.check(at) {
                Check::Valid(r) => return Some(self.take(r)),
                Check::Unknown(r) if self.may_start_record(at + TS_LEN + r.frame.len()) => {
                    self.unknown_id += 1;
                    return Some(self.take(r));
                }
                Check::BadCrc(n) if self.starts_record(at + n) => {
                    self.damage.bad_crc += 1;
                    self.damage.skipped_bytes += n as u64;
                    self.at += n;
                    continue;
                }
                other => other,
            };
            match self.resync(at + 1) {
                Some((p, r)) => {
                    self.damage.garbage_runs += 1;
                    self.damage.skipped_bytes += (p - at) as u64;
                    self.at = p;
                    return Some(self.take(r));
                }
                None => {
                    if matches!(failed, Check::Truncated) {
                        self.damage.truncated_tail += 1;
                    } else {
                        self.damage.garbage_runs += 1;
                    }
                    self.damage.skipped_bytes += (self.buf.len() - at) as u64;
                    self.at = self.buf.len();
                    return None;
                }
            }
        }
    }
}

/// The whole file, or an error naming it.
pub fn read_file(path: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))
}

// --------------------------------------------------------------------------- stats

/// Messages of one type.
#[derive(Clone, Debug, Serialize)]
pub struct TypeStats {
    pub id: u32,
    /// Name in the dialect, `UNKNOWN_<id>` otherwise.
    pub name: String,
    pub count: u64,
    /// Mean rate over the type's own span, `(count - 1) / (last - first)` [Hz]; 0 for fewer
    /// than two messages.
    pub rate_hz: f64,
}

/// Frames of one (sysid, compid).
#[derive(Clone, Debug, Serialize)]
pub struct ComponentStats {
    pub sysid: u8,
    pub compid: u8,
    pub frames: u64,
    /// Frames missing by the 8-bit sequence: sum of `(seq - (previous + 1)) mod 256` over the
    /// frames whose sequence is not the previous one's (repeats are counted apart).
    pub seq_losses: u64,
    /// Frames with the same sequence number as the previous one of this component.
    pub seq_repeats: u64,
    /// Largest time between two consecutive frames of this component [s].
    pub max_gap_s: f64,
}

/// What `log stats` reports.
#[derive(Clone, Debug, Serialize)]
pub struct Stats {
    pub file: String,
    pub bytes: u64,
    pub records: u64,
    pub v1: u64,
    pub v2: u64,
    pub signed: u64,
    /// First and last timestamp [us since the Unix epoch] (None without records).
    pub first_us: Option<u64>,
    pub last_us: Option<u64>,
    /// `last - first` [s].
    pub duration_s: f64,
    /// Largest time between two consecutive records [s] (timestamps going back count 0).
    pub max_gap_s: f64,
    pub types: Vec<TypeStats>,
    pub components: Vec<ComponentStats>,
    /// Records with a message id the dialect does not know (included in `records`).
    pub unknown_id: u64,
    pub damage: Damage,
}

#[derive(Clone, Copy)]
struct TypeAcc {
    id: u32,
    count: u64,
    first_us: u64,
    last_us: u64,
}

#[derive(Clone, Copy)]
struct CompAcc {
    frames: u64,
    last_seq: u8,
    last_us: u64,
    losses: u64,
    repeats: u64,
    max_gap_us: u64,
}

const NONE: u32 = u32::MAX;

/// Messages per type, counted with a dense index by message id (< 65536; larger MAVLink 2
/// ids in a map).
struct TypeCounter {
    slot: Vec<u32>,
    large: HashMap<u32, u32>,
    types: Vec<TypeAcc>,
}

impl TypeCounter {
    fn new() -> Self {
        TypeCounter {
            slot: vec![NONE; 1 << 16],
            large: HashMap::new(),
            types: Vec::new(),
        }
    }

    fn count(&mut self, msgid: u32, ts: u64) {
        let slot = match self.slot.get_mut(msgid as usize) {
            Some(s) => s,
            None => self.large.entry(msgid).or_insert(NONE),
        };
        if *slot == NONE {
            *slot = self.types.len() as u32;
            self.types.push(TypeAcc {
                id: msgid,
                count: 0,
                first_us: ts,
                last_us: ts,
            });
        }
        let t = &mut self.types[*slot as usize];
        t.count += 1;
        t.last_us = ts;
    }

    /// The types by name.
    fn stats(&self) -> Vec<TypeStats> {
        let mut types: Vec<TypeStats> = self
            .types
            .iter()
            .map(|t| {
                let span = t.last_us.saturating_sub(t.first_us);
                TypeStats {
                    id: t.id,
                    name: message_name(t.id)
                        .map_or_else(|| format!("UNKNOWN_{}", t.id), str::to_string),
                    count: t.count,
                    rate_hz: if t.count >= 2 && span > 0 {
                        (t.count - 1) as f64 / seconds(span)
                    } else {
                        0.0
                    },
                }
            })
            .collect();
        types.sort_by(|a, b| a.name.cmp(&b.name));
        types
    }
}

/// Frames per component, counted with a dense index by sysid << 8 | compid.
struct ComponentCounter {
    slot: Vec<u32>,
    comps: Vec<(u8, u8, CompAcc)>,
}

impl ComponentCounter {
    fn new() -> Self {
        ComponentCounter {
            slot: vec![NONE; 1 << 16],
            comps: Vec::new(),
        }
    }

    fn count(&mut self, r: &Record<'_>) {
        let ts = r.timestamp_us;
        let key = (r.sysid as usize) << 8 | r.compid as usize;
        if self.slot[key] == NONE {
            self.slot[key] = self.comps.len() as u32;
            self.comps.push((
                r.sysid,
                r.compid,
                CompAcc {
                    frames: 0,
                    last_seq: r.seq.wrapping_sub(1),
                    last_us: ts,
                    losses: 0,
                    repeats: 0,
                    max_gap_us: 0,
                },
            ));
        }
        let c = &mut self.comps[self.slot[key] as usize].2;
        if r.seq == c.last_seq {
            c.repeats += 1;
        } else {
            c.losses += r.seq.wrapping_sub(c.last_seq.wrapping_add(1)) as u64;
        }
        c.max_gap_us = c.max_gap_us.max(ts.saturating_sub(c.last_us));
        c.frames += 1;
        c.last_seq = r.seq;
        c.last_us = ts;
    }

    /// The components by (sysid, compid).
    fn stats(&self) -> Vec<ComponentStats> {
        let mut components: Vec<ComponentStats> = self
            .comps
            .iter()
            .map(|(sysid, compid, c)| ComponentStats {
                sysid: *sysid,
                compid: *compid,
                frames: c.frames,
                seq_losses: c.losses,
                seq_repeats: c.repeats,
                max_gap_s: seconds(c.max_gap_us),
            })
            .collect();
        components.sort_by_key(|c| (c.sysid, c.compid));
        components
    }
}

/// Microseconds as seconds.
fn seconds(us: u64) -> f64 {
    us as f64 * 1e-6
}

/// One pass over the records, without decoding payloads or allocating per record.
pub fn stats(file: &str, buf: &[u8]) -> Stats {
    let mut reader = TlogReader::new(buf);
    let mut types = TypeCounter::new();
    let mut comps = ComponentCounter::new();
    let (mut records, mut v1, mut signed) = (0u64, 0u64, 0u64);
    let (mut first, mut last) = (None::<u64>, 0u64);
    let mut max_gap_us = 0u64;
    for r in reader.by_ref() {
        let ts = r.timestamp_us;
        records += 1;
        v1 += (r.version == 1) as u64;
        signed += r.signed as u64;
        if first.is_none() {
            first = Some(ts);
        } else {
            max_gap_us = max_gap_us.max(ts.saturating_sub(last));
        }
        last = ts;
        types.count(r.msgid, ts);
        comps.count(&r);
    }
    Stats {
        file: file.to_string(),
        bytes: buf.len() as u64,
        records,
        v1,
        v2: records - v1,
        signed,
        first_us: first,
        last_us: first.map(|_| last),
        duration_s: first.map_or(0.0, |f| seconds(last.saturating_sub(f))),
        max_gap_s: seconds(max_gap_us),
        types: types.stats(),
        components: comps.stats(),
        unknown_id: reader.unknown_id,
        damage: reader.damage,
    }
}

/// The human table of `log stats`.
pub fn stats_text(st: &Stats) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "file        {} ({} bytes)", st.file, st.bytes);
    let _ = writeln!(
        o,
        "records     {} (MAVLink 1: {}, MAVLink 2: {}, signed: {}, unknown ids: {})",
        st.records, st.v1, st.v2, st.signed, st.unknown_id
    );
    match (st.first_us, st.last_us) {
        (Some(f), Some(l)) => {
            let _ = writeln!(
                o,
                "time        {:.6} .. {:.6} s since the epoch: {:.3} s, largest gap {:.3} s",
                f as f64 * 1e-6,
                l as f64 * 1e-6,
                st.duration_s,
                st.max_gap_s
            );
        }
        _ => {
            let _ = writeln!(o, "time        (no records)");
        }
    }
    let d = &st.damage;
    if d.records() == 0 {
        let _ = writeln!(o, "damage      none");
    } else {
        let _ = writeln!(
            o,
            "damage      bad CRC {}, garbage runs {}, truncated tail {}; {} bytes skipped",
            d.bad_crc, d.garbage_runs, d.truncated_tail, d.skipped_bytes
        );
    }
    let _ = writeln!(o);
    let _ = writeln!(
        o,
        "{:<36} {:>7} {:>10} {:>10}",
        "message", "id", "count", "rate [Hz]"
    );
    for t in &st.types {
        let _ = writeln!(
            o,
            "{:<36} {:>7} {:>10} {:>10.2}",
            t.name, t.id, t.count, t.rate_hz
        );
    }
    let _ = writeln!(o);
    let _ = writeln!(
        o,
        "{:<10} {:>10} {:>11} {:>8} {:>16}",
        "sys:comp", "frames", "seq losses", "repeats", "largest gap [s]"
    );
    for c in &st.components {
        let _ = writeln!(
            o,
            "{:<10} {:>10} {:>11} {:>8} {:>16.3}",
            format!("{}:{}", c.sysid, c.compid),
            c.frames,
            c.seq_losses,
            c.seq_repeats,
            c.max_gap_s
        );
    }
    o
}

// --------------------------------------------------------------------------- dump

/// A JSON object with its keys in serialization order (serde_json's `Value` sorts them).
struct Ordered(Vec<(String, serde_json::Value)>);

impl<'de> serde::Deserialize<'de> for Ordered {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Ordered;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut m: A,
            ) -> Result<Ordered, A::Error> {
                let mut v = Vec::new();
                while let Some(kv) = m.next_entry()? {
                    v.push(kv);
                }
                Ok(Ordered(v))
            }
        }
        d.deserialize_map(V)
    }
}

/// An enum value as the dialect's serde writes it (`{"type": "MAV_STATE_ACTIVE"}`) -> its name.
fn simplify(v: serde_json::Value) -> serde_json::Value {
    use serde_json::Value;
    match v {
        Value::Object(m) if m.len() == 1 && m.get("type").is_some_and(Value::is_string) => {
            m.into_iter().next().map_or(Value::Null, |(_, v)| v)
        }
        Value::Array(a) => Value::Array(a.into_iter().map(simplify).collect()),
        other => other,
    }
}

/// A message's fields by their MAVLink names, in the dialect's order: enum values by name,
/// bitmasks as the dialect's `A | B` strings, char arrays as strings, NaN as null.
pub fn message_fields(msg: &MavMessage) -> Vec<(String, serde_json::Value)> {
    let Ok(text) = serde_json::to_string(msg) else {
        return Vec::new();
    };
    let Ok(Ordered(fields)) = serde_json::from_str::<Ordered>(&text) else {
        return Vec::new();
    };
    fields
        .into_iter()
        .filter(|(k, _)| k != "type")
        // mavlink-bindgen renames the field `type` (a Rust keyword) to `mavtype`.
        .map(|(k, v)| (if k == "mavtype" { "type".into() } else { k }, simplify(v)))
        .collect()
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DumpFormat {
    /// One line per message: timestamp, sysid:compid, type, fields.
    Text,
    /// A header (timestamp, type, sysid, compid, then the union of the types' fields), one row
    /// per message; fields a type does not have are empty.
    Csv,
    /// One JSON object per line.
    Json,
}

/// Message ids of `--types` names (case-insensitive); the error names the unknown ones.
pub fn parse_types(list: &[String]) -> Result<Vec<u32>, String> {
    let mut ids = Vec::new();
    let mut unknown = Vec::new();
    for name in list.iter().map(|s| s.trim()).filter(|s| !s.is_empty()) {
        match MavMessage::message_id_from_name(&name.to_ascii_uppercase()) {
            Some(id) => {
                if !ids.contains(&id) {
                    ids.push(id)
                }
            }
            None => unknown.push(name.to_string()),
        }
    }
    if !unknown.is_empty() {
        return Err(format!(
            "--types: unknown message type(s) {} (not in the SMH dialect)",
            unknown.join(", ")
        ));
    }
    if ids.is_empty() {
        return Err("--types: no message type given".into());
    }
    Ok(ids)
}

/// What `log dump` did, for its closing line on stderr.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DumpCounts {
    pub written: u64,
    /// Records of a selected (or, without --types, any known) type the dialect could not decode.
    pub undecodable: u64,
    pub unknown_id: u64,
    pub damage: Damage,
}

fn csv_cell(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Null => String::new(),
        other => other.to_string(),
    }
}

fn csv_row(out: &mut impl Write, cells: &[String]) -> io::Result<()> {
    let mut line = String::new();
    for (i, c) in cells.iter().enumerate() {
        if i > 0 {
            line.push(',');
        }
        if c.contains([',', '"', '\n', '\r']) {
            line.push('"');
            line.push_str(&c.replace('"', "\"\""));
            line.push('"');
        } else {
            line.push_str(c);
        }
    }
    line.push('\n');
    out.write_all(line.as_bytes())
}

/// The CSV columns of `log dump`: the fields of the selected types in the order given, or of
/// the types in the log by id.
fn csv_columns(buf: &[u8], types: Option<&[u32]>) -> Vec<String> {
    let ids: Vec<u32> = match types {
        Some(t) => t.to_vec(),
        None => {
            let mut seen: Vec<u32> = TlogReader::new(buf)
                .filter(|r| r.known)
                .map(|r| r.msgid)
                .collect();
            seen.sort_unstable();
            seen.dedup();
            seen
        }
    };
    let mut columns: Vec<String> = Vec::new();
    for id in ids {
        if let Some(m) = MavMessage::default_message_from_id(id) {
            for (k, _) in message_fields(&m) {
                if !columns.contains(&k) {
                    columns.push(k);
                }
            }
        }
    }
    columns
}

/// Writes one decoded message of record `r` in `format` (`columns`: the CSV's fields).
fn dump_message(
    out: &mut impl Write,
    format: DumpFormat,
    columns: &[String],
    r: &Record<'_>,
    msg: &MavMessage,
) -> io::Result<()> {
    let t = r.timestamp_us as f64 * 1e-6;
    let fields = message_fields(msg);
    match format {
        DumpFormat::Text => {
            let mut line = format!("{t:.6} {}:{} {} {{", r.sysid, r.compid, msg.message_name());
            for (i, (k, v)) in fields.iter().enumerate() {
                let sep = if i == 0 { "" } else { ", " };
                let _ = write!(line, "{sep}{k}: {v}");
            }
            line.push_str("}\n");
            out.write_all(line.as_bytes())
        }
        DumpFormat::Json => {
            let mut obj = serde_json::Map::new();
            for (k, v) in fields {
                obj.insert(k, v);
            }
            let line = serde_json::json!({
                "timestamp": t,
                "sysid": r.sysid,
                "compid": r.compid,
                "seq": r.seq,
                "version": r.version,
                "signed": r.signed,
                "type": msg.message_name(),
                "fields": obj,
            });
            out.write_all(line.to_string().as_bytes())?;
            out.write_all(b"\n")
        }
        DumpFormat::Csv => {
            let mut cells = vec![
                format!("{t:.6}"),
                msg.message_name().to_string(),
                r.sysid.to_string(),
                r.compid.to_string(),
            ];
            cells.extend(columns.iter().map(|c| {
                fields
                    .iter()
                    .find(|(k, _)| k == c)
                    .map_or_else(String::new, |(_, v)| csv_cell(v))
            }));
            csv_row(out, &cells)
        }
    }
}

/// Writes the decoded messages of `buf` (of the `types` ids, or all known ones) to `out`.
pub fn dump(
    buf: &[u8],
    types: Option<&[u32]>,
    format: DumpFormat,
    out: &mut impl Write,
) -> io::Result<DumpCounts> {
    let selected = |id: u32| types.is_none_or(|t| t.contains(&id));
    let mut counts = DumpCounts::default();
    let mut columns: Vec<String> = Vec::new();
    if format == DumpFormat::Csv {
        columns = csv_columns(buf, types);
        let mut header: Vec<String> = ["timestamp", "type", "sysid", "compid"]
            .map(String::from)
            .to_vec();
        header.extend(columns.iter().cloned());
        csv_row(out, &header)?;
    }
    let mut reader = TlogReader::new(buf);
    for r in reader.by_ref() {
        if !r.known || !selected(r.msgid) {
            continue;
        }
        let Some(msg) = r.decode() else {
            counts.undecodable += 1;
            continue;
        };
        dump_message(out, format, &columns, &r, &msg)?;
        counts.written += 1;
    }
    out.flush()?;
    counts.unknown_id = reader.unknown_id;
    counts.damage = reader.damage;
    Ok(counts)
}

// --------------------------------------------------------------------------- plot

/// Time series of one vehicle, paper frame, time in seconds of the vehicle's `time_boot_ms`.
#[derive(Clone, Debug, Default)]
pub struct FlightSeries {
    pub sysid: u8,
    /// LOCAL_POSITION_NED -> paper (x, y, z).
    pub pos: Vec<(f64, [f64; 3])>,
    /// POSITION_TARGET_LOCAL_NED (or SET_POSITION_TARGET_LOCAL_NED to this system) -> paper.
    pub setpoint: Vec<(f64, [f64; 3])>,
    /// Which message the setpoints came from.
    pub setpoint_source: Option<&'static str>,
    /// ATTITUDE -> paper (phi, theta, psi) [rad].
    pub eta: Vec<(f64, [f64; 3])>,
    /// SMH_CONTROLLER (phi_ref, theta_ref, psi_ref) [rad] (already paper frame).
    pub eta_ref: Vec<(f64, [f64; 3])>,
    /// SMH_ACTUATORS applied (T1, l_x, l_y, M_psi).
    pub inputs: Vec<(f64, [f64; 4])>,
    /// SMH_ACTUATORS commanded (T1, l_x, l_y, M_psi).
    pub inputs_cmd: Vec<(f64, [f64; 4])>,
    /// What the lines came from (a tlog's messages, a ULog's topics).
    pub labels: PlotLabels,
}

/// The legend's names of a [`FlightSeries`]'s sources and its time axis.
#[derive(Clone, Copy, Debug)]
pub struct PlotLabels {
    pub position: &'static str,
    pub attitude: &'static str,
    pub attitude_ref: &'static str,
    pub time: &'static str,
}

impl Default for PlotLabels {
    /// A tlog's.
    fn default() -> Self {
        PlotLabels {
            position: "LOCAL_POSITION_NED",
            attitude: "ATTITUDE",
            attitude_ref: "SMH_CONTROLLER reference",
            time: "t [s] (vehicle time_boot_ms)",
        }
    }
}

/// Bits of POSITION_TARGET_*'s type_mask that ignore x, y, z.
const IGNORE_POSITION: u16 = 0x7;

/// The system to plot: the first HEARTBEAT of a vehicle (not a GCS, a real autopilot), else
/// the first LOCAL_POSITION_NED's sender.
pub fn vehicle_sysid(buf: &[u8]) -> Option<u8> {
    use smh_dialect::smh::{MavAutopilot, MavType};
    let mut first_pos = None;
    for r in TlogReader::new(buf) {
        match r.msgid {
            HEARTBEAT_DATA::ID => {
                if let Some(MavMessage::HEARTBEAT(h)) = r.decode() {
                    if h.mavtype != MavType::MAV_TYPE_GCS
                        && h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
                    {
                        return Some(r.sysid);
                    }
                }
            }
            LOCAL_POSITION_NED_DATA::ID if first_pos.is_none() => first_pos = Some(r.sysid),
            _ => {}
        }
    }
    first_pos
}

/// Collects the plot's series of system `sysid`.
pub fn flight_series(buf: &[u8], sysid: u8) -> FlightSeries {
    use smh_firmware::frames::{paper_attitude_from_ned, paper_from_ned, NedAttitude};
    let v3 = |x: f32, y: f32, z: f32| {
        let p = paper_from_ned(&nalgebra::Vector3::new(x, y, z));
        [p.x as f64, p.y as f64, p.z as f64]
    };
    let mut s = FlightSeries {
        sysid,
        ..FlightSeries::default()
    };
    let mut set_targets = Vec::new();
    // The latest (tlog timestamp, vehicle time) pair, to put a GCS's setpoints on the
    // vehicle's clock.
    let mut clock: Option<(u64, f64)> = None;
    let boot = |ms: u32| ms as f64 * 1e-3;
    for r in TlogReader::new(buf) {
        // A GCS's setpoints for `sysid` (any sender), the vehicle's own telemetry.
        let wanted = match r.msgid {
            SET_POSITION_TARGET_LOCAL_NED_DATA::ID => true,
            ATTITUDE_DATA::ID
            | LOCAL_POSITION_NED_DATA::ID
            | POSITION_TARGET_LOCAL_NED_DATA::ID
            | SMH_ACTUATORS_DATA::ID
            | SMH_CONTROLLER_DATA::ID => r.sysid == sysid,
            _ => false,
        };
        if !wanted {
            continue;
        }
        let Some(msg) = r.decode() else { continue };
        if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = &msg {
            if m.target_system == sysid && m.type_mask.bits() & IGNORE_POSITION == 0 {
                if let Some((ts0, t0)) = clock {
                    let t = t0 + (r.timestamp_us as f64 - ts0 as f64) * 1e-6;
                    set_targets.push((t, v3(m.x, m.y, m.z)));
                }
            }
            continue;
        }
        match msg {
            MavMessage::LOCAL_POSITION_NED(m) => {
                clock = Some((r.timestamp_us, boot(m.time_boot_ms)));
                s.pos.push((boot(m.time_boot_ms), v3(m.x, m.y, m.z)));
            }
            MavMessage::POSITION_TARGET_LOCAL_NED(m)
                if m.type_mask.bits() & IGNORE_POSITION == 0 =>
            {
                s.setpoint.push((boot(m.time_boot_ms), v3(m.x, m.y, m.z)));
            }
            MavMessage::ATTITUDE(m) => {
                clock = Some((r.timestamp_us, boot(m.time_boot_ms)));
                let (eta, _) = paper_attitude_from_ned(&NedAttitude {
                    roll: m.roll,
                    pitch: m.pitch,
                    yaw: m.yaw,
                    rollspeed: m.rollspeed,
                    pitchspeed: m.pitchspeed,
                    yawspeed: m.yawspeed,
                });
                s.eta.push((
                    boot(m.time_boot_ms),
                    [eta.x as f64, eta.y as f64, eta.z as f64],
                ));
            }
            MavMessage::SMH_CONTROLLER(m) => {
                s.eta_ref.push((
                    boot(m.time_boot_ms),
                    [m.phi_ref as f64, m.theta_ref as f64, m.psi_ref as f64],
                ));
            }
            MavMessage::SMH_ACTUATORS(m) => {
                let t = boot(m.time_boot_ms);
                s.inputs
                    .push((t, [m.t1, m.l_x, m.l_y, m.m_psi].map(|v| v as f64)));
                s.inputs_cmd.push((
                    t,
                    [m.t1_cmd, m.l_x_cmd, m.l_y_cmd, m.m_psi_cmd].map(|v| v as f64),
                ));
            }
            _ => {}
        }
    }
    if !s.setpoint.is_empty() {
        s.setpoint_source = Some("POSITION_TARGET_LOCAL_NED");
    } else if !set_targets.is_empty() {
        s.setpoint = set_targets;
        s.setpoint_source = Some("SET_POSITION_TARGET_LOCAL_NED");
    }
    s
}

/// A panel of the flight's lines (non-finite values already left out), both axes fitted.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    name: &str,
    x_desc: &str,
    lines: &[Line],
) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let x_range = bounds(lines.iter().flat_map(|l| l.2.iter().map(|p| p.0)));
    let caption = if lines.iter().all(|l| l.2.is_empty()) {
        format!("{name} (not in the log)")
    } else {
        name.to_string()
    };
    line_panel(area, &caption, Some(x_desc), x_range, lines)
}

fn finite(points: impl Iterator<Item = (f64, f64)>) -> Vec<(f64, f64)> {
    points
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect()
}

/// One of a flight's panels: its name, its x axis and its lines.
pub struct FlightPanel<'a> {
    pub name: &'static str,
    pub x_desc: &'a str,
    pub lines: Vec<Line<'a>>,
}

/// The paper's panels of a recorded flight, in plot order (the layout of
/// [`crate::runs::report::plot_run`]): x, y, z against the setpoints, phi, theta, psi against
/// the controller's references, T1, l_x, l_y, M_psi, and a top view.
pub fn flight_panels(s: &FlightSeries) -> Vec<FlightPanel<'_>> {
    let t_desc = s.labels.time;
    let col =
        |v: &[(f64, [f64; 3])], i: usize, k: f64| finite(v.iter().map(|(t, a)| (*t, a[i] * k)));
    let col4 = |v: &[(f64, [f64; 4])], i: usize| finite(v.iter().map(|(t, a)| (*t, a[i])));
    let sp_label = s.setpoint_source.unwrap_or("setpoint");
    let mut out = Vec::with_capacity(11);
    for (i, name) in ["x [m]", "y [m]", "z [m]"].into_iter().enumerate() {
        out.push(FlightPanel {
            name,
            x_desc: t_desc,
            lines: vec![
                (s.labels.position, BLUE, col(&s.pos, i, 1.0)),
                (sp_label, RED, col(&s.setpoint, i, 1.0)),
            ],
        });
    }
    let deg = 180.0 / std::f64::consts::PI;
    for (i, name) in ["phi [deg]", "theta [deg]", "psi [deg]"]
        .into_iter()
        .enumerate()
    {
        out.push(FlightPanel {
            name,
            x_desc: t_desc,
            lines: vec![
                (s.labels.attitude, BLUE, col(&s.eta, i, deg)),
                (s.labels.attitude_ref, RED, col(&s.eta_ref, i, deg)),
            ],
        });
    }
    for (i, name) in ["T1 [N]", "l_x [m]", "l_y [m]", "M_psi [N m]"]
        .into_iter()
        .enumerate()
    {
        out.push(FlightPanel {
            name,
            x_desc: t_desc,
            lines: vec![
                ("applied", BLACK, col4(&s.inputs, i)),
                ("commanded", RED, col4(&s.inputs_cmd, i)),
            ],
        });
    }
    let xy = |v: &[(f64, [f64; 3])]| finite(v.iter().map(|(_, a)| (a[0], a[1])));
    out.push(FlightPanel {
        name: "top view: y [m] against x [m]",
        x_desc: "x [m]",
        lines: vec![
            (s.labels.position, BLUE, xy(&s.pos)),
            (sp_label, RED, xy(&s.setpoint)),
        ],
    });
    out
}

/// Draws [`flight_panels`] into one SVG, four rows of three under `title`.
pub fn plot_flight(s: &FlightSeries, title: &str, path: &Path) -> PlotResult {
    let root = SVGBackend::new(path, (1500, 1600)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, body) = root.split_vertically(40);
    top.titled(title, ("sans-serif", 22))?;
    let areas = body.split_evenly((4, 3));
    for (p, area) in flight_panels(s).iter().zip(&areas) {
        panel(area, p.name, p.x_desc, &p.lines)?;
    }
    root.present()?;
    Ok(())
}

/// One panel alone as an SVG document (the HTML report draws each on its own).
pub fn panel_svg(p: &FlightPanel) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        panel(&root, p.name, p.x_desc, &p.lines).map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use smh_dialect::smh::{HEARTBEAT_DATA, SMH_ACTUATORS_DATA};
    use smh_dialect::{write_v1_msg, write_v2_msg, MavHeader};

    fn frame(seq: u8, v1: bool, msg: &MavMessage) -> Vec<u8> {
        let h = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        };
        let mut w = Vec::new();
        if v1 {
            write_v1_msg(&mut w, h, msg).unwrap();
        } else {
            write_v2_msg(&mut w, h, msg).unwrap();
        }
        w
    }

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    fn tlog(frames: &[Vec<u8>]) -> Vec<u8> {
        let mut out = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            out.extend((1_700_000_000_000_000u64 + i as u64 * 1000).to_be_bytes());
            out.extend(f);
        }
        out
    }

    #[test]
    fn crc_matches_mavlink_core() {
        let data: Vec<u8> = (0..300u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for n in 0..=data.len() {
            assert_eq!(
                mavlink_crc(&data[..n], 50),
                smh_dialect::calculate_crc(&data[..n], 50)
            );
        }
    }

    #[test]
    fn reads_v1_v2_and_counts_sequence_losses() {
        let act = MavMessage::SMH_ACTUATORS(SMH_ACTUATORS_DATA {
            t1: 19.5,
            ..SMH_ACTUATORS_DATA::DEFAULT
        });
        let log = tlog(&[
            frame(0, false, &hb()),
            frame(1, true, &hb()),
            frame(4, false, &act),
        ]);
        let st = stats("t", &log);
        assert_eq!((st.records, st.v1, st.v2, st.signed), (3, 1, 2, 0));
        assert_eq!(st.components.len(), 1);
        assert_eq!(st.components[0].seq_losses, 2);
        assert_eq!(st.damage, Damage::default());
        let recs: Vec<_> = TlogReader::new(&log).collect();
        let Some(MavMessage::SMH_ACTUATORS(a)) = recs[2].decode() else {
            panic!("SMH_ACTUATORS decodes")
        };
        assert_eq!(a.t1, 19.5);
    }

    #[test]
    fn garbage_between_records_is_skipped_and_counted() {
        let frames: Vec<Vec<u8>> = (0..10).map(|i| frame(i, false, &hb())).collect();
        let clean = tlog(&frames);
        let rec = 8 + frames[0].len();
        let mut bad = clean[..3 * rec].to_vec();
        bad.extend([0xFD, 0x55, 0xFE, 0x00, 0x01]);
        bad.extend(&clean[3 * rec..]);
        let st = stats("t", &bad);
        assert_eq!(st.records, 10);
        assert_eq!(st.damage.garbage_runs, 1);
        assert_eq!(st.damage.skipped_bytes, 5);
        // A flipped payload byte: that record's CRC fails, the rest is read.
        let mut flipped = clean.clone();
        flipped[5 * rec + 8 + 12] ^= 0xFF;
        let st = stats("t", &flipped);
        assert_eq!((st.records, st.damage.bad_crc), (9, 1));
        assert_eq!(st.components[0].seq_losses, 1);
        // A cut tail.
        let st = stats("t", &clean[..clean.len() - 3]);
        assert_eq!((st.records, st.damage.truncated_tail), (9, 1));
        assert_eq!(st.damage.skipped_bytes, rec as u64 - 3);
    }

    #[test]
    fn no_input_panics() {
        let frames: Vec<Vec<u8>> = (0..6).map(|i| frame(i, i % 2 == 0, &hb())).collect();
        let clean = tlog(&frames);
        for i in 0..=clean.len() {
            for part in [&clean[..i], &clean[i..]] {
                let st = stats("t", part);
                assert_eq!(
                    st.damage.skipped_bytes
                        + TlogReader::new(part)
                            .map(|r| 8 + r.frame.len() as u64)
                            .sum::<u64>(),
                    part.len() as u64
                );
            }
        }
        // Pseudo-random bytes, rich in magic bytes.
        let mut x = 0x1234_5678u32;
        let noise: Vec<u8> = (0..200_000)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                match x % 7 {
                    0 => 0xFD,
                    1 => 0xFE,
                    _ => (x >> 8) as u8,
                }
            })
            .collect();
        let st = stats("t", &noise);
        assert!(st.records < 10);
        let mut sink = Vec::new();
        dump(&noise, None, DumpFormat::Json, &mut sink).unwrap();
    }

    #[test]
    fn types_are_parsed_and_unknown_ones_named() {
        assert_eq!(
            parse_types(&["heartbeat".into(), "SMH_ACTUATORS".into()]).unwrap(),
            [0, 52800]
        );
        let e = parse_types(&["HEARTBEAT".into(), "NOPE".into(), "BAD2".into()]).unwrap_err();
        assert!(e.contains("NOPE, BAD2"), "{e}");
    }
}
