//! Parameters of the flight-mode manager, named after their PX4 counterparts.

use super::shaper::ShaperLimits;

/// What happens when offboard setpoints stop (PX4 `COM_OBL_RC_ACT`-like).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OffboardLossAction {
    /// Hold position (PX4 value 5, "Hold"; also what PX4's default "Position" amounts to
    /// without sticks).
    #[default]
    Hold,
    /// Land where it is (PX4 value 4).
    Land,
}

/// What the vehicle does when the ground station's HEARTBEATs stop (PX4 `NAV_DLL_ACT`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LinkLossAction {
    /// 0: nothing (PX4's default).
    #[default]
    Off,
    /// 1: hold position.
    Hold,
    /// 2: return to launch (nearest rally point).
    Return,
    /// 3: land where it is.
    Land,
}

/// What the vehicle does as the battery runs down (PX4 `COM_LOW_BAT_ACT`); the low level is
/// always a warning only.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LowBatteryAction {
    /// 0: warn (PX4's default).
    #[default]
    Warn,
    /// 2: land at the critical level.
    Land,
    /// 3: return at the critical level, land at the emergency level.
    ReturnThenLand,
}

/// What the vehicle does on a (predicted) geofence breach (PX4 `GF_ACTION`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FenceAction {
    /// 0: nothing.
    None,
    /// 1: a warning only.
    Warning,
    /// 2: stop and hold (default).
    #[default]
    Hold,
    /// 3: return to launch.
    Return,
    /// 5: land.
    Land,
}

/// `FLW_TGT_ALT_M`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FollowAltitude {
    /// 0: `FLW_TGT_HT` above home.
    #[default]
    Constant,
    /// 1: above the terrain in PX4; flown as [`FollowAltitude::Constant`] (no terrain model).
    Terrain,
    /// 2: `FLW_TGT_HT` above the target's altitude.
    Target,
}

/// Follow me (`FLW_TGT_*`, PX4's names and defaults, except the speed: `MPC_XY_VEL_MAX` caps it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FollowParams {
    /// `FLW_TGT_HT`: height above home (or the target) [m]. PX4 8.
    pub height_m: f32,
    /// `FLW_TGT_DST`: horizontal distance from the target [m]. PX4 8.
    pub distance_m: f32,
    /// `FLW_TGT_FA`: angle from the target's heading [deg], 0 front, 180 behind, + right.
    pub angle_deg: f32,
    /// `FLW_TGT_RS`: 0 responsive .. 1 sluggish (the station's low-pass: RS x 5 s). PX4 0.1.
    pub responsiveness: f32,
    /// `FLW_TGT_ALT_M`.
    pub altitude: FollowAltitude,
    /// `FLW_TGT_MAX_VEL`: horizontal speed cap while following [m/s]. PX4 5.
    pub max_vel_m_s: f32,
}

impl FollowParams {
    /// Heights and distances up to 1 km, the angle within +-180 deg, responsiveness in
    /// `[0, 1]`, a positive speed.
    pub fn is_valid(&self) -> bool {
        let f = self;
        (0.0..=1000.0).contains(&f.height_m)
            && (0.0..=1000.0).contains(&f.distance_m)
            && (-180.0..=180.0).contains(&f.angle_deg)
            && (0.0..=1.0).contains(&f.responsiveness)
            && f.max_vel_m_s.is_finite()
            && f.max_vel_m_s > 0.0
    }
}

impl Default for FollowParams {
    fn default() -> Self {
        FollowParams {
            height_m: 8.0,
            distance_m: 8.0,
            angle_deg: 180.0,
            responsiveness: 0.1,
            altitude: FollowAltitude::Constant,
            max_vel_m_s: 5.0,
        }
    }
}

