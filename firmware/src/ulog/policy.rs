//! When the vehicle logs and how many logs it keeps: PX4's SDLOG_MODE and SDLOG_DIRS_MAX.

/// `SDLOG_MODE`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LogMode {
    /// -1: no logging.
    Disabled,
    /// 0 (PX4's default): from arming to disarming, a log per flight.
    ArmToDisarm,
    /// 1: from boot to the first disarm, then a log per flight.
    BootToDisarm,
    /// 2: from boot to shutdown, one log.
    BootToShutdown,
    /// 4: from the first arming to shutdown, one log.
    FirstArmToShutdown,
}

impl LogMode {
    /// The SDLOG_MODE value (3, PX4's "while an AUX1 switch is on", has no RC here).
    pub fn from_param(v: i32) -> Option<LogMode> {
        Some(match v {
            -1 => LogMode::Disabled,
            0 => LogMode::ArmToDisarm,
            1 => LogMode::BootToDisarm,
            2 => LogMode::BootToShutdown,
            4 => LogMode::FirstArmToShutdown,
            _ => return None,
        })
    }

    pub fn param(self) -> i32 {
        match self {
            LogMode::Disabled => -1,
            LogMode::ArmToDisarm => 0,
            LogMode::BootToDisarm => 1,
            LogMode::BootToShutdown => 2,
            LogMode::FirstArmToShutdown => 4,
        }
    }
}

/// SDLOG_PROFILE bits, PX4's numbering: the default set (every topic at its rate).
pub const PROFILE_DEFAULT: u16 = 1 << 0;
/// Estimator replay: the estimator's IMU input and its status every tick (the mocap and
/// GNSS fixes are not topics here, so a full EKF2 replay cannot be built from it).
pub const PROFILE_ESTIMATOR_REPLAY: u16 = 1 << 1;
/// System identification and high rate: attitude, its setpoint, the outputs and the IMU
/// every tick (PX4 logs them at every update).
pub const PROFILE_SYSTEM_ID: u16 = 1 << 3;
pub const PROFILE_HIGH_RATE: u16 = 1 << 4;

/// The logging parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LogSettings {
    pub mode: LogMode,
    /// `SDLOG_DIRS_MAX`: the date directories kept under `log/`, the oldest removed when a new
    /// log would make more (0: all kept, PX4's default).
    pub dirs_max: u16,
    /// `SDLOG_PROFILE`: PX4's bits of topic sets (the `PROFILE_*` above; what they log:
    /// `crate::ulog::topics::Topic::period_under`), read when a log starts. 1, the default
    /// set, is PX4's default.
    pub profile: u16,
}

impl Default for LogSettings {
    fn default() -> Self {
        LogSettings {
            mode: LogMode::ArmToDisarm,
            dirs_max: 0,
            profile: PROFILE_DEFAULT,
        }
    }
}

/// What the logger has seen since boot, to apply [`LogMode`] each tick.
#[derive(Clone, Copy, Debug, Default)]
pub struct LogPolicy {
    armed_once: bool,
    disarmed_after_arming: bool,
}

impl LogPolicy {
    /// Whether a log should be open now, `armed` being the vehicle's state this tick.
    pub fn wanted(&mut self, mode: LogMode, armed: bool) -> bool {
        if armed {
            self.armed_once = true;
        } else if self.armed_once {
            self.disarmed_after_arming = true;
        }
        match mode {
            LogMode::Disabled => false,
            LogMode::ArmToDisarm => armed,
            LogMode::BootToDisarm => armed || !self.disarmed_after_arming,
            LogMode::BootToShutdown => true,
            LogMode::FirstArmToShutdown => self.armed_once,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Open (true) or closed per tick over boot, arm, disarm, arm, disarm.
    fn run(mode: LogMode) -> [bool; 5] {
        let mut p = LogPolicy::default();
        [false, true, false, true, false].map(|armed| p.wanted(mode, armed))
    }

    #[test]
    fn each_mode_opens_and_closes_as_px4s() {
        assert_eq!(run(LogMode::Disabled), [false; 5]);
        assert_eq!(run(LogMode::ArmToDisarm), [false, true, false, true, false]);
        assert_eq!(run(LogMode::BootToDisarm), [true, true, false, true, false]);
        assert_eq!(run(LogMode::BootToShutdown), [true; 5]);
        assert_eq!(
            run(LogMode::FirstArmToShutdown),
            [false, true, true, true, true]
        );
        for v in -1..=4 {
            match LogMode::from_param(v) {
                Some(m) => assert_eq!(m.param(), v),
                None => assert_eq!(v, 3),
            }
        }
    }
}
