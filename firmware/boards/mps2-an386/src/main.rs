//! The SMH flight controller on QEMU's `mps2-an386` (Cortex-M4F at 25 MHz): an FPGA
//! evaluation board, the image the project started on. This crate only brings up SysTick and
//! UART0 (CMSDK APB UART, polled) for MAVLink; the HIL loop, figures, panic path and safe
//! outputs are `smh-bsp`, the node and controller `smh-firmware`. The board has no actuators
//! and no non-volatile memory: the outputs are the SMH_ACTUATORS reply only, and the records
//! are not kept ([`smh_bsp::NoStorage`]).
#![no_std]
#![no_main]

mod uart;

use core::panic::PanicInfo;
use cortex_m_rt::{entry, exception};
use smh_bsp::{Board, NoStorage};
use smh_firmware::storage::Storage;
use uart::{Uart, UART0_BASE};

/// Core clock of the mps2-an386 (SysTick counts it).
const CORE_HZ: u32 = 25_000_000;
const BAUD: u32 = 115_200;

struct Mps2 {
    uart: Uart,
    storage: NoStorage,
}

impl Mps2 {
    /// # Safety
    /// Nothing else may drive UART0 (`main`, or a fault handler once `main` has stopped).
    unsafe fn take() -> Self {
        // SAFETY: as the caller promises.
        let mut uart = unsafe { Uart::new(UART0_BASE) };
        uart.init(CORE_HZ, BAUD);
        Mps2 {
            uart,
            storage: NoStorage,
        }
    }
}

impl Board for Mps2 {
    fn read(&mut self) -> Option<u8> {
        self.uart.read()
    }
    fn write_all(&mut self, bytes: &[u8]) {
        self.uart.write_all(bytes)
    }
    /// No actuators on this machine: in HIL the outputs are the SMH_ACTUATORS reply.
    fn set_pulses(&mut self, _pulses: [u16; 4], _rate_hz: u16) {}
    fn storage(&mut self) -> &mut dyn Storage {
        &mut self.storage
    }
}

#[entry]
fn main() -> ! {
    smh_bsp::figures::paint_stack();
    let mut cp = cortex_m::Peripherals::take().unwrap_or_else(|| panic!());
    smh_bsp::clock::start(&mut cp.SYST, CORE_HZ);
    // SAFETY: the only UART0 user until a fault handler takes over.
    let mut board = unsafe { Mps2::take() };
    smh_bsp::run(&mut board)
}

/// A fault is handled like a panic: safe outputs, a report naming the faulting pc.
#[exception]
unsafe fn HardFault(ef: &cortex_m_rt::ExceptionFrame) -> ! {
    let mut pc = [0u8; 10];
    let pc = smh_bsp::digits(ef.pc(), &mut pc);
    // SAFETY: the faulted code no longer runs; the handler owns UART0 from here on.
    let mut board = unsafe { Mps2::take() };
    smh_bsp::on_fault(&mut board, &[b"PANIC HardFault pc=", pc])
}

#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    cortex_m::interrupt::disable();
    // SAFETY: the main loop no longer runs; the panic handler owns UART0 from here on.
    let mut board = unsafe { Mps2::take() };
    smh_bsp::on_panic(&mut board, info)
}