/// Parameters of [`super::FlightManager`]. Times are integer microseconds; `0` disables an
/// auto-disarm timer (PX4 uses a negative value for that).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlightParams {
    /// `MIS_TAKEOFF_ALT`: takeoff height above home [m]. PX4 default 2.5.
    pub takeoff_alt_m: f32,
    /// `RTL_RETURN_ALT`: minimum height above home for the return leg [m]. PX4's default is
    /// 60 m (outdoor missions with trees and buildings); this vehicle is small and flies in a
    /// test area, so 10 m: clear of the usual obstacles, and a climb of a few seconds.
    pub rtl_return_alt_m: f32,
    /// `COM_OF_LOSS_T`: offboard setpoint timeout [us]. PX4 default 1.0 s.
    pub offboard_loss_timeout_us: u64,
    /// `COM_OBL_RC_ACT`: failsafe action on offboard loss. Default Hold.
    pub offboard_loss_action: OffboardLossAction,
    /// `COM_DISARM_LAND`: auto-disarm delay after landing [us]. PX4 default 2 s.
    pub disarm_land_us: u64,
    /// `COM_DISARM_PRFLT`: auto-disarm delay after arming without taking off [us]. PX4
    /// default 10 s.
    pub disarm_preflight_us: u64,
    /// Setpoint shaper limits (`MPC_XY_VEL_MAX`, `MPC_ACC_HOR`, `MPC_Z_VEL_MAX_UP`,
    /// `MPC_Z_VEL_MAX_DN`, `MPC_ACC_UP_MAX`, `MPC_YAWRAUTO_MAX`, `MPC_JERK_AUTO`, ...).
    pub shaper: ShaperLimits,
    /// `MPC_LAND_SPEED`: descent speed of Land and of RTL's last leg [m/s]. PX4 default 0.7.
    pub land_speed_m_s: f32,
    /// Land detector: height band around home altitude that counts as the ground [m]
    /// (0.3; cf. `LNDMC_ALT_GND`).
    pub land_alt_tolerance_m: f32,
    /// Land detector: largest measured `|vz|` on the ground [m/s] (0.2; cf.
    /// `LNDMC_Z_VEL_MAX`).
    pub land_vz_max_m_s: f32,
    /// Land detector: how long the ground conditions must hold [us] (1 s; cf.
    /// `LNDMC_TRIG_TIME`).
    pub land_detect_us: u64,
    /// Largest offboard/trajectory target distance from home [m] (10 km).
    pub max_distance_m: f32,
    /// Largest offboard setpoint speed, and largest peak speed of a built-in trajectory
    /// [m/s] (50).
    pub max_speed_m_s: f32,
    /// Controller tick period, the shaper's step [s] (0.01).
    pub dt_s: f32,
    /// `MPC_XY_CRUISE`: horizontal mission speed [m/s] until a DO_CHANGE_SPEED (capped by
    /// `MPC_XY_VEL_MAX`). PX4: 5 m/s; here 2 m/s, the shaper's speed limit.
    pub cruise_m_s: f32,
    /// `NAV_ACC_RAD`: default acceptance radius of a waypoint [m]: how far a fly-through
    /// corner may be cut. PX4: 10 m (large outdoor vehicles); here 1 m.
    pub acceptance_radius_m: f32,
    /// `COM_LOW_BAT_ACT`.
    pub low_battery_action: LowBatteryAction,
    /// `NAV_DLL_ACT`: data-link loss action.
    pub link_loss_action: LinkLossAction,
    /// `COM_DL_LOSS_T`: GCS heartbeat timeout [us]. PX4 default 10 s.
    pub link_loss_timeout_us: u64,
    /// `NAV_RCL_ACT`: stick (MANUAL_CONTROL) loss action in POSCTL, the values of
    /// `NAV_DLL_ACT`. PX4 default 2, return.
    pub rc_loss_action: LinkLossAction,
    /// `COM_RC_LOSS_T`: stick input timeout [us]. PX4 default 0.5 s.
    pub rc_loss_timeout_us: u64,
    /// `GF_ACTION`.
    pub fence_action: FenceAction,
    /// `GF_MAX_HOR_DIST`: largest horizontal distance from home [m], 0 = none.
    pub fence_max_hor_m: f32,
    /// `GF_MAX_VER_DIST`: largest height above home [m], 0 = none.
    pub fence_max_ver_m: f32,
    /// `FLW_TGT_*`.
    pub follow: FollowParams,
    /// `FD_FAIL_R`, `FD_FAIL_P`: the failure detector's roll and pitch limits [deg], 0 = off.
    /// PX4 default 60.
    pub fd_fail_roll_deg: f32,
    pub fd_fail_pitch_deg: f32,
    /// `FD_FAIL_R_TTRI`, `FD_FAIL_P_TTRI`: how long beyond the limit is a failure [us]. PX4
    /// default 0.3 s.
    pub fd_fail_roll_ttri_us: u64,
    pub fd_fail_pitch_ttri_us: u64,
}

