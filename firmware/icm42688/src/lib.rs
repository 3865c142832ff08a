//! Driver for the TDK InvenSense **ICM-42688-P** 6-axis IMU (3-axis gyroscope, 3-axis
//! accelerometer, temperature sensor) over an embedded-hal 1.0 [`SpiDevice`].
//!
//! `no_std`, no heap, no `unsafe`, no formatting: a board owns the SPI bus and a delay, builds an
//! [`Icm42688`] from a [`Config`], calls [`Icm42688::init`] once at start-up and
//! [`Icm42688::read`] every estimator tick.
//!
//! # Registers used (user bank 0, datasheet DS-000347)
//!
//! | register | address | use here |
//! | --- | --- | --- |
//! | `DEVICE_CONFIG` | `0x11` | bit 0 `SOFT_RESET_CONFIG`: software reset, then wait 1 ms |
//! | `TEMP_DATA1` | `0x1D` | start of the 14-byte burst `TEMP_DATA1..GYRO_DATA_Z0` (`0x1D..=0x2A`) |
//! | `PWR_MGMT0` | `0x4E` | `GYRO_MODE` (bits 3:2) and `ACCEL_MODE` (bits 1:0) = `0b11`, low-noise |
//! | `GYRO_CONFIG0` | `0x4F` | `GYRO_FS_SEL` (bits 7:5), `GYRO_ODR` (bits 3:0) |
//! | `ACCEL_CONFIG0` | `0x50` | `ACCEL_FS_SEL` (bits 7:5), `ACCEL_ODR` (bits 3:0) |
//! | `WHO_AM_I` | `0x75` | reads `0x47` on an ICM-42688-P |
//! | `REG_BANK_SEL` | `0x76` | bits 2:0 select the register bank; set to 0 |
//!
//! SPI framing: the first byte is the register address, bit 7 set for a read
//! (`address | 0x80`) and clear for a write; the device auto-increments the address over a burst.
//! The sensor data registers are big-endian (`INTF_CONFIG0.SENSOR_DATA_ENDIAN` = 1 after reset).
//! The chip supports SPI modes 0 and 3, up to 24 MHz; the board configures its `SpiDevice` for that.
//!
//! # Start-up ([`Icm42688::init`])
//!
//! 1. `REG_BANK_SEL` ← 0, read `WHO_AM_I`. Anything but `0x47` (a missing or dead chip reads
//!    `0x00` or `0xFF`) returns [`Error::WrongId`] at once, with no further bus traffic: that is the
//!    IMU fault a board reports ([`Error::describe`] gives the STATUSTEXT).
//! 2. `DEVICE_CONFIG` ← `0x01` (soft reset), wait 1 ms, read `WHO_AM_I` again.
//! 3. `GYRO_CONFIG0`, `ACCEL_CONFIG0` ← full scale and ODR from the [`Config`].
//! 4. `PWR_MGMT0` ← `0x0F` (gyro and accel low-noise, temperature on), then wait 45 ms: the
//!    datasheet forbids register writes for 200 µs after leaving the off mode, the gyro needs about
//!    30 ms to give valid data and must stay on at least 45 ms.
//!
//! # Samples ([`Icm42688::read`])
//!
//! One 14-byte burst from `TEMP_DATA1`: temperature, accel X/Y/Z, gyro X/Y/Z, each a big-endian
//! `i16`. A word of `-32768` (`0x8000`, the reset value) marks data not yet valid and gives
//! [`Error::DataInvalid`]. Scaling: accel `32768 / FS_g` LSB per g (2048 at ±16 g), gyro
//! `32768 / FS_dps` LSB per °/s (16.384, the datasheet's "16.4", at ±2000 °/s), temperature
//! `raw / 132.48 + 25` °C. The [`Sample`] is in SI units (m/s² with g = 9.80665, rad/s), rotated
//! from the sensor frame to the vehicle body frame FLU (x forward, y left, z up) by the
//! [`AxisMap`] of the [`Config`].
//!
//! # On a board
//!
//! ```
//! # use embedded_hal::spi::{ErrorKind, ErrorType, Operation, SpiDevice};
//! # // No chip on the bus: every read returns 0x00.
//! # struct NoChip;
//! # impl ErrorType for NoChip { type Error = ErrorKind; }
//! # impl SpiDevice for NoChip {
//! #     fn transaction(&mut self, ops: &mut [Operation<'_, u8>]) -> Result<(), ErrorKind> {
//! #         for op in ops { if let Operation::Read(b) = op { b.fill(0); } }
//! #         Ok(())
//! #     }
//! # }
//! # struct Delay;
//! # impl embedded_hal::delay::DelayNs for Delay { fn delay_ns(&mut self, _: u32) {} }
//! # let (spi_device, mut delay) = (NoChip, Delay);
//! # let mut statustext = |_: &str| {};
//! use smh_icm42688::{Axis, AxisMap, Config, Error, Icm42688, Sign};
//!
//! // Sensor X to the right, Y forward, Z up; checked at compile time.
//! const MOUNT: AxisMap =
//!     AxisMap::new([(Axis::Y, Sign::Plus), (Axis::X, Sign::Minus), (Axis::Z, Sign::Plus)])
//!         .expect("not a rotation");
//!
//! let mut imu = Icm42688::new(spi_device, Config { axis_map: MOUNT, ..Config::DEFAULT });
//! if let Err(e) = imu.init(&mut delay) {
//!     statustext(e.describe()); // "IMU: WHO_AM_I mismatch (no ICM-42688-P)"
//!     assert_eq!(e, Error::WrongId { found: 0x00 });
//! }
//! // Every tick:
//! match imu.read() {
//!     Ok(sample) => { /* estimator.update(sample.gyro, sample.accel) */ }
//!     Err(Error::DataInvalid) => {} // no valid sample yet: skip this tick
//!     Err(e) => statustext(e.describe()),
//! }
//! ```
#![no_std]
#![forbid(unsafe_code)]

