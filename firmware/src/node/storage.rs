//! The node's persistent data as records ([`crate::storage`]): the parameters and the mission,
//! fence and rally plans, saved into a caller's buffer and loaded back through the same checks
//! PARAM_SET and a mission upload go through, so a stored record can never install what the
//! links would refuse. The node keeps no storage state: a caller that wants to know whether
//! something changed encodes the records and compares them with what it last saved.
//!
//! Payloads (little-endian):
//! - parameters: `count: u16`, then per parameter `name_len: u8` (1..=16), the name,
//!   `MAV_PARAM_TYPE: u8` and the value as PARAM_SET carries it (4 bytes; INT32 bit-copied).
//!   Stored by name, so a table that gained or lost parameters loads the rest.
//! - plans: per plan `MAV_MISSION_TYPE: u8`, `count: u16`, then `count` items of
//!   [`ITEM_LEN`] bytes: command u16, frame u8, autocontinue u8, param1..4 f32, x i32, y i32,
//!   z f32 (the fields a download returns).

use super::Node;
use crate::link::SecretKey;
use crate::mission::{Item, MissionResult, MissionType, MAX_CAPACITY};
use crate::params::{self, PARAMS};
use crate::storage::{
    decode_record_of, plan_name, seal_record, Loaded, ParamsLoad, PlansLoad, RecordKind,
    StorageError, HEADER_LEN, ITEM_LEN,
};
use smh_dialect::smh::MavSeverity;

/// Appends to a payload, refusing to run past the buffer.
struct Writer<'a> {
    buf: &'a mut [u8],
    len: usize,
}

impl Writer<'_> {
    fn bytes(&mut self, b: &[u8]) -> Result<(), StorageError> {
        let end = self.len + b.len();
        self.buf
            .get_mut(self.len..end)
            .ok_or(StorageError::BufferTooSmall)?
            .copy_from_slice(b);
        self.len = end;
        Ok(())
    }
}

/// Reads a payload; every read past its end is [`StorageError::BadPayload`].
struct Reader<'a> {
    bytes: &'a [u8],
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], StorageError> {
        if n > self.bytes.len() {
            return Err(StorageError::BadPayload);
        }
        let (head, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(head)
    }

    fn u8(&mut self) -> Result<u8, StorageError> {
        Ok(self.take(1)?[0])
    }

    fn u16(&mut self) -> Result<u16, StorageError> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self) -> Result<u32, StorageError> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }
}

/// One stored parameter.
struct StoredParam<'a> {
    name: &'a [u8],
    mav_type: u8,
    wire: f32,
}

fn read_param<'a>(r: &mut Reader<'a>) -> Result<StoredParam<'a>, StorageError> {
    let n = r.u8()? as usize;
    if !(1..=16).contains(&n) {
        return Err(StorageError::BadPayload);
    }
    Ok(StoredParam {
        name: r.take(n)?,
        mav_type: r.u8()?,
        wire: f32::from_bits(r.u32()?),
    })
}

/// The stored parameters, after checking the whole payload's layout.
fn stored_params(payload: &[u8]) -> Result<(u16, Reader<'_>), StorageError> {
    let mut r = Reader { bytes: payload };
    let count = r.u16()?;
    let entries = Reader { bytes: r.bytes };
    for _ in 0..count {
        read_param(&mut r)?;
    }
    if !r.is_empty() {
        return Err(StorageError::BadPayload);
    }
    Ok((count, entries))
}

fn write_item(w: &mut Writer<'_>, it: &Item) -> Result<(), StorageError> {
    let mut b = [0u8; ITEM_LEN];
    b[0..2].copy_from_slice(&it.command.to_le_bytes());
    b[2] = it.frame;
    b[3] = it.autocontinue;
    for (i, p) in it.params.iter().enumerate() {
        b[4 + 4 * i..8 + 4 * i].copy_from_slice(&p.to_bits().to_le_bytes());
    }
    b[20..24].copy_from_slice(&it.x.to_le_bytes());
    b[24..28].copy_from_slice(&it.y.to_le_bytes());
    b[28..32].copy_from_slice(&it.z.to_bits().to_le_bytes());
    w.bytes(&b)
}

