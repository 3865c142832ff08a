//! The dimensions: the error-state size and the first index of each block, the history
//! and queue lengths.

/// Error-state size and the first index of each block.
pub(super) const N: usize = 15;
pub(super) const TH: usize = 0;
pub(super) const VE: usize = 3;
pub(super) const PO: usize = 6;
pub(super) const BG: usize = 9;
pub(super) const BA: usize = 12;

/// History steps (a power of two): 32 x 10 ms = 320 ms.
pub(super) const HIST_N: usize = 32;
/// Queue length per fix kind.
pub(super) const QN: usize = 8;

pub(super) type Mat = [[f32; N]; N];
