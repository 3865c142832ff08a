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
    }
}