fn read_item(r: &mut Reader<'_>) -> Result<Item, StorageError> {
    let b = r.take(ITEM_LEN)?;
    let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    let f = |i: usize| f32::from_bits(u32_at(i));
    Ok(Item {
        command: u16::from_le_bytes([b[0], b[1]]),
        frame: b[2],
        autocontinue: b[3],
        params: [f(4), f(8), f(12), f(16)],
        x: u32_at(20) as i32,
        y: u32_at(24) as i32,
        z: f(28),
    })
}

/// The plan sections of a payload, after checking its layout: each type at most once, every
/// count's items present, nothing after them.
fn check_plans_layout(payload: &[u8]) -> Result<(), StorageError> {
    let mut r = Reader { bytes: payload };
    let mut seen = [false; 3];
    while !r.is_empty() {
        let t = MissionType::from_wire(r.u8()?).ok_or(StorageError::BadPayload)?;
        if core::mem::replace(&mut seen[t.index()], true) {
            return Err(StorageError::BadPayload);
        }
        let n = r.u16()? as usize;
        r.take(n * ITEM_LEN)?;
    }
    Ok(())
}

/// A STATUSTEXT built from pieces (at most 50 bytes, cut there).
struct Text {
    buf: [u8; 50],
    len: usize,
}

impl Text {
    fn new() -> Self {
        Text {
            buf: [0; 50],
            len: 0,
        }
    }

    fn byte(&mut self, b: u8) {
        if let Some(slot) = self.buf.get_mut(self.len) {
            *slot = b;
            self.len += 1;
        }
    }

    fn push(&mut self, s: &str) -> &mut Self {
        for &b in s.as_bytes() {
            self.byte(b);
        }
        self
    }

    fn num(&mut self, v: u16) -> &mut Self {
        let mut digits = [0u8; 5];
        let mut n = 0;
        let mut v = v;
        while n == 0 || v > 0 {
            digits[n] = b'0' + (v % 10) as u8;
            n += 1;
            v /= 10;
        }
        for &d in digits[..n].iter().rev() {
            self.byte(d);
        }
        self
    }

    fn as_str(&self) -> &str {
        core::str::from_utf8(&self.buf[..self.len]).unwrap_or("Stored data")
    }
}

/// How far the persisted signing clock can be behind the running one when the vehicle stops
/// without a clean shutdown [us]: the record is due every 5 min
/// ([`super::signing::PERSIST_INTERVAL`]) and the hosts poll their records once a second.
pub const SIGNING_SAVE_INTERVAL_US: u64 = 1_000_000 + super::signing::PERSIST_INTERVAL * 10;

impl<const Q: usize> Node<Q> {
    /// Encodes the record of `kind` into `out` (at least [`RecordKind::max_len`] bytes);
    /// returns its length.
    pub fn save_record(&self, kind: RecordKind, out: &mut [u8]) -> Result<usize, StorageError> {
        match kind {
            RecordKind::Params => self.save_params(out),
            RecordKind::Plans => self.save_plans(out),
            RecordKind::Signing => self.save_signing(out),
        }
    }

    /// Loads a record of `kind` (the whole record, as a storage returned it). On an error
    /// nothing changes and a STATUSTEXT tells the ground station the vehicle runs on what it
    /// had (its defaults at boot).
    pub fn load_record(&mut self, kind: RecordKind, record: &[u8]) -> Result<Loaded, StorageError> {
        match kind {
            RecordKind::Params => self.load_params(record).map(Loaded::Params),
            RecordKind::Plans => self.load_plans(record).map(Loaded::Plans),
            RecordKind::Signing => self
                .load_signing(record)
                .map(|keyed| Loaded::Signing { keyed }),
        }
    }

    /// Queues the STATUSTEXT (error) saying the stored `kind` is unusable and why: what the
    /// load functions send on a bad record, and what a caller sends when its storage failed
    /// (or again when a ground station appears after boot).
    pub fn report_storage_error(&mut self, kind: RecordKind, e: StorageError) {
        let mut t = Text::new();
        t.push("Stored ")
            .push(kind.name())
            .push(" bad (")
            .push(e.as_str())
            .push("): defaults");
        self.status_text(MavSeverity::MAV_SEVERITY_ERROR, t.as_str());
    }

