//! Ground contact for the SITL plant: the vehicle rests on flat ground at height `ground_z`
//! (paper frame, z up) instead of falling through it while disarmed or landed.
//!
//! The contact model is deliberately crude (a landing gear that sticks): after each plant step,
//! if `z < ground_z` the state is replaced by one on the ground: `z = ground_z`, the velocity
//! into and along the ground taken down at the gear's 3 g ([`GEAR_DECEL_M_S2`], so that the
//! accelerometer sees the touchdown), all angular rates zero, roll and pitch level, yaw and
//! servo positions kept. Nothing holds the vehicle down: with more than hover thrust
//! it accelerates upwards and leaves the ground on the next step. The correction goes through
//! [`Plant::state`]/[`Plant::set_state`], so it is consistent for both plants (the rigid plant
//! stores body rates, the paper plant Euler rates; both are zero here). A non-finite state is
//! left alone so that divergence checks still see it.
//!
//! With the ground comes the tumble stop ([`tumble_stop`]): a vehicle out of control (a rotor
//! off) falls at no more than 80 deg of tilt instead of reaching the Euler angles' singularity.

use crate::simulated::plant::{Actuation, Disturbance, Plant, TrueState};

/// Height tolerance of [`on_ground`] [m].
pub const ON_GROUND_HEIGHT_TOL: f64 = 0.01;
/// Vertical speed tolerance of [`on_ground`] [m/s].
pub const ON_GROUND_VZ_TOL: f64 = 0.1;

/// Whether the vehicle sits on the ground at z = 0: within 1 cm of it and with
/// `|vz| < 0.1 m/s`.
pub fn on_ground(s: &TrueState) -> bool {
    on_ground_at(s, 0.0)
}

/// [`on_ground`] for ground at `ground_z`.
pub fn on_ground_at(s: &TrueState, ground_z: f64) -> bool {
    (s.pos.z - ground_z).abs() <= ON_GROUND_HEIGHT_TOL && s.vel.z.abs() < ON_GROUND_VZ_TOL
}

/// The deceleration the landing gear gives a vehicle that reaches the ground [m/s^2] (3 g): a
/// touchdown at the 0.7 m/s land speed stops in 24 ms. Stopping it within one plant step made
/// an impulse no accelerometer sample could see (700 m/s^2 for 1 ms, clipped at 16 g and
/// sampled every 2 ms), so the estimate went on descending through the ground after every
/// touchdown flown without a position fix.
pub const GEAR_DECEL_M_S2: f64 = 30.0;

/// The state after contact with the ground at `ground_z` at the end of a plant step of `h`
/// seconds, or `None` if `s` is not below it: on the ground, level, no angular rate; the
/// velocity into the ground and along it taken down by at most [`GEAR_DECEL_M_S2`] over the
/// step (`h` infinite: stopped at once). Rising, `vz` is kept.
pub fn ground_contact(s: &TrueState, ground_z: f64, h: f64) -> Option<TrueState> {
    // A NaN height is not below the ground: a non-finite state is not touched.
    if s.pos.z.partial_cmp(&ground_z) != Some(std::cmp::Ordering::Less) {
        return None;
    }
    let dv = GEAR_DECEL_M_S2 * h;
    let slow = |v: f64| v.signum() * (v.abs() - dv).max(0.0);
    let mut g = *s;
    g.pos.z = ground_z;
    g.vel.x = slow(s.vel.x);
    g.vel.y = slow(s.vel.y);
    g.vel.z = if s.vel.z < 0.0 {
        slow(s.vel.z)
    } else {
        s.vel.z
    };
    g.eta.x = 0.0;
    g.eta.y = 0.0;
    g.eta_dot.fill(0.0);
    Some(g)
}

/// Largest roll or pitch either plant keeps [rad] (80 deg): both integrate Euler angles,
/// singular at 90 deg pitch, so a vehicle that tumbles (a rotor lost) would end in NaN there.
pub const TUMBLE_STOP_RAD: f64 = 80.0 * std::f64::consts::PI / 180.0;

