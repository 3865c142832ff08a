//! Persistent vehicle data: the record format the parameters and the plans are stored in, the
//! [`Storage`] a board implements (a flash sector on real hardware, RAM under QEMU; a directory
//! in the SITL) and [`RamStorage`].
//!
//! A record, all integers little-endian:
//!
//! | bytes          | field                                                   |
//! |----------------|---------------------------------------------------------|
//! | 0..4           | magic `SMHD`                                            |
//! | 4              | format version ([`FORMAT_VERSION`])                     |
//! | 5              | record kind ([`RecordKind`])                            |
//! | 6..8           | payload length `n` (u16)                                |
//! | 8..8+n         | payload (its layout belongs to the kind, see `Node`)    |
//! | 8+n..12+n      | CRC32 (IEEE) of bytes 0..8+n                            |
//!
//! A stored record is input like any other: [`decode_record`] checks every byte of it and
//! never panics, and a record refused here leaves the vehicle on its defaults. Saving and
//! loading the node's data: `Node::save_record` / `Node::load_record` (`node/storage.rs`).
//!
//! Adding a kind: a [`RecordKind`] variant (with its name, its place in [`RecordKind::ALL`] and
//! its largest record), a [`Loaded`] variant, and the arms of `Node::save_record` /
//! `Node::load_record`; the storages and the SITL's data directory need nothing else.

use crate::mission::RALLY_CAPACITY;
use crate::mission::{MissionResult, MissionType, FENCE_CAPACITY, MISSION_CAPACITY};
use crate::params::PARAMS;
use core::fmt;

/// The first four bytes of every record.
pub const MAGIC: [u8; 4] = *b"SMHD";
/// The format this code writes and reads.
pub const FORMAT_VERSION: u8 = 1;
/// Magic, version, kind, payload length.
pub const HEADER_LEN: usize = 8;
/// The CRC32 after the payload.
pub const CRC_LEN: usize = 4;
/// A record's bytes besides its payload.
pub const OVERHEAD: usize = HEADER_LEN + CRC_LEN;
/// The largest payload the length field can say.
pub const MAX_PAYLOAD: usize = u16::MAX as usize;

/// Bytes of one stored parameter at most: name length, name (16), MAV_PARAM_TYPE, value.
pub const PARAM_ENTRY_MAX: usize = 1 + 16 + 1 + 4;
/// The largest parameter record: a count, then every parameter of the table.
pub const PARAMS_RECORD_MAX: usize = OVERHEAD + 2 + PARAMS.len() * PARAM_ENTRY_MAX;
/// Bytes of one stored plan item.
pub const ITEM_LEN: usize = 32;
/// The largest plan record: per plan its type and count, then its items.
pub const PLANS_RECORD_MAX: usize =
    OVERHEAD + 3 * 3 + (MISSION_CAPACITY + FENCE_CAPACITY + RALLY_CAPACITY) * ITEM_LEN;
/// The largest record of any kind (a buffer that fits every one).
pub const MAX_RECORD_LEN: usize = if PARAMS_RECORD_MAX > PLANS_RECORD_MAX {
    PARAMS_RECORD_MAX
} else {
    PLANS_RECORD_MAX
};
// Every record the firmware writes fits the length field.
const _: () = assert!(MAX_RECORD_LEN <= OVERHEAD + MAX_PAYLOAD);

/// A signing record: the key, the timestamp and a flags byte (bit 0: saved at shutdown).
pub const SIGNING_RECORD_LEN: usize = OVERHEAD + 32 + 8 + 1;

/// What a record holds; the byte at offset 5.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum RecordKind {
    /// The parameter table, by name (`Node::save_params`).
    Params = 1,
    /// The mission, fence and rally plans (`Node::save_plans`).
    Plans = 2,
    /// The MAVLink signing key and clock (`Node::save_signing`): 32 key bytes (all zero:
    /// signing off), the u64 timestamp (as PX4's 40-byte key file) and a flags byte (bit 0:
    /// written at shutdown, so the timestamp is exact).
    Signing = 3,
}

