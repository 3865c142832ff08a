//! The SMH flight controller on an STM32F405 (Cortex-M4F, 1 MiB flash, 128 KiB SRAM + 64 KiB
//! CCM), the chip of most small flight controllers; also QEMU's `netduinoplus2`.
//!
//! This crate brings up the chip and implements `smh_bsp::Board`; the HIL loop, figures,
//! panic path and safe outputs are `smh-bsp`, the node and controller `smh-firmware`.
//! - Clocks: on silicon HSE ([`HSE_HZ`], 8 MHz unless `SMH_HSE_HZ` says otherwise at build
//!   time) and the PLL at 168 MHz. QEMU does not model RCC (its ready bits read 0, so waiting
//!   for the PLL hangs): RCC_CR reads 0 there, HSI on and ready on silicon, so that register
//!   picks HSI under QEMU. The core runs at 168 MHz either way (QEMU's is fixed), so SysTick,
//!   the only time base, has one reload for both.
//! - USART1 (PA9 TX, PA10 RX; QEMU's first `-serial`): MAVLink and the HIL link. USART2 (PA2,
//!   PA3; the second `-serial`): a telemetry radio, the node's link 1. Reception is
//!   interrupt-driven into ring buffers (QEMU models no DMA); transmission polls TXE.
//! - TIM3 PWM on PB4, PB5, PB0, PB1 (channels 1-4: upper rotor, lower rotor, `l_x` and `l_y`
//!   swash servos by default; `PWM_MAIN_FUNC1..4` remap them, `PWM_MAIN_TIM0` sets the rate),
//!   safe (rotors off, masses centred) from boot, on panic and on HIL link loss.
//! - SPI1 (PA5 SCK, PA6 MISO, PA7 MOSI, PA4 CS): the ICM-42688-P, probed at boot; a failed
//!   WHO_AM_I (QEMU has no SPI device: it reads 0) is reported as a sensor fault.
//! - Records (parameters, plans, signing key): flash sectors 10 and 11 on silicon; RAM under
//!   QEMU, whose flash ignores writes.
#![no_std]
#![no_main]

mod flash;
mod rx;

use core::panic::PanicInfo;
use cortex_m_rt::{entry, exception};
use embedded_hal::delay::DelayNs;
use smh_bsp::{Board, BoardNode};
use smh_dialect::smh::MavSeverity;
use smh_firmware::storage::{
    RamStorage, Storage, PARAMS_RECORD_MAX, PLANS_RECORD_MAX, SIGNING_RECORD_LEN,
};
use smh_icm42688::{Config as ImuConfig, Icm42688};
use stm32f4xx_hal::pac::{self, interrupt};
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::rcc::Config as RccConfig;
use stm32f4xx_hal::serial::{self, Serial};
use stm32f4xx_hal::spi::{Mode, Phase, Polarity, Spi};

/// Core clock [Hz]: the PLL's on silicon, QEMU's fixed one.
const CORE_HZ: u32 = 168_000_000;
/// The board's crystal [Hz] (`SMH_HSE_HZ` at build time; 8 MHz, the common one).
const HSE_HZ: u32 = parse_hz(match option_env!("SMH_HSE_HZ") {
    Some(v) => v,
    None => "8000000",
});
const BAUD: u32 = 115_200;
/// RAM records under QEMU: room for one of each kind.
const RAM_STORAGE: usize = PARAMS_RECORD_MAX + PLANS_RECORD_MAX + SIGNING_RECORD_LEN;

const fn parse_hz(s: &str) -> u32 {
    let b = s.as_bytes();
    let mut v = 0u32;
    let mut i = 0;
    while i < b.len() {
        assert!(
            b[i].is_ascii_digit(),
            "SMH_HSE_HZ must be a number of hertz"
        );
        v = v * 10 + (b[i] - b'0') as u32;
        i += 1;
    }
    assert!(v >= 4_000_000 && v <= 26_000_000, "SMH_HSE_HZ: 4-26 MHz");
    v
}

/// The RAM records (static, not on `main`'s stack, which never unwinds).
fn ram_records() -> &'static mut RamStorage<RAM_STORAGE> {
    static mut RECORDS: RamStorage<RAM_STORAGE> = RamStorage::new();
    // SAFETY: called once, from `main`.
    unsafe { &mut *core::ptr::addr_of_mut!(RECORDS) }
}

