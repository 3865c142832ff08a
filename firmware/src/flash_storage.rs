//! [`FlashStorage`]: the core's [`Storage`] in two regions of a microcontroller's NOR flash
//! (on the STM32F405: sectors 10 and 11, 128 KiB each at offsets `0xC0000` and `0xE0000`),
//! over any [`embedded_storage::nor_flash::NorFlash`], so the board only hands in its flash
//! driver and the host tests run it on a simulated flash.
//!
//! # Design
//!
//! Two regions, each one or more whole erase sectors, are used in turn. At most one of them is
//! *active*: the one with a valid header and the higher generation.
//!
//! A region starts with its header, all integers little-endian:
//!
//! | bytes  | field                                         |
//! |--------|-----------------------------------------------|
//! | 0..4   | magic `SMHF` ([`REGION_MAGIC`])               |
//! | 4..8   | generation (u32, +1 at every compaction)      |
//! | 8..12  | CRC32 (IEEE) of bytes 0..8                    |
//!
//! padded with `0xFF` to the flash's write unit (the larger of `WRITE_SIZE` and `READ_SIZE`;
//! see [`FlashStorage::header_len`]). The header is written last, after every record of the
//! region has been written and read back, so a region is valid only once it is complete.
//!
//! After the header come records exactly as [`crate::storage`] encodes them (magic `SMHD`,
//! version, kind, length, payload, CRC32), one after the other, each padded with `0xFF` to the
//! write unit. The newest intact record of a kind is the stored one. Nothing is ever written
//! twice: bits only go from 1 to 0 by writes, erasing sets a whole region to `0xFF`.
//!
//! Mounting (at [`FlashStorage::new`], [`FlashStorage::mount`], or the first use after a
//! failed save) reads both headers, picks the valid one with the higher generation (compared
//! in wrapping serial-number arithmetic), and scans its records until the first one that is
//! not intact (bad magic, a version or length this firmware does not read, bad CRC: in a
//! healthy region that is the erased space). Intact records of kinds this firmware does not
//! know are skipped. If everything after the last intact record is erased, saves append there;
//! otherwise (a torn record from a power cut, garbage) the tail is unusable and the next save
//! compacts.
//!
//! Saving a record of kind K:
//! - *append* when the active region's tail is usable and has room: write the record, read it
//!   back. A power cut leaves at most a torn record at the end, which the scan stops at, so the
//!   previous record of K stays the stored one.
//! - otherwise (or when the read-back differs) *compact*: erase the other region, copy into it
//!   the newest record of every other kind, then the new record of K (each read back), then
//!   write its header with generation + 1. Until that header is complete the old region is
//!   the active one, untouched; from then on the new one is.
//!
//! Both regions are erased in turn, so the wear is shared equally. Every byte read from flash
//! is checked before use and all indexing is bounds-checked: corrupt contents give errors or
//! an empty storage, never a panic. Flash driver errors are [`StorageError::Io`]. No heap; one
//! 256-byte buffer on the stack per call ([`CHUNK`]), records are copied through it in pieces.

use crate::storage::{
    decode_record_of, record_len, RecordKind, Storage, StorageError, CRC_LEN, HEADER_LEN,
    MAX_RECORD_LEN,
};
use core::fmt;
use core::ops::Range;
use embedded_storage::nor_flash::NorFlash;

/// The first four bytes of a region's header.
pub const REGION_MAGIC: [u8; 4] = *b"SMHF";
/// Bytes of a region header before its padding to the write unit.
pub const REGION_HEADER_LEN: usize = 12;
/// The copy buffer every call keeps on the stack; the flash's write and read units must divide
/// it.
pub const CHUNK: usize = 256;

const KINDS: usize = RecordKind::ALL.len();

/// Why [`FlashStorage::new`] refused its flash or regions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RegionError {
    /// The flash's `READ_SIZE`, `WRITE_SIZE` or `ERASE_SIZE` is zero, or its write unit does not
    /// divide [`CHUNK`].
    UnsupportedFlash,
    /// A region's end is not after its start.
    Empty,
    /// A region reaches past the flash's capacity.
    OutOfBounds,
    /// A region's bounds are not on `ERASE_SIZE` (and write unit) boundaries.
    Misaligned,
    /// The two regions share bytes.
    Overlap,
    /// A region cannot hold its header and the largest record of every kind
    /// ([`FlashStorage::min_region_len`]).
    TooSmall,
}

