//! A small fixed ring queue (one per fix kind).

/// A small fixed ring queue (oldest dropped when full).
#[derive(Clone, Copy, Debug)]
pub(super) struct Ring<T: Copy, const M: usize> {
    pub(super) buf: [Option<T>; M],
    pub(super) head: usize,
    pub(super) len: usize,
}

impl<T: Copy, const M: usize> Ring<T, M> {
    pub(super) const fn new() -> Self {
        Ring {
            buf: [None; M],
            head: 0,
            len: 0,
        }
    }
    /// Pushes; true if the oldest entry had to be dropped.
    pub(super) fn push(&mut self, x: T) -> bool {
        let mut dropped = false;
        if self.len >= M {
            self.head = (self.head + 1) % M;
            self.len = M - 1;
            dropped = true;
        }
        let i = (self.head + self.len) % M;
        if let Some(slot) = self.buf.get_mut(i) {
            *slot = Some(x);
        }
        self.len += 1;
        dropped
    }
    pub(super) fn pop(&mut self) -> Option<T> {
        if self.len == 0 {
            return None;
        }
        let x = self.buf.get_mut(self.head).and_then(|s| s.take());
        self.head = (self.head + 1) % M;
        self.len -= 1;
        x
    }
}