    /// The signing record: the key (all zero without one) and the signing clock. The clock
    /// moves all the time, so a host comparing bytes saves it at its polling interval.
    pub fn save_signing(&self, out: &mut [u8]) -> Result<usize, StorageError> {
        let mut payload = [0u8; 41];
        if let Some(r) = self.signing_record() {
            payload[..32].copy_from_slice(r.key.bytes());
            payload[32..40].copy_from_slice(&r.timestamp.to_le_bytes());
        }
        payload[40] = u8::from(self.signing.shutdown);
        crate::storage::encode_record(RecordKind::Signing, &payload, out)
    }

    /// Loads a signing record; returns whether it held a key. The clock restarts 60 s past
    /// the stored one ([`super::signing::restore_margin`]), plus [`SIGNING_SAVE_INTERVAL_US`]
    /// unless the record was written at shutdown (then the stored clock is exact), so frames
    /// accepted before the restart are stale after it, while a client on the real clock
    /// restarting later than that is not. A bad record changes nothing.
    pub fn load_signing(&mut self, record: &[u8]) -> Result<bool, StorageError> {
        let checked = decode_record_of(RecordKind::Signing, record).and_then(|p| {
            let key: [u8; 32] = p
                .get(..32)
                .and_then(|k| k.try_into().ok())
                .ok_or(StorageError::BadPayload)?;
            let ts: [u8; 8] = p
                .get(32..40)
                .and_then(|t| t.try_into().ok())
                .ok_or(StorageError::BadPayload)?;
            if p.len() != 41 || p[40] > 1 {
                return Err(StorageError::BadPayload);
            }
            Ok((SecretKey::new(key), u64::from_le_bytes(ts), p[40] == 1))
        });
        match checked {
            Ok((key, _, _)) if key.is_zero() => Ok(false),
            Ok((key, timestamp, at_shutdown)) => {
                let interval = if at_shutdown {
                    0
                } else {
                    SIGNING_SAVE_INTERVAL_US
                };
                let margin = super::signing::restore_margin(interval);
                self.restore_signing(&super::signing::SigningRecord { key, timestamp }, margin);
                Ok(true)
            }
            Err(e) => {
                self.report_storage_error(RecordKind::Signing, e);
                Err(e)
            }
        }
    }

    /// Says the host is about to write its records for the last time (clean shutdown): the
    /// signing record then marks its clock exact, and the restored clock needs no save
    /// interval of margin.
    pub fn prepare_shutdown(&mut self) {
        self.signing.persist_now();
    }

    /// The parameter record: every parameter of the table by name, type and value.
    pub fn save_params(&self, out: &mut [u8]) -> Result<usize, StorageError> {
        let body = out
            .get_mut(HEADER_LEN..)
            .ok_or(StorageError::BufferTooSmall)?;
        let mut w = Writer { buf: body, len: 0 };
        w.bytes(&(PARAMS.len() as u16).to_le_bytes())?;
        for (i, def) in super::param_table().iter().enumerate() {
            let value = self.settings.get(i).unwrap_or(0.0);
            let name = def.name.as_bytes();
            w.bytes(&[name.len() as u8])?;
            w.bytes(name)?;
            w.bytes(&[def.kind.mav_type()])?;
            w.bytes(&params::to_wire(def, value).to_bits().to_le_bytes())?;
        }
        let len = w.len;
        seal_record(RecordKind::Params, out, len)
    }

