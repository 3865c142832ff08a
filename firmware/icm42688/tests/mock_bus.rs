//! The driver against embedded-hal-mock's SPI device: the exact bus traffic of `init` and
//! `read`, the WHO_AM_I fault, scaling, byte order, the axis map and the error paths.
//!
//! The register addresses and values here are written out as literals from the datasheet,
//! not taken from `smh_icm42688::reg`, so that a wrong constant in the driver fails a test.

use std::cell::RefCell;

use embedded_hal::delay::DelayNs;
use embedded_hal::spi::{ErrorKind, ErrorType, Operation, SpiDevice};
use embedded_hal_mock::eh1::delay::{CheckedDelay, NoopDelay, Transaction as DelayTransaction};
use embedded_hal_mock::eh1::spi::{Mock as SpiMock, Transaction as T};
use smh_icm42688::{
    AccelRange, Axis, AxisMap, Config, Error, GyroRange, Icm42688, Odr, RawSample, Sign,
};

const G: f32 = 9.806_65;
const DEG: f32 = core::f32::consts::PI / 180.0;

/// A one-register write: CS low, `[address, value]`, CS high.
fn write_reg(address: u8, value: u8) -> Vec<T<u8>> {
    vec![
        T::transaction_start(),
        T::write_vec(vec![address, value]),
        T::transaction_end(),
    ]
}

/// A one-register read: CS low, `address | 0x80`, one byte back, CS high.
fn read_reg(address: u8, value: u8) -> Vec<T<u8>> {
    vec![
        T::transaction_start(),
        T::write(address | 0x80),
        T::read(value),
        T::transaction_end(),
    ]
}

/// The 14-byte burst from TEMP_DATA1 (0x1D): read address 0x9D.
fn burst(bytes: [u8; 14]) -> Vec<T<u8>> {
    vec![
        T::transaction_start(),
        T::write(0x9D),
        T::read_vec(bytes.to_vec()),
        T::transaction_end(),
    ]
}

/// Big-endian bytes of the seven words temp, accel x/y/z, gyro x/y/z.
fn words(temp: i16, accel: [i16; 3], gyro: [i16; 3]) -> [u8; 14] {
    let mut out = [0u8; 14];
    let all = [
        temp, accel[0], accel[1], accel[2], gyro[0], gyro[1], gyro[2],
    ];
    for (i, w) in all.iter().enumerate() {
        out[2 * i..2 * i + 2].copy_from_slice(&w.to_be_bytes());
    }
    out
}

/// The whole successful init sequence with the given GYRO_CONFIG0 / ACCEL_CONFIG0 values.
fn init_sequence(gyro_config0: u8, accel_config0: u8) -> Vec<T<u8>> {
    [
        write_reg(0x76, 0x00), // REG_BANK_SEL <- bank 0
        read_reg(0x75, 0x47),  // WHO_AM_I
        write_reg(0x11, 0x01), // DEVICE_CONFIG <- SOFT_RESET_CONFIG
        read_reg(0x75, 0x47),  // WHO_AM_I again after the reset
        write_reg(0x4F, gyro_config0),
        write_reg(0x50, accel_config0),
        write_reg(0x4E, 0x0F), // PWR_MGMT0 <- gyro LN, accel LN
    ]
    .concat()
}

fn init_delays() -> Vec<DelayTransaction> {
    vec![
        DelayTransaction::delay_us(1_000),
        DelayTransaction::delay_us(45_000),
    ]
}

/// A driver through a successful init, with `after` expected afterwards.
fn initialised(config: Config, after: Vec<T<u8>>) -> Icm42688<SpiMock<u8>> {
    let mut expected = init_sequence(config.gyro_config0(), config.accel_config0());
    expected.extend(after);
    let mut imu = Icm42688::new(SpiMock::new(&expected), config);
    imu.init(&mut NoopDelay::new()).unwrap();
    imu
}

