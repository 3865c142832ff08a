//! Failure injection, PX4's interface (MAV_CMD_INJECT_FAILURE, `SYS_FAILURE_EN`): the table of
//! injected failures and what each does to the samples, the actuator command and the links.
//! Plain data in and out: the node consults it where a sample enters the estimator, where the
//! actuator command leaves the tick and where a frame arrives, so SITL and a board under HIL
//! fail the same way (PX4 does it at the same places: its sensor wrappers, the mixer and the
//! MAVLink receiver).
//!
//! What each supported failure does (anything else is answered UNSUPPORTED):
//! - gyro / accel `off`: no IMU sample reaches the estimator (it takes the gyro and the
//!   accelerometer as one sample, as PX4's `sensor_combined`); `stuck`: that half of every sample
//!   repeats the last value before the failure (the estimator's frozen-IMU check sees it).
//! - mag, baro, gps, vio (motion capture and external vision) `off`: their samples are dropped;
//!   `stuck`: they repeat the last value before the failure, newly stamped.
//! - motor `off`: instance 1 the upper rotor, 2 the lower, 0 both; the rotor's thrust is cut
//!   after the mixer's split, so the other rotor's yaw torque is no longer balanced.
//! - servo `stuck`: instance 1 the `l_x` swash pair, 2 `l_y`, 0 both: the pair stays where the
//!   last command put it.
//! - battery `off`: the power module reads the pack empty (its cells at BAT1_V_EMPTY), as
//!   PX4's battery simulator forces it empty; the battery failsafe follows as COM_LOW_BAT_ACT
//!   says. The pack itself (the rotors' power) is not touched.
//! - rc_signal `off`: MANUAL_CONTROL is ignored (the stick-loss failsafe follows).
//! - mavlink_signal `off`: every received frame is ignored (the data-link-loss failsafe
//!   follows) except the INJECT_FAILURE command that ends it; telemetry still goes out.
//!
//! `ok` ends a unit's failure. Instance 0 means every instance of the unit.

use super::measurement::Measurement;
use crate::control::Command;
use crate::outputs::{mix, OutputParams};
use crate::params::is_whole;
use smh_dialect::smh::MANUAL_CONTROL_DATA;
use smh_dialect::MessageData;
use smh_estimator::{HeightFix, ImuSample, MagSample, PositionFix, VelocityFix, YawFix};

/// MAV_CMD_INJECT_FAILURE.
pub const INJECT_FAILURE: u16 = 420;

/// FAILURE_UNIT values this vehicle has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unit {
    Gyro,
    Accel,
    Mag,
    Baro,
    Gps,
    Vio,
    Motor,
    Servo,
    Battery,
    RcSignal,
    MavlinkSignal,
}

const UNITS: usize = 11;

impl Unit {
    /// The unit of a FAILURE_UNIT value; `None` for units the vehicle does not have (optical
    /// flow, distance sensor, airspeed, avoidance).
    pub fn from_mav(v: f32) -> Option<Unit> {
        Some(match v as i32 {
            _ if !is_whole(v) => return None,
            0 => Unit::Gyro,
            1 => Unit::Accel,
            2 => Unit::Mag,
            3 => Unit::Baro,
            4 => Unit::Gps,
            6 => Unit::Vio,
            101 => Unit::Motor,
            100 => Unit::Battery,
            102 => Unit::Servo,
            104 => Unit::RcSignal,
            105 => Unit::MavlinkSignal,
            _ => return None,
        })
    }

    /// How many instances of the unit the vehicle has (two rotors, two swash pairs).
    fn instances(self) -> u8 {
        match self {
            Unit::Motor | Unit::Servo => 2,
            _ => 1,
        }
    }

    /// The failure types the unit supports (besides OK).
    fn supports(self, kind: Kind) -> bool {
        match self {
            Unit::Gyro | Unit::Accel | Unit::Mag | Unit::Baro | Unit::Gps | Unit::Vio => {
                matches!(kind, Kind::Off | Kind::Stuck)
            }
            Unit::Motor | Unit::Battery | Unit::RcSignal | Unit::MavlinkSignal => kind == Kind::Off,
            Unit::Servo => kind == Kind::Stuck,
        }
    }

    /// Whether the unit is a sensor (the failure only acts when the vehicle flies on its
    /// estimator).
    pub fn is_sensor(self) -> bool {
        matches!(
            self,
            Unit::Gyro | Unit::Accel | Unit::Mag | Unit::Baro | Unit::Gps | Unit::Vio
        )
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// The FAILURE_TYPE values acted on (OK ends a failure).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Off,
    Stuck,
}

/// A parsed MAV_CMD_INJECT_FAILURE: `Ok(None)` is FAILURE_TYPE_OK.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Injection {
    pub unit: Unit,
    pub kind: Option<Kind>,
    /// Bit i: instance i + 1.
    pub mask: u8,
}

/// Why an injection was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InjectError {
    /// A unit or type this vehicle does not have or support (MAV_RESULT_UNSUPPORTED).
    Unsupported,
    /// An instance beyond the unit's, or a parameter that is not a whole number (DENIED).
    BadInstance,
}