static USART1_RX: rx::Ring = rx::Ring::new();
static USART2_RX: rx::Ring = rx::Ring::new();

#[interrupt]
fn USART1() {
    rx::drain(pac::USART1::ptr(), &USART1_RX);
}

#[interrupt]
fn USART2() {
    rx::drain(pac::USART2::ptr(), &USART2_RX);
}

/// Blocking byte writes on a USART (TXE polled; instant under QEMU).
fn usart_write(regs: *const pac::usart1::RegisterBlock, bytes: &[u8]) {
    // SAFETY: `regs` is USART1's or USART2's block; SR and DR are read/written by this one
    // writer (the receive interrupt only reads DR when RXNE is set, which a write does not
    // disturb).
    let usart = unsafe { &*regs };
    for &b in bytes {
        while usart.sr().read().txe().bit_is_clear() {}
        usart.dr().write(|w| unsafe { w.dr().bits(b as u16) });
    }
}

/// Delay on the SysTick cycle counter (the HAL's timer delays hang under QEMU).
struct CycleDelay;

impl DelayNs for CycleDelay {
    fn delay_ns(&mut self, ns: u32) {
        let wait = (ns as u64 * CORE_HZ as u64).div_ceil(1_000_000_000);
        let t0 = smh_bsp::clock::cycles();
        while smh_bsp::clock::cycles() - t0 < wait {}
    }
}

type Pwm = stm32f4xx_hal::timer::PwmManager<pac::TIM3, 1_000_000>;