impl RecordKind {
    /// Every kind, in the order they are loaded.
    pub const ALL: [RecordKind; 3] = [RecordKind::Params, RecordKind::Plans, RecordKind::Signing];

    pub fn from_u8(v: u8) -> Option<RecordKind> {
        RecordKind::ALL.into_iter().find(|k| *k as u8 == v)
    }

    /// A short name (messages; the SITL's file `<name>.bin`).
    pub fn name(self) -> &'static str {
        match self {
            RecordKind::Params => "params",
            RecordKind::Plans => "plans",
            RecordKind::Signing => "signing",
        }
    }

    /// The largest record of this kind the current firmware writes.
    pub fn max_len(self) -> usize {
        match self {
            RecordKind::Params => PARAMS_RECORD_MAX,
            RecordKind::Plans => PLANS_RECORD_MAX,
            RecordKind::Signing => SIGNING_RECORD_LEN,
        }
    }
}

/// Why a record could not be written, read or used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StorageError {
    /// Not a record (the first four bytes are not [`MAGIC`]).
    BadMagic,
    /// A format version this firmware does not read.
    UnsupportedVersion(u8),
    /// Shorter than its header says (or than a header).
    Truncated,
    /// Longer than its header says.
    TrailingBytes,
    /// The CRC32 does not match: a bit changed somewhere.
    BadChecksum,
    /// A record kind this firmware does not know.
    UnknownKind(u8),
    /// A valid record of another kind than the one asked for.
    WrongKind {
        expected: RecordKind,
        found: RecordKind,
    },
    /// The record is intact but its payload does not parse as its kind's layout.
    BadPayload,
    /// The output or load buffer is too small for the record.
    BufferTooSmall,
    /// A payload longer than [`MAX_PAYLOAD`].
    PayloadTooLarge,
    /// The storage has no room for the record.
    NoSpace,
    /// The medium failed (flash, file system).
    Io,
}

impl StorageError {
    /// A short description (STATUSTEXT, at most 19 characters).
    pub fn as_str(&self) -> &'static str {
        match self {
            StorageError::BadMagic => "bad magic",
            StorageError::UnsupportedVersion(_) => "unsupported version",
            StorageError::Truncated => "truncated",
            StorageError::TrailingBytes => "trailing bytes",
            StorageError::BadChecksum => "bad checksum",
            StorageError::UnknownKind(_) => "unknown kind",
            StorageError::WrongKind { .. } => "wrong kind",
            StorageError::BadPayload => "bad payload",
            StorageError::BufferTooSmall => "buffer too small",
            StorageError::PayloadTooLarge => "payload too large",
            StorageError::NoSpace => "no space",
            StorageError::Io => "I/O error",
        }
    }
}

impl fmt::Display for StorageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StorageError::UnsupportedVersion(v) => {
                write!(
                    f,
                    "unsupported format version {v} (this firmware reads {FORMAT_VERSION})"
                )
            }
            StorageError::UnknownKind(k) => write!(f, "unknown record kind {k}"),
            StorageError::WrongKind { expected, found } => write!(
                f,
                "a {} record where a {} record belongs",
                found.name(),
                expected.name()
            ),
            e => f.write_str(e.as_str()),
        }
    }
}

/// CRC32 (IEEE 802.3: reflected, polynomial 0xEDB88320, initial and final inversion), bitwise:
/// no table, a few hundred bytes at boot and per save.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xEDB8_8320 & mask);
        }
    }
    !crc
}

