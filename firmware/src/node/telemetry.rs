//! Telemetry: which messages go out how often and their scheduling on the caller's clock
//! (the builders of their contents from the node's state are in `telemetry_msgs.rs`).

use crate::params::TelemetryRates;
use smh_dialect::smh::*;
use smh_dialect::MessageData;

/// Declares the periodic messages once: the enum, [`STREAMS`], the message ids and where each
/// default rate comes from (a [`TelemetryRates`] field and the parameter that sets it, or a
/// fixed rate). The order is the order they are emitted within a tick.
macro_rules! streams {
    (@hz $rates:ident, fixed $hz:literal) => { $hz };
    (@hz $rates:ident, $field:ident $param:literal) => { $rates.$field };
    (@param fixed $hz:literal) => { None };
    (@param $field:ident $param:literal) => { Some($param) };
    ($($(#[$doc:meta])* $name:ident => $msg:ty, $source:ident $value:literal;)+) => {
        /// The periodic messages, in the order they are emitted within a tick.
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub enum Stream {
            $($(#[$doc])* $name,)+
        }

        pub const STREAMS: [Stream; [$(stringify!($name)),+].len()] = [$(Stream::$name),+];

        impl Stream {
            pub fn msg_id(self) -> u32 {
                match self {
                    $(Stream::$name => <$msg as MessageData>::ID,)+
                }
            }

            /// The default rate [Hz] from the rate parameters.
            fn default_hz(self, rates: &TelemetryRates) -> f32 {
                match self {
                    $(Stream::$name => streams!(@hz rates, $source $value),)+
                }
            }

            /// The parameter that sets the default rate (`None`: a fixed rate).
            pub fn rate_param(self) -> Option<&'static str> {
                match self {
                    $(Stream::$name => streams!(@param $source $value),)+
                }
            }
        }
    };
}

streams! {
    /// HEARTBEAT, fixed at 1 Hz (and on every mode or arming change).
    Heartbeat => HEARTBEAT_DATA, fixed 1.0;
    SysStatus => SYS_STATUS_DATA, sys_status_hz "SMH_RATE_SYS";
    ExtendedSysState => EXTENDED_SYS_STATE_DATA, extended_sys_state_hz "SMH_RATE_XSYS";
    Attitude => ATTITUDE_DATA, attitude_hz "SMH_RATE_ATT";
    LocalPosition => LOCAL_POSITION_NED_DATA, local_position_hz "SMH_RATE_LPOS";
    GlobalPosition => GLOBAL_POSITION_INT_DATA, global_position_hz "SMH_RATE_GPOS";
    PositionTarget => POSITION_TARGET_LOCAL_NED_DATA, position_target_hz "SMH_RATE_PTGT";
    HomePosition => HOME_POSITION_DATA, home_position_hz "SMH_RATE_HOME";
    SmhActuators => SMH_ACTUATORS_DATA, smh_actuators_hz "SMH_RATE_ACT";
    SmhController => SMH_CONTROLLER_DATA, smh_controller_hz "SMH_RATE_CTRL";
    /// MISSION_CURRENT, 1 Hz (and on every change).
    MissionCurrent => MISSION_CURRENT_DATA, fixed 1.0;
    /// ESTIMATOR_STATUS, 1 Hz while the vehicle flies on its estimator.
    EstimatorStatus => ESTIMATOR_STATUS_DATA, fixed 1.0;
    /// GPS_RAW_INT, 1 Hz always (as PX4: fix type 0 while no GNSS receiver reports).
    GpsRawInt => GPS_RAW_INT_DATA, fixed 1.0;
    /// HIGHRES_IMU: off until asked for (MAVSDK `set_rate_imu`); sent while HIL_SENSOR comes.
    HighresImu => HIGHRES_IMU_DATA, fixed 0.0;
    /// ATTITUDE_QUATERNION: off until asked for.
    AttitudeQuaternion => ATTITUDE_QUATERNION_DATA, fixed 0.0;
    /// VFR_HUD: off until asked for.
    VfrHud => VFR_HUD_DATA, fixed 0.0;
    /// ORBIT_EXECUTION_STATUS, 5 Hz while in Orbit (PX4's rate).
    OrbitStatus => ORBIT_EXECUTION_STATUS_DATA, fixed 5.0;
    /// ALTITUDE: off until asked for.
    Altitude => ALTITUDE_DATA, fixed 0.0;
    /// SCALED_IMU: off until asked for; sent while HIL_SENSOR comes.
    ScaledImu => SCALED_IMU_DATA, fixed 0.0;
    /// SERVO_OUTPUT_RAW: the four output pulses, off until asked for.
    ServoOutputRaw => SERVO_OUTPUT_RAW_DATA, fixed 0.0;
    /// ACTUATOR_OUTPUT_STATUS: the same pulses, off until asked for.
    ActuatorOutputStatus => ACTUATOR_OUTPUT_STATUS_DATA, fixed 0.0;
    /// SYSTEM_TIME: off until asked for (no wall clock on board: time_unix_usec 0).
    SystemTime => SYSTEM_TIME_DATA, fixed 0.0;
    /// VIBRATION, 0.5 Hz while IMU samples come.
    Vibration => VIBRATION_DATA, fixed 0.5;
    /// ODOMETRY (the state estimate for a companion, as PX4's onboard streams): off until
    /// asked for.
    Odometry => ODOMETRY_DATA, fixed 0.0;
    /// BATTERY_STATUS, 1 Hz while a power module reports (PX4 sends it at 0.5-1 Hz).
    BatteryStatus => BATTERY_STATUS_DATA, fixed 1.0;
}

impl Stream {
    pub fn from_msg_id(id: u32) -> Option<Stream> {
        STREAMS.iter().copied().find(|s| s.msg_id() == id)
    }

    /// The stream's slot in the schedule: its place in [`STREAMS`], which the declaration
    /// above makes the same as the declaration order.
    fn index(self) -> usize {
        self as usize
    }

    /// Default interval [us] from the rate parameters (HEARTBEAT is fixed at 1 Hz).
    pub fn default_interval_us(self, rates: &TelemetryRates) -> Option<u64> {
        hz_to_interval_us(self.default_hz(rates))
    }
}

/// `None` (off) for 0 Hz or anything not a positive finite rate.
pub fn hz_to_interval_us(hz: f32) -> Option<u64> {
    if hz.is_finite() && hz > 0.0 {
        Some(((1e6 / hz) as u64).max(1))
    } else {
        None
    }
}

/// What SET_MESSAGE_INTERVAL said about a stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Override {
    /// Use the rate parameter.
    Default,
    Off,
    Interval(u64),
}

/// Per-stream schedule on the caller's clock.
#[derive(Clone, Debug)]
pub struct Scheduler {
    overrides: [Override; STREAMS.len()],
    next_due_us: [u64; STREAMS.len()],
}

impl Default for Scheduler {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl Scheduler {
    /// Every stream at its rate parameter, none due yet (a constant: the node writes it in
    /// place, see `Node::init_in`).
    pub const EMPTY: Scheduler = Scheduler {
        overrides: [Override::Default; STREAMS.len()],
        next_due_us: [0; STREAMS.len()],
    };

    /// The interval in force [us], or `None` when the stream is off.
    pub fn interval_us(&self, s: Stream, rates: &TelemetryRates) -> Option<u64> {
        match self.overrides[s.index()] {
            Override::Default => s.default_interval_us(rates),
            Override::Off => None,
            Override::Interval(i) => Some(i),
        }
    }

    /// Applies SET_MESSAGE_INTERVAL; HEARTBEAT cannot be switched off or slowed below 1 Hz
    /// (clients declare the link lost after 3 s without one).
    pub fn set(&mut self, s: Stream, o: Override, now_us: u64) -> bool {
        if s == Stream::Heartbeat {
            match o {
                Override::Off => return false,
                Override::Interval(i) if i > 1_000_000 => return false,
                _ => {}
            }
        }
        self.overrides[s.index()] = o;
        self.next_due_us[s.index()] = now_us;
        true
    }

    /// Streams due at `now_us`, marking them sent. The next deadline advances by whole
    /// intervals so the average rate is exact; after a long gap it restarts from now.
    pub fn due(&mut self, now_us: u64, rates: &TelemetryRates, mut emit: impl FnMut(Stream)) {
        for s in STREAMS {
            let Some(interval) = self.interval_us(s, rates) else {
                continue;
            };
            let i = s.index();
            if now_us >= self.next_due_us[i] {
                emit(s);
                let next = self.next_due_us[i].saturating_add(interval);
                self.next_due_us[i] = if next <= now_us {
                    now_us.saturating_add(interval)
                } else {
                    next
                };
            }
        }
    }

    /// Sends the stream again at the next opportunity (an extra HEARTBEAT after a mode change).
    pub fn expedite(&mut self, s: Stream, now_us: u64) {
        self.next_due_us[s.index()] = now_us;
    }
}

#[cfg(test)]
mod tests {
    use super::{hz_to_interval_us, STREAMS};
    use crate::params::{self, Settings, MAV_PARAM_TYPE_REAL32, PARAMS};

    #[test]
    fn each_rate_parameter_sets_its_stream_only() {
        let defaults = Settings::default().telemetry;
        for s in STREAMS {
            let Some(name) = s.rate_param() else {
                continue;
            };
            let i = params::find(name.as_bytes()).expect(name);
            let mut settings = Settings::default();
            settings.set(i, 7.0, MAV_PARAM_TYPE_REAL32).expect(name);
            let rates = settings.telemetry;
            assert_eq!(
                s.default_interval_us(&rates),
                hz_to_interval_us(7.0),
                "{name}"
            );
            for other in STREAMS.iter().filter(|o| **o != s) {
                assert_eq!(
                    other.default_interval_us(&rates),
                    other.default_interval_us(&defaults),
                    "{name} changed {other:?}"
                );
            }
        }
    }

    #[test]
    fn every_rate_parameter_belongs_to_a_stream() {
        for def in PARAMS.iter().filter(|d| d.name.starts_with("SMH_RATE_")) {
            let owner = STREAMS.iter().find(|s| s.rate_param() == Some(def.name));
            assert!(owner.is_some(), "{} sets no stream", def.name);
        }
    }

    #[test]
    fn streams_sit_at_their_index() {
        for (i, s) in STREAMS.iter().enumerate() {
            assert_eq!(s.index(), i);
        }
    }
}