impl Injection {
    /// The injection of a command's p1 (unit), p2 (type), p3 (instance, 0 = all).
    pub fn parse(unit: f32, kind: f32, instance: f32) -> Result<Injection, InjectError> {
        let unit = Unit::from_mav(unit).ok_or(InjectError::Unsupported)?;
        let kind = match kind as i32 {
            _ if !is_whole(kind) => return Err(InjectError::Unsupported),
            0 => None,
            1 => Some(Kind::Off),
            2 => Some(Kind::Stuck),
            // GARBAGE, WRONG, SLOW, DELAYED, INTERMITTENT: not built.
            _ => return Err(InjectError::Unsupported),
        };
        if kind.is_some_and(|k| !unit.supports(k)) {
            return Err(InjectError::Unsupported);
        }
        // MAVSDK sends NaN for "not given": every instance.
        let instance = if instance.is_nan() { 0.0 } else { instance };
        if !is_whole(instance) || instance < 0.0 || instance > unit.instances() as f32 {
            return Err(InjectError::BadInstance);
        }
        let all = (1u8 << unit.instances()) - 1;
        let mask = match instance as u8 {
            0 => all,
            i => 1 << (i - 1),
        };
        Ok(Injection { unit, kind, mask })
    }
}

/// PX4's `failure` console command names, `(name, FAILURE_UNIT)` (the units this vehicle
/// has).
pub const UNIT_NAMES: [(&str, u8); UNITS] = [
    ("gyro", 0),
    ("accel", 1),
    ("mag", 2),
    ("baro", 3),
    ("gps", 4),
    ("vio", 6),
    ("motor", 101),
    ("servo", 102),
    ("battery", 100),
    ("rc_signal", 104),
    ("mavlink_signal", 105),
];

/// PX4's failure type names, `(name, FAILURE_TYPE)`.
pub const TYPE_NAMES: [(&str, u8); 8] = [
    ("ok", 0),
    ("off", 1),
    ("stuck", 2),
    ("garbage", 3),
    ("wrong", 4),
    ("slow", 5),
    ("delayed", 6),
    ("intermittent", 7),
];

impl Injection {
    /// The injection PX4's console writes `failure UNIT TYPE -i INSTANCE`; `None` for a name
    /// that is not in [`UNIT_NAMES`] / [`TYPE_NAMES`].
    pub fn from_names(
        unit: &str,
        kind: &str,
        instance: u8,
    ) -> Option<Result<Injection, InjectError>> {
        let u = UNIT_NAMES.iter().find(|(n, _)| *n == unit)?.1;
        let k = TYPE_NAMES.iter().find(|(n, _)| *n == kind)?.1;
        Some(Injection::parse(u as f32, k as f32, instance as f32))
    }
}

/// The sensor a sample came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sensor {
    Imu,
    Mag,
    Baro,
    Gps,
    /// Motion capture or external vision.
    Vio,
}

/// One unit's failure: its kind and the instances it hits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Active {
    kind: Kind,
    mask: u8,
}

/// The last good value of each sensor, for `stuck`.
#[derive(Clone, Copy, Debug, Default)]
struct LastGood {
    imu: Option<ImuSample>,
    mag: Option<MagSample>,
    baro: Option<HeightFix>,
    gps_pos: Option<PositionFix>,
    gps_vel: Option<VelocityFix>,
    vio_pos: Option<PositionFix>,
    vio_yaw: Option<YawFix>,
}

/// The injected failures and what they need to remember.
#[derive(Clone, Copy, Debug, Default)]
pub struct Failures {
    active: [Option<Active>; UNITS],
    last: LastGood,
    /// Where a stuck swash pair stays (`l_x`, `l_y`) [m], once it has stuck.
    servo_hold: [Option<f32>; 2],
    /// Injections accepted since boot.
    pub injected: u32,
}

impl Failures {
    pub const fn new() -> Self {
        Failures {
            active: [None; UNITS],
            last: LastGood {
                imu: None,
                mag: None,
                baro: None,
                gps_pos: None,
                gps_vel: None,
                vio_pos: None,
                vio_yaw: None,
            },
            servo_hold: [None; 2],
            injected: 0,
        }
    }

    /// Applies an injection (OK ends the unit's failure on the instances given).
    pub fn apply(&mut self, inj: &Injection) {
        let slot = &mut self.active[inj.unit.index()];
        match inj.kind {
            Some(kind) => {
                let mask = match slot {
                    Some(a) if a.kind == kind => a.mask | inj.mask,
                    _ => inj.mask,
                };
                *slot = Some(Active { kind, mask });
            }
            None => {
                *slot = slot
                    .map(|a| Active {
                        mask: a.mask & !inj.mask,
                        ..a
                    })
                    .filter(|a| a.mask != 0);
            }
        }
        if inj.unit == Unit::Servo {
            for (i, hold) in self.servo_hold.iter_mut().enumerate() {
                if self.active[Unit::Servo.index()].is_none_or(|a| a.mask & (1 << i) == 0) {
                    *hold = None;
                }
            }
        }
        self.injected = self.injected.wrapping_add(1);
    }