impl RegionError {
    /// A short description.
    pub fn as_str(&self) -> &'static str {
        match self {
            RegionError::UnsupportedFlash => "unsupported flash",
            RegionError::Empty => "empty region",
            RegionError::OutOfBounds => "region out of flash",
            RegionError::Misaligned => "region misaligned",
            RegionError::Overlap => "regions overlap",
            RegionError::TooSmall => "region too small",
        }
    }
}

impl fmt::Display for RegionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Region {
    start: u32,
    end: u32,
}

/// Where a stored record is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Slot {
    at: u32,
    len: usize,
}

/// What a mount found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Mounted {
    /// Index of the active region; `None`: neither is valid (a fresh or cleared flash).
    active: Option<usize>,
    generation: u32,
    /// Where the next record is appended.
    end: u32,
    /// Whether everything from `end` on is erased.
    append_ok: bool,
    /// The newest intact record of each kind, in [`RecordKind::ALL`] order.
    latest: [Option<Slot>; KINDS],
}

impl Mounted {
    const EMPTY: Mounted = Mounted {
        active: None,
        generation: 0,
        end: 0,
        append_ok: false,
        latest: [None; KINDS],
    };
}

/// The records in two regions of a NOR flash (see the [module](self) documentation).
#[derive(Debug)]
pub struct FlashStorage<F> {
    flash: F,
    regions: [Region; 2],
    /// `None` until mounted, and after a failed save (mounted again on the next call).
    mounted: Option<Mounted>,
}

fn io<E>(_: E) -> StorageError {
    StorageError::Io
}

/// Whether generation `a` is newer than `b` (serial-number arithmetic: wrapping-safe).
fn newer(a: u32, b: u32) -> bool {
    (a.wrapping_sub(b) as i32) > 0
}

fn slot_of(kind: RecordKind) -> Option<usize> {
    RecordKind::ALL.iter().position(|k| *k == kind)
}

/// CRC32 (IEEE) fed piece by piece; equal to [`crate::storage::crc32`] of the whole.
struct Crc(u32);

impl Crc {
    fn new() -> Crc {
        Crc(!0)
    }

    fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u32;
            for _ in 0..8 {
                let mask = (self.0 & 1).wrapping_neg();
                self.0 = (self.0 >> 1) ^ (0xEDB8_8320 & mask);
            }
        }
    }

    fn finish(&self) -> u32 {
        !self.0
    }
}

fn header_bytes(generation: u32) -> [u8; REGION_HEADER_LEN] {
    let mut h = [0u8; REGION_HEADER_LEN];
    h[..4].copy_from_slice(&REGION_MAGIC);
    h[4..8].copy_from_slice(&generation.to_le_bytes());
    let mut crc = Crc::new();
    crc.update(&h[..8]);
    h[8..].copy_from_slice(&crc.finish().to_le_bytes());
    h
}

/// The generation a header holds, if it is one.
fn parse_header(bytes: &[u8]) -> Option<u32> {
    let h = bytes.get(..REGION_HEADER_LEN)?;
    let generation = u32::from_le_bytes([h[4], h[5], h[6], h[7]]);
    (header_bytes(generation) == h).then_some(generation)
}

impl<F: NorFlash> FlashStorage<F> {
    /// The unit every offset and length read or written is a multiple of.
    const UNIT: usize = {
        let u = if F::READ_SIZE > F::WRITE_SIZE {
            F::READ_SIZE
        } else {
            F::WRITE_SIZE
        };
        if u == 0 {
            1
        } else {
            u
        }
    };

    fn round_up(n: usize) -> usize {
        n.div_ceil(Self::UNIT) * Self::UNIT
    }

    /// Bytes a region header takes in flash: [`REGION_HEADER_LEN`] padded to the write unit.
    pub fn header_len() -> usize {
        Self::round_up(REGION_HEADER_LEN)
    }

    /// The smallest region: its header and the largest record of every kind.
    pub fn min_region_len() -> usize {
        Self::header_len() + KINDS * Self::round_up(MAX_RECORD_LEN)
    }

