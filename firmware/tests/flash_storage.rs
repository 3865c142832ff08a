//! `FlashStorage` on a simulated NOR flash: records round-trip, thousands of saves compact
//! with the wear shared between the regions, a power cut at every point of a save leaves the
//! old record or the new one (and every other kind as it was), and no flash contents make it
//! panic or hand out a record whose CRC fails.

use embedded_storage::nor_flash::{
    ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash,
};
use proptest::prelude::*;
use smh_firmware::flash_storage::{FlashStorage, RegionError, CHUNK, REGION_HEADER_LEN};
use smh_firmware::storage::{
    crc32, decode_record_of, encode_record, RecordKind, Storage, StorageError, CRC_LEN,
    MAX_RECORD_LEN, OVERHEAD,
};
use std::ops::Range;

// ---------------------------------------------------------------------------- the simulator

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum SimError {
    NotAligned,
    OutOfBounds,
    /// A byte written twice without an erase in between.
    Rewrite,
    /// The power is gone: every operation fails until `revive`.
    PowerLost,
}

impl NorFlashError for SimError {
    fn kind(&self) -> NorFlashErrorKind {
        match self {
            SimError::NotAligned => NorFlashErrorKind::NotAligned,
            SimError::OutOfBounds => NorFlashErrorKind::OutOfBounds,
            _ => NorFlashErrorKind::Other,
        }
    }
}

/// A NOR flash of `R`-byte reads, `W`-byte writes and `E`-byte erase sectors. Writes AND into
/// the cells (bits only go 1 -> 0) and may not touch a byte twice between erases; erasing sets
/// `0xFF`. With a `budget`, the power goes after that many byte writes and erases: the write
/// that runs out leaves the word it was in undefined (garbage), the erase that runs out leaves
/// the sector half erased (its start, where a header is, untouched), and from then on every
/// operation fails.
#[derive(Clone, Debug)]
struct SimFlash<const R: usize, const W: usize, const E: usize> {
    mem: Vec<u8>,
    written: Vec<bool>,
    erases: Vec<u32>,
    /// Where writes and erases may go (anything else is a violation).
    allowed: Vec<Range<u32>>,
    budget: Option<u64>,
    dead: bool,
    /// Byte writes and erases done so far.
    ops: u64,
    /// Misaligned, out-of-bounds, rewriting or outside-the-regions operations seen.
    violations: u32,
    noise: u32,
}

impl<const R: usize, const W: usize, const E: usize> SimFlash<R, W, E> {
    fn new(capacity: usize, allowed: &[Range<u32>]) -> Self {
        SimFlash {
            mem: vec![0xFF; capacity],
            written: vec![false; capacity],
            erases: vec![0; capacity / E.max(1)],
            allowed: allowed.to_vec(),
            budget: None,
            dead: false,
            ops: 0,
            violations: 0,
            noise: 0x1234_5678,
        }
    }

    fn cut_after(&mut self, ops: u64) {
        self.budget = Some(ops);
    }

    fn revive(&mut self) {
        self.dead = false;
        self.budget = None;
    }

    fn erase_count(&self, at: u32) -> u32 {
        self.erases[at as usize / E]
    }

    fn garbage(&mut self) -> u8 {
        self.noise ^= self.noise << 13;
        self.noise ^= self.noise >> 17;
        self.noise ^= self.noise << 5;
        self.noise as u8
    }

    fn check(&mut self, offset: u32, len: usize, align: usize) -> Result<(), SimError> {
        let (o, end) = (offset as usize, offset as usize + len);
        if end > self.mem.len() {
            self.violations += 1;
            return Err(SimError::OutOfBounds);
        }
        if o % align != 0 || !len.is_multiple_of(align) {
            self.violations += 1;
            return Err(SimError::NotAligned);
        }
        Ok(())
    }

    fn check_allowed(&mut self, from: u32, to: u32) {
        if !self.allowed.iter().any(|r| r.start <= from && to <= r.end) {
            self.violations += 1;
        }
    }

    fn alive(&self) -> Result<(), SimError> {
        if self.dead {
            Err(SimError::PowerLost)
        } else {
            Ok(())
        }
    }

    /// Writes past the budget: programs what it can, garbles the rest of that word, dies.
    fn take_budget(&mut self, want: u64) -> u64 {
        match self.budget {
            Some(left) if left < want => {
                self.budget = Some(0);
                self.ops += left;
                left
            }
            Some(left) => {
                self.budget = Some(left - want);
                self.ops += want;
                want
            }
            None => {
                self.ops += want;
                want
            }
        }
    }
}

impl<const R: usize, const W: usize, const E: usize> ErrorType for SimFlash<R, W, E> {
    type Error = SimError;
}

impl<const R: usize, const W: usize, const E: usize> ReadNorFlash for SimFlash<R, W, E> {
    const READ_SIZE: usize = R;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), SimError> {
        self.alive()?;
        self.check(offset, bytes.len(), R)?;
        let o = offset as usize;
        bytes.copy_from_slice(&self.mem[o..o + bytes.len()]);
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.mem.len()
    }
}