impl Default for FlightParams {
    fn default() -> Self {
        FlightParams {
            takeoff_alt_m: 2.5,
            rtl_return_alt_m: 10.0,
            offboard_loss_timeout_us: 1_000_000,
            offboard_loss_action: OffboardLossAction::Hold,
            disarm_land_us: 2_000_000,
            disarm_preflight_us: 10_000_000,
            shaper: ShaperLimits::default(),
            land_speed_m_s: 0.7,
            land_alt_tolerance_m: 0.3,
            land_vz_max_m_s: 0.2,
            land_detect_us: 1_000_000,
            max_distance_m: 10_000.0,
            max_speed_m_s: 50.0,
            dt_s: 0.01,
            cruise_m_s: 2.0,
            acceptance_radius_m: 1.0,
            link_loss_action: LinkLossAction::Off,
            link_loss_timeout_us: 10_000_000,
            low_battery_action: LowBatteryAction::Warn,
            rc_loss_action: LinkLossAction::Return,
            rc_loss_timeout_us: 500_000,
            fence_action: FenceAction::Hold,
            fence_max_hor_m: 0.0,
            fence_max_ver_m: 0.0,
            follow: FollowParams::default(),
            fd_fail_roll_deg: 60.0,
            fd_fail_pitch_deg: 60.0,
            fd_fail_roll_ttri_us: 300_000,
            fd_fail_pitch_ttri_us: 300_000,
        }
    }
}

impl FlightParams {
    /// Refuses non-finite, non-positive and absurd values: heights and distances up to
    /// 100 km, timeouts up to an hour, land speed within the shaper's descent limit, the land
    /// band below the takeoff height, `dt` in `(0, 1]` s.
    pub fn validate(&self) -> bool {
        let pos = |x: f32, max: f32| x.is_finite() && x > 0.0 && x <= max;
        const HOUR_US: u64 = 3_600_000_000;
        pos(self.takeoff_alt_m, 100_000.0)
            && self.rtl_return_alt_m.is_finite()
            && (0.0..=100_000.0).contains(&self.rtl_return_alt_m)
            && self.offboard_loss_timeout_us > 0
            && self.offboard_loss_timeout_us <= HOUR_US
            && self.disarm_land_us <= HOUR_US
            && self.disarm_preflight_us <= HOUR_US
            && self.shaper.is_valid()
            && pos(self.land_speed_m_s, self.shaper.down_vel)
            && pos(self.land_alt_tolerance_m, self.takeoff_alt_m)
            && pos(self.land_vz_max_m_s, 10.0)
            && self.land_detect_us > 0
            && self.land_detect_us <= HOUR_US
            && pos(self.max_distance_m, 100_000.0)
            && pos(self.max_speed_m_s, 1000.0)
            && pos(self.dt_s, 1.0)
            && pos(self.cruise_m_s, 100.0)
            && pos(self.acceptance_radius_m, 1000.0)
            && self.link_loss_timeout_us > 0
            && self.link_loss_timeout_us <= HOUR_US
            && self.rc_loss_timeout_us > 0
            && self.rc_loss_timeout_us <= HOUR_US
            && (0.0..=100_000.0).contains(&self.fence_max_hor_m)
            && (0.0..=100_000.0).contains(&self.fence_max_ver_m)
            && self.follow.is_valid()
            && [self.fd_fail_roll_deg, self.fd_fail_pitch_deg]
                .iter()
                .all(|d| *d == 0.0 || (60.0..=180.0).contains(d))
            && [self.fd_fail_roll_ttri_us, self.fd_fail_pitch_ttri_us]
                .iter()
                .all(|t| (20_000..=5_000_000).contains(t))
    }
}
