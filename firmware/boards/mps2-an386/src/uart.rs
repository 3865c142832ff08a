//! Polled driver for the ARM CMSDK APB UART (QEMU mps2-an386: UART0 at 0x4000_4000).

use core::ptr::{read_volatile, write_volatile};

/// UART0 of the mps2-an385/an386 machines (QEMU's first `-serial`).
pub const UART0_BASE: usize = 0x4000_4000;

const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const BAUDDIV: usize = 0x10;

const STATE_TX_FULL: u32 = 1 << 0;
const STATE_RX_FULL: u32 = 1 << 1;
const CTRL_TX_EN: u32 = 1 << 0;
const CTRL_RX_EN: u32 = 1 << 1;

pub struct Uart {
    base: usize,
}

impl Uart {
    /// # Safety
    /// `base` must be the address of a CMSDK APB UART that nothing else drives.
    pub const unsafe fn new(base: usize) -> Self {
        Uart { base }
    }

    fn reg(&self, offset: usize) -> *mut u32 {
        (self.base + offset) as *mut u32
    }

    /// Enables transmitter and receiver (QEMU drops output until TX is enabled) at
    /// `core_hz / baud` (the divider only matters on real hardware).
    pub fn init(&mut self, core_hz: u32, baud: u32) {
        // SAFETY: registers of the UART this value owns (see `new`).
        unsafe {
            write_volatile(self.reg(BAUDDIV), (core_hz / baud).max(16));
            write_volatile(self.reg(CTRL), CTRL_TX_EN | CTRL_RX_EN);
        }
    }

    /// A received byte, if one is waiting.
    pub fn read(&mut self) -> Option<u8> {
        // SAFETY: as in `init`.
        unsafe {
            if read_volatile(self.reg(STATE)) & STATE_RX_FULL != 0 {
                Some(read_volatile(self.reg(DATA)) as u8)
            } else {
                None
            }
        }
    }

    /// Sends `bytes`, waiting while the transmit buffer is full.
    pub fn write_all(&mut self, bytes: &[u8]) {
        for &b in bytes {
            // SAFETY: as in `init`.
            unsafe {
                while read_volatile(self.reg(STATE)) & STATE_TX_FULL != 0 {}
                write_volatile(self.reg(DATA), b as u32);
            }
        }
    }
}