    /// Storage in `region_a` and `region_b` of `flash` (byte offsets as the driver takes them;
    /// each a whole number of erase sectors, not overlapping, at least
    /// [`Self::min_region_len`] long), mounted: the records stored there are found. A flash that
    /// fails to read here is mounted again on first use.
    pub fn new(
        flash: F,
        region_a: Range<u32>,
        region_b: Range<u32>,
    ) -> Result<FlashStorage<F>, RegionError> {
        if F::READ_SIZE == 0
            || F::WRITE_SIZE == 0
            || F::ERASE_SIZE == 0
            || Self::UNIT % F::READ_SIZE != 0
            || Self::UNIT % F::WRITE_SIZE != 0
            || !CHUNK.is_multiple_of(Self::UNIT)
        {
            return Err(RegionError::UnsupportedFlash);
        }
        let capacity = flash.capacity();
        let a = Self::check_region(&region_a, capacity)?;
        let b = Self::check_region(&region_b, capacity)?;
        if a.start < b.end && b.start < a.end {
            return Err(RegionError::Overlap);
        }
        let mut storage = FlashStorage {
            flash,
            regions: [a, b],
            mounted: None,
        };
        // A read failure is not fatal here: load and save mount again.
        let _ = storage.mount();
        Ok(storage)
    }

    fn check_region(r: &Range<u32>, capacity: usize) -> Result<Region, RegionError> {
        if r.end <= r.start {
            return Err(RegionError::Empty);
        }
        if r.end as usize > capacity {
            return Err(RegionError::OutOfBounds);
        }
        for bound in [r.start as usize, r.end as usize] {
            if bound % F::ERASE_SIZE != 0 || bound % Self::UNIT != 0 {
                return Err(RegionError::Misaligned);
            }
        }
        if ((r.end - r.start) as usize) < Self::min_region_len() {
            return Err(RegionError::TooSmall);
        }
        Ok(Region {
            start: r.start,
            end: r.end,
        })
    }

    /// Reads both headers and scans the active region again (after the flash was changed behind
    /// this storage's back, say).
    pub fn mount(&mut self) -> Result<(), StorageError> {
        self.mounted = None;
        let mut buf = [0u8; CHUNK];
        let m = self.scan(&mut buf)?;
        self.mounted = Some(m);
        Ok(())
    }

    /// Erases both regions: no record is stored any more (a board's "reset to defaults"). The
    /// older region goes first, so a power cut in between leaves the current records.
    pub fn clear(&mut self) -> Result<(), StorageError> {
        let active = self.mounted.and_then(|m| m.active);
        self.mounted = None;
        let order = if active == Some(0) { [1, 0] } else { [0, 1] };
        for i in order {
            let r = self.region(i)?;
            self.flash.erase(r.start, r.end).map_err(io)?;
        }
        self.mounted = Some(Mounted::EMPTY);
        Ok(())
    }

    /// The active region's generation; `None` when no region is valid (or not mounted).
    pub fn generation(&self) -> Option<u32> {
        self.mounted.and_then(|m| m.active.map(|_| m.generation))
    }

    /// The active region; `None` when no region is valid (or not mounted).
    pub fn active_region(&self) -> Option<Range<u32>> {
        let r = self.regions.get(self.mounted?.active?)?;
        Some(r.start..r.end)
    }

    /// Bytes left for appending in the active region before the next save compacts (0 when
    /// none is active or its tail is unusable).
    pub fn free(&self) -> usize {
        match self.mounted {
            Some(Mounted {
                active: Some(i),
                end,
                append_ok: true,
                ..
            }) => self
                .regions
                .get(i)
                .map_or(0, |r| r.end.saturating_sub(end) as usize),
            _ => 0,
        }
    }

    /// The flash.
    pub fn flash(&self) -> &F {
        &self.flash
    }

    /// The flash, writable: after changing its contents, [`Self::mount`] again.
    pub fn flash_mut(&mut self) -> &mut F {
        &mut self.flash
    }

    /// Gives the flash back.
    pub fn into_inner(self) -> F {
        self.flash
    }