impl<const R: usize, const W: usize, const E: usize> NorFlash for SimFlash<R, W, E> {
    const WRITE_SIZE: usize = W;
    const ERASE_SIZE: usize = E;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), SimError> {
        self.alive()?;
        if from > to {
            self.violations += 1;
            return Err(SimError::OutOfBounds);
        }
        self.check(from, (to - from) as usize, E)?;
        self.check_allowed(from, to);
        let (from, to) = (from as usize, to as usize);
        if self.take_budget(1) == 0 {
            // Torn erase: the second half of every sector erased, the first half as it was.
            for s in (from..to).step_by(E) {
                for i in s + E / 2..s + E {
                    self.mem[i] = 0xFF;
                    self.written[i] = false;
                }
            }
            self.dead = true;
            return Err(SimError::PowerLost);
        }
        self.mem[from..to].fill(0xFF);
        self.written[from..to].fill(false);
        for s in (from..to).step_by(E) {
            self.erases[s / E] += 1;
        }
        Ok(())
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), SimError> {
        self.alive()?;
        self.check(offset, bytes.len(), W)?;
        self.check_allowed(offset, offset + bytes.len() as u32);
        let o = offset as usize;
        if self.written[o..o + bytes.len()].iter().any(|&w| w) {
            self.violations += 1;
            return Err(SimError::Rewrite);
        }
        let done = self.take_budget(bytes.len() as u64) as usize;
        for (i, &b) in bytes[..done].iter().enumerate() {
            self.mem[o + i] &= b;
            self.written[o + i] = true;
        }
        if done < bytes.len() {
            // The word being programmed when the power went is undefined.
            let word_end = (done / W + 1) * W;
            for i in done..word_end.min(bytes.len()) {
                let g = self.garbage();
                self.mem[o + i] &= g;
                self.written[o + i] = true;
            }
            self.dead = true;
            return Err(SimError::PowerLost);
        }
        Ok(())
    }
}

// ------------------------------------------------------------------------------- helpers

/// Word writes, byte reads, 2 KiB sectors; two 18 KiB regions inside a larger flash.
type Flash = SimFlash<1, 4, 2048>;
const A: Range<u32> = 4096..4096 + 18 * 1024;
const B: Range<u32> = 4096 + 18 * 1024..4096 + 36 * 1024;
const CAPACITY: usize = 48 * 1024;

fn flash() -> Flash {
    Flash::new(CAPACITY, &[A, B])
}

fn mount<const R: usize, const W: usize, const E: usize>(
    f: SimFlash<R, W, E>,
    a: Range<u32>,
    b: Range<u32>,
) -> FlashStorage<SimFlash<R, W, E>> {
    FlashStorage::new(f, a, b).expect("valid regions")
}

fn storage(f: Flash) -> FlashStorage<Flash> {
    mount(f, A, B)
}

fn remount<const R: usize, const W: usize, const E: usize>(
    s: FlashStorage<SimFlash<R, W, E>>,
    a: Range<u32>,
    b: Range<u32>,
) -> FlashStorage<SimFlash<R, W, E>> {
    let mut f = s.into_inner();
    f.revive();
    mount(f, a, b)
}

fn kind_of(i: usize) -> RecordKind {
    RecordKind::ALL[i % RecordKind::ALL.len()]
}

/// A record of `kind` with a `len`-byte payload derived from `seed`.
fn rec(kind: RecordKind, len: usize, seed: u32) -> Vec<u8> {
    let payload: Vec<u8> = (0..len as u32)
        .map(|i| (i.wrapping_mul(31).wrapping_add(seed.wrapping_mul(7919)) >> 1) as u8)
        .collect();
    let mut out = vec![0u8; OVERHEAD + len];
    let n = encode_record(kind, &payload, &mut out).unwrap();
    out.truncate(n);
    out
}

type Records = [Option<Vec<u8>>; 3];

/// Every kind's stored record; each one returned must decode (its CRC holds).
fn load_all<S: Storage>(s: &mut S) -> Records {
    let mut buf = vec![0u8; MAX_RECORD_LEN];
    RecordKind::ALL.map(|kind| {
        let n = s.load(kind, &mut buf).expect("load")?;
        let r = buf[..n].to_vec();
        decode_record_of(kind, &r).expect("a loaded record decodes");
        Some(r)
    })
}

/// Loads that may fail (corrupt flash) but never hand out a record whose CRC fails.
fn load_all_checked<S: Storage>(s: &mut S) {
    let mut buf = vec![0u8; MAX_RECORD_LEN];
    for kind in RecordKind::ALL {
        if let Ok(Some(n)) = s.load(kind, &mut buf) {
            assert!(n <= MAX_RECORD_LEN);
            decode_record_of(kind, &buf[..n]).expect("a loaded record decodes");
        }
    }
}

fn save_all(s: &mut FlashStorage<Flash>, records: &Records) {
    for (i, r) in records.iter().enumerate() {
        if let Some(r) = r {
            s.save(kind_of(i), r).unwrap();
        }
    }
}

// ------------------------------------------------------------------- 1. round trips