use embedded_hal::delay::DelayNs;
use embedded_hal::spi::{Operation, SpiDevice};

/// Register addresses (user bank 0 unless noted) and field values, from the ICM-42688-P datasheet.
pub mod reg {
    /// `DEVICE_CONFIG`: bit 0 `SOFT_RESET_CONFIG`, bit 4 `SPI_MODE`.
    pub const DEVICE_CONFIG: u8 = 0x11;
    /// `TEMP_DATA1`: high byte of the temperature; first of the 14 data bytes up to `GYRO_DATA_Z0`
    /// (`0x2A`).
    pub const TEMP_DATA1: u8 = 0x1D;
    /// `PWR_MGMT0`: bit 5 `TEMP_DIS`, bit 4 `IDLE`, bits 3:2 `GYRO_MODE`, bits 1:0 `ACCEL_MODE`.
    pub const PWR_MGMT0: u8 = 0x4E;
    /// `GYRO_CONFIG0`: bits 7:5 `GYRO_FS_SEL`, bits 3:0 `GYRO_ODR`.
    pub const GYRO_CONFIG0: u8 = 0x4F;
    /// `ACCEL_CONFIG0`: bits 7:5 `ACCEL_FS_SEL`, bits 3:0 `ACCEL_ODR`.
    pub const ACCEL_CONFIG0: u8 = 0x50;
    /// `WHO_AM_I`: the device id.
    pub const WHO_AM_I: u8 = 0x75;
    /// `REG_BANK_SEL` (in every bank): bits 2:0 `BANK_SEL`.
    pub const REG_BANK_SEL: u8 = 0x76;

    /// `WHO_AM_I` of an ICM-42688-P.
    pub const WHO_AM_I_VALUE: u8 = 0x47;
    /// `DEVICE_CONFIG.SOFT_RESET_CONFIG`.
    pub const SOFT_RESET: u8 = 0x01;
    /// `PWR_MGMT0`: temperature sensor on, `GYRO_MODE` = `ACCEL_MODE` = `0b11` (low-noise).
    pub const PWR_GYRO_ACCEL_LN: u8 = 0b0000_1111;
    /// Bit 7 of the address byte: set for a read, clear for a write.
    pub const READ: u8 = 0x80;
    /// Bytes in the `TEMP_DATA1..=GYRO_DATA_Z0` burst.
    pub const DATA_LEN: usize = 14;
    /// The data word value that marks invalid (not yet sampled) data.
    pub const INVALID: i16 = i16::MIN;
}