/// Writes the header and the CRC around a payload of `payload_len` bytes already placed at
/// `out[HEADER_LEN..]`; returns the record's length. Lets a writer build the payload in place
/// (no second buffer).
pub fn seal_record(
    kind: RecordKind,
    out: &mut [u8],
    payload_len: usize,
) -> Result<usize, StorageError> {
    if payload_len > MAX_PAYLOAD {
        return Err(StorageError::PayloadTooLarge);
    }
    let body = HEADER_LEN + payload_len;
    let total = body + CRC_LEN;
    let out = out.get_mut(..total).ok_or(StorageError::BufferTooSmall)?;
    out[..4].copy_from_slice(&MAGIC);
    out[4] = FORMAT_VERSION;
    out[5] = kind as u8;
    out[6..8].copy_from_slice(&(payload_len as u16).to_le_bytes());
    let crc = crc32(&out[..body]);
    out[body..].copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

/// Encodes one record of `kind` around `payload` into `out`; returns its length.
pub fn encode_record(
    kind: RecordKind,
    payload: &[u8],
    out: &mut [u8],
) -> Result<usize, StorageError> {
    if payload.len() > MAX_PAYLOAD {
        return Err(StorageError::PayloadTooLarge);
    }
    out.get_mut(HEADER_LEN..HEADER_LEN + payload.len())
        .ok_or(StorageError::BufferTooSmall)?
        .copy_from_slice(payload);
    seal_record(kind, out, payload.len())
}

/// The length of the record that starts `bytes` (magic and version checked, not the CRC):
/// what a storage reads a record's extent by.
pub fn record_len(bytes: &[u8]) -> Result<usize, StorageError> {
    let n = bytes.len().min(MAGIC.len());
    if bytes[..n] != MAGIC[..n] {
        return Err(StorageError::BadMagic);
    }
    let head = bytes.get(..HEADER_LEN).ok_or(StorageError::Truncated)?;
    if head[4] != FORMAT_VERSION {
        return Err(StorageError::UnsupportedVersion(head[4]));
    }
    Ok(OVERHEAD + u16::from_le_bytes([head[6], head[7]]) as usize)
}

/// Decodes exactly one record (`bytes` is the whole record, nothing after it): its kind and
/// its payload. Every single changed bit is refused (CRC32 over header and payload, exact
/// length).
pub fn decode_record(bytes: &[u8]) -> Result<(RecordKind, &[u8]), StorageError> {
    let total = record_len(bytes)?;
    if bytes.len() < total {
        return Err(StorageError::Truncated);
    }
    if bytes.len() > total {
        return Err(StorageError::TrailingBytes);
    }
    let (body, crc) = bytes.split_at(total - CRC_LEN);
    let stored = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    if crc32(body) != stored {
        return Err(StorageError::BadChecksum);
    }
    let kind = RecordKind::from_u8(body[5]).ok_or(StorageError::UnknownKind(body[5]))?;
    Ok((kind, &body[HEADER_LEN..]))
}

/// [`decode_record`] of a record that must be of kind `expected`.
pub fn decode_record_of(expected: RecordKind, bytes: &[u8]) -> Result<&[u8], StorageError> {
    match decode_record(bytes)? {
        (found, payload) if found == expected => Ok(payload),
        (found, _) => Err(StorageError::WrongKind { expected, found }),
    }
}

/// Where a vehicle keeps its records: one per kind, each replaced whole.
pub trait Storage {
    /// Copies the stored record of `kind` (whole, as [`encode_record`] wrote it) into `buf`
    /// and returns its length; `None` when none is stored. The bytes are not checked here:
    /// the loader decodes them.
    fn load(&mut self, kind: RecordKind, buf: &mut [u8]) -> Result<Option<usize>, StorageError>;
    /// Replaces the record of `kind` with `record`, all or nothing: after a failure (or a power
    /// cut) the old record or the new one is stored, never a mix.
    fn save(&mut self, kind: RecordKind, record: &[u8]) -> Result<(), StorageError>;
}

/// Records kept in `N` bytes of RAM, packed one after the other (the board under QEMU, tests).
#[derive(Clone, Debug)]
pub struct RamStorage<const N: usize> {
    data: [u8; N],
    used: usize,
}

impl<const N: usize> Default for RamStorage<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> RamStorage<N> {
    pub const fn new() -> Self {
        RamStorage {
            data: [0; N],
            used: 0,
        }
    }

    /// Forgets every record (a board's "reset to defaults"; also the way out of corrupt
    /// contents, which [`Storage::save`] refuses to pack behind).
    pub fn clear(&mut self) {
        self.used = 0;
    }

    /// Bytes in use.
    pub fn used(&self) -> usize {
        self.used
    }

    /// The stored bytes (records one after the other).
    pub fn bytes(&self) -> &[u8] {
        self.data.get(..self.used).unwrap_or(&[])
    }

    /// The stored bytes, writable (tests corrupt them; a loader must refuse the result).
    pub fn bytes_mut(&mut self) -> &mut [u8] {
        self.data.get_mut(..self.used).unwrap_or(&mut [])
    }

    /// Start and length of the record of `kind`.
    fn find(&self, kind: RecordKind) -> Result<Option<(usize, usize)>, StorageError> {
        let mut at = 0;
        while at < self.used {
            let rest = self
                .data
                .get(at..self.used)
                .ok_or(StorageError::Truncated)?;
            let len = record_len(rest)?;
            if len > rest.len() {
                return Err(StorageError::Truncated);
            }
            if rest[5] == kind as u8 {
                return Ok(Some((at, len)));
            }
            at += len;
        }
        Ok(None)
    }
}

impl<const N: usize> Storage for RamStorage<N> {
    fn load(&mut self, kind: RecordKind, buf: &mut [u8]) -> Result<Option<usize>, StorageError> {
        let Some((at, len)) = self.find(kind)? else {
            return Ok(None);
        };
        let src = self.data.get(at..at + len).ok_or(StorageError::Truncated)?;
        buf.get_mut(..len)
            .ok_or(StorageError::BufferTooSmall)?
            .copy_from_slice(src);
        Ok(Some(len))
    }

    fn save(&mut self, kind: RecordKind, record: &[u8]) -> Result<(), StorageError> {
        // Only intact records of this kind go in: the packing relies on their headers.
        decode_record_of(kind, record)?;
        let old = self.find(kind)?;
        let old_len = old.map_or(0, |(_, len)| len);
        if self.used - old_len + record.len() > N {
            return Err(StorageError::NoSpace);
        }
        if let Some((at, len)) = old {
            self.data.copy_within(at + len..self.used, at);
            self.used -= len;
        }
        let end = self.used + record.len();
        self.data
            .get_mut(self.used..end)
            .ok_or(StorageError::NoSpace)?
            .copy_from_slice(record);
        self.used = end;
        Ok(())
    }
}

/// What loading the parameter record did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ParamsLoad {
    /// Stored values now in force.
    pub applied: u16,
    /// Stored values the current table refused (type, range, consistency): skipped.
    pub refused: u16,
    /// Stored names the current table does not have: skipped.
    pub unknown: u16,
}