fn round_trips<const R: usize, const W: usize, const E: usize>(a: Range<u32>, b: Range<u32>) {
    let cap = a.end.max(b.end) as usize + E;
    let mut s = mount(
        SimFlash::<R, W, E>::new(cap, &[a.clone(), b.clone()]),
        a.clone(),
        b.clone(),
    );
    assert_eq!(
        load_all(&mut s),
        [None, None, None],
        "a fresh flash holds nothing"
    );
    assert_eq!(s.generation(), None);

    let mut model: Records = [None, None, None];
    for (i, kind) in RecordKind::ALL.into_iter().enumerate() {
        let r = rec(kind, 10 + 97 * i, i as u32);
        s.save(kind, &r).unwrap();
        model[i] = Some(r);
        assert_eq!(load_all(&mut s), model, "kinds coexist");
    }
    // Replacing: the newest wins, the others stay.
    for (i, kind) in RecordKind::ALL.into_iter().enumerate() {
        for len in [0, 1, 3, 255, 300, 600] {
            let r = rec(kind, len, 100 + len as u32);
            s.save(kind, &r).unwrap();
            model[i] = Some(r);
            assert_eq!(load_all(&mut s), model);
        }
    }
    // The largest record of every kind.
    for (i, kind) in RecordKind::ALL.into_iter().enumerate() {
        let r = rec(kind, kind.max_len() - OVERHEAD, 7);
        s.save(kind, &r).unwrap();
        model[i] = Some(r);
        assert_eq!(load_all(&mut s), model);
    }
    let mut s = remount(s, a.clone(), b.clone());
    assert_eq!(load_all(&mut s), model, "the records survive a remount");
    assert_eq!(s.flash().violations, 0);

    s.clear().unwrap();
    assert_eq!(load_all(&mut s), [None, None, None]);
    let mut s = remount(s, a.clone(), b.clone());
    assert_eq!(load_all(&mut s), [None, None, None], "cleared for good");
    let r = rec(RecordKind::Plans, 40, 1);
    s.save(RecordKind::Plans, &r).unwrap();
    let mut s = remount(s, a, b);
    assert_eq!(load_all(&mut s), [None, Some(r), None]);
    assert_eq!(s.flash().violations, 0);
}

#[test]
fn records_round_trip_on_flashes_of_every_write_size() {
    round_trips::<1, 4, 2048>(A, B);
    round_trips::<1, 1, 4096>(4096..28672, 28672..53248);
    // The region order does not matter.
    round_trips::<1, 1, 4096>(28672..53248, 4096..28672);
    round_trips::<4, 8, 2048>(0..20480, 20480..40960);
    round_trips::<1, 16, 1024>(0..18432, 18432..36864);
    round_trips::<32, 32, 4096>(0..20480, 20480..40960);
    round_trips::<2, 256, 8192>(0..24576, 24576..49152);
}

/// The STM32F405 layout: 1 MiB, sectors 10 and 11 (128 KiB each) at 0xC0000 and 0xE0000,
/// erased whole; nothing else of the flash is ever touched.
#[test]
fn the_stm32f405_layout_works_and_stays_inside_its_sectors() {
    type F405 = SimFlash<1, 1, { 128 * 1024 }>;
    let (a, b) = (0xC0000..0xE0000, 0xE0000..0x100000);
    round_trips::<1, 1, { 128 * 1024 }>(a.clone(), b.clone());
    let mut s = mount(
        F405::new(1 << 20, &[a.clone(), b.clone()]),
        a.clone(),
        b.clone(),
    );
    assert_eq!(FlashStorage::<F405>::header_len(), REGION_HEADER_LEN);
    let mut model: Records = [None, None, None];
    for i in 0..1000 {
        let kind = kind_of(i);
        let r = rec(
            kind,
            (kind.max_len() - OVERHEAD).saturating_sub(i % 50),
            i as u32,
        );
        s.save(kind, &r).unwrap();
        model[i % 3] = Some(r);
    }
    let mut s = remount(s, a.clone(), b.clone());
    assert_eq!(load_all(&mut s), model);
    let f = s.flash();
    assert_eq!(f.violations, 0);
    let (ea, eb) = (f.erase_count(a.start), f.erase_count(b.start));
    assert!(ea + eb >= 10 && ea.abs_diff(eb) <= 1, "erases {ea} / {eb}");
    for sector in 0..6 {
        assert_eq!(f.erase_count(sector * 128 * 1024), 0);
    }
    assert!(f.mem[..0xC0000].iter().all(|&b| b == 0xFF));
}

#[test]
fn saves_refuse_what_is_not_an_intact_record_of_their_kind() {
    let mut s = storage(flash());
    let params = rec(RecordKind::Params, 20, 1);
    s.save(RecordKind::Params, &params).unwrap();
    let plans = rec(RecordKind::Plans, 20, 2);
    assert!(matches!(
        s.save(RecordKind::Params, &plans),
        Err(StorageError::WrongKind { .. })
    ));
    let mut bad = rec(RecordKind::Params, 20, 3);
    bad[12] ^= 1;
    assert_eq!(
        s.save(RecordKind::Params, &bad),
        Err(StorageError::BadChecksum)
    );
    assert!(s.save(RecordKind::Params, &bad[..10]).is_err());
    let huge = rec(RecordKind::Plans, MAX_RECORD_LEN - OVERHEAD + 1, 4);
    assert_eq!(
        s.save(RecordKind::Plans, &huge),
        Err(StorageError::PayloadTooLarge)
    );
    assert_eq!(load_all(&mut s), [Some(params.clone()), None, None]);
    // Too small a load buffer.
    let mut small = [0u8; 8];
    assert_eq!(
        s.load(RecordKind::Params, &mut small),
        Err(StorageError::BufferTooSmall)
    );
    let mut s = remount(s, A, B);
    assert_eq!(load_all(&mut s), [Some(params), None, None]);
    assert_eq!(s.flash().violations, 0);
}