    /// The failure of `unit`'s first instance, if any.
    pub fn of(&self, unit: Unit) -> Option<Kind> {
        self.of_instance(unit, 0)
    }

    fn of_instance(&self, unit: Unit, i: u8) -> Option<Kind> {
        self.active[unit.index()]
            .filter(|a| a.mask & (1 << i) != 0)
            .map(|a| a.kind)
    }

    /// Whether any failure is injected.
    pub fn any(&self) -> bool {
        self.active.iter().any(Option::is_some)
    }

    /// A sample from `sensor` as the failed sensor delivers it (`None`: it delivers nothing).
    /// A healthy sample is remembered for a later `stuck`.
    pub fn sample(&mut self, sensor: Sensor, m: &Measurement) -> Option<Measurement> {
        let unit = match (sensor, m) {
            (Sensor::Imu, Measurement::Imu(s)) => return self.imu(s).map(Measurement::Imu),
            (Sensor::Mag, _) => Unit::Mag,
            (Sensor::Baro, _) => Unit::Baro,
            (Sensor::Gps, _) => Unit::Gps,
            (Sensor::Vio, _) => Unit::Vio,
            // An IMU source with another sample kind: nothing to fail.
            (Sensor::Imu, _) => return Some(*m),
        };
        let l = &mut self.last;
        let stuck = match self.active[unit.index()].map(|a| a.kind) {
            Some(Kind::Off) => return None,
            Some(Kind::Stuck) => true,
            None => false,
        };
        // `stuck`: the remembered value, stamped now; nothing remembered yet: nothing sent.
        macro_rules! hold {
            ($slot:expr, $s:expr, $variant:ident, $($field:ident),+) => {{
                if stuck {
                    let held = ($slot)?;
                    Some(Measurement::$variant(
                        { let mut h = held; h.t_us = $s.t_us; $(h.$field = held.$field;)+ h },
                    ))
                } else {
                    $slot = Some(*$s);
                    Some(*m)
                }
            }};
        }
        match (sensor, m) {
            (Sensor::Mag, Measurement::Mag(s)) => hold!(l.mag, s, Mag, field),
            (Sensor::Baro, Measurement::Height(s)) => hold!(l.baro, s, Height, z),
            (Sensor::Gps, Measurement::Position(s)) => hold!(l.gps_pos, s, Position, pos),
            (Sensor::Gps, Measurement::Velocity(s)) => hold!(l.gps_vel, s, Velocity, vel),
            (Sensor::Vio, Measurement::Position(s)) => hold!(l.vio_pos, s, Position, pos),
            (Sensor::Vio, Measurement::Yaw(s)) => hold!(l.vio_yaw, s, Yaw, psi),
            _ => (!stuck).then_some(*m),
        }
    }

    fn imu(&mut self, s: &ImuSample) -> Option<ImuSample> {
        let (gyro, accel) = (self.of(Unit::Gyro), self.of(Unit::Accel));
        if gyro == Some(Kind::Off) || accel == Some(Kind::Off) {
            return None;
        }
        if gyro.is_none() && accel.is_none() {
            self.last.imu = Some(*s);
            return Some(*s);
        }
        let held = self.last.imu?;
        Some(ImuSample {
            t_us: s.t_us,
            gyro: if gyro.is_some() { held.gyro } else { s.gyro },
            accel: if accel.is_some() { held.accel } else { s.accel },
        })
    }

    /// The actuator command as the failed actuators execute it: a rotor that is off makes no
    /// thrust (the other's yaw torque unbalanced), a stuck swash pair stays put.
    pub fn actuate(&mut self, cmd: &Command, p: &OutputParams) -> Command {
        let mut out = *cmd;
        let upper_off = self.of_instance(Unit::Motor, 0).is_some();
        let lower_off = self.of_instance(Unit::Motor, 1).is_some();
        if upper_off || lower_off {
            let (mut upper, mut lower, _, _) = mix(cmd, p);
            if upper_off {
                upper = 0.0;
            }
            if lower_off {
                lower = 0.0;
            }
            out.thrust = upper + lower;
            out.m_psi = p.kq * (upper - lower);
        }
        for i in 0..2u8 {
            if self.of_instance(Unit::Servo, i).is_some() {
                let now = if i == 0 { cmd.l_x } else { cmd.l_y };
                let held = *self.servo_hold[i as usize].get_or_insert(now);
                if i == 0 {
                    out.l_x = held;
                } else {
                    out.l_y = held;
                }
            }
        }
        out
    }

    /// Whether a received frame is ignored: MANUAL_CONTROL while the RC signal is off,
    /// everything but an INJECT_FAILURE command while the MAVLink signal is off.
    pub fn blocks(&self, msg_id: u32, command_id: Option<u16>) -> bool {
        if self.of(Unit::MavlinkSignal).is_some() && command_id != Some(INJECT_FAILURE) {
            return true;
        }
        msg_id == MANUAL_CONTROL_DATA::ID && self.of(Unit::RcSignal).is_some()
    }
}