fn assert_close(got: f32, want: f32) {
    let tol = 1e-6 * want.abs().max(1e-30);
    assert!(
        (got - want).abs() <= tol,
        "got {got}, want {want} (rel err {})",
        ((got - want) / want).abs()
    );
}

fn assert_close3(got: [f32; 3], want: [f32; 3]) {
    for i in 0..3 {
        if want[i] == 0.0 {
            assert_eq!(got[i], 0.0, "axis {i}: got {got:?}, want {want:?}");
        } else {
            assert_close(got[i], want[i]);
        }
    }
}

// ---- 1. init ----------------------------------------------------------------------------------

#[test]
fn init_default_config_register_sequence() {
    // ±2000 dps (FS_SEL 0), ±16 g (FS_SEL 0), 1 kHz (ODR 6): both CONFIG0 = 0x06.
    let expected = init_sequence(0x06, 0x06);
    let mut delay = CheckedDelay::new(&init_delays());
    let mut imu = Icm42688::new(SpiMock::new(&expected), Config::default());
    assert!(!imu.is_initialised());
    imu.init(&mut delay).unwrap();
    assert!(imu.is_initialised());
    imu.release().done();
    delay.done();
}

#[test]
fn init_other_configs_register_sequence() {
    let cases = [
        // ±250 dps (3 << 5), ±2 g (3 << 5), 500 Hz (0b1111).
        (GyroRange::Dps250, AccelRange::G2, Odr::Hz500, 0x6F, 0x6F),
        // ±1000 dps (1 << 5), ±8 g (1 << 5), 200 Hz (7).
        (GyroRange::Dps1000, AccelRange::G8, Odr::Hz200, 0x27, 0x27),
        // ±500 dps (2 << 5), ±4 g (2 << 5), 100 Hz (8).
        (GyroRange::Dps500, AccelRange::G4, Odr::Hz100, 0x48, 0x48),
        // ±125 dps (4 << 5), ±16 g, 8 kHz (3).
        (GyroRange::Dps125, AccelRange::G16, Odr::Hz8000, 0x83, 0x03),
        // ±15.625 dps (7 << 5), ±8 g, 12.5 Hz (11).
        (
            GyroRange::Dps15_625,
            AccelRange::G8,
            Odr::Hz12_5,
            0xEB,
            0x2B,
        ),
    ];
    for (gyro_range, accel_range, odr, gyro_cfg, accel_cfg) in cases {
        let config = Config {
            gyro_range,
            accel_range,
            odr,
            ..Config::default()
        };
        assert_eq!(config.gyro_config0(), gyro_cfg);
        assert_eq!(config.accel_config0(), accel_cfg);
        let expected = init_sequence(gyro_cfg, accel_cfg);
        let mut delay = CheckedDelay::new(&init_delays());
        let mut imu = Icm42688::new(SpiMock::new(&expected), config);
        imu.init(&mut delay).unwrap();
        imu.release().done();
        delay.done();
    }
}

/// A bus event or a delay, in the order they happened.
#[derive(Debug, PartialEq)]
enum Event {
    /// A transaction, by the bytes written in it.
    Spi(Vec<u8>),
    DelayNs(u64),
}

/// The mock SPI device, logging each transaction's written bytes into a shared log.
struct Logged<'a> {
    inner: SpiMock<u8>,
    log: &'a RefCell<Vec<Event>>,
}

impl ErrorType for Logged<'_> {
    type Error = ErrorKind;
}

impl SpiDevice for Logged<'_> {
    fn transaction(&mut self, ops: &mut [Operation<'_, u8>]) -> Result<(), ErrorKind> {
        let mut written = Vec::new();
        for op in ops.iter() {
            if let Operation::Write(w) = op {
                written.extend_from_slice(w);
            }
        }
        self.log.borrow_mut().push(Event::Spi(written));
        self.inner.transaction(ops)
    }
}

struct LoggedDelay<'a>(&'a RefCell<Vec<Event>>);

