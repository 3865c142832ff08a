//! Telemetry streams: which messages go out how often, and their scheduling on the caller's
//! clock. The message contents are built in [`super::Node`]; this module only keeps time.

use crate::params::TelemetryRates;
use smh_dialect::smh::{
    ATTITUDE_DATA, EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA, HEARTBEAT_DATA,
    HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA, MISSION_CURRENT_DATA,
    POSITION_TARGET_LOCAL_NED_DATA, SMH_ACTUATORS_DATA, SMH_CONTROLLER_DATA, SYS_STATUS_DATA,
};
use smh_dialect::MessageData;

/// The periodic messages, in the order they are emitted within a tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    Heartbeat,
    SysStatus,
    ExtendedSysState,
    Attitude,
    LocalPosition,
    GlobalPosition,
    PositionTarget,
    HomePosition,
    SmhActuators,
    SmhController,
    /// MISSION_CURRENT, 1 Hz (and on every change).
    MissionCurrent,
}

pub const STREAMS: [Stream; 11] = [
    Stream::Heartbeat,
    Stream::SysStatus,
    Stream::ExtendedSysState,
    Stream::Attitude,
    Stream::LocalPosition,
    Stream::GlobalPosition,
    Stream::PositionTarget,
    Stream::HomePosition,
    Stream::SmhActuators,
    Stream::SmhController,
    Stream::MissionCurrent,
];

impl Stream {
    pub fn msg_id(self) -> u32 {
        match self {
            Stream::Heartbeat => HEARTBEAT_DATA::ID,
            Stream::SysStatus => SYS_STATUS_DATA::ID,
            Stream::ExtendedSysState => EXTENDED_SYS_STATE_DATA::ID,
            Stream::Attitude => ATTITUDE_DATA::ID,
            Stream::LocalPosition => LOCAL_POSITION_NED_DATA::ID,
            Stream::GlobalPosition => GLOBAL_POSITION_INT_DATA::ID,
            Stream::PositionTarget => POSITION_TARGET_LOCAL_NED_DATA::ID,
            Stream::HomePosition => HOME_POSITION_DATA::ID,
            Stream::SmhActuators => SMH_ACTUATORS_DATA::ID,
            Stream::SmhController => SMH_CONTROLLER_DATA::ID,
            Stream::MissionCurrent => MISSION_CURRENT_DATA::ID,
        }
    }

    pub fn from_msg_id(id: u32) -> Option<Stream> {
        STREAMS.iter().copied().find(|s| s.msg_id() == id)
    }

    fn index(self) -> usize {
        STREAMS.iter().position(|s| *s == self).unwrap_or(0)
    }

    /// Default interval [us] from the rate parameters (HEARTBEAT is fixed at 1 Hz).
    pub fn default_interval_us(self, rates: &TelemetryRates) -> Option<u64> {
        let hz = match self {
            Stream::Heartbeat | Stream::MissionCurrent => 1.0,
            Stream::SysStatus => rates.sys_status_hz,
            Stream::ExtendedSysState => rates.extended_sys_state_hz,
            Stream::Attitude => rates.attitude_hz,
            Stream::LocalPosition => rates.local_position_hz,
            Stream::GlobalPosition => rates.global_position_hz,
            Stream::PositionTarget => rates.position_target_hz,
            Stream::HomePosition => rates.home_position_hz,
            Stream::SmhActuators => rates.smh_actuators_hz,
            Stream::SmhController => rates.smh_controller_hz,
        };
        hz_to_interval_us(hz)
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
        Scheduler {
            overrides: [Override::Default; STREAMS.len()],
            next_due_us: [0; STREAMS.len()],
        }
    }
}

impl Scheduler {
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