/// Wait after the soft reset before the next register access (datasheet: 1 ms).
pub const RESET_DELAY_US: u32 = 1_000;
/// Wait after `PWR_MGMT0` turns the sensors on: no register write for 200 µs, gyro start-up
/// about 30 ms, gyro kept on at least 45 ms (datasheet `PWR_MGMT0` notes).
pub const STARTUP_DELAY_US: u32 = 45_000;

/// Standard gravity, m/s² per g.
pub const STANDARD_GRAVITY: f32 = 9.806_65;

/// Gyro full scale (`GYRO_CONFIG0.GYRO_FS_SEL`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GyroRange {
    /// ±2000 °/s (`GYRO_FS_SEL` = 0), 16.4 LSB per °/s. The default.
    Dps2000,
    /// ±1000 °/s (1), 32.8 LSB per °/s.
    Dps1000,
    /// ±500 °/s (2), 65.5 LSB per °/s.
    Dps500,
    /// ±250 °/s (3), 131 LSB per °/s.
    Dps250,
    /// ±125 °/s (4), 262 LSB per °/s.
    Dps125,
    /// ±62.5 °/s (5), 524.3 LSB per °/s.
    Dps62_5,
    /// ±31.25 °/s (6), 1048.6 LSB per °/s.
    Dps31_25,
    /// ±15.625 °/s (7), 2097.2 LSB per °/s.
    Dps15_625,
}

impl GyroRange {
    /// The `GYRO_FS_SEL` field value (bits 7:5 of `GYRO_CONFIG0`, unshifted).
    pub const fn fs_sel(self) -> u8 {
        match self {
            Self::Dps2000 => 0,
            Self::Dps1000 => 1,
            Self::Dps500 => 2,
            Self::Dps250 => 3,
            Self::Dps125 => 4,
            Self::Dps62_5 => 5,
            Self::Dps31_25 => 6,
            Self::Dps15_625 => 7,
        }
    }

    /// The full scale in °/s.
    pub const fn full_scale_dps(self) -> f32 {
        match self {
            Self::Dps2000 => 2000.0,
            Self::Dps1000 => 1000.0,
            Self::Dps500 => 500.0,
            Self::Dps250 => 250.0,
            Self::Dps125 => 125.0,
            Self::Dps62_5 => 62.5,
            Self::Dps31_25 => 31.25,
            Self::Dps15_625 => 15.625,
        }
    }

    /// rad/s per LSB: `FS_dps / 32768` in rad/s.
    pub fn rad_per_s_per_lsb(self) -> f32 {
        self.full_scale_dps() / 32768.0 * (core::f32::consts::PI / 180.0)
    }
}

/// Accelerometer full scale (`ACCEL_CONFIG0.ACCEL_FS_SEL`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AccelRange {
    /// ±16 g (`ACCEL_FS_SEL` = 0), 2048 LSB per g. The default.
    G16,
    /// ±8 g (1), 4096 LSB per g.
    G8,
    /// ±4 g (2), 8192 LSB per g.
    G4,
    /// ±2 g (3), 16384 LSB per g.
    G2,
}

impl AccelRange {
    /// The `ACCEL_FS_SEL` field value (bits 7:5 of `ACCEL_CONFIG0`, unshifted).
    pub const fn fs_sel(self) -> u8 {
        match self {
            Self::G16 => 0,
            Self::G8 => 1,
            Self::G4 => 2,
            Self::G2 => 3,
        }
    }

    /// The full scale in g.
    pub const fn full_scale_g(self) -> f32 {
        match self {
            Self::G16 => 16.0,
            Self::G8 => 8.0,
            Self::G4 => 4.0,
            Self::G2 => 2.0,
        }
    }

    /// m/s² per LSB: `FS_g / 32768` g.
    pub fn m_per_s2_per_lsb(self) -> f32 {
        self.full_scale_g() / 32768.0 * STANDARD_GRAVITY
    }
}