impl DelayNs for LoggedDelay<'_> {
    fn delay_ns(&mut self, ns: u32) {
        self.0.borrow_mut().push(Event::DelayNs(ns.into()));
    }
    fn delay_us(&mut self, us: u32) {
        self.0
            .borrow_mut()
            .push(Event::DelayNs(u64::from(us) * 1_000));
    }
    fn delay_ms(&mut self, ms: u32) {
        self.0
            .borrow_mut()
            .push(Event::DelayNs(u64::from(ms) * 1_000_000));
    }
}

#[test]
fn init_waits_at_the_right_places() {
    let log = RefCell::new(Vec::new());
    let expected = init_sequence(0x06, 0x06);
    let spi = Logged {
        inner: SpiMock::new(&expected),
        log: &log,
    };
    let mut imu = Icm42688::new(spi, Config::default());
    imu.init(&mut LoggedDelay(&log)).unwrap();
    imu.release().inner.done();

    let log = log.into_inner();
    let spi = |b: &[u8]| Event::Spi(b.to_vec());
    assert_eq!(
        log,
        vec![
            spi(&[0x76, 0x00]),
            spi(&[0xF5]),
            spi(&[0x11, 0x01]),
            Event::DelayNs(1_000_000), // soft reset: 1 ms before the next access
            spi(&[0xF5]),
            spi(&[0x4F, 0x06]),
            spi(&[0x50, 0x06]),
            spi(&[0x4E, 0x0F]),
            Event::DelayNs(45_000_000), // >= 200 us without writes, gyro start-up
        ]
    );
}

// ---- 2. WHO_AM_I fault ------------------------------------------------------------------------

#[test]
fn wrong_who_am_i_stops_all_traffic() {
    for found in [0x00u8, 0xFF, 0x6A /* ICM-20602-ish */] {
        let expected = [write_reg(0x76, 0x00), read_reg(0x75, found)].concat();
        // No delay may be called either.
        let mut delay = CheckedDelay::new(&[]);
        let mut imu = Icm42688::new(SpiMock::new(&expected), Config::default());
        assert_eq!(imu.init(&mut delay), Err(Error::WrongId { found }));
        assert!(!imu.is_initialised());
        // read without touching the bus (the mock has no expectation left).
        assert_eq!(imu.read(), Err(Error::NotInitialised));
        assert_eq!(imu.read_raw(), Err(Error::NotInitialised));
        imu.release().done();
        delay.done();
    }
}

#[test]
fn wrong_who_am_i_after_reset() {
    let expected = [
        write_reg(0x76, 0x00),
        read_reg(0x75, 0x47),
        write_reg(0x11, 0x01),
        read_reg(0x75, 0xFF),
    ]
    .concat();
    let mut delay = CheckedDelay::new(&[DelayTransaction::delay_us(1_000)]);
    let mut imu = Icm42688::new(SpiMock::new(&expected), Config::default());
    assert_eq!(imu.init(&mut delay), Err(Error::WrongId { found: 0xFF }));
    assert_eq!(imu.read(), Err(Error::NotInitialised));
    imu.release().done();
    delay.done();
}

#[test]
fn failed_reinit_leaves_driver_uninitialised() {
    let expected = [
        init_sequence(0x06, 0x06),
        write_reg(0x76, 0x00),
        read_reg(0x75, 0x00),
    ]
    .concat();
    let mut imu = Icm42688::new(SpiMock::new(&expected), Config::default());
    imu.init(&mut NoopDelay::new()).unwrap();
    assert_eq!(
        imu.init(&mut NoopDelay::new()),
        Err(Error::WrongId { found: 0 })
    );
    assert_eq!(imu.read(), Err(Error::NotInitialised));
    imu.release().done();
}

#[test]
fn read_before_init_has_no_traffic() {
    let mut imu = Icm42688::new(SpiMock::new(&[]), Config::default());
    assert_eq!(imu.read(), Err(Error::NotInitialised));
    imu.release().done();
}

