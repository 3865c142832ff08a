//! The parameter table behind the MAVLink parameter protocol: every tunable of the vehicle as
//! a named value with a type, a range and a getter/setter on [`Settings`].
//!
//! PX4 conventions: at most 16-character names, REAL32 as float, integers as INT32 whose bits
//! are copied bytewise into the float field of PARAM_VALUE / PARAM_SET.

use crate::control::{ControllerConfig, Decoupling, Gains, YawMode};
use crate::flight::{
    FenceAction, FlightParams, FollowAltitude, LinkLossAction, LowBatteryAction, OffboardLossAction,
};
use crate::node::battery::BatterySettings;
use crate::outputs::{
    OutputFunction, OutputParams, CHANNELS, PULSE_MAX_US, PULSE_MIN_US, RATE_MAX_HZ, RATE_MIN_HZ,
};
use crate::ulog::policy::{LogMode, LogSettings};

/// MAV_PARAM_TYPE values used on the wire.
pub const MAV_PARAM_TYPE_INT32: u8 = 6;
pub const MAV_PARAM_TYPE_REAL32: u8 = 9;

/// Telemetry stream rates [Hz]; 0 switches a stream off.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TelemetryRates {
    pub attitude_hz: f32,
    pub local_position_hz: f32,
    pub global_position_hz: f32,
    pub position_target_hz: f32,
    pub sys_status_hz: f32,
    pub extended_sys_state_hz: f32,
    pub home_position_hz: f32,
    pub smh_actuators_hz: f32,
    pub smh_controller_hz: f32,
}

impl Default for TelemetryRates {
    fn default() -> Self {
        TelemetryRates {
            attitude_hz: 50.0,
            local_position_hz: 50.0,
            global_position_hz: 10.0,
            position_target_hz: 10.0,
            sys_status_hz: 1.0,
            extended_sys_state_hz: 2.0,
            home_position_hz: 0.5,
            smh_actuators_hz: 10.0,
            smh_controller_hz: 10.0,
        }
    }
}

/// Everything the parameter protocol can read and write.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    pub controller: ControllerConfig,
    pub flight: FlightParams,
    pub telemetry: TelemetryRates,
    /// The actuator outputs: channel map, pulse ranges, PWM rate, mixer ([`crate::outputs`]).
    pub outputs: OutputParams,
    /// `SYS_FAILURE_EN`: MAV_CMD_INJECT_FAILURE is accepted (PX4 default 0: refused).
    pub failure_injection: bool,
    /// `BAT1_*`, `BAT_*_THR`: the battery monitor ([`crate::node::battery`]).
    pub battery: BatterySettings,
    /// `SDLOG_MODE`, `SDLOG_DIRS_MAX`, `SDLOG_PROFILE`: the flight log ([`crate::ulog::policy`]).
    pub logging: LogSettings,
}