#[test]
fn flash_failures_are_io_errors_and_the_storage_recovers() {
    let mut s = storage(flash());
    let old = rec(RecordKind::Signing, 41, 1);
    s.save(RecordKind::Signing, &old).unwrap();
    // The flash stops answering (the cut_after(0) makes the next write fail).
    s.flash_mut().cut_after(0);
    let new = rec(RecordKind::Signing, 41, 2);
    assert_eq!(s.save(RecordKind::Signing, &new), Err(StorageError::Io));
    let mut buf = vec![0u8; MAX_RECORD_LEN];
    assert_eq!(s.load(RecordKind::Signing, &mut buf), Err(StorageError::Io));
    // It answers again: the same storage mounts again by itself.
    s.flash_mut().revive();
    assert_eq!(load_all(&mut s), [None, None, Some(old)]);
    s.save(RecordKind::Signing, &new).unwrap();
    assert_eq!(load_all(&mut s), [None, None, Some(new.clone())]);
    // A storage made while the flash is dead mounts on first use.
    let mut f = s.into_inner();
    f.dead = true;
    let mut s = storage(f);
    assert_eq!(s.load(RecordKind::Signing, &mut buf), Err(StorageError::Io));
    s.flash_mut().revive();
    assert_eq!(load_all(&mut s), [None, None, Some(new)]);
}

// ------------------------------------------------------------- 2. compaction and wear

#[test]
fn thousands_of_saves_compact_and_share_the_wear() {
    let mut s = storage(flash());
    let mut model: Records = [None, None, None];
    let mut generations = 0;
    let mut last = s.generation();
    for i in 0..6000u32 {
        let k = (i * 7 % 11 % 3) as usize;
        let kind = kind_of(k);
        let len = match i % 97 {
            0 => kind.max_len() - OVERHEAD,
            n => (n as usize * 13 + i as usize) % 700,
        };
        let r = rec(kind, len, i);
        s.save(kind, &r).unwrap();
        model[k] = Some(r);
        let mut buf = vec![0u8; MAX_RECORD_LEN];
        let n = s.load(kind, &mut buf).unwrap().unwrap();
        assert_eq!(Some(&buf[..n]), model[k].as_deref());
        if s.generation() != last {
            generations += 1;
            last = s.generation();
        }
        if i % 50 == 0 {
            assert_eq!(load_all(&mut s), model, "save {i}");
        }
        if i % 700 == 0 {
            s = remount(s, A, B);
            assert_eq!(load_all(&mut s), model, "remount after save {i}");
        }
    }
    let s = remount(s, A, B);
    let f = s.flash();
    let (ea, eb) = (f.erase_count(A.start), f.erase_count(B.start));
    assert!(generations > 100, "{generations} compactions");
    assert_eq!(ea + eb, generations);
    assert!(ea.abs_diff(eb) <= 1, "erases A {ea}, B {eb}");
    // Every sector of a region is erased as often as its first.
    for at in (A.start..B.end).step_by(2048) {
        let region_start = if at < B.start { A.start } else { B.start };
        assert_eq!(f.erase_count(at), f.erase_count(region_start));
    }
    assert_eq!(f.violations, 0);
}

// ------------------------------------------------------------------------ 3. power cuts

/// Cuts the power after every possible number of byte writes and erases of `kind`'s save of
/// `new` on `before`, then remounts: the saved kind is the old record or the new one, every
/// other kind as it was, and the storage takes the next saves as usual. Returns the number of
/// cut points.
fn cut_everywhere<const R: usize, const W: usize, const E: usize>(
    before: &SimFlash<R, W, E>,
    (a, b): (Range<u32>, Range<u32>),
    kind: RecordKind,
    new: &[u8],
) -> u64 {
    let k = RecordKind::ALL.iter().position(|x| *x == kind).unwrap();
    let mut s = mount(before.clone(), a.clone(), b.clone());
    let old = load_all(&mut s);
    let start = s.flash().ops;
    s.save(kind, new).unwrap();
    let total = s.flash().ops - start;
    assert!(total > 0);
    let mut outcomes = [0u32; 2];
    for n in 0..=total {
        let mut f = before.clone();
        f.cut_after(n);
        let mut s = mount(f, a.clone(), b.clone());
        let saved = s.save(kind, new);
        assert_eq!(saved.is_ok(), n == total, "cut after {n} of {total}");
        if let Err(e) = saved {
            assert_eq!(e, StorageError::Io);
        }
        let mut s = remount(s, a.clone(), b.clone());
        let got = load_all(&mut s);
        for i in 0..3 {
            if i == k {
                let is_new = got[i].as_deref() == Some(new);
                assert!(
                    is_new || got[i] == old[i],
                    "cut after {n} of {total}: {} is neither old nor new",
                    kind.name()
                );
                outcomes[is_new as usize] += 1;
                if saved.is_ok() {
                    assert!(is_new);
                }
            } else {
                assert_eq!(
                    got[i], old[i],
                    "cut after {n} of {total}: another kind changed"
                );
            }
        }
        // Life goes on: two more saves, then a remount.
        let mut want = got.clone();
        let again = rec(kind, 33, n as u32);
        s.save(kind, &again).unwrap();
        want[k] = Some(again);
        let other = (k + 1) % 3;
        let o = rec(kind_of(other), 20, n as u32 + 1);
        s.save(kind_of(other), &o).unwrap();
        want[other] = Some(o);
        assert_eq!(load_all(&mut s), want);
        let mut s = remount(s, a.clone(), b.clone());
        assert_eq!(load_all(&mut s), want, "cut after {n}: after the recovery");
        assert_eq!(s.flash().violations, 0);
    }
    assert!(outcomes[0] > 0 && outcomes[1] > 0);
    total + 1
}

