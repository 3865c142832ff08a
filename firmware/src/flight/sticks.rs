//! Sticks (MANUAL_CONTROL) as PX4 flies them: in POSCTL deflections are velocity demands in
//! the heading frame and centred sticks hold the position; in STABILIZED they are roll and
//! pitch angles, a yaw rate and the collective thrust; loss after `COM_RC_LOSS_T` trips
//! `NAV_RCL_ACT`.

use super::clock::{LinkClock, Stamp};
use super::params::{FlightParams, LinkLossAction};
use super::shaper::{Goal, Shaper};
use crate::control::{clampf, AttitudeDemand};
#[allow(unused_imports)]
use nalgebra::{ComplexField, RealField};

/// Stick deflections inside this share of full travel count as centred (PX4 `MPC_HOLD_DZ`).
pub const STICK_DEADZONE: f32 = 0.1;
/// Full-stick body rate in ACRO [rad/s]: PX4's `MC_ACRO_R_MAX` / `_P_MAX` / `_Y_MAX` default
/// (100 deg/s).
pub const ACRO_RATE_MAX: f32 = 100.0 * core::f32::consts::PI / 180.0;

/// [m/s^2]: what ALTCTL's stick angles are turned into accelerations with.
const STANDARD_GRAVITY: f32 = 9.80665;

/// PX4's expo (`MPC_XY_MAN_EXPO`, also used for climb and yaw here): `(1 - e) x + e x^3`.
pub const STICK_EXPO: f32 = 0.6;

/// MANUAL_CONTROL normalised: `pitch` forward +, `roll` right +, `yaw` clockwise + in
/// `[-1, 1]`; `throttle` in `[0, 1]` (0.5: hold the height).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct StickInput {
    pub pitch: f32,
    pub roll: f32,
    pub throttle: f32,
    pub yaw: f32,
}

impl StickInput {
    /// Every field finite and within its range.
    pub fn is_valid(&self) -> bool {
        let unit = |v: f32| (-1.0..=1.0).contains(&v);
        unit(self.pitch)
            && unit(self.roll)
            && unit(self.yaw)
            && (0.0..=1.0).contains(&self.throttle)
    }
}

/// PX4's `expo_deadzone`: zero inside the deadzone, rescaled outside it, then the expo.
pub fn shape(x: f32) -> f32 {
    let x = clampf(x, -1.0, 1.0);
    let a = x.abs();
    if a <= STICK_DEADZONE {
        return 0.0;
    }
    let d = (a - STICK_DEADZONE) / (1.0 - STICK_DEADZONE);
    let y = (1.0 - STICK_EXPO) * d + STICK_EXPO * d * d * d;
    if x < 0.0 {
        -y
    } else {
        y
    }
}

/// The controller limits STABILIZED scales the sticks to: full roll/pitch deflection is
/// `tilt_max` [rad], full throttle `thrust_max` [N] (so mid-throttle hovers with the default
/// limits, whose maximum is twice the weight).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StickLimits {
    pub tilt_max: f32,
    pub thrust_max: f32,
}

/// The last stick input and the loss watch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Sticks {
    last: Option<(StickInput, Stamp)>,
    limits: StickLimits,
    /// STABILIZED: the heading the yaw stick turns [rad, paper] and the time it is for.
    heading: Option<(f32, u64)>,
    /// STABILIZED and ACRO: this tick's attitude demand (ACRO integrates its own, with the
    /// time it is for).
    demand: Option<AttitudeDemand>,
    acro_at_us: Option<u64>,
    lost: bool,
}

impl Sticks {
    #[inline(always)]
    pub(super) const fn blank() -> Self {
        Sticks {
            last: None,
            limits: StickLimits {
                tilt_max: 0.0,
                thrust_max: 0.0,
            },
            heading: None,
            demand: None,
            acro_at_us: None,
            lost: false,
        }
    }

    pub(super) fn reset(&mut self) {
        *self = Sticks::blank();
    }

    /// The last valid input and when it came [us, flight clock].
    pub(super) fn last_input(&self) -> Option<(StickInput, u64)> {
        self.last.map(|(input, at)| (input, at.flight_us))
    }

    /// A valid input with the limits to scale it to; true if it ends a loss.
    pub(super) fn receive(&mut self, input: StickInput, limits: StickLimits, at: Stamp) -> bool {
        self.last = Some((input, at));
        self.limits = limits;
        core::mem::replace(&mut self.lost, false)
    }

    /// A tick of STABILIZED: the attitude demand from the last input (none before one
    /// came): roll and pitch proportional to the sticks up to the tilt limit (forward = nose
    /// down, right = right wing down), thrust proportional to the throttle, the heading
    /// turned by the yaw stick at up to `yaw_rate_max` [rad/s] from the vehicle's heading
    /// `psi` when the mode started.
    pub(super) fn step_stabilized(&mut self, now_us: u64, psi: f32, yaw_rate_max: f32) {
        self.demand = self.stabilized(now_us, psi, yaw_rate_max);
    }

    /// The demand of this tick of STABILIZED.
    pub(super) fn stabilized_demand(&self) -> Option<AttitudeDemand> {
        self.demand
    }