impl fmt::Display for ParamsLoad {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} parameters", self.applied)?;
        if self.refused > 0 {
            write!(f, ", {} refused", self.refused)?;
        }
        if self.unknown > 0 {
            write!(f, ", {} unknown", self.unknown)?;
        }
        Ok(())
    }
}

/// What loading the plan record did: per plan ([`MissionType`] index) the items now in force,
/// or why the checks refused the stored plan (the plan in force was kept).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlansLoad {
    pub plans: [Result<u16, MissionResult>; 3],
}

impl Default for PlansLoad {
    fn default() -> Self {
        PlansLoad { plans: [Ok(0); 3] }
    }
}

impl PlansLoad {
    /// Stored plans the checks refused.
    pub fn refused(&self) -> usize {
        self.plans.iter().filter(|p| p.is_err()).count()
    }
}

/// The name of a plan type in messages.
pub fn plan_name(t: MissionType) -> &'static str {
    match t {
        MissionType::Mission => "mission",
        MissionType::Fence => "fence",
        MissionType::Rally => "rally",
    }
}

impl fmt::Display for PlansLoad {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, t) in MissionType::ALL.into_iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            match self.plans[i] {
                Ok(n) => write!(f, "{} {n} items", plan_name(t))?,
                Err(e) => write!(f, "{} refused ({e:?})", plan_name(t))?,
            }
        }
        Ok(())
    }
}