/// A flash holding a record of every kind.
fn filled() -> Flash {
    let mut s = storage(flash());
    save_all(
        &mut s,
        &[
            Some(rec(RecordKind::Params, 300, 1)),
            Some(rec(RecordKind::Plans, 280, 2)),
            Some(rec(RecordKind::Signing, 41, 3)),
        ],
    );
    s.into_inner()
}

/// `filled()` with the active region so full that the next save of a `need`-byte (padded)
/// record compacts; `flips` compactions happened first (so the target region may hold an
/// older valid header).
fn nearly_full(need: usize, flips: u32) -> Flash {
    let mut s = storage(filled());
    let g0 = s.generation().unwrap();
    let mut i = 0;
    while s.generation().unwrap() < g0 + flips || s.free() >= need {
        s.save(RecordKind::Signing, &rec(RecordKind::Signing, 41, 1000 + i))
            .unwrap();
        i += 1;
    }
    s.into_inner()
}

#[test]
fn a_power_cut_at_any_point_of_an_append_leaves_old_or_new() {
    let f = filled();
    for kind in RecordKind::ALL {
        cut_everywhere(&f, (A, B), kind, &rec(kind, 290, 77));
    }
}

#[test]
fn a_power_cut_at_any_point_of_a_compaction_leaves_old_or_new() {
    let mut points = 0;
    for flips in [0, 1, 2] {
        let need = rec(RecordKind::Params, 300, 0).len().div_ceil(4) * 4;
        let f = nearly_full(need, flips);
        let g = storage(f.clone()).generation();
        for kind in RecordKind::ALL {
            points += cut_everywhere(&f, (A, B), kind, &rec(kind, 300, 78));
            // That save compacts.
            let mut s = storage(f.clone());
            s.save(kind, &rec(kind, 300, 78)).unwrap();
            assert_eq!(s.generation(), g.map(|g| g + 1));
        }
    }
    assert!(points > 3 * 3 * 600, "{points} cut points");
}

#[test]
fn a_power_cut_during_the_first_save_leaves_nothing_or_the_record() {
    let f = flash();
    for kind in RecordKind::ALL {
        cut_everywhere(&f, (A, B), kind, &rec(kind, 100, 5));
    }
}

#[test]
fn power_cuts_with_other_write_sizes() {
    type Bytes = SimFlash<1, 1, 2048>;
    type Wide = SimFlash<4, 16, 2048>;
    let regions = (0..18432, 18432..36864);
    for flips in [0, 1] {
        let mut s = mount(
            Bytes::new(36864, &[regions.0.clone(), regions.1.clone()]),
            regions.0.clone(),
            regions.1.clone(),
        );
        let mut w = mount(
            Wide::new(36864, &[regions.0.clone(), regions.1.clone()]),
            regions.0.clone(),
            regions.1.clone(),
        );
        for i in 0..(if flips == 0 { 3 } else { 60 }) {
            let r = rec(kind_of(i), 290, i as u32);
            s.save(kind_of(i), &r).unwrap();
            w.save(kind_of(i), &r).unwrap();
        }
        let (sb, wb) = (s.into_inner(), w.into_inner());
        for kind in RecordKind::ALL {
            cut_everywhere(&sb, regions.clone(), kind, &rec(kind, 270, 9));
            cut_everywhere(&wb, regions.clone(), kind, &rec(kind, 270, 9));
        }
    }
}

#[test]
fn a_torn_tail_makes_the_next_save_compact() {
    let f = filled();
    let mut s = storage(f);
    let g = s.generation().unwrap();
    // A record torn by a power cut: its first word only.
    let tail = s.active_region().unwrap().end - s.free() as u32;
    s.flash_mut().write(tail, b"SMHD").unwrap();
    s.mount().unwrap();
    assert_eq!(s.free(), 0, "nothing is appended behind garbage");
    let before = load_all(&mut s);
    assert!(before.iter().all(|r| r.is_some()));
    let r = rec(RecordKind::Plans, 10, 10);
    s.save(RecordKind::Plans, &r).unwrap();
    assert_eq!(s.generation(), Some(g + 1));
    let mut s = remount(s, A, B);
    assert_eq!(
        load_all(&mut s),
        [before[0].clone(), Some(r), before[2].clone()]
    );
    assert_eq!(s.flash().violations, 0);
}

#[test]
fn unknown_kinds_are_skipped_and_unreadable_versions_end_the_scan() {
    let mut s = storage(filled());
    let before = load_all(&mut s);
    let g = s.generation().unwrap();
    // A newer firmware's record of kind 77 (intact): skipped, appending goes on behind it.
    let mut other = rec(RecordKind::Plans, 30, 5);
    other[5] = 77;
    let n = other.len();
    let crc = crc32(&other[..n - CRC_LEN]);
    other[n - CRC_LEN..].copy_from_slice(&crc.to_le_bytes());
    other.resize(n.div_ceil(4) * 4, 0xFF);
    let tail = s.active_region().unwrap().end - s.free() as u32;
    s.flash_mut().write(tail, &other).unwrap();
    s.mount().unwrap();
    assert_eq!(load_all(&mut s), before);
    assert!(s.free() > 0);
    let r = rec(RecordKind::Signing, 41, 6);
    s.save(RecordKind::Signing, &r).unwrap();
    assert_eq!(s.generation(), Some(g), "appended");
    let mut s = remount(s, A, B);
    let want = [before[0].clone(), before[1].clone(), Some(r)];
    assert_eq!(load_all(&mut s), want);
    // A record of format version 9: the scan ends there, the next save compacts.
    let mut v9 = rec(RecordKind::Params, 30, 7);
    v9[4] = 9;
    v9.resize(v9.len().div_ceil(4) * 4, 0xFF);
    let tail = s.active_region().unwrap().end - s.free() as u32;
    s.flash_mut().write(tail, &v9).unwrap();
    s.mount().unwrap();
    assert_eq!(load_all(&mut s), want);
    assert_eq!(s.free(), 0);
    let p = rec(RecordKind::Params, 5, 8);
    s.save(RecordKind::Params, &p).unwrap();
    assert_eq!(s.generation(), Some(g + 1), "compacted");
    let mut s = remount(s, A, B);
    assert_eq!(
        load_all(&mut s),
        [Some(p), want[1].clone(), want[2].clone()]
    );
}