/// Output data rate of both the gyro and the accelerometer (`GYRO_ODR` / `ACCEL_ODR`, bits 3:0 of
/// `GYRO_CONFIG0` / `ACCEL_CONFIG0`). Only the rates valid for both sensors in low-noise mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Odr {
    /// 32 kHz (`ODR` = 1).
    Hz32000,
    /// 16 kHz (2).
    Hz16000,
    /// 8 kHz (3).
    Hz8000,
    /// 4 kHz (4).
    Hz4000,
    /// 2 kHz (5).
    Hz2000,
    /// 1 kHz (6, the reset value). The default.
    Hz1000,
    /// 500 Hz (15).
    Hz500,
    /// 200 Hz (7).
    Hz200,
    /// 100 Hz (8).
    Hz100,
    /// 50 Hz (9).
    Hz50,
    /// 25 Hz (10).
    Hz25,
    /// 12.5 Hz (11).
    Hz12_5,
}

impl Odr {
    /// The `GYRO_ODR` / `ACCEL_ODR` field value (bits 3:0). Note 500 Hz is `0b1111`, out of order.
    pub const fn bits(self) -> u8 {
        match self {
            Self::Hz32000 => 1,
            Self::Hz16000 => 2,
            Self::Hz8000 => 3,
            Self::Hz4000 => 4,
            Self::Hz2000 => 5,
            Self::Hz1000 => 6,
            Self::Hz200 => 7,
            Self::Hz100 => 8,
            Self::Hz50 => 9,
            Self::Hz25 => 10,
            Self::Hz12_5 => 11,
            Self::Hz500 => 15,
        }
    }

    /// The rate in Hz.
    pub const fn hz(self) -> f32 {
        match self {
            Self::Hz32000 => 32000.0,
            Self::Hz16000 => 16000.0,
            Self::Hz8000 => 8000.0,
            Self::Hz4000 => 4000.0,
            Self::Hz2000 => 2000.0,
            Self::Hz1000 => 1000.0,
            Self::Hz500 => 500.0,
            Self::Hz200 => 200.0,
            Self::Hz100 => 100.0,
            Self::Hz50 => 50.0,
            Self::Hz25 => 25.0,
            Self::Hz12_5 => 12.5,
        }
    }
}

/// A sensor axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// Sensor X.
    X,
    /// Sensor Y.
    Y,
    /// Sensor Z.
    Z,
}

impl Axis {
    const fn index(self) -> usize {
        match self {
            Self::X => 0,
            Self::Y => 1,
            Self::Z => 2,
        }
    }
}

/// A sign.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sign {
    /// +1.
    Plus,
    /// −1.
    Minus,
}

/// How the sensor is mounted: body axis `i` (FLU: x forward, y left, z up) is
/// `sign_i * sensor[axis_i]` for `rows()[i] = (axis_i, sign_i)`.
///
/// Only proper rotations are accepted ([`AxisMap::new`]): each sensor axis used once, and the
/// determinant +1 (the sensor frame is right-handed, so is FLU; a mirror image is always a
/// mistake in the mount description).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AxisMap {
    rows: [(Axis, Sign); 3],
}

impl AxisMap {
    /// Sensor frame = body frame.
    pub const IDENTITY: Self = Self {
        rows: [
            (Axis::X, Sign::Plus),
            (Axis::Y, Sign::Plus),
            (Axis::Z, Sign::Plus),
        ],
    };

    /// A map from `rows[i] = (sensor axis, sign)` for body x, y, z; `None` unless it is a
    /// permutation of X, Y, Z with determinant +1.
    ///
    /// For example a sensor with its X to the vehicle's right, Y forward, Z up:
    /// `AxisMap::new([(Axis::Y, Sign::Plus), (Axis::X, Sign::Minus), (Axis::Z, Sign::Plus)])`.
    pub const fn new(rows: [(Axis, Sign); 3]) -> Option<Self> {
        let (a, b, c) = (rows[0].0.index(), rows[1].0.index(), rows[2].0.index());
        if a == b || b == c || a == c {
            return None;
        }
        // Even permutations of (0, 1, 2) are the cyclic shifts.
        let even = (a + 1) % 3 == b;
        let mut negatives = 0;
        let mut i = 0;
        while i < 3 {
            if let Sign::Minus = rows[i].1 {
                negatives += 1;
            }
            i += 1;
        }
        let positive_signs = negatives % 2 == 0;
        if even == positive_signs {
            Some(Self { rows })
        } else {
            None
        }
    }

    /// The rows: `(sensor axis, sign)` for body x, y, z.
    pub const fn rows(&self) -> [(Axis, Sign); 3] {
        self.rows
    }