#[test]
fn describe_texts_fit_a_statustext() {
    let errors: [Error<ErrorKind>; 4] = [
        Error::Bus(ErrorKind::Other),
        Error::WrongId { found: 0 },
        Error::NotInitialised,
        Error::DataInvalid,
    ];
    for e in errors {
        let text = e.describe();
        assert!(text.starts_with("IMU: "), "{text}");
        assert!(text.len() <= 50, "{text}");
    }
    assert_eq!(
        Error::<ErrorKind>::WrongId { found: 0xFF }.describe(),
        "IMU: WHO_AM_I mismatch (no ICM-42688-P)"
    );
}

// ---- 3. scaling, byte order, axis map ---------------------------------------------------------

#[test]
fn default_scaling() {
    let bytes = words(0, [2048, -2048, 4096], [16384, -16384, 0]);
    let mut imu = initialised(Config::default(), burst(bytes));
    let s = imu.read().unwrap();
    // ±16 g: 2048 LSB/g.
    assert_close3(s.accel, [G, -G, 2.0 * G]);
    // ±2000 dps: 32768 / 2000 = 16.384 LSB per deg/s, so 16384 LSB = 1000 deg/s.
    assert_close3(s.gyro, [1000.0 * DEG, -1000.0 * DEG, 0.0]);
    // 0 LSB = 25 degC.
    assert_close(s.temp_c, 25.0);
    imu.release().done();
}

#[test]
fn gyro_one_lsb_and_one_degree_per_second() {
    // 1 LSB at ±2000 dps is 2000 / 32768 deg/s; 164 LSB is the datasheet's 16.4 LSB/dps x 10
    // (10.0098 deg/s with the exact 16.384).
    let bytes = words(0, [0, 0, 0], [1, 164, -32767]);
    let mut imu = initialised(Config::default(), burst(bytes));
    let s = imu.read().unwrap();
    assert_close(s.gyro[0], 2000.0 / 32768.0 * DEG);
    assert_close(s.gyro[1], 164.0 / 16.384 * DEG);
    assert_close(s.gyro[2], -32767.0 * 2000.0 / 32768.0 * DEG);
    imu.release().done();
}

#[test]
fn temperature_scaling() {
    // degC = raw / 132.48 + 25.
    for (raw, want) in [
        (0i16, 25.0f32),
        (13248, 125.0),
        (-3312, 0.0),
        (1325, 25.0 + 1325.0 / 132.48),
        (-6624, -25.0),
    ] {
        let mut imu = initialised(Config::default(), burst(words(raw, [0; 3], [0; 3])));
        let t = imu.read().unwrap().temp_c;
        if want == 0.0 {
            assert!(t.abs() < 1e-5, "{t}");
        } else {
            assert_close(t, want);
        }
        imu.release().done();
    }
}

#[test]
fn other_full_scales() {
    let accel = [
        (AccelRange::G16, 2048.0f32),
        (AccelRange::G8, 4096.0),
        (AccelRange::G4, 8192.0),
        (AccelRange::G2, 16384.0),
    ];
    let gyro = [
        (GyroRange::Dps2000, 2000.0f32),
        (GyroRange::Dps1000, 1000.0),
        (GyroRange::Dps500, 500.0),
        (GyroRange::Dps250, 250.0),
        (GyroRange::Dps125, 125.0),
        (GyroRange::Dps62_5, 62.5),
        (GyroRange::Dps31_25, 31.25),
        (GyroRange::Dps15_625, 15.625),
    ];
    for (accel_range, lsb_per_g) in accel {
        for (gyro_range, fs_dps) in gyro {
            let config = Config {
                gyro_range,
                accel_range,
                ..Config::default()
            };
            let bytes = words(0, [1000, -16000, 32767], [1000, -16000, 32767]);
            let mut imu = initialised(config, burst(bytes));
            let s = imu.read().unwrap();
            assert_close3(
                s.accel,
                [
                    1000.0 / lsb_per_g * G,
                    -16000.0 / lsb_per_g * G,
                    32767.0 / lsb_per_g * G,
                ],
            );
            let lsb_per_dps = 32768.0 / fs_dps;
            assert_close3(
                s.gyro,
                [
                    1000.0 / lsb_per_dps * DEG,
                    -16000.0 / lsb_per_dps * DEG,
                    32767.0 / lsb_per_dps * DEG,
                ],
            );
            imu.release().done();
        }
    }
}