#[derive(Clone, Debug)]
struct Save {
    kind: usize,
    len: usize,
    seed: u32,
}

fn save_op() -> impl Strategy<Value = Save> {
    (
        0usize..3,
        prop_oneof![8 => 0usize..700, 1 => 5000usize..5770],
        any::<u32>(),
    )
        .prop_map(|(kind, len, seed)| Save { kind, len, seed })
}

/// Runs `ops`, the power going after `cut` byte writes and erases; remounts and checks: every
/// kind but the one being saved as last saved, that one old or new; then runs the rest.
fn run_with_cut(ops: &[Save], cut: u64) {
    let mut f = flash();
    f.cut_after(cut);
    let mut s = storage(f);
    let mut model: Records = [None, None, None];
    let mut pending = None;
    for (i, op) in ops.iter().enumerate() {
        let kind = kind_of(op.kind);
        let r = rec(kind, op.len.min(kind.max_len() - OVERHEAD), op.seed);
        match s.save(kind, &r) {
            Ok(()) => model[op.kind] = Some(r),
            Err(e) => {
                assert_eq!(e, StorageError::Io);
                pending = Some((i, r));
                break;
            }
        }
    }
    let mut s = remount(s, A, B);
    let got = load_all(&mut s);
    let rest = match pending {
        Some((i, new)) => {
            let k = ops[i].kind;
            for j in 0..3 {
                if j == k {
                    assert!(got[j] == model[j] || got[j].as_deref() == Some(&new[..]));
                } else {
                    assert_eq!(got[j], model[j]);
                }
            }
            model[k] = got[k].clone();
            &ops[i + 1..]
        }
        None => {
            assert_eq!(got, model);
            &[][..]
        }
    };
    for op in rest {
        let kind = kind_of(op.kind);
        let r = rec(kind, op.len.min(kind.max_len() - OVERHEAD), op.seed);
        s.save(kind, &r).unwrap();
        model[op.kind] = Some(r);
    }
    let mut s = remount(s, A, B);
    assert_eq!(load_all(&mut s), model);
    assert_eq!(s.flash().violations, 0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Random save sequences cut at a random point.
    #[test]
    fn random_saves_cut_anywhere_leave_old_or_new(
        ops in proptest::collection::vec(save_op(), 1..60),
        cut in 0u64..60_000,
    ) {
        run_with_cut(&ops, cut);
    }
}

// ---------------------------------------------------------------- 4. corrupt contents

/// A flash where both regions hold valid headers (a few compactions done) and records.
fn lived_in() -> (Flash, [Vec<Vec<u8>>; 3]) {
    let mut s = storage(flash());
    let mut saved: [Vec<Vec<u8>>; 3] = Default::default();
    for i in 0..130u32 {
        let k = (i % 3) as usize;
        let r = rec(kind_of(k), 150 + (i as usize * 37) % 300, i);
        s.save(kind_of(k), &r).unwrap();
        saved[k].push(r);
    }
    assert!(s.generation().unwrap() >= 3);
    (s.into_inner(), saved)
}

/// Mounts `f` and loads everything: no panic, and whatever is returned is a record once saved.
fn check_survives(f: Flash, saved: &[Vec<Vec<u8>>; 3]) {
    let mut s = storage(f);
    load_all_checked(&mut s);
    let mut buf = vec![0u8; MAX_RECORD_LEN];
    for (k, kind) in RecordKind::ALL.into_iter().enumerate() {
        if let Ok(Some(n)) = s.load(kind, &mut buf) {
            assert!(saved[k].iter().any(|r| r[..] == buf[..n]));
        }
    }
    // A save still goes through and loads back.
    let r = rec(RecordKind::Plans, 64, 999);
    s.save(RecordKind::Plans, &r).unwrap();
    let n = s.load(RecordKind::Plans, &mut buf).unwrap().unwrap();
    assert_eq!(&buf[..n], &r[..]);
    let mut s = remount(s, A, B);
    let n = s.load(RecordKind::Plans, &mut buf).unwrap().unwrap();
    assert_eq!(&buf[..n], &r[..]);
    load_all_checked(&mut s);
}

#[test]
fn every_flipped_bit_in_the_headers_and_records_is_survived() {
    let (f, saved) = lived_in();
    let s = storage(f.clone());
    let active = s.active_region().unwrap();
    let used = active.end - s.free() as u32;
    // Every bit of both headers and of the first records; every 61st byte of the rest.
    let mut spots: Vec<u32> = (0..REGION_HEADER_LEN as u32)
        .flat_map(|i| [A.start + i, B.start + i])
        .collect();
    let records = active.start + REGION_HEADER_LEN as u32;
    spots.extend(records..(records + 700).min(used));
    spots.extend((records + 700..used).step_by(61));
    let mut buf = vec![0u8; MAX_RECORD_LEN];
    for at in spots {
        for bit in 0..8 {
            let mut g = f.clone();
            g.mem[at as usize] ^= 1 << bit;
            let mut s = storage(g);
            for (k, kind) in RecordKind::ALL.into_iter().enumerate() {
                // Never a panic, never a record that was not saved (so never a bad CRC).
                if let Ok(Some(n)) = s.load(kind, &mut buf) {
                    assert!(
                        saved[k].iter().any(|r| r[..] == buf[..n]),
                        "bit {bit} at {at:#x}: a {} record that was never saved",
                        kind.name()
                    );
                }
            }
        }
    }
    // Full recoveries (mount, save, remount) from flipped bits.
    for at in [A.start + 5, B.start + 9, records + 20, used - 3] {
        let mut g = f.clone();
        g.mem[at as usize] ^= 0x10;
        check_survives(g, &saved);
    }
}

#[test]
fn a_record_corrupted_after_the_mount_is_refused_not_returned() {
    let mut s = storage(filled());
    // Params (312 bytes) first, then plans.
    let plans_at = s.active_region().unwrap().start + REGION_HEADER_LEN as u32 + 312 + 20;
    s.flash_mut().mem[plans_at as usize] ^= 4;
    let mut buf = vec![0u8; MAX_RECORD_LEN];
    assert_eq!(
        s.load(RecordKind::Plans, &mut buf),
        Err(StorageError::BadChecksum)
    );
    assert!(s.load(RecordKind::Params, &mut buf).unwrap().is_some());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Both regions full of random bytes.
    #[test]
    fn random_flash_contents_never_panic(seed in any::<u64>(), ff_runs in any::<bool>()) {
        let mut f = flash();
        let mut x = seed | 1;
        for r in [A, B] {
            for i in r.start..r.end {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                f.mem[i as usize] = if ff_runs && (x >> 40) % 4 == 0 { 0xFF } else { x as u8 };
            }
        }
        check_survives(f, &Default::default());
    }

    /// A valid history with random patches anywhere in the regions, including fake headers and
    /// record starts.
    #[test]
    fn random_patches_never_panic_nor_return_bad_records(
        patches in proptest::collection::vec(
            (0u32..36 * 1024, proptest::collection::vec(any::<u8>(), 1..64), 0usize..4),
            1..8,
        ),
    ) {
        let (mut f, saved) = lived_in();
        for (off, bytes, style) in patches {
            let at = A.start as usize + off as usize;
            let mut bytes = bytes;
            match style {
                // A plausible region header (any generation) or a record start.
                1 => bytes.splice(0..0, *b"SMHF").for_each(drop),
                2 => bytes.splice(0..0, *b"SMHD\x01\x02").for_each(drop),
                // A valid region header with a random generation at a region's start.
                3 => {
                    let g = u32::from_le_bytes([bytes[0], off as u8, 0, bytes[0] >> 4]);
                    let mut h = [0u8; 12];
                    h[..4].copy_from_slice(b"SMHF");
                    h[4..8].copy_from_slice(&g.to_le_bytes());
                    let crc = crc32(&h[..8]);
                    h[8..].copy_from_slice(&crc.to_le_bytes());
                    let start = if off % 2 == 0 { A.start } else { B.start };
                    f.mem[start as usize..start as usize + 12].copy_from_slice(&h);
                    continue;
                }
                _ => {}
            }
            for (i, b) in bytes.into_iter().enumerate() {
                if let Some(m) = f.mem.get_mut(at + i) {
                    if at + i < B.end as usize {
                        *m = b;
                    }
                }
            }
        }
        check_survives(f, &saved);
    }
}

// ---------------------------------------------------------------- 5. bad construction

#[test]
fn bad_regions_are_refused() {
    let new = |a: Range<u32>, b: Range<u32>| FlashStorage::new(flash(), a, b).err();
    let min = FlashStorage::<Flash>::min_region_len() as u32;
    assert!(min > 3 * MAX_RECORD_LEN as u32);
    assert_eq!(new(A, A), Some(RegionError::Overlap));
    assert_eq!(
        new(A, A.start + 2048..A.end + 2048),
        Some(RegionError::Overlap)
    );
    assert_eq!(new(B, A.start..B.start + 2048), Some(RegionError::Overlap));
    assert_eq!(new(0..16384, 16384..32768), Some(RegionError::TooSmall));
    assert_eq!(new(A, 4096..4096), Some(RegionError::Empty));
    #[allow(clippy::reversed_empty_ranges)]
    let reversed = B.end..B.start;
    assert_eq!(new(A, reversed), Some(RegionError::Empty));
    assert_eq!(new(A.start + 4..A.end, B), Some(RegionError::Misaligned));
    assert_eq!(new(A, B.start..B.end + 1), Some(RegionError::Misaligned));
    assert_eq!(
        new(A, B.start..CAPACITY as u32 + 2048),
        Some(RegionError::OutOfBounds)
    );
    assert_eq!(new(A, B), None);
    // Adjacent is fine, either order.
    assert!(FlashStorage::new(flash(), B, A).is_ok());

    // Flashes whose units the copy buffer cannot take.
    fn unsupported<const R: usize, const W: usize, const E: usize>() -> Option<RegionError> {
        let f = SimFlash::<R, W, E>::new(1 << 17, &[]);
        FlashStorage::new(f, 0..1 << 16, 1 << 16..1 << 17).err()
    }
    assert_eq!(
        unsupported::<1, 3, 4096>(),
        Some(RegionError::UnsupportedFlash)
    );
    assert_eq!(
        unsupported::<1, 512, 4096>(),
        Some(RegionError::UnsupportedFlash)
    );
    assert_eq!(
        unsupported::<2, 3, 4096>(),
        Some(RegionError::UnsupportedFlash)
    );
    assert_eq!(
        unsupported::<0, 4, 4096>(),
        Some(RegionError::UnsupportedFlash)
    );
    assert_eq!(
        unsupported::<1, 4, 0>(),
        Some(RegionError::UnsupportedFlash)
    );
    assert_eq!(unsupported::<1, CHUNK, 4096>(), None);
    for e in [
        RegionError::UnsupportedFlash,
        RegionError::Empty,
        RegionError::OutOfBounds,
        RegionError::Misaligned,
        RegionError::Overlap,
        RegionError::TooSmall,
    ] {
        assert!(!e.as_str().is_empty() && e.as_str().len() <= 19);
        assert_eq!(e.to_string(), e.as_str());
    }
}

#[test]
fn the_header_overhead_is_one_write_unit_rounded_header() {
    assert_eq!(FlashStorage::<SimFlash<1, 1, 2048>>::header_len(), 12);
    assert_eq!(FlashStorage::<SimFlash<1, 4, 2048>>::header_len(), 12);
    assert_eq!(FlashStorage::<SimFlash<1, 8, 2048>>::header_len(), 16);
    assert_eq!(FlashStorage::<SimFlash<32, 32, 2048>>::header_len(), 32);
}

// ------------------------------------------------------------------ signing record flash wear

/// The STM32F405's record sectors (10 and 11, 128 KiB each) in its 1 MiB flash.
type F405 = SimFlash<1, 1, { 128 * 1024 }>;
const S10: Range<u32> = 0xC0000..0xE0000;
const S11: Range<u32> = 0xE0000..0x100000;

/// A keyed vehicle left on, disarmed, for `seconds`, on the F405's record sectors, saving what
/// changed once a second as the board does (`firmware/boards/bsp`): the record writes and the
/// erases of the busier sector. `old_way`: the signing record carries the running clock (as
/// before the clock was persisted every 5 min), so it changes every second.
fn keyed_disarmed(seconds: u64, old_way: bool) -> (u32, u32) {
    use smh_firmware::link::SecretKey;
    use smh_firmware::node::{GeoOrigin, Node};
    use smh_firmware::params::Settings;
    let unix0 = 1_800_000_000_000_000u64;
    let mut store = mount(F405::new(0x100000, &[S10, S11]), S10, S11);
    let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
    node.set_signing_key(Some(SecretKey::new([7; 32])), 0);
    let at_rest = smh_firmware::VehicleState::at_rest(Default::default(), 0.0);
    let mut last: [Option<Vec<u8>>; 3] = [None, None, None];
    let mut writes = 0u32;
    let mut buf = vec![0u8; MAX_RECORD_LEN];
    for s in 0..seconds {
        node.set_signing_time(unix0 + s * 1_000_000);
        node.tick(s * 1_000_000, &at_rest);
        for (i, kind) in RecordKind::ALL.into_iter().enumerate() {
            let n = if old_way && kind == RecordKind::Signing {
                let mut p = [0u8; 41];
                p[..32].copy_from_slice(&[7; 32]);
                p[32..40].copy_from_slice(&node.signing_clock().to_le_bytes());
                encode_record(kind, &p, &mut buf).unwrap()
            } else {
                node.save_record(kind, &mut buf).unwrap()
            };
            if last[i].as_deref() != Some(&buf[..n]) {
                store.save(kind, &buf[..n]).unwrap();
                last[i] = Some(buf[..n].to_vec());
                writes += 1;
            }
        }
    }
    let f = store.flash();
    (
        writes,
        f.erase_count(S10.start).max(f.erase_count(S11.start)),
    )
}

#[test]
fn a_keyed_disarmed_hour_writes_the_signing_record_every_5_min_not_every_second() {
    let (now, _) = keyed_disarmed(3_600, false);
    let (old, _) = keyed_disarmed(3_600, true);
    // 12 due saves an hour, plus the first record of each of the 3 kinds.
    assert_eq!(now, 12 + 3, "record writes in an hour");
    assert_eq!(old, 3_600 + 2, "the old way: every second");
}

/// The flash-wear figure (a report: `cargo test --release -p smh-firmware --test
/// flash_storage wear_report -- --ignored --nocapture`, about 20 s): 10 keyed disarmed days,
/// and 1 day the old way, on the F405's sectors.
#[test]
#[ignore]
fn wear_report() {
    let days = 10;
    let (w_now, e_now) = keyed_disarmed(days * 86_400, false);
    let (w_old, e_old) = keyed_disarmed(86_400, true);
    let years = |erases_per_day: f64| 10_000.0 / erases_per_day / 365.0;
    println!(
        "{days} keyed disarmed days: {w_now} record writes, {e_now} erases of the busier sector \
         ({:.0} years to 10,000 cycles); the old way, 1 day: {w_old} writes, {e_old} erases \
         ({:.1} years)",
        years(e_now.max(1) as f64 / days as f64),
        years(e_old as f64)
    );
}