    /// A sensor-frame vector in the body frame.
    pub fn apply(&self, v: [f32; 3]) -> [f32; 3] {
        let pick = |(axis, sign): (Axis, Sign)| {
            let x = v[axis.index()];
            match sign {
                Sign::Plus => x,
                Sign::Minus => -x,
            }
        };
        [pick(self.rows[0]), pick(self.rows[1]), pick(self.rows[2])]
    }
}

impl Default for AxisMap {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// Driver configuration. Default: ±2000 °/s, ±16 g, 1 kHz, identity axis map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Config {
    /// Gyro full scale.
    pub gyro_range: GyroRange,
    /// Accelerometer full scale.
    pub accel_range: AccelRange,
    /// Output data rate of both sensors.
    pub odr: Odr,
    /// Sensor frame to body frame (FLU).
    pub axis_map: AxisMap,
}

impl Config {
    /// The default configuration, usable in a `const`.
    pub const DEFAULT: Self = Self {
        gyro_range: GyroRange::Dps2000,
        accel_range: AccelRange::G16,
        odr: Odr::Hz1000,
        axis_map: AxisMap::IDENTITY,
    };

    /// The `GYRO_CONFIG0` value: `GYRO_FS_SEL << 5 | GYRO_ODR`.
    pub const fn gyro_config0(&self) -> u8 {
        (self.gyro_range.fs_sel() << 5) | self.odr.bits()
    }

    /// The `ACCEL_CONFIG0` value: `ACCEL_FS_SEL << 5 | ACCEL_ODR`.
    pub const fn accel_config0(&self) -> u8 {
        (self.accel_range.fs_sel() << 5) | self.odr.bits()
    }
}

impl Default for Config {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// A driver error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error<E> {
    /// The SPI device failed.
    Bus(E),
    /// `WHO_AM_I` did not read `0x47`: no ICM-42688-P answers (`0x00` / `0xFF` for none at all).
    WrongId {
        /// The value read.
        found: u8,
    },
    /// [`Icm42688::read`] before a successful [`Icm42688::init`].
    NotInitialised,
    /// A data word read `-32768` (`0x8000`): the sensor has no valid sample yet.
    DataInvalid,
}

impl<E> Error<E> {
    /// A fixed text for a MAVLink STATUSTEXT (at most 50 characters, no formatting).
    pub fn describe(&self) -> &'static str {
        match self {
            Self::Bus(_) => "IMU: SPI bus error",
            Self::WrongId { .. } => "IMU: WHO_AM_I mismatch (no ICM-42688-P)",
            Self::NotInitialised => "IMU: read before init",
            Self::DataInvalid => "IMU: invalid data (0x8000)",
        }
    }
}

/// One burst of raw data words in the sensor frame, as the device gives them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawSample {
    /// `TEMP_DATA`.
    pub temp: i16,
    /// `ACCEL_DATA_X/Y/Z`.
    pub accel: [i16; 3],
    /// `GYRO_DATA_X/Y/Z`.
    pub gyro: [i16; 3],
}

impl RawSample {
    /// Decodes the 14 bytes from `TEMP_DATA1` (big-endian words).
    pub fn from_bytes(b: &[u8; reg::DATA_LEN]) -> Self {
        let w = |i: usize| i16::from_be_bytes([b[2 * i], b[2 * i + 1]]);
        Self {
            temp: w(0),
            accel: [w(1), w(2), w(3)],
            gyro: [w(4), w(5), w(6)],
        }
    }

    /// `false` if any word (temperature, accel, gyro) is the invalid marker `-32768`.
    pub fn is_valid(&self) -> bool {
        self.temp != reg::INVALID
            && !self.accel.contains(&reg::INVALID)
            && !self.gyro.contains(&reg::INVALID)
    }
}

/// One sample in SI units, in the body frame FLU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Specific force, m/s² (about +9.81 on z at rest, level).
    pub accel: [f32; 3],
    /// Angular rate, rad/s.
    pub gyro: [f32; 3],
    /// Die temperature, °C.
    pub temp_c: f32,
}

/// The ICM-42688-P on an SPI device.
pub struct Icm42688<SPI> {
    spi: SPI,
    config: Config,
    gyro_scale: f32,
    accel_scale: f32,
    initialised: bool,
}