    /// Loads a parameter record as a series of PARAM_SETs: each stored value goes through the
    /// table's checks ([`crate::params::Settings::set`]), then the settings are applied as
    /// PARAM_SET applies them. Names the table does not know and values it refuses are
    /// skipped and counted (a STATUSTEXT warns); the rest is loaded. Values that depend on
    /// each other (a thrust floor above the default ceiling) are retried until no more go in.
    /// A bad record changes nothing.
    pub fn load_params(&mut self, record: &[u8]) -> Result<ParamsLoad, StorageError> {
        let checked = decode_record_of(RecordKind::Params, record).and_then(stored_params);
        let (count, entries) = match checked {
            Ok(v) => v,
            Err(e) => {
                self.report_storage_error(RecordKind::Params, e);
                return Err(e);
            }
        };
        let mut settings = self.settings;
        let mut last_refused = u16::MAX;
        let result = loop {
            let mut pass = ParamsLoad::default();
            let mut r = Reader {
                bytes: entries.bytes,
            };
            for _ in 0..count {
                let Ok(p) = read_param(&mut r) else {
                    break; // checked above
                };
                match params::find(p.name) {
                    None => pass.unknown += 1,
                    Some(i) => match settings.set(i, p.wire, p.mav_type) {
                        Ok(_) => pass.applied += 1,
                        Err(_) => pass.refused += 1,
                    },
                }
            }
            if pass.refused == 0 || pass.refused >= last_refused {
                break pass;
            }
            last_refused = pass.refused;
        };
        self.settings = settings;
        self.apply_settings();
        if result.refused > 0 || result.unknown > 0 {
            let mut t = Text::new();
            t.push("Stored params: ")
                .num(result.refused)
                .push(" refused, ")
                .num(result.unknown)
                .push(" unknown, skipped");
            self.status_text(MavSeverity::MAV_SEVERITY_WARNING, t.as_str());
        }
        Ok(result)
    }

    /// The plan record: the mission, fence and rally plans in force, every item as a download
    /// returns it.
    pub fn save_plans(&self, out: &mut [u8]) -> Result<usize, StorageError> {
        let body = out
            .get_mut(HEADER_LEN..)
            .ok_or(StorageError::BufferTooSmall)?;
        let mut w = Writer { buf: body, len: 0 };
        let plans = self.missions.plans();
        for t in MissionType::ALL {
            let items = plans.items(t);
            w.bytes(&[t as u8])?;
            w.bytes(&(items.len() as u16).to_le_bytes())?;
            for it in items {
                write_item(&mut w, it)?;
            }
        }
        let len = w.len;
        seal_record(RecordKind::Plans, out, len)
    }

    /// Loads a plan record: each stored plan goes through the checks of an upload (capacity,
    /// every item, the whole plan) and replaces the plan in force only if it passes; a refused
    /// plan keeps the one in force and a STATUSTEXT warns. A plan type missing from the record
    /// is left as it is. Fence and rally take effect at once. A bad record changes nothing.
    /// The result gives each plan's items in force afterwards, or why the stored one was
    /// refused.
    pub fn load_plans(&mut self, record: &[u8]) -> Result<PlansLoad, StorageError> {
        let checked = decode_record_of(RecordKind::Plans, record)
            .and_then(|p| check_plans_layout(p).map(|_| p));
        let payload = match checked {
            Ok(p) => p,
            Err(e) => {
                self.report_storage_error(RecordKind::Plans, e);
                return Err(e);
            }
        };
        let mut result = PlansLoad::default();
        let mut r = Reader { bytes: payload };
        while !r.is_empty() {
            let (Ok(raw), Ok(n)) = (r.u8(), r.u16()) else {
                break; // checked above
            };
            let Some(t) = MissionType::from_wire(raw) else {
                break;
            };
            let mut items: heapless::Vec<Item, MAX_CAPACITY> = heapless::Vec::new();
            let mut fits = true;
            for _ in 0..n {
                match read_item(&mut r) {
                    Ok(it) => fits &= items.push(it).is_ok(),
                    Err(_) => break,
                }
            }
            let outcome = if fits {
                self.missions.install(t, &items)
            } else {
                Err(MissionResult::NoSpace)
            };
            if let Err(e) = outcome {
                result.plans[t.index()] = Err(e);
                let mut text = Text::new();
                text.push("Stored ")
                    .push(plan_name(t))
                    .push(" plan refused by the checks");
                self.status_text(MavSeverity::MAV_SEVERITY_WARNING, text.as_str());
            }
        }
        for t in MissionType::ALL {
            if result.plans[t.index()].is_ok() {
                result.plans[t.index()] = Ok(self.missions.plans().items(t).len() as u16);
            }
        }
        // Rebuilds the fence and the rally points now (the transfer timers have nothing to do
        // at boot).
        self.mission_tick();
        Ok(result)
    }
}
