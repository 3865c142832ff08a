//! A cursor over the fuzzer's bytes that the harnesses decode into operations.
//!
//! Every read succeeds: past the end of the data it yields zeros (and `bytes` an empty slice),
//! so any input is a valid program and a mutation never makes the rest of it unparseable.
//! Choices are biased towards values that matter to the firmware (`f32` specials, small counts,
//! our own system id) while still reaching every value.

/// Floats worth trying anywhere a float is read: specials, boundaries and the values the
/// firmware compares against (PX4's force magic, arm = 1.0, the mode numbers).
pub const SPECIAL_F32: [f32; 24] = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    2.0,
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::MAX,
    f32::MIN,
    f32::MIN_POSITIVE,
    1.0e-45, // the smallest subnormal
    -1.0e-45,
    f32::EPSILON,
    21196.0, // PX4's force arm/disarm magic
    3.0,
    4.0,
    6.0,
    1.0e6,
    1.0e9,
    -1.0e9,
    100.0,
    0.1,
];

#[derive(Clone, Debug)]
pub struct Input<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Input<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Input { data, pos: 0 }
    }

    /// Whether every byte has been read.
    pub fn is_empty(&self) -> bool {
        self.pos >= self.data.len()
    }

    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    pub fn u8(&mut self) -> u8 {
        match self.data.get(self.pos) {
            Some(&b) => {
                self.pos += 1;
                b
            }
            None => 0,
        }
    }

    pub fn bool(&mut self) -> bool {
        self.u8() & 1 != 0
    }

    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }

    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }

    pub fn u64(&mut self) -> u64 {
        u64::from(self.u32()) | u64::from(self.u32()) << 32
    }

    pub fn i16(&mut self) -> i16 {
        self.u16() as i16
    }

    /// A value in `0..n` (`n > 0`), from one byte when `n <= 256`.
    pub fn below(&mut self, n: usize) -> usize {
        debug_assert!(n > 0);
        if n <= 256 {
            usize::from(self.u8()) % n
        } else {
            usize::from(self.u16()) % n
        }
    }

    /// One of `items` (non-empty).
    pub fn pick<T: Copy>(&mut self, items: &[T]) -> T {
        items[self.below(items.len())]
    }

    /// Up to `n` raw bytes (fewer at the end of the data).
    pub fn bytes(&mut self, n: usize) -> &'a [u8] {
        let start = self.pos.min(self.data.len());
        let end = start.saturating_add(n).min(self.data.len());
        self.pos = end;
        &self.data[start..end]
    }

    /// A float: a special value, a small "human" value, a value in `[-1000, 1000]`, or raw bits.
    pub fn f32(&mut self) -> f32 {
        let sel = self.u8();
        match sel {
            0..=95 => SPECIAL_F32[usize::from(sel) % SPECIAL_F32.len()],
            96..=159 => f32::from(self.i16()) / 100.0,
            160..=223 => f32::from(self.i16()) * (1000.0 / 32768.0),
            _ => f32::from_bits(self.u32()),
        }
    }

    /// A finite float in `[lo, hi]` (a boundary, or a point between them).
    pub fn f32_in(&mut self, lo: f32, hi: f32) -> f32 {
        match self.u8() % 8 {
            0 => lo,
            1 => hi,
            _ => {
                let frac = f32::from(self.u16()) / f32::from(u16::MAX);
                (lo + (hi - lo) * frac).clamp(lo, hi)
            }
        }
    }
}
