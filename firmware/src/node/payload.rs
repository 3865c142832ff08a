//! Reading fields out of a received payload.

/// A little-endian f32 at byte `i` of a (zero-filled, 255-byte) payload.
pub(super) fn f32_at(p: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]])
}

/// A little-endian i32 at byte `i` of a (zero-filled, 255-byte) payload.
pub(super) fn i32_at(p: &[u8], i: usize) -> i32 {
    i32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]])
}