/// What loading one record did (`Node::load_record`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Loaded {
    Params(ParamsLoad),
    Plans(PlansLoad),
    /// A signing record: whether it held a key (signing on).
    Signing {
        keyed: bool,
    },
}

impl Loaded {
    /// Whether something stored was skipped or refused (a warning is due).
    pub fn skipped_any(&self) -> bool {
        match self {
            Loaded::Params(p) => p.refused > 0 || p.unknown > 0,
            Loaded::Plans(p) => p.refused() > 0,
            Loaded::Signing { .. } => false,
        }
    }
}

impl fmt::Display for Loaded {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Loaded::Params(p) => p.fmt(f),
            Loaded::Plans(p) => p.fmt(f),
            Loaded::Signing { keyed: true } => f.write_str("signing key"),
            Loaded::Signing { keyed: false } => f.write_str("signing off"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(kind: RecordKind, payload: &[u8]) -> ([u8; 64], usize) {
        let mut out = [0u8; 64];
        let n = encode_record(kind, payload, &mut out).unwrap();
        (out, n)
    }

    #[test]
    fn crc32_is_the_ieee_one() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }

    #[test]
    fn round_trip_keeps_kind_and_payload() {
        for kind in RecordKind::ALL {
            for payload in [&b""[..], b"x", b"some payload bytes \x00\xff"] {
                let (out, n) = record(kind, payload);
                assert_eq!(n, OVERHEAD + payload.len());
                assert_eq!(&out[..4], b"SMHD");
                assert_eq!(decode_record(&out[..n]), Ok((kind, payload)));
                assert_eq!(decode_record_of(kind, &out[..n]), Ok(payload));
            }
        }
    }

    #[test]
    fn kinds_round_trip_through_their_byte() {
        for kind in RecordKind::ALL {
            assert_eq!(RecordKind::from_u8(kind as u8), Some(kind));
            assert!(kind.max_len() <= MAX_RECORD_LEN);
        }
        assert_eq!(RecordKind::from_u8(0), None);
        assert_eq!(RecordKind::from_u8(200), None);
    }

    #[test]
    fn every_error_is_reported() {
        let (good, n) = record(RecordKind::Params, b"payload");
        let good = &good[..n];
        let mut bad = [0u8; 64];
        bad[..n].copy_from_slice(good);
        bad[0] = b'X';
        assert_eq!(decode_record(&bad[..n]), Err(StorageError::BadMagic));
        assert_eq!(decode_record(b"no"), Err(StorageError::BadMagic));
        assert_eq!(decode_record(&[]), Err(StorageError::Truncated));
        assert_eq!(decode_record(b"SMH"), Err(StorageError::Truncated));
        assert_eq!(decode_record(&good[..5]), Err(StorageError::Truncated));

        bad[..n].copy_from_slice(good);
        bad[4] = 2;
        assert_eq!(
            decode_record(&bad[..n]),
            Err(StorageError::UnsupportedVersion(2))
        );
        for cut in HEADER_LEN..n {
            assert_eq!(decode_record(&good[..cut]), Err(StorageError::Truncated));
        }
        let mut long = [0u8; 64];
        long[..n].copy_from_slice(good);
        assert_eq!(
            decode_record(&long[..n + 1]),
            Err(StorageError::TrailingBytes)
        );

        bad[..n].copy_from_slice(good);
        bad[HEADER_LEN] ^= 0x20;
        assert_eq!(decode_record(&bad[..n]), Err(StorageError::BadChecksum));

        // An unknown kind with a valid CRC (a newer firmware's record).
        let mut other = [0u8; 64];
        let m = encode_record(RecordKind::Plans, b"p", &mut other).unwrap();
        other[5] = 77;
        let crc = crc32(&other[..m - CRC_LEN]);
        other[m - CRC_LEN..m].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(
            decode_record(&other[..m]),
            Err(StorageError::UnknownKind(77))
        );

        assert_eq!(
            decode_record_of(RecordKind::Plans, good),
            Err(StorageError::WrongKind {
                expected: RecordKind::Plans,
                found: RecordKind::Params
            })
        );

        let mut small = [0u8; OVERHEAD + 6];
        assert_eq!(
            encode_record(RecordKind::Params, b"payload", &mut small),
            Err(StorageError::BufferTooSmall)
        );
        assert_eq!(
            seal_record(RecordKind::Params, &mut small, MAX_PAYLOAD + 1),
            Err(StorageError::PayloadTooLarge)
        );
    }

