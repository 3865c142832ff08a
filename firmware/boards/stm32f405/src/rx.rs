//! Received bytes of a USART, from its interrupt to the main loop: a single-producer,
//! single-consumer ring (the interrupt pushes, the loop pops). Bytes arriving to a full ring
//! are dropped and counted; the MAVLink parser then sees a broken frame and resynchronises.

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicU32, AtomicUsize, Ordering};
use stm32f4xx_hal::pac;

const SIZE: usize = 1024;

pub struct Ring {
    buf: UnsafeCell<[u8; SIZE]>,
    /// Next slot to write (the interrupt's).
    head: AtomicUsize,
    /// Next slot to read (the loop's).
    tail: AtomicUsize,
    pub dropped: AtomicU32,
}

// SAFETY: one producer (the interrupt) writes only the slot at `head` before publishing it,
// one consumer (the loop, or the panic path once interrupts are off) reads only slots
// published and not yet released; the atomics order the accesses.
unsafe impl Sync for Ring {}

impl Ring {
    pub const fn new() -> Self {
        Ring {
            buf: UnsafeCell::new([0; SIZE]),
            head: AtomicUsize::new(0),
            tail: AtomicUsize::new(0),
            dropped: AtomicU32::new(0),
        }
    }

    /// From the interrupt only.
    fn push(&self, b: u8) {
        let head = self.head.load(Ordering::Relaxed);
        let next = (head + 1) % SIZE;
        if next == self.tail.load(Ordering::Acquire) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        // SAFETY: slot `head` is not visible to the consumer until `head` moves past it.
        unsafe { (*self.buf.get())[head] = b };
        self.head.store(next, Ordering::Release);
    }

    /// From the main loop only.
    pub fn pop(&self) -> Option<u8> {
        let tail = self.tail.load(Ordering::Relaxed);
        if tail == self.head.load(Ordering::Acquire) {
            return None;
        }
        // SAFETY: slot `tail` was published by the producer and is not reused until released.
        let b = unsafe { (*self.buf.get())[tail] };
        self.tail.store((tail + 1) % SIZE, Ordering::Release);
        Some(b)
    }
}

/// The receive interrupt of a USART: every waiting byte into `ring` (an overrun clears by
/// the same SR-then-DR read).
pub fn drain(regs: *const pac::usart1::RegisterBlock, ring: &Ring) {
    // SAFETY: `regs` is the interrupt's own USART; SR then DR reads are its receive path.
    let usart = unsafe { &*regs };
    loop {
        let sr = usart.sr().read();
        if sr.rxne().bit_is_clear() && sr.ore().bit_is_clear() {
            return;
        }
        let b = usart.dr().read().bits() as u8;
        if sr.rxne().bit_is_set() {
            ring.push(b);
        }
    }
}
