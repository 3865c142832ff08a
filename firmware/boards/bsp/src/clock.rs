//! The board clock: SysTick at [`TICK_HZ`], the only time base (QEMU's STM32 timers ignore the
//! HAL's delays), and a cycle counter built on it for the instruction figures.

use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::{SCB, SYST};
use cortex_m_rt::exception;

/// SysTick interrupts per second.
pub const TICK_HZ: u32 = 100;

static SYSTICKS: AtomicU32 = AtomicU32::new(0);
static RELOAD: AtomicU32 = AtomicU32::new(0);

#[exception]
fn SysTick() {
    SYSTICKS.fetch_add(1, Ordering::Relaxed);
}

/// Starts SysTick on the core clock (`core_hz`) at [`TICK_HZ`] and waits until it counts.
pub fn start(syst: &mut SYST, core_hz: u32) {
    let reload = core_hz / TICK_HZ - 1;
    RELOAD.store(reload, Ordering::Relaxed);
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(reload);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
    // VAL reads 0 until the counter has loaded the reload value.
    while SYST::get_current() == 0 {}
}

/// SysTick interrupts since [`start`] (10 ms each).
pub fn systicks() -> u32 {
    SYSTICKS.load(Ordering::Relaxed)
}

/// Core clock cycles since [`start`] (SysTick wraps counted), for cost measurement.
pub fn cycles() -> u64 {
    let reload = RELOAD.load(Ordering::Relaxed);
    loop {
        let t0 = SYSTICKS.load(Ordering::Relaxed);
        let v0 = SYST::get_current();
        // A wrap whose interrupt has not run yet: the counter has reloaded but SYSTICKS is
        // one short. Read without this, the figure went back a whole period (a bench tick
        // measured as 2^64 - 1 cycles, once a layout change moved a read onto a wrap).
        let pending = SCB::is_pendst_pending();
        let v1 = SYST::get_current();
        let t1 = SYSTICKS.load(Ordering::Relaxed);
        if t0 == t1 {
            // Pending: v1 was read after the wrap; not pending: v0 was read before any.
            let (wraps, v) = if pending {
                (t0 as u64 + 1, v1)
            } else {
                (t0 as u64, v0)
            };
            return wraps * (reload as u64 + 1) + reload.saturating_sub(v) as u64;
        }
    }
}