    fn stabilized(&mut self, now_us: u64, psi: f32, yaw_rate_max: f32) -> Option<AttitudeDemand> {
        let (input, _) = self.last?;
        let l = self.limits;
        // Clockwise (PX4 +) is negative in the paper frame.
        let rate = -shape(input.yaw) * yaw_rate_max;
        let (heading, since) = self.heading.unwrap_or((psi, now_us));
        let dt = super::clock::integration_step_s(since, now_us);
        let heading = crate::control::wrap_pi(heading + dt * rate);
        self.heading = Some((heading, now_us));
        Some(AttitudeDemand {
            phi: input.roll * l.tilt_max,
            // Paper theta = -NED pitch: a forward stick (nose down) is theta > 0.
            theta: input.pitch * l.tilt_max,
            psi: heading,
            psi_rate: rate,
            thrust: input.throttle * l.thrust_max,
        })
    }

    /// Out of STABILIZED and ACRO: no demand; the next entry starts from the vehicle's
    /// attitude again.
    pub(super) fn leave_stabilized(&mut self) {
        self.heading = None;
        self.demand = None;
        self.acro_at_us = None;
    }

    /// A tick of ACRO: the sticks are FRD body rates up to [`ACRO_RATE_MAX`] (roll right,
    /// pitch forward = nose down, yaw clockwise; the POSCTL deadzone and expo), integrated
    /// into the demanded attitude from the vehicle's `eta` when the mode started, roll and
    /// pitch held within the tilt limit (the SMH's swash masses cannot right a vehicle beyond
    /// it: no flips); the throttle is the thrust, as STABILIZED.
    pub(super) fn step_acro(&mut self, now_us: u64, eta: &nalgebra::Vector3<f32>) {
        let Some((input, _)) = self.last else {
            self.demand = None;
            return;
        };
        let l = self.limits;
        let mut d = self
            .demand
            .filter(|_| self.acro_at_us.is_some())
            .unwrap_or(AttitudeDemand {
                phi: eta.x,
                theta: eta.y,
                psi: eta.z,
                psi_rate: 0.0,
                thrust: 0.0,
            });
        let since = self.acro_at_us.unwrap_or(now_us);
        let dt = super::clock::integration_step_s(since, now_us);
        let frd = nalgebra::Vector3::new(
            shape(input.roll) * ACRO_RATE_MAX,
            -shape(input.pitch) * ACRO_RATE_MAX,
            shape(input.yaw) * ACRO_RATE_MAX,
        );
        let omega = crate::frames::flu_from_frd(&frd);
        super::offboard::integrate_body_rates(&mut d, &omega, dt, l.tilt_max);
        d.thrust = input.throttle * l.thrust_max;
        self.demand = Some(d);
        self.acro_at_us = Some(now_us);
    }

    /// The tilt limit full roll or pitch stick stands for [rad] (0 before any input).
    pub(super) fn tilt_max(&self) -> f32 {
        self.limits.tilt_max
    }

    /// The input, if it came within `COM_RC_LOSS_T`.
    pub(super) fn fresh(
        &self,
        now_us: u64,
        clock: &LinkClock,
        p: &FlightParams,
    ) -> Option<StickInput> {
        let (input, at) = self.last?;
        clock
            .fresh(now_us, at, p.rc_loss_timeout_us)
            .then_some(input)
    }

    /// A new loss: sticks were seen and none for `COM_RC_LOSS_T`. True once per loss.
    pub(super) fn new_loss(&mut self, now_us: u64, clock: &LinkClock, p: &FlightParams) -> bool {
        if self.last.is_none() || self.lost || p.rc_loss_action == LinkLossAction::Off {
            return false;
        }
        if self.fresh(now_us, clock, p).is_some() {
            return false;
        }
        self.lost = true;
        true
    }

    /// POSCTL's shaper goals for `input` with the nose at `yaw` (paper frame): horizontal
    /// velocity up to `MPC_XY_VEL_MAX` along and across the nose, climb and descent up to
    /// their limits, yaw rate up to the yaw-rate limit. Centred sticks: velocity 0, so the
    /// reference brakes and holds where it stops.
    pub(super) fn apply(input: &StickInput, yaw: f32, shaper: &mut Shaper) {
        let l = *shaper.limits();
        let fwd = shape(input.pitch) * l.h_vel;
        let right = shape(input.roll) * l.h_vel;
        let (s, c) = crate::trig::sin_cos(yaw);
        // Paper frame (x North, y West): forward (cos, sin), right of the nose (sin, -cos).
        let vx = fwd * c + right * s;
        let vy = fwd * s - right * c;
        let climb = shape((input.throttle - 0.5) * 2.0);
        let vz = if climb >= 0.0 {
            climb * l.up_vel
        } else {
            climb * l.down_vel
        };
        let _ = shaper.set_goals(Goal::Velocity(vx), Goal::Velocity(vy), Goal::Velocity(vz));
        // Clockwise (PX4 +) is negative in the paper frame.
        let _ = shaper.set_yaw_rate_target(-shape(input.yaw) * l.yaw_rate);
    }

    /// ALTCTL's horizontal acceleration [m/s^2, paper frame] for `input` with the nose at
    /// `yaw`: the one a tilt of the sticks' angle (up to `tilt_max`, as STABILIZED) gives at
    /// hover thrust, `g tan(angle)` along and across the nose; centred sticks: none (the
    /// vehicle drifts on, as PX4's ALTCTL with the sticks let go).
    pub(super) fn altctl_acceleration(input: &StickInput, yaw: f32, tilt_max: f32) -> (f32, f32) {
        let accel = |stick: f32| {
            let (s, c) = crate::trig::sin_cos(shape(stick) * tilt_max);
            STANDARD_GRAVITY * s / c
        };
        let (fwd, right) = (accel(input.pitch), accel(input.roll));
        let (s, c) = crate::trig::sin_cos(yaw);
        (fwd * c + right * s, fwd * s - right * c)
    }
}