/// The records' home: flash on silicon, RAM under QEMU.
enum Records {
    Flash(smh_firmware::flash_storage::FlashStorage<flash::F405Flash>),
    Ram(&'static mut RamStorage<RAM_STORAGE>),
}

struct F405 {
    pwm: Option<Pwm>,
    rate_hz: u16,
    records: Records,
    /// What the boot probe found, for `boot_report`.
    imu: ImuProbe,
    qemu: bool,
    /// Why the flash records could not be used (they are kept in RAM then).
    flash_error: Option<&'static str>,
}

#[derive(Clone, Copy)]
enum ImuProbe {
    Ok,
    Fault { what: &'static str, id: Option<u8> },
}

impl Board for F405 {
    fn read(&mut self) -> Option<u8> {
        USART1_RX.pop()
    }
    fn write_all(&mut self, bytes: &[u8]) {
        usart_write(pac::USART1::ptr(), bytes);
    }
    fn read_telemetry(&mut self) -> Option<u8> {
        USART2_RX.pop()
    }
    fn write_telemetry(&mut self, bytes: &[u8]) {
        usart_write(pac::USART2::ptr(), bytes);
    }
    fn has_telemetry(&self) -> bool {
        true
    }
    fn set_pulses(&mut self, pulses: [u16; 4], rate_hz: u16) {
        let Some(pwm) = self.pwm.as_mut() else {
            return set_pulses_raw(pulses);
        };
        if rate_hz != self.rate_hz && (50..=400).contains(&rate_hz) {
            pwm.set_period((1_000_000 / rate_hz as u32).micros());
            self.rate_hz = rate_hz;
        }
        set_pulses_raw(pulses);
    }
    fn read_back_pulses(&self) -> Option<[u16; 4]> {
        Some(read_back_pulses_raw())
    }
    fn storage(&mut self) -> &mut dyn Storage {
        match &mut self.records {
            Records::Flash(f) => f,
            Records::Ram(r) => *r,
        }
    }
    fn boot_report(&mut self, node: &mut BoardNode) {
        node.send_named_value_int(b"QEMU", self.qemu as u64);
        node.send_named_value_int(b"PWM_HZ", self.rate_hz as u64);
        match self.imu {
            ImuProbe::Ok => {
                node.send_status_text(MavSeverity::MAV_SEVERITY_INFO, b"IMU: ICM-42688-P ok")
            }
            ImuProbe::Fault { what, id } => {
                node.send_status_text(MavSeverity::MAV_SEVERITY_CRITICAL, what.as_bytes());
                if let Some(id) = id {
                    node.send_named_value_int(b"IMU_ID", id as u64);
                }
            }
        }
        let text: &[u8] = match (&self.records, self.flash_error) {
            (Records::Flash(_), _) => b"Records: flash sectors 10-11",
            (Records::Ram(_), None) => b"Records: RAM (QEMU: flash not modelled)",
            (Records::Ram(_), Some(e)) => {
                node.send_status_text(MavSeverity::MAV_SEVERITY_ERROR, e.as_bytes());
                b"Records: flash unusable, kept in RAM"
            }
        };
        node.send_status_text(MavSeverity::MAV_SEVERITY_INFO, text);
    }
}

/// The four compare registers of TIM3 [us].
fn read_back_pulses_raw() -> [u16; 4] {
    // SAFETY: reads of TIM3's compare registers, which only `set_pulses_raw` writes.
    let tim = unsafe { &*pac::TIM3::ptr() };
    core::array::from_fn(|i| tim.ccr(i).read().bits() as u16)
}

/// Writes the four compare registers of TIM3 (1 tick = 1 us).
fn set_pulses_raw(pulses: [u16; 4]) {
    // SAFETY: TIM3's compare registers; this board is their only writer.
    let tim = unsafe { &*pac::TIM3::ptr() };
    for (i, p) in pulses.into_iter().enumerate() {
        tim.ccr(i).write(|w| unsafe { w.bits(p as u32) });
    }
}

/// The clocks: HSI under QEMU (which does not model RCC), HSE and the PLL on silicon.
fn rcc_config(qemu: bool) -> RccConfig {
    if qemu {
        RccConfig::hsi()
    } else {
        RccConfig::hse(HSE_HZ.Hz()).sysclk(CORE_HZ.Hz())
    }
}

#[entry]
fn main() -> ! {
    smh_bsp::figures::paint_stack();
    let mut cp = cortex_m::Peripherals::take().unwrap_or_else(|| panic!());
    let dp = pac::Peripherals::take().unwrap_or_else(|| panic!());
    // QEMU's RCC is a stub reading 0; on silicon HSI is on and ready after reset.
    let qemu = dp.RCC.cr().read().bits() == 0;
    let mut rcc = dp.RCC.freeze(rcc_config(qemu));
    smh_bsp::clock::start(&mut cp.SYST, CORE_HZ);

    let gpioa = dp.GPIOA.split(&mut rcc);
    let gpiob = dp.GPIOB.split(&mut rcc);

    // Outputs first: safe pulses before anything else can go wrong.
    let (pwm, (ch1, ch2, ch3, ch4)) = dp.TIM3.pwm_us(2_500.micros(), &mut rcc);
    // The channels are not kept: the pins stay in PWM mode, and `set_pulses` writes the
    // compare registers directly.
    let mut chans = (
        ch1.with(gpiob.pb4.into_floating_input()), // PB4 boots as JTAG NJTRST
        ch2.with(gpiob.pb5),
        ch3.with(gpiob.pb0),
        ch4.with(gpiob.pb1),
    );
    chans.0.enable();
    chans.1.enable();
    chans.2.enable();
    chans.3.enable();
    let mut board = F405 {
        pwm: Some(pwm),
        rate_hz: 400,
        records: Records::Ram(ram_records()),
        imu: ImuProbe::Ok,
        qemu,
        flash_error: None,
    };
    board.set_pulses(
        smh_firmware::outputs::safe_pulses_us(&Default::default()),
        400,
    );

    let config = serial::Config::default().baudrate(BAUD.bps());
    match Serial::<_, u8>::new(dp.USART1, (gpioa.pa9, gpioa.pa10), config, &mut rcc) {
        Ok(mut s) => s.listen(serial::Event::RxNotEmpty),
        Err(_) => panic!(),
    }
    match Serial::<_, u8>::new(dp.USART2, (gpioa.pa2, gpioa.pa3), config, &mut rcc) {
        Ok(mut s) => s.listen(serial::Event::RxNotEmpty),
        Err(_) => panic!(),
    }
    // SAFETY: the handlers only touch their ring buffers and their USART's SR/DR.
    unsafe {
        cortex_m::peripheral::NVIC::unmask(pac::Interrupt::USART1);
        cortex_m::peripheral::NVIC::unmask(pac::Interrupt::USART2);
    }

    // The IMU on SPI1. Mode 3 (the ICM-42688-P takes 0 or 3), 8 MHz (it takes up to 24).
    let mode = Mode {
        polarity: Polarity::IdleHigh,
        phase: Phase::CaptureOnSecondTransition,
    };
    let spi = Spi::new(
        dp.SPI1,
        (Some(gpioa.pa5), Some(gpioa.pa6), Some(gpioa.pa7)),
        mode,
        8.MHz(),
        &mut rcc,
    );
    let cs = gpioa.pa4.into_push_pull_output();
    board.imu = match embedded_hal_bus::spi::ExclusiveDevice::new(spi, cs, CycleDelay) {
        Ok(dev) => probe_imu(dev),
        Err(_) => ImuProbe::Fault {
            what: "IMU: chip select failed",
            id: None,
        },
    };

    if !qemu {
        open_flash_records(&mut board, dp.FLASH);
    }
    smh_bsp::run(&mut board)
}

/// Brings up the ICM-42688-P on `dev`: the probe's result for the boot report.
fn probe_imu<D: embedded_hal::spi::SpiDevice>(dev: D) -> ImuProbe {
    let mut imu = Icm42688::new(dev, ImuConfig::default());
    match imu.init(&mut CycleDelay) {
        Ok(()) => ImuProbe::Ok,
        Err(e) => ImuProbe::Fault {
            what: e.describe(),
            id: match e {
                smh_icm42688::Error::WrongId { found } => Some(found),
                _ => None,
            },
        },
    }
}

/// The records in flash sectors 10 and 11 (silicon only: QEMU's flash ignores writes); a
/// flash that cannot be opened leaves them in RAM, reported at boot.
fn open_flash_records(board: &mut F405, regs: pac::FLASH) {
    match smh_firmware::flash_storage::FlashStorage::new(
        flash::F405Flash::new(regs),
        flash::SECTOR_10,
        flash::SECTOR_11,
    ) {
        Ok(f) => board.records = Records::Flash(f),
        Err(e) => board.flash_error = Some(e.as_str()),
    }
}

/// The panic path's board: the USARTs and TIM3 by register (the main loop has stopped).
struct PanicBoard;

impl Board for PanicBoard {
    fn read(&mut self) -> Option<u8> {
        // Interrupts are off on the panic path: poll the USART.
        // SAFETY: USART1's registers; the main loop no longer runs.
        let usart = unsafe { &*pac::USART1::ptr() };
        USART1_RX.pop().or_else(|| {
            let sr = usart.sr().read();
            if sr.rxne().bit_is_set() {
                Some(usart.dr().read().bits() as u8)
            } else {
                None
            }
        })
    }
    fn write_all(&mut self, bytes: &[u8]) {
        usart_write(pac::USART1::ptr(), bytes);
    }
    fn set_pulses(&mut self, pulses: [u16; 4], _rate_hz: u16) {
        set_pulses_raw(pulses);
    }
    fn read_back_pulses(&self) -> Option<[u16; 4]> {
        Some(read_back_pulses_raw())
    }
    fn storage(&mut self) -> &mut dyn Storage {
        unreachable_storage()
    }
}

/// The panic path never saves records.
fn unreachable_storage() -> &'static mut dyn Storage {
    static mut NONE: smh_bsp::NoStorage = smh_bsp::NoStorage;
    // SAFETY: only the panic path (one, never returning) reaches this.
    unsafe { &mut *core::ptr::addr_of_mut!(NONE) }
}

/// A fault is handled like a panic: safe outputs, a report naming the faulting pc.
#[exception]
unsafe fn HardFault(ef: &cortex_m_rt::ExceptionFrame) -> ! {
    let mut pc = [0u8; 10];
    let pc = smh_bsp::digits(ef.pc(), &mut pc);
    smh_bsp::on_fault(&mut PanicBoard, &[b"PANIC HardFault pc=", pc])
}

#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    smh_bsp::on_panic(&mut PanicBoard, info)
}