    #[test]
    fn every_flipped_bit_is_detected() {
        let (good, n) = record(RecordKind::Plans, b"\x01\x02\x03 the plans \xfe");
        for byte in 0..n {
            for bit in 0..8 {
                let mut b = good;
                b[byte] ^= 1 << bit;
                assert!(
                    decode_record(&b[..n]).is_err(),
                    "bit {bit} of byte {byte} went unnoticed"
                );
            }
        }
    }

    #[test]
    fn errors_describe_themselves_briefly() {
        let all = [
            StorageError::BadMagic,
            StorageError::UnsupportedVersion(9),
            StorageError::Truncated,
            StorageError::TrailingBytes,
            StorageError::BadChecksum,
            StorageError::UnknownKind(9),
            StorageError::WrongKind {
                expected: RecordKind::Params,
                found: RecordKind::Plans,
            },
            StorageError::BadPayload,
            StorageError::BufferTooSmall,
            StorageError::PayloadTooLarge,
            StorageError::NoSpace,
            StorageError::Io,
        ];
        for e in all {
            assert!(!e.as_str().is_empty() && e.as_str().len() <= 19, "{e:?}");
        }
    }

    #[test]
    fn ram_storage_replaces_records_by_kind() {
        let mut s = RamStorage::<80>::new();
        let mut buf = [0u8; 64];
        assert_eq!(s.load(RecordKind::Params, &mut buf), Ok(None));
        let (a, na) = record(RecordKind::Params, b"first");
        let (b, nb) = record(RecordKind::Plans, b"plans");
        let (c, nc) = record(RecordKind::Params, b"second one");
        s.save(RecordKind::Params, &a[..na]).unwrap();
        s.save(RecordKind::Plans, &b[..nb]).unwrap();
        s.save(RecordKind::Params, &c[..nc]).unwrap();
        assert_eq!(s.used(), nb + nc);
        assert_eq!(s.load(RecordKind::Params, &mut buf), Ok(Some(nc)));
        assert_eq!(&buf[..nc], &c[..nc]);
        assert_eq!(s.load(RecordKind::Plans, &mut buf), Ok(Some(nb)));
        assert_eq!(&buf[..nb], &b[..nb]);
        // Too small a buffer, a record of the wrong kind, no room: refused, nothing changes.
        assert_eq!(
            s.load(RecordKind::Plans, &mut buf[..3]),
            Err(StorageError::BufferTooSmall)
        );
        assert!(s.save(RecordKind::Plans, &c[..nc]).is_err());
        let (big, nbig) = record(RecordKind::Plans, &[7u8; 50]);
        assert_eq!(
            s.save(RecordKind::Plans, &big[..nbig]),
            Err(StorageError::NoSpace)
        );
        assert_eq!(s.load(RecordKind::Plans, &mut buf), Ok(Some(nb)));
        // Corrupted bytes are reported, never a panic.
        s.bytes_mut()[1] ^= 1;
        assert_eq!(
            s.load(RecordKind::Plans, &mut buf),
            Err(StorageError::BadMagic)
        );
        s.bytes_mut()[1] ^= 1;
        s.bytes_mut()[6] = 0xFF;
        assert_eq!(
            s.load(RecordKind::Plans, &mut buf),
            Err(StorageError::Truncated)
        );
    }
}