/// The state held at the tumble stop, or `None` within it: a roll or pitch beyond
/// [`TUMBLE_STOP_RAD`] is put back on it and the roll and pitch rates zeroed (an inelastic
/// stop; yaw, position and velocity kept). What the simulation cannot model, the flips of a
/// vehicle out of control, becomes a vehicle falling at 80 deg of tilt until the ground stops
/// it. A non-finite state is left alone.
pub fn tumble_stop(s: &TrueState) -> Option<TrueState> {
    let beyond = |a: f64| a.abs() > TUMBLE_STOP_RAD;
    if !(beyond(s.eta.x) || beyond(s.eta.y)) {
        return None;
    }
    let mut g = *s;
    g.eta.x = s.eta.x.clamp(-TUMBLE_STOP_RAD, TUMBLE_STOP_RAD);
    g.eta.y = s.eta.y.clamp(-TUMBLE_STOP_RAD, TUMBLE_STOP_RAD);
    g.eta_dot.x = 0.0;
    g.eta_dot.y = 0.0;
    Some(g)
}

/// Applies [`tumble_stop`], then [`ground_contact`] after a step of `h` seconds, to a plant;
/// returns whether it touched the ground. For loops that
/// hold a `Box<dyn Plant>` and step it themselves.
pub fn apply_ground(plant: &mut dyn Plant, ground_z: f64, h: f64) -> bool {
    if let Some(g) = tumble_stop(&plant.state()) {
        plant.set_state(&g);
    }
    match ground_contact(&plant.state(), ground_z, h) {
        Some(g) => {
            plant.set_state(&g);
            true
        }
        None => false,
    }
}

/// A plant standing on flat ground at `ground_z` (see the module docs).
#[derive(Clone, Debug)]
pub struct Grounded<P: Plant> {
    plant: P,
    ground_z: f64,
    in_contact: bool,
}

impl<P: Plant> Grounded<P> {
    /// Wraps `plant`; if it starts below the ground it is put on it.
    pub fn new(mut plant: P, ground_z: f64) -> Self {
        let in_contact = apply_ground(&mut plant, ground_z, f64::INFINITY);
        Grounded {
            plant,
            ground_z,
            in_contact,
        }
    }

    pub fn ground_z(&self) -> f64 {
        self.ground_z
    }

    /// Whether the last step ended in contact (the state was corrected).
    pub fn in_contact(&self) -> bool {
        self.in_contact
    }

    /// [`on_ground_at`] for the current state.
    pub fn on_ground(&self) -> bool {
        on_ground_at(&self.plant.state(), self.ground_z)
    }

    pub fn inner(&self) -> &P {
        &self.plant
    }

    pub fn inner_mut(&mut self) -> &mut P {
        &mut self.plant
    }

    pub fn into_inner(self) -> P {
        self.plant
    }
}

impl<P: Plant> Plant for Grounded<P> {
    fn state(&self) -> TrueState {
        self.plant.state()
    }

    fn step(
        &mut self,
        input: &Actuation,
        t: f64,
        h: f64,
        disturbance: &dyn Fn(f64) -> Disturbance,
    ) {
        self.plant.step(input, t, h, disturbance);
        self.in_contact = apply_ground(&mut self.plant, self.ground_z, h);
    }

    fn measures_servo(&self) -> bool {
        self.plant.measures_servo()
    }

    /// Sets the state as given (even below the ground; the next step corrects it).
    fn set_state(&mut self, s: &TrueState) {
        self.plant.set_state(s);
    }
}

/// Lets a boxed plant (what [`crate::simulated::plant::make_plant`] returns) be wrapped:
/// `Grounded::new(make_plant(kind, &initial), 0.0)`.
impl<P: Plant + ?Sized> Plant for Box<P> {
    fn state(&self) -> TrueState {
        (**self).state()
    }

    fn step(
        &mut self,
        input: &Actuation,
        t: f64,
        h: f64,
        disturbance: &dyn Fn(f64) -> Disturbance,
    ) {
        (**self).step(input, t, h, disturbance)
    }

    fn step_held(&mut self, input: &Actuation, h: f64, n: u32, d: &Disturbance) {
        (**self).step_held(input, h, n, d)
    }

    fn measures_servo(&self) -> bool {
        (**self).measures_servo()
    }

    fn set_state(&mut self, s: &TrueState) {
        (**self).set_state(s)
    }
}