impl Default for Settings {
    /// The paper's scenario B gains (the stiffer attitude loop of the two presets) with the
    /// yaw given by the setpoint, as a multicopter user expects.
    fn default() -> Self {
        Settings {
            controller: ControllerConfig::paper(Gains::SCENARIO_B, YawMode::Given),
            flight: FlightParams::default(),
            telemetry: TelemetryRates::default(),
            outputs: OutputParams::default(),
            failure_injection: false,
            battery: BatterySettings::default(),
            logging: LogSettings::default(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamKind {
    Real,
    Int,
}

impl ParamKind {
    pub fn mav_type(self) -> u8 {
        match self {
            ParamKind::Real => MAV_PARAM_TYPE_REAL32,
            ParamKind::Int => MAV_PARAM_TYPE_INT32,
        }
    }
}

/// One parameter: name, type, inclusive range, and how to reach it in [`Settings`].
pub struct ParamDef {
    pub name: &'static str,
    pub kind: ParamKind,
    pub min: f32,
    pub max: f32,
    pub get: fn(&Settings) -> f32,
    pub set: fn(&mut Settings, f32),
}

/// Why a PARAM_SET was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamError {
    UnknownName,
    WrongType,
    NotFinite,
    OutOfRange,
    /// The value is in range but the resulting configuration is inconsistent (e.g. the
    /// thrust floor above the ceiling).
    Inconsistent,
}

macro_rules! gain {
    ($name:literal, $field:ident, $i:literal, $max:literal) => {
        ParamDef {
            name: $name,
            kind: ParamKind::Real,
            min: 1e-3,
            max: $max,
            get: |s| s.controller.gains.$field[$i],
            set: |s, v| s.controller.gains.$field[$i] = v,
        }
    };
}

/// A duration parameter in seconds (PX4 style, REAL32) over an integer microsecond field.
macro_rules! seconds {
    ($name:literal, $min:expr, $max:expr, $($path:ident).+) => {
        ParamDef {
            name: $name,
            kind: ParamKind::Real,
            min: $min,
            max: $max,
            // In f64, rounded to the nearest microsecond (the ranges are not negative): in f32
            // and truncated, a value read back and written again lost a microsecond each time
            // (30 us read as 2.9999999e-5 s, written back as 29 us; found by fuzzing).
            get: |s| (s.$($path).+ as f64 * 1e-6) as f32,
            set: |s, v| s.$($path).+ = (v as f64 * 1e6 + 0.5) as u64,
        }
    };
}

/// `NAV_DLL_ACT` / `NAV_RCL_ACT`'s value of a loss action (PX4: 0 disabled, 1 hold, 2 return,
/// 3 land).
fn loss_action_value(a: LinkLossAction) -> f32 {
    match a {
        LinkLossAction::Off => 0.0,
        LinkLossAction::Hold => 1.0,
        LinkLossAction::Return => 2.0,
        LinkLossAction::Land => 3.0,
    }
}

/// The loss action of a `NAV_DLL_ACT` / `NAV_RCL_ACT` value.
fn loss_action_of(v: f32) -> LinkLossAction {
    match v as i32 {
        1 => LinkLossAction::Hold,
        2 => LinkLossAction::Return,
        3 => LinkLossAction::Land,
        _ => LinkLossAction::Off,
    }
}

macro_rules! real {
    ($name:literal, $min:expr, $max:expr, $($path:ident).+) => {
        ParamDef {
            name: $name,
            kind: ParamKind::Real,
            min: $min,
            max: $max,
            get: |s| s.$($path).+,
            set: |s, v| s.$($path).+ = v,
        }
    };
}

/// A failure-detector angle limit [deg], INT32 as PX4's `FD_FAIL_R`: 0 (off) or 60..=180
/// (`FlightParams::validate` refuses 1..=59).
macro_rules! fd_deg {
    ($name:literal, $field:ident) => {
        ParamDef {
            name: $name,
            kind: ParamKind::Int,
            min: 0.0,
            max: 180.0,
            get: |s| s.flight.$field,
            set: |s, v| s.flight.$field = v,
        }
    };
}

/// The PX4 output function of channel `$ch` (1-based), INT32: 0 disabled, 101/102 the upper
/// and lower rotor, 201/202 the `l_x` and `l_y` servo; other numbers are refused.
macro_rules! pwm_func {
    ($name:literal, $ch:literal) => {
        ParamDef {
            name: $name,
            kind: ParamKind::Int,
            min: 0.0,
            max: 202.0,
            get: |s| s.outputs.channels[$ch - 1].function.px4() as f32,
            set: |s, v| {
                // `Settings::set` refuses the numbers without a function before this.
                if let Some(f) = OutputFunction::from_px4(v as i32) {
                    s.outputs.channels[$ch - 1].function = f;
                }
            },
        }
    };
}

/// A pulse width [us] of channel `$ch` (1-based), INT32 as PX4's `PWM_MAIN_MINn` & co.
macro_rules! pwm_us {
    ($name:literal, $ch:literal, $field:ident) => {
        ParamDef {
            name: $name,
            kind: ParamKind::Int,
            min: PULSE_MIN_US as f32,
            max: PULSE_MAX_US as f32,
            get: |s| s.outputs.channels[$ch - 1].$field as f32,
            set: |s, v| s.outputs.channels[$ch - 1].$field = v as u16,
        }
    };
}

/// The table, in the order PARAM_REQUEST_LIST reports it.
pub const PARAMS: &[ParamDef] = &[
    gain!("SMH_KP_X", kp, 0, 100.0),
    gain!("SMH_KP_Y", kp, 1, 100.0),
    gain!("SMH_KP_Z", kp, 2, 100.0),
    gain!("SMH_KP_ROLL", kp, 3, 1000.0),
    gain!("SMH_KP_PITCH", kp, 4, 1000.0),
    gain!("SMH_KP_YAW", kp, 5, 1000.0),
    gain!("SMH_KD_X", kd, 0, 100.0),
    gain!("SMH_KD_Y", kd, 1, 100.0),
    gain!("SMH_KD_Z", kd, 2, 100.0),
    gain!("SMH_KD_ROLL", kd, 3, 1000.0),
    gain!("SMH_KD_PITCH", kd, 4, 1000.0),
    gain!("SMH_KD_YAW", kd, 5, 1000.0),
    gain!("SMH_KI_X", ki, 0, 100.0),
    gain!("SMH_KI_Y", ki, 1, 100.0),
    gain!("SMH_KI_Z", ki, 2, 100.0),
    gain!("SMH_KI_ROLL", ki, 3, 100.0),
    gain!("SMH_KI_PITCH", ki, 4, 100.0),
    gain!("SMH_KI_YAW", ki, 5, 100.0),
    ParamDef {
        name: "SMH_ROBUST",
        kind: ParamKind::Int,
        min: 0.0,
        max: 1.0,
        get: |s| s.controller.robust as u8 as f32,
        set: |s, v| s.controller.robust = v != 0.0,
    },
    ParamDef {
        name: "SMH_DECOUPLING",
        kind: ParamKind::Int,
        min: 0.0,
        max: 1.0,
        get: |s| match s.controller.decoupling {
            Decoupling::Paper => 0.0,
            Decoupling::Body => 1.0,
        },
        set: |s, v| {
            s.controller.decoupling = if v == 0.0 {
                Decoupling::Paper
            } else {
                Decoupling::Body
            }
        },
    },
    ParamDef {
        name: "SMH_YAW_MODE",
        kind: ParamKind::Int,
        min: 0.0,
        max: 2.0,
        get: |s| match s.controller.yaw_mode {
            YawMode::Given => 0.0,
            YawMode::Heading => 1.0,
            YawMode::Error => 2.0,
        },
        set: |s, v| {
            s.controller.yaw_mode = match v as i32 {
                0 => YawMode::Given,
                1 => YawMode::Heading,
                _ => YawMode::Error,
            }
        },
    },
    real!("SMH_L_MAX", 1e-3, 0.2, controller.limits.l_max),
    real!("SMH_THR_MIN", 0.1, 30.0, controller.limits.thrust_min),
    real!("SMH_THR_MAX", 1.0, 30.0, controller.limits.thrust_max),
    ParamDef {
        name: "SMH_TILT_MAX",
        kind: ParamKind::Real,
        min: 1.0,
        max: 60.0,
        // Converted in f64: in f32, 60 degrees read back as 60.000004, above the range, so a
        // ground station writing the value back was refused (found by fuzzing).
        get: |s| (s.controller.limits.tilt_max as f64).to_degrees() as f32,
        set: |s, v| s.controller.limits.tilt_max = (v as f64).to_radians() as f32,
    },
    real!("SMH_REF_BW", 5.0, 30.0, controller.filter_bandwidth),
    real!("MIS_TAKEOFF_ALT", 0.5, 100.0, flight.takeoff_alt_m),
    real!("RTL_RETURN_ALT", 0.0, 150.0, flight.rtl_return_alt_m),
    seconds!("COM_OF_LOSS_T", 0.1, 60.0, flight.offboard_loss_timeout_us),
    ParamDef {
        name: "COM_OBL_RC_ACT",
        kind: ParamKind::Int,
        // PX4 numbering: 4 = Land, 5 = Hold (the two actions this vehicle offers).
        min: 4.0,
        max: 5.0,
        get: |s| match s.flight.offboard_loss_action {
            OffboardLossAction::Land => 4.0,
            OffboardLossAction::Hold => 5.0,
        },
        set: |s, v| {
            s.flight.offboard_loss_action = if v == 4.0 {
                OffboardLossAction::Land
            } else {
                OffboardLossAction::Hold
            }
        },
    },
    seconds!("COM_DISARM_LAND", 0.0, 600.0, flight.disarm_land_us),
    seconds!("COM_DISARM_PRFLT", 0.0, 600.0, flight.disarm_preflight_us),
    real!("MPC_XY_VEL_MAX", 0.1, 20.0, flight.shaper.h_vel),
    real!("MPC_ACC_HOR", 0.1, 20.0, flight.shaper.h_acc),
    ParamDef {
        // One jerk limit for the horizontal and vertical shaper axes, as in PX4's auto modes.
        name: "MPC_JERK_AUTO",
        kind: ParamKind::Real,
        min: 0.5,
        max: 100.0,
        get: |s| s.flight.shaper.h_jerk,
        set: |s, v| {
            s.flight.shaper.h_jerk = v;
            s.flight.shaper.v_jerk = v;
        },
    },
    real!("MPC_Z_VEL_MAX_UP", 0.1, 10.0, flight.shaper.up_vel),
    real!("MPC_Z_VEL_MAX_DN", 0.1, 10.0, flight.shaper.down_vel),
    // Vertical acceleration limit, up and down alike (PX4 splits it into UP and DOWN).
    real!("MPC_ACC_UP_MAX", 0.1, 20.0, flight.shaper.v_acc),
    real!("MPC_YAWRAUTO_MAX", 0.05, 10.0, flight.shaper.yaw_rate),
    real!("MPC_LAND_SPEED", 0.1, 5.0, flight.land_speed_m_s),
    real!("MPC_XY_CRUISE", 0.1, 20.0, flight.cruise_m_s),
    real!("NAV_ACC_RAD", 0.05, 100.0, flight.acceptance_radius_m),
    ParamDef {
        name: "NAV_DLL_ACT",
        kind: ParamKind::Int,
        // PX4: 0 disabled, 1 hold, 2 return, 3 land.
        min: 0.0,
        max: 3.0,
        get: |s| loss_action_value(s.flight.link_loss_action),
        set: |s, v| s.flight.link_loss_action = loss_action_of(v),
    },
    seconds!("COM_DL_LOSS_T", 1.0, 300.0, flight.link_loss_timeout_us),
    ParamDef {
        name: "NAV_RCL_ACT",
        kind: ParamKind::Int,
        // PX4: 0 disabled, 1 hold, 2 return, 3 land.
        min: 0.0,
        max: 3.0,
        get: |s| loss_action_value(s.flight.rc_loss_action),
        set: |s, v| s.flight.rc_loss_action = loss_action_of(v),
    },
    seconds!("COM_RC_LOSS_T", 0.1, 35.0, flight.rc_loss_timeout_us),
    real!("FLW_TGT_HT", 0.0, 1000.0, flight.follow.height_m),
    real!("FLW_TGT_DST", 0.0, 1000.0, flight.follow.distance_m),
    real!("FLW_TGT_FA", -180.0, 180.0, flight.follow.angle_deg),
    real!("FLW_TGT_RS", 0.0, 1.0, flight.follow.responsiveness),
    ParamDef {
        name: "FLW_TGT_ALT_M",
        kind: ParamKind::Int,
        // PX4: 0 constant height above home, 1 terrain (kept, flown as 0: no terrain model),
        // 2 the target's altitude.
        min: 0.0,
        max: 2.0,
        get: |s| match s.flight.follow.altitude {
            FollowAltitude::Constant => 0.0,
            FollowAltitude::Terrain => 1.0,
            FollowAltitude::Target => 2.0,
        },
        set: |s, v| {
            s.flight.follow.altitude = match v as i32 {
                1 => FollowAltitude::Terrain,
                2 => FollowAltitude::Target,
                _ => FollowAltitude::Constant,
            }
        },
    },
    real!("FLW_TGT_MAX_VEL", 0.1, 20.0, flight.follow.max_vel_m_s),
    ParamDef {
        name: "GF_ACTION",
        kind: ParamKind::Int,
        // PX4: 0 none, 1 warning, 2 hold, 3 return, 4 terminate (refused here), 5 land.
        min: 0.0,
        max: 5.0,
        get: |s| match s.flight.fence_action {
            FenceAction::None => 0.0,
            FenceAction::Warning => 1.0,
            FenceAction::Hold => 2.0,
            FenceAction::Return => 3.0,
            FenceAction::Land => 5.0,
        },
        set: |s, v| {
            s.flight.fence_action = match v as i32 {
                0 => FenceAction::None,
                1 => FenceAction::Warning,
                3 => FenceAction::Return,
                5 => FenceAction::Land,
                _ => FenceAction::Hold,
            }
        },
    },
    real!("GF_MAX_HOR_DIST", 0.0, 100_000.0, flight.fence_max_hor_m),
    real!("GF_MAX_VER_DIST", 0.0, 100_000.0, flight.fence_max_ver_m),
    real!("SMH_RATE_ATT", 0.0, 100.0, telemetry.attitude_hz),
    real!("SMH_RATE_LPOS", 0.0, 100.0, telemetry.local_position_hz),
    real!("SMH_RATE_GPOS", 0.0, 100.0, telemetry.global_position_hz),
    real!("SMH_RATE_PTGT", 0.0, 100.0, telemetry.position_target_hz),
    real!("SMH_RATE_SYS", 0.0, 100.0, telemetry.sys_status_hz),
    real!("SMH_RATE_XSYS", 0.0, 100.0, telemetry.extended_sys_state_hz),
    real!("SMH_RATE_HOME", 0.0, 100.0, telemetry.home_position_hz),
    real!("SMH_RATE_ACT", 0.0, 100.0, telemetry.smh_actuators_hz),
    real!("SMH_RATE_CTRL", 0.0, 100.0, telemetry.smh_controller_hz),
    // Actuator outputs (PX4's PWM_MAIN group; checked together by `OutputParams::validate`).
    pwm_func!("PWM_MAIN_FUNC1", 1),
    pwm_func!("PWM_MAIN_FUNC2", 2),
    pwm_func!("PWM_MAIN_FUNC3", 3),
    pwm_func!("PWM_MAIN_FUNC4", 4),
    pwm_us!("PWM_MAIN_MIN1", 1, min_us),
    pwm_us!("PWM_MAIN_MIN2", 2, min_us),
    pwm_us!("PWM_MAIN_MIN3", 3, min_us),
    pwm_us!("PWM_MAIN_MIN4", 4, min_us),
    pwm_us!("PWM_MAIN_MAX1", 1, max_us),
    pwm_us!("PWM_MAIN_MAX2", 2, max_us),
    pwm_us!("PWM_MAIN_MAX3", 3, max_us),
    pwm_us!("PWM_MAIN_MAX4", 4, max_us),
    pwm_us!("PWM_MAIN_DIS1", 1, disarmed_us),
    pwm_us!("PWM_MAIN_DIS2", 2, disarmed_us),
    pwm_us!("PWM_MAIN_DIS3", 3, disarmed_us),
    pwm_us!("PWM_MAIN_DIS4", 4, disarmed_us),
    ParamDef {
        // Bit n-1 reverses channel n.
        name: "PWM_MAIN_REV",
        kind: ParamKind::Int,
        min: 0.0,
        max: ((1 << CHANNELS) - 1) as f32,
        get: |s| s.outputs.reverse as f32,
        set: |s, v| s.outputs.reverse = v as u8,
    },
    ParamDef {
        // The PWM rate of the group [Hz] (PX4's other values, OneShot and DShot, are refused).
        name: "PWM_MAIN_TIM0",
        kind: ParamKind::Int,
        min: RATE_MIN_HZ as f32,
        max: RATE_MAX_HZ as f32,
        get: |s| s.outputs.rate_hz as f32,
        set: |s, v| s.outputs.rate_hz = v as u16,
    },
    real!("SMH_MIX_KQ", 1e-3, 1.0, outputs.kq),
    real!("SMH_MIX_TMAX", 0.5, 200.0, outputs.t_max),
    fd_deg!("FD_FAIL_R", fd_fail_roll_deg),
    fd_deg!("FD_FAIL_P", fd_fail_pitch_deg),
    seconds!("FD_FAIL_R_TTRI", 0.02, 5.0, flight.fd_fail_roll_ttri_us),
    seconds!("FD_FAIL_P_TTRI", 0.02, 5.0, flight.fd_fail_pitch_ttri_us),
    ParamDef {
        name: "BAT1_N_CELLS",
        kind: ParamKind::Int,
        min: 1.0,
        max: 14.0,
        get: |s| s.battery.cells as f32,
        set: |s, v| s.battery.cells = v as u32,
    },
    real!("BAT1_V_EMPTY", 2.5, 4.0, battery.v_empty),
    real!("BAT1_V_CHARGED", 3.0, 4.5, battery.v_charged),
    real!("BAT1_R_INTERNAL", 0.0, 0.2, battery.r_internal),
    real!("BAT1_CAPACITY", -1.0, 100_000.0, battery.capacity_mah),
    real!("BAT_LOW_THR", 0.12, 0.5, battery.low_thr),
    real!("BAT_CRIT_THR", 0.05, 0.25, battery.crit_thr),
    real!("BAT_EMERGEN_THR", 0.03, 0.1, battery.emergen_thr),
    ParamDef {
        name: "COM_LOW_BAT_ACT",
        kind: ParamKind::Int,
        // PX4: 0 warning, 2 land, 3 return at critical and land at emergency (1 is unused).
        min: 0.0,
        max: 3.0,
        get: |s| match s.flight.low_battery_action {
            LowBatteryAction::Warn => 0.0,
            LowBatteryAction::Land => 2.0,
            LowBatteryAction::ReturnThenLand => 3.0,
        },
        set: |s, v| {
            s.flight.low_battery_action = match v as i32 {
                2 => LowBatteryAction::Land,
                3 => LowBatteryAction::ReturnThenLand,
                _ => LowBatteryAction::Warn,
            }
        },
    },
    ParamDef {
        name: "SDLOG_MODE",
        kind: ParamKind::Int,
        // -1 off, 0 arm to disarm, 1 boot to disarm, 2 boot to shutdown, 4 first arm to
        // shutdown (3, an RC switch, is refused in `set`).
        min: -1.0,
        max: 4.0,
        get: |s| s.logging.mode.param() as f32,
        set: |s, v| {
            if let Some(m) = LogMode::from_param(v as i32) {
                s.logging.mode = m;
            }
        },
    },
    ParamDef {
        name: "SDLOG_DIRS_MAX",
        kind: ParamKind::Int,
        min: 0.0,
        max: 1000.0,
        get: |s| s.logging.dirs_max as f32,
        set: |s, v| s.logging.dirs_max = v as u16,
    },
    ParamDef {
        name: "SDLOG_PROFILE",
        kind: ParamKind::Int,
        // PX4's bits: 0 default set, 1 estimator replay, 3 system identification, 4 high rate
        // (the others are accepted and add nothing here).
        min: 0.0,
        max: 1023.0,
        get: |s| s.logging.profile as f32,
        set: |s, v| s.logging.profile = v as u16,
    },
    ParamDef {
        name: "SYS_FAILURE_EN",
        kind: ParamKind::Int,
        min: 0.0,
        max: 1.0,
        get: |s| s.failure_injection as i32 as f32,
        set: |s, v| s.failure_injection = v == 1.0,
    },
];

/// A finite value without a fractional part (no_std has no `f32::fract`).
pub(crate) fn is_whole(v: f32) -> bool {
    v.is_finite() && v.abs() < 9.0e15 && v == (v as i64) as f32
}

/// Index of a parameter by name; `name` may be NUL-padded as in PARAM_* messages.
pub fn find(name: &[u8]) -> Option<usize> {
    let end = name.iter().position(|&b| b == 0).unwrap_or(name.len());
    let name = &name[..end];
    PARAMS.iter().position(|p| p.name.as_bytes() == name)
}

/// The PARAM_VALUE float field for a value: REAL32 as is, INT32 bit-copied (PX4 bytewise).
pub fn to_wire(def: &ParamDef, value: f32) -> f32 {
    match def.kind {
        ParamKind::Real => value,
        ParamKind::Int => f32::from_bits(value as i32 as u32),
    }
}

/// The value a PARAM_SET float field carries, for the parameter's own type.
pub fn from_wire(def: &ParamDef, wire: f32) -> f32 {
    match def.kind {
        ParamKind::Real => wire,
        ParamKind::Int => wire.to_bits() as i32 as f32,
    }
}

impl Settings {
    /// Current value of parameter `index`, if it exists.
    pub fn get(&self, index: usize) -> Option<f32> {
        PARAMS.get(index).map(|d| (d.get)(self))
    }

    /// Validates and applies a PARAM_SET. On success returns the new value as stored (read
    /// back through the getter); on failure nothing changes.
    pub fn set(&mut self, index: usize, wire: f32, wire_type: u8) -> Result<f32, ParamError> {
        let def = PARAMS.get(index).ok_or(ParamError::UnknownName)?;
        if wire_type != def.kind.mav_type() {
            return Err(ParamError::WrongType);
        }
        let value = from_wire(def, wire);
        if !value.is_finite() {
            return Err(ParamError::NotFinite);
        }
        if value < def.min || value > def.max || (def.kind == ParamKind::Int && !is_whole(value)) {
            return Err(ParamError::OutOfRange);
        }
        if def.name == "GF_ACTION" && value == 4.0 {
            // Flight termination: this vehicle has no parachute to deploy.
            return Err(ParamError::OutOfRange);
        }
        if def.name == "SDLOG_MODE" && LogMode::from_param(value as i32).is_none() {
            // 3 (log while an AUX1 switch is on): no RC switches here.
            return Err(ParamError::OutOfRange);
        }
        if def.name.starts_with("PWM_MAIN_FUNC") && OutputFunction::from_px4(value as i32).is_none()
        {
            // Only the output functions this vehicle has (0, 101, 102, 201, 202).
            return Err(ParamError::OutOfRange);
        }
        let mut next = *self;
        (def.set)(&mut next, value);
        if !next.is_consistent() {
            return Err(ParamError::Inconsistent);
        }
        *self = next;
        Ok((def.get)(self))
    }

    fn is_consistent(&self) -> bool {
        let l = &self.controller.limits;
        l.thrust_min < l.thrust_max
            && self.controller.gains.is_valid()
            && self.flight.validate()
            && self.outputs.validate()
    }
}