impl<SPI: SpiDevice> Icm42688<SPI> {
    /// A driver for the chip on `spi`; no bus traffic until [`Icm42688::init`].
    pub fn new(spi: SPI, config: Config) -> Self {
        Self {
            spi,
            config,
            gyro_scale: config.gyro_range.rad_per_s_per_lsb(),
            accel_scale: config.accel_range.m_per_s2_per_lsb(),
            initialised: false,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Whether [`Icm42688::init`] has succeeded (and no later `init` failed).
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// Checks the id, resets and configures the chip, and turns the gyro and accel on in
    /// low-noise mode, waiting for the gyro to start (about 46 ms in all). See the crate
    /// documentation for the sequence. On a wrong `WHO_AM_I` it returns [`Error::WrongId`] with
    /// no further bus traffic. Calling it again re-initialises; a failure leaves the driver not
    /// initialised.
    pub fn init(&mut self, delay: &mut impl DelayNs) -> Result<(), Error<SPI::Error>> {
        self.initialised = false;
        self.write_reg(reg::REG_BANK_SEL, 0)?;
        self.check_id()?;

        self.write_reg(reg::DEVICE_CONFIG, reg::SOFT_RESET)?;
        delay.delay_us(RESET_DELAY_US);
        // The reset puts REG_BANK_SEL back to bank 0.
        self.check_id()?;

        self.write_reg(reg::GYRO_CONFIG0, self.config.gyro_config0())?;
        self.write_reg(reg::ACCEL_CONFIG0, self.config.accel_config0())?;
        self.write_reg(reg::PWR_MGMT0, reg::PWR_GYRO_ACCEL_LN)?;
        delay.delay_us(STARTUP_DELAY_US);

        self.initialised = true;
        Ok(())
    }

    /// One burst read of the raw words, sensor frame, no validity check.
    pub fn read_raw(&mut self) -> Result<RawSample, Error<SPI::Error>> {
        if !self.initialised {
            return Err(Error::NotInitialised);
        }
        let mut buf = [0u8; reg::DATA_LEN];
        self.spi
            .transaction(&mut [
                Operation::Write(&[reg::TEMP_DATA1 | reg::READ]),
                Operation::Read(&mut buf),
            ])
            .map_err(Error::Bus)?;
        Ok(RawSample::from_bytes(&buf))
    }

    /// One burst read, scaled to SI units and mapped to the body frame.
    pub fn read(&mut self) -> Result<Sample, Error<SPI::Error>> {
        let raw = self.read_raw()?;
        if !raw.is_valid() {
            return Err(Error::DataInvalid);
        }
        Ok(self.convert(&raw))
    }

    /// Scales a valid raw sample to SI units in the body frame with this driver's configuration.
    pub fn convert(&self, raw: &RawSample) -> Sample {
        let scale = |v: [i16; 3], k: f32| [v[0] as f32 * k, v[1] as f32 * k, v[2] as f32 * k];
        let map = &self.config.axis_map;
        Sample {
            accel: map.apply(scale(raw.accel, self.accel_scale)),
            gyro: map.apply(scale(raw.gyro, self.gyro_scale)),
            temp_c: raw.temp as f32 / 132.48 + 25.0,
        }
    }

    /// Gives the SPI device back.
    pub fn release(self) -> SPI {
        self.spi
    }

    fn check_id(&mut self) -> Result<(), Error<SPI::Error>> {
        let found = self.read_reg(reg::WHO_AM_I)?;
        if found == reg::WHO_AM_I_VALUE {
            Ok(())
        } else {
            Err(Error::WrongId { found })
        }
    }

    fn read_reg(&mut self, address: u8) -> Result<u8, Error<SPI::Error>> {
        let mut value = [0u8];
        self.spi
            .transaction(&mut [
                Operation::Write(&[address | reg::READ]),
                Operation::Read(&mut value),
            ])
            .map_err(Error::Bus)?;
        Ok(value[0])
    }

    fn write_reg(&mut self, address: u8, value: u8) -> Result<(), Error<SPI::Error>> {
        self.spi
            .write(&[address & !reg::READ, value])
            .map_err(Error::Bus)
    }
}