#[test]
fn big_endian_words() {
    // Each word's high byte first: 0x0102 = 258 etc.; little-endian would give 0x0201 = 513.
    let bytes = [
        0x00, 0x01, // temp = 1
        0x01, 0x02, // ax = 0x0102
        0xFF, 0xFE, // ay = -2
        0x80, 0x01, // az = -32767
        0x7F, 0xFF, // gx = 32767
        0x00, 0x80, // gy = 128
        0xF0, 0x00, // gz = -4096
    ];
    let mut imu = initialised(Config::default(), burst(bytes));
    let raw = imu.read_raw().unwrap();
    assert_eq!(
        raw,
        RawSample {
            temp: 1,
            accel: [0x0102, -2, -32767],
            gyro: [32767, 128, -4096],
        }
    );
    imu.release().done();
}

#[test]
fn axis_map_permutes_and_negates() {
    // Sensor X to the right, Y forward, Z up: body x = +sensor Y, y = -sensor X, z = +sensor Z.
    let mount = AxisMap::new([
        (Axis::Y, Sign::Plus),
        (Axis::X, Sign::Minus),
        (Axis::Z, Sign::Plus),
    ])
    .unwrap();
    let config = Config {
        axis_map: mount,
        ..Config::default()
    };
    let bytes = words(0, [2048, 4096, -6144], [16384, -8192, 4096]);
    let mut imu = initialised(config, burst(bytes));
    let s = imu.read().unwrap();
    assert_close3(s.accel, [2.0 * G, -G, -3.0 * G]);
    assert_close3(s.gyro, [-500.0 * DEG, -1000.0 * DEG, 250.0 * DEG]);
    imu.release().done();

    // Upside down, nose forward (sensor FRD): body = (x, -y, -z).
    let frd = AxisMap::new([
        (Axis::X, Sign::Plus),
        (Axis::Y, Sign::Minus),
        (Axis::Z, Sign::Minus),
    ])
    .unwrap();
    assert_eq!(frd.apply([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0]);
    // A cyclic permutation: body (x, y, z) = sensor (z, x, y).
    let cyc = AxisMap::new([
        (Axis::Z, Sign::Plus),
        (Axis::X, Sign::Plus),
        (Axis::Y, Sign::Plus),
    ])
    .unwrap();
    assert_eq!(cyc.apply([1.0, 2.0, 3.0]), [3.0, 1.0, 2.0]);
    assert_eq!(AxisMap::default(), AxisMap::IDENTITY);
    assert_eq!(AxisMap::IDENTITY.apply([1.0, 2.0, 3.0]), [1.0, 2.0, 3.0]);
}

#[test]
fn axis_map_rejects_non_rotations() {
    use Axis::*;
    use Sign::*;
    // An axis used twice.
    assert_eq!(AxisMap::new([(X, Plus), (X, Minus), (Z, Plus)]), None);
    assert_eq!(AxisMap::new([(Z, Plus), (Y, Plus), (Z, Plus)]), None);
    // Mirror images (determinant -1).
    assert_eq!(AxisMap::new([(X, Plus), (Y, Plus), (Z, Minus)]), None);
    assert_eq!(AxisMap::new([(Y, Plus), (X, Plus), (Z, Plus)]), None);
    assert_eq!(AxisMap::new([(X, Minus), (Y, Minus), (Z, Minus)]), None);
    // All 24 proper rotations among the 48 signed permutations.
    let axes = [X, Y, Z];
    let signs = [Plus, Minus];
    let mut proper = 0;
    for a in axes {
        for b in axes {
            for c in axes {
                for sa in signs {
                    for sb in signs {
                        for sc in signs {
                            if AxisMap::new([(a, sa), (b, sb), (c, sc)]).is_some() {
                                proper += 1;
                            }
                        }
                    }
                }
            }
        }
    }
    assert_eq!(proper, 24);
}

// ---- 4. invalid data, bus errors --------------------------------------------------------------

#[test]
fn invalid_marker_on_any_word() {
    for word in 0..7 {
        let mut bytes = words(100, [100; 3], [100; 3]);
        bytes[2 * word] = 0x80;
        bytes[2 * word + 1] = 0x00;
        let mut imu = initialised(Config::default(), [burst(bytes), burst(bytes)].concat());
        assert_eq!(imu.read(), Err(Error::DataInvalid), "word {word}");
        // read_raw passes it through for diagnostics.
        assert!(!imu.read_raw().unwrap().is_valid());
        imu.release().done();
    }
    // -32767 is valid.
    let bytes = words(-32767, [-32767; 3], [-32767; 3]);
    let mut imu = initialised(Config::default(), burst(bytes));
    assert!(imu.read().is_ok());
    imu.release().done();
}

/// An SPI device that answers register reads from a register file and fails the `fail_at`-th
/// transaction (0-based) with `ErrorKind::Other`.
struct FlakySpi {
    regs: [u8; 128],
    transactions: usize,
    fail_at: usize,
}

impl FlakySpi {
    fn new(fail_at: usize) -> Self {
        let mut regs = [0u8; 128];
        regs[0x75] = 0x47;
        Self {
            regs,
            transactions: 0,
            fail_at,
        }
    }
}

impl ErrorType for FlakySpi {
    type Error = ErrorKind;
}

impl SpiDevice for FlakySpi {
    fn transaction(&mut self, ops: &mut [Operation<'_, u8>]) -> Result<(), ErrorKind> {
        let n = self.transactions;
        self.transactions += 1;
        if n == self.fail_at {
            return Err(ErrorKind::Other);
        }
        let mut address = None;
        for op in ops.iter_mut() {
            match op {
                Operation::Write(w) => {
                    let a = w[0] & 0x7F;
                    if w[0] & 0x80 == 0 {
                        for (i, v) in w[1..].iter().enumerate() {
                            self.regs[a as usize + i] = *v;
                        }
                    }
                    address = Some(a);
                }
                Operation::Read(r) => {
                    let a = address.expect("read before the address byte") as usize;
                    r.copy_from_slice(&self.regs[a..a + r.len()]);
                }
                _ => panic!("unexpected operation"),
            }
        }
        Ok(())
    }
}

#[test]
fn bus_error_propagates() {
    // init does 7 transactions; each one failing fails init with Error::Bus.
    for fail_at in 0..7 {
        let mut imu = Icm42688::new(FlakySpi::new(fail_at), Config::default());
        assert_eq!(
            imu.init(&mut NoopDelay::new()),
            Err(Error::Bus(ErrorKind::Other)),
            "transaction {fail_at}"
        );
        assert!(!imu.is_initialised());
        // Nothing after the failing transaction.
        assert_eq!(imu.release().transactions, fail_at + 1);
    }
    // init succeeds, the first burst fails, the second one works.
    let mut imu = Icm42688::new(FlakySpi::new(7), Config::default());
    imu.init(&mut NoopDelay::new()).unwrap();
    assert_eq!(imu.read(), Err(Error::Bus(ErrorKind::Other)));
    let s = imu.read().unwrap();
    // The fake's data registers read zero: 25 degC, no motion.
    assert_eq!(s.accel, [0.0; 3]);
    assert_eq!(s.gyro, [0.0; 3]);
    assert_close(s.temp_c, 25.0);
    let spi = imu.release();
    assert_eq!(spi.regs[0x4E], 0x0F);
    assert_eq!(spi.regs[0x4F], 0x06);
    assert_eq!(spi.regs[0x50], 0x06);
    assert_eq!(spi.regs[0x11], 0x01);
}