    fn region(&self, i: usize) -> Result<Region, StorageError> {
        self.regions.get(i).copied().ok_or(StorageError::Io)
    }

    fn state(&mut self, buf: &mut [u8; CHUNK]) -> Result<Mounted, StorageError> {
        if let Some(m) = self.mounted {
            return Ok(m);
        }
        let m = self.scan(buf)?;
        self.mounted = Some(m);
        Ok(m)
    }

    /// Reads `n` bytes (rounded up to the unit; `n <= CHUNK`) at `at` into `buf`.
    fn read_chunk<'b>(
        &mut self,
        at: u32,
        n: usize,
        buf: &'b mut [u8; CHUNK],
    ) -> Result<&'b [u8], StorageError> {
        let dst = buf
            .get_mut(..Self::round_up(n))
            .ok_or(StorageError::BufferTooSmall)?;
        self.flash.read(at, dst).map_err(io)?;
        dst.get(..n).ok_or(StorageError::BufferTooSmall)
    }

    /// The generation of region `i`'s header, if it is valid.
    fn read_header(
        &mut self,
        i: usize,
        buf: &mut [u8; CHUNK],
    ) -> Result<Option<u32>, StorageError> {
        let r = self.region(i)?;
        let h = self.read_chunk(r.start, REGION_HEADER_LEN, buf)?;
        Ok(parse_header(h))
    }

    fn scan(&mut self, buf: &mut [u8; CHUNK]) -> Result<Mounted, StorageError> {
        let ga = self.read_header(0, buf)?;
        let gb = self.read_header(1, buf)?;
        let (i, generation) = match (ga, gb) {
            (Some(a), Some(b)) if newer(b, a) => (1, b),
            (Some(a), _) => (0, a),
            (None, Some(b)) => (1, b),
            (None, None) => return Ok(Mounted::EMPTY),
        };
        let r = self.region(i)?;
        let mut at = r.start + Self::header_len() as u32;
        let mut latest = [None; KINDS];
        while let Some((kind, len)) = self.check_record(at, r.end, buf)? {
            if let Some(s) = RecordKind::from_u8(kind)
                .and_then(slot_of)
                .and_then(|s| latest.get_mut(s))
            {
                *s = Some(Slot { at, len });
            }
            // check_record kept the padded record inside the region.
            at += Self::round_up(len) as u32;
        }
        let append_ok = self.is_erased(at, r.end, buf)?;
        Ok(Mounted {
            active: Some(i),
            generation,
            end: at,
            append_ok,
            latest,
        })
    }

    /// The kind byte and length of the intact record at `at` (one whose padded extent lies
    /// before `end`), or `None` when there is none.
    fn check_record(
        &mut self,
        at: u32,
        end: u32,
        buf: &mut [u8; CHUNK],
    ) -> Result<Option<(u8, usize)>, StorageError> {
        let avail = end.saturating_sub(at) as usize;
        let first = avail.min(CHUNK);
        if first < HEADER_LEN {
            return Ok(None);
        }
        let head = self.read_chunk(at, first, buf)?;
        let Ok(len) = record_len(head) else {
            return Ok(None);
        };
        let Some(&kind) = head.get(5) else {
            return Ok(None);
        };
        if len > MAX_RECORD_LEN || Self::round_up(len) > avail {
            return Ok(None);
        }
        let body = len - CRC_LEN;
        let mut crc = Crc::new();
        let mut stored = [0u8; CRC_LEN];
        let mut off = 0;
        while off < len {
            let n = (len - off).min(CHUNK);
            // The first piece was read with the header (`first >= n`).
            let piece = if off == 0 {
                buf.get(..n).ok_or(StorageError::BufferTooSmall)?
            } else {
                self.read_chunk(at + off as u32, n, buf)?
            };
            for (i, &b) in piece.iter().enumerate() {
                let pos = off + i;
                if pos < body {
                    crc.update(&[b]);
                } else if let Some(s) = stored.get_mut(pos - body) {
                    *s = b;
                }
            }
            off += n;
        }
        Ok((crc.finish() == u32::from_le_bytes(stored)).then_some((kind, len)))
    }

    /// Whether `at..end` is all `0xFF`.
    fn is_erased(
        &mut self,
        mut at: u32,
        end: u32,
        buf: &mut [u8; CHUNK],
    ) -> Result<bool, StorageError> {
        while at < end {
            let n = ((end - at) as usize).min(CHUNK);
            if self.read_chunk(at, n, buf)?.iter().any(|&b| b != 0xFF) {
                return Ok(false);
            }
            at += n as u32;
        }
        Ok(true)
    }

    /// Writes `record` at `at`, padded with `0xFF` to the unit.
    fn write_record(
        &mut self,
        at: u32,
        record: &[u8],
        buf: &mut [u8; CHUNK],
    ) -> Result<(), StorageError> {
        for (i, piece) in record.chunks(CHUNK).enumerate() {
            let dst = buf
                .get_mut(..Self::round_up(piece.len()))
                .ok_or(StorageError::BufferTooSmall)?;
            dst.fill(0xFF);
            dst.get_mut(..piece.len())
                .ok_or(StorageError::BufferTooSmall)?
                .copy_from_slice(piece);
            self.flash.write(at + (i * CHUNK) as u32, dst).map_err(io)?;
        }
        Ok(())
    }

    /// Whether the flash at `at` holds exactly `record`.
    fn holds(
        &mut self,
        at: u32,
        record: &[u8],
        buf: &mut [u8; CHUNK],
    ) -> Result<bool, StorageError> {
        for (i, piece) in record.chunks(CHUNK).enumerate() {
            if self.read_chunk(at + (i * CHUNK) as u32, piece.len(), buf)? != piece {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// Copies the `len`-byte record at `from` to `to`, padded with `0xFF` to the unit.
    fn copy_record(
        &mut self,
        from: u32,
        to: u32,
        len: usize,
        buf: &mut [u8; CHUNK],
    ) -> Result<(), StorageError> {
        let mut off = 0;
        while off < len {
            let n = (len - off).min(CHUNK);
            let padded = Self::round_up(n);
            self.read_chunk(from + off as u32, n, buf)?;
            let dst = buf.get_mut(..padded).ok_or(StorageError::BufferTooSmall)?;
            if let Some(pad) = dst.get_mut(n..) {
                pad.fill(0xFF);
            }
            self.flash.write(to + off as u32, dst).map_err(io)?;
            off += n;
        }
        Ok(())
    }

    fn save_with(
        &mut self,
        kind: RecordKind,
        record: &[u8],
        buf: &mut [u8; CHUNK],
    ) -> Result<(), StorageError> {
        let m = self.state(buf)?;
        let slot = slot_of(kind).ok_or(StorageError::UnknownKind(kind as u8))?;
        let padded = Self::round_up(record.len());
        if let (Some(i), true) = (m.active, m.append_ok) {
            let r = self.region(i)?;
            if r.end.saturating_sub(m.end) as usize >= padded {
                self.write_record(m.end, record, buf)?;
                if self.holds(m.end, record, buf)? {
                    let mut next = m;
                    next.end = m.end + padded as u32;
                    if let Some(s) = next.latest.get_mut(slot) {
                        *s = Some(Slot {
                            at: m.end,
                            len: record.len(),
                        });
                    }
                    self.mounted = Some(next);
                    return Ok(());
                }
                // The bytes did not take: that tail is unusable, start a fresh region.
            }
        }
        self.compact(m, slot, record, buf)
    }

    /// Writes the other region anew: the newest record of every kind but `slot`'s, `record`,
    /// then the header.
    fn compact(
        &mut self,
        m: Mounted,
        slot: usize,
        record: &[u8],
        buf: &mut [u8; CHUNK],
    ) -> Result<(), StorageError> {
        let target = if m.active == Some(0) { 1 } else { 0 };
        let t = self.region(target)?;
        let mut need = Self::header_len();
        for (i, s) in m.latest.iter().enumerate() {
            need += match s {
                _ if i == slot => Self::round_up(record.len()),
                Some(s) => Self::round_up(s.len),
                None => 0,
            };
        }
        if need > (t.end - t.start) as usize {
            return Err(StorageError::NoSpace);
        }
        self.flash.erase(t.start, t.end).map_err(io)?;
        let mut at = t.start + Self::header_len() as u32;
        let mut latest = [None; KINDS];
        for (i, kind) in RecordKind::ALL.into_iter().enumerate() {
            let len = if i == slot {
                self.write_record(at, record, buf)?;
                if !self.holds(at, record, buf)? {
                    return Err(StorageError::Io);
                }
                record.len()
            } else if let Some(Some(s)) = m.latest.get(i) {
                self.copy_record(s.at, at, s.len, buf)?;
                if self.check_record(at, t.end, buf)? != Some((kind as u8, s.len)) {
                    return Err(StorageError::Io);
                }
                s.len
            } else {
                continue;
            };
            if let Some(l) = latest.get_mut(i) {
                *l = Some(Slot { at, len });
            }
            at += Self::round_up(len) as u32;
        }
        let generation = m.generation.wrapping_add(1);
        let dst = buf
            .get_mut(..Self::header_len())
            .ok_or(StorageError::BufferTooSmall)?;
        dst.fill(0xFF);
        dst.get_mut(..REGION_HEADER_LEN)
            .ok_or(StorageError::BufferTooSmall)?
            .copy_from_slice(&header_bytes(generation));
        self.flash.write(t.start, dst).map_err(io)?;
        if self.read_header(target, buf)? != Some(generation) {
            return Err(StorageError::Io);
        }
        self.mounted = Some(Mounted {
            active: Some(target),
            generation,
            end: at,
            append_ok: true,
            latest,
        });
        Ok(())
    }
}

impl<F: NorFlash> Storage for FlashStorage<F> {
    /// The newest intact record of `kind`, checked again as it is copied out (a record whose
    /// bytes changed since the mount is refused, not returned).
    fn load(&mut self, kind: RecordKind, buf: &mut [u8]) -> Result<Option<usize>, StorageError> {
        let mut scratch = [0u8; CHUNK];
        let m = self.state(&mut scratch)?;
        let Some(s) = slot_of(kind).and_then(|i| m.latest.get(i).copied().flatten()) else {
            return Ok(None);
        };
        let out = buf.get_mut(..s.len).ok_or(StorageError::BufferTooSmall)?;
        for (i, piece) in out.chunks_mut(CHUNK).enumerate() {
            let n = piece.len();
            piece.copy_from_slice(self.read_chunk(s.at + (i * CHUNK) as u32, n, &mut scratch)?);
        }
        decode_record_of(kind, out)?;
        Ok(Some(s.len))
    }

    /// Appends `record` (an intact record of `kind`, at most [`MAX_RECORD_LEN`] bytes) or
    /// compacts; after a failure the storage mounts again on its next call.
    fn save(&mut self, kind: RecordKind, record: &[u8]) -> Result<(), StorageError> {
        decode_record_of(kind, record)?;
        if record.len() > MAX_RECORD_LEN {
            return Err(StorageError::PayloadTooLarge);
        }
        let mut buf = [0u8; CHUNK];
        let result = self.save_with(kind, record, &mut buf);
        if result.is_err() {
            self.mounted = None;
        }
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::storage::crc32;

    #[test]
    fn piecewise_crc_is_the_storage_one() {
        let data = b"123456789 and some more bytes";
        for cut in 0..data.len() {
            let mut c = Crc::new();
            c.update(&data[..cut]);
            c.update(&data[cut..]);
            assert_eq!(c.finish(), crc32(data));
        }
    }

    #[test]
    fn headers_parse_back_and_refuse_changes() {
        for g in [0, 1, 0x1234_5678, u32::MAX] {
            let h = header_bytes(g);
            assert_eq!(parse_header(&h), Some(g));
            for byte in 0..REGION_HEADER_LEN {
                for bit in 0..8 {
                    let mut b = h;
                    b[byte] ^= 1 << bit;
                    assert_eq!(parse_header(&b), None);
                }
            }
        }
        assert_eq!(parse_header(&[0xFF; REGION_HEADER_LEN]), None);
        assert_eq!(parse_header(&[0; 3]), None);
    }

    #[test]
    fn generations_compare_across_the_wrap() {
        assert!(newer(2, 1));
        assert!(!newer(1, 2));
        assert!(!newer(5, 5));
        assert!(newer(0, u32::MAX));
        assert!(!newer(u32::MAX, 0));
    }
}
