//! The simulated vehicle, in f64: the paper plant (spec 3) and the rigid-body Newton-Euler
//! plant with servo lag (spec 8), both integrated with classic RK4.

use nalgebra::{Matrix3, SVector, Vector2, Vector3};
use smh_firmware::model::{self, Params};
use smh_firmware::{Command, VehicleState};

/// Matched disturbance (spec 3.7): a force on x, y, z [N] and Euler accelerations [rad/s^2].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Disturbance {
    pub force: Vector3<f64>,
    pub euler_accel: Vector3<f64>,
}

impl Disturbance {
    /// The same value in all six channels (the paper's scenario B uses 0.8).
    pub fn uniform(value: f64) -> Self {
        Disturbance {
            force: Vector3::repeat(value),
            euler_accel: Vector3::repeat(value),
        }
    }
}

/// The simulated vehicle's physics, which a robustness sweep moves away from the controller's
/// nominal model: masses and stroke (`params`), inertia, rotor constants, servo lag. The
/// nominal values give bit-identical flights to the unscaled plants (every factor is 1.0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantModel {
    pub params: Params<f64>,
    /// Factors on the body inertia's `Ixx`, `Iyy`, `Izz` (`Ixy` by `sqrt(sx sy)`, so `J` stays
    /// symmetric positive definite).
    pub inertia_scale: [f64; 3],
    /// Rotor thrust constant error: the thrust the rotors make per thrust commanded.
    pub thrust_gain: f64,
    /// Rotor drag constant error: the yaw moment made per yaw moment commanded.
    pub yaw_moment_gain: f64,
    /// First-order servo time constant of the rigid plant [s] (the paper plant has no lag).
    pub servo_tau_s: f64,
}

impl Default for PlantModel {
    fn default() -> Self {
        PlantModel::nominal()
    }
}

impl PlantModel {
    /// The paper's vehicle, exact rotors, the spec's 20 ms servo lag on the rigid plant.
    pub fn nominal() -> Self {
        PlantModel {
            params: Params::paper(),
            inertia_scale: [1.0; 3],
            thrust_gain: 1.0,
            yaw_moment_gain: 1.0,
            servo_tau_s: RigidPlant::SERVO_TAU,
        }
    }

    /// `J` scaled by `inertia_scale`.
    pub fn scale_inertia(&self, j: &Matrix3<f64>) -> Matrix3<f64> {
        let [sx, sy, sz] = self.inertia_scale;
        let sxy = (sx * sy).sqrt();
        Matrix3::new(
            j.m11 * sx,
            j.m12 * sxy,
            j.m13,
            j.m21 * sxy,
            j.m22 * sy,
            j.m23,
            j.m31,
            j.m32,
            j.m33 * sz,
        )
    }

    /// What the rotors make of an applied command.
    fn rotor_output(&self, input: &Actuation) -> Actuation {
        Actuation {
            thrust: input.thrust * self.thrust_gain,
            m_psi: input.m_psi * self.yaw_moment_gain,
            ..*input
        }
    }

    /// Checks the factors; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let p = &self.params;
        let positive = |v: f64, name: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be a finite number > 0, got {v}"))
            }
        };
        positive(p.mass_total, "mass")?;
        positive(p.mass_swash, "mass_swash")?;
        positive(p.stroke, "stroke")?;
        positive(p.gravity, "gravity")?;
        if 4.0 * p.mass_swash >= p.mass_total {
            return Err(format!(
                "the four swash masses ({} kg) must weigh less than the vehicle ({} kg)",
                4.0 * p.mass_swash,
                p.mass_total
            ));
        }
        for (v, n) in self.inertia_scale.iter().zip(["ixx", "iyy", "izz"]) {
            positive(*v, n)?;
        }
        positive(self.thrust_gain, "thrust_gain")?;
        positive(self.yaw_moment_gain, "yaw_gain")?;
        if !(self.servo_tau_s.is_finite() && self.servo_tau_s >= 0.0) {
            return Err(format!(
                "servo_tau must be a finite number >= 0 s, got {}",
                self.servo_tau_s
            ));
        }
        Ok(())
    }
}

/// The command as the plant applies it: thrust in `[0, T_max]`, `l` within `+-L`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Actuation {
    pub thrust: f64,
    pub l_x: f64,
    pub l_y: f64,
    pub m_psi: f64,
}

impl Actuation {
    pub fn from_command(cmd: &Command, params: &Params<f64>, thrust_max: f64) -> Self {
        let l = params.stroke;
        Actuation {
            thrust: (cmd.thrust as f64).clamp(0.0, thrust_max),
            l_x: (cmd.l_x as f64).clamp(-l, l),
            l_y: (cmd.l_y as f64).clamp(-l, l),
            m_psi: cmd.m_psi as f64,
        }
    }
    /// What the plant gets from the vehicle's output: the command while the motors run, the
    /// rotor off and the masses centred otherwise.
    pub fn from_output(
        out: &smh_firmware::node::ActuatorOutput,
        params: &Params<f64>,
        thrust_max: f64,
    ) -> Self {
        if out.motors_on {
            Actuation::from_command(&out.command, params, thrust_max)
        } else {
            Actuation {
                thrust: 0.0,
                l_x: 0.0,
                l_y: 0.0,
                m_psi: 0.0,
            }
        }
    }
}

/// True state in the paper frame (z up): what the logs and metrics use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrueState {
    pub pos: Vector3<f64>,
    pub vel: Vector3<f64>,
    pub eta: Vector3<f64>,
    pub eta_dot: Vector3<f64>,
    /// Servo positions `(l_x, l_y)` [m].
    pub servo: Vector2<f64>,
}

impl TrueState {
    pub fn at_rest(pos: Vector3<f64>, eta: Vector3<f64>) -> Self {
        TrueState {
            pos,
            vel: Vector3::zeros(),
            eta,
            eta_dot: Vector3::zeros(),
            servo: Vector2::zeros(),
        }
    }

    pub fn is_finite(&self) -> bool {
        self.pos
            .iter()
            .chain(&self.vel)
            .chain(&self.eta)
            .chain(&self.eta_dot)
            .all(|v| v.is_finite())
    }

    /// What the controller sees (f32), with or without a servo-position measurement.
    pub fn to_vehicle_state(&self, measure_servo: bool) -> VehicleState {
        let f = |v: &Vector3<f64>| v.map(|c| c as f32);
        VehicleState {
            pos: f(&self.pos),
            vel: f(&self.vel),
            eta: f(&self.eta),
            eta_dot: f(&self.eta_dot),
            servo: measure_servo.then(|| self.servo.map(|c| c as f32)),
        }
    }
}

/// A plant the simulator can step with a held input.
pub trait Plant {
    fn state(&self) -> TrueState;
    /// Advances by `h` seconds from time `t` with `input` held; `disturbance(t)` is evaluated
    /// at the RK4 substep times.
    fn step(&mut self, input: &Actuation, t: f64, h: f64, disturbance: &dyn Fn(f64) -> Disturbance);
    /// `n` steps of `h` with `input` and the disturbance `d` held over all of them (the
    /// plants are time-invariant, so no time is needed). Plants override it to compute what
    /// the held input fixes once, not per step.
    fn step_held(&mut self, input: &Actuation, h: f64, n: u32, d: &Disturbance) {
        for _ in 0..n {
            self.step(input, 0.0, h, &|_| *d);
        }
    }
    /// Whether the controller gets a measurement of the servo positions.
    fn measures_servo(&self) -> bool;
    /// Puts the vehicle at a state (servo positions included).
    fn set_state(&mut self, s: &TrueState);
}

/// One classic RK4 step of `x' = f(t, x)`.
pub fn rk4<const N: usize>(
    x: &SVector<f64, N>,
    t: f64,
    h: f64,
    f: impl Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
) -> SVector<f64, N> {
    let k1 = f(t, x);
    let k2 = f(t + 0.5 * h, &(x + k1 * (0.5 * h)));
    let k3 = f(t + 0.5 * h, &(x + k2 * (0.5 * h)));
    let k4 = f(t + h, &(x + k3 * h));
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

fn v3<const N: usize>(x: &SVector<f64, N>, i: usize) -> Vector3<f64> {
    Vector3::new(x[i], x[i + 1], x[i + 2])
}

fn put3<const N: usize>(x: &mut SVector<f64, N>, i: usize, v: &Vector3<f64>) {
    x[i] = v.x;
    x[i + 1] = v.y;
    x[i + 2] = v.z;
}

/// Sines and cosines of the three Euler angles, carried from one RK4 stage to the next by the
/// angle-addition formulas instead of three `sin_cos` per stage: the stage angles differ from
/// the step's by `c h eta'` (a milliradian), whose sine and cosine short series give to
/// rounding. Resynchronised with `sin_cos` at the start of every [`PaperPlant::step_held`]
/// run (one controller tick) and every single [`Plant::step`], so rounding cannot build up.
#[derive(Clone, Copy, Debug)]
struct AngleTrig {
    s: [f64; 3],
    c: [f64; 3],
}

impl AngleTrig {
    fn of(eta: &[f64; 3]) -> Self {
        let mut t = AngleTrig {
            s: [0.0; 3],
            c: [0.0; 3],
        };
        for i in 0..3 {
            (t.s[i], t.c[i]) = eta[i].sin_cos();
        }
        t
    }

    /// The angles `eta + d` (`eta` the angles of `self`; `eta_plus_d` is their rounded sum,
    /// used when an increment is too large for the series).
    fn add(&self, d: &[f64; 3], eta_plus_d: impl Fn(usize) -> f64) -> Self {
        let mut t = *self;
        for i in 0..3 {
            match sin_cosm1_small(d[i]) {
                Some((sd, cm1)) => {
                    // sin(a + d) = sin a + (sin a (cos d - 1) + cos a sin d), likewise cos.
                    let (sa, ca) = (self.s[i], self.c[i]);
                    t.s[i] = sa + (sa * cm1 + ca * sd);
                    t.c[i] = ca + (ca * cm1 - sa * sd);
                }
                None => (t.s[i], t.c[i]) = eta_plus_d(i).sin_cos(),
            }
        }
        t
    }

    fn trig(&self) -> model::Trig<f64> {
        model::Trig {
            s_phi: self.s[0],
            c_phi: self.c[0],
            s_theta: self.s[1],
            c_theta: self.c[1],
            s_psi: self.s[2],
            c_psi: self.c[2],
        }
    }
}

/// `(sin d, cos d - 1)` by their Taylor series for `|d| <= 2^-5` (the first term left out is
/// below 1e-19), `None` beyond. Shorter series for `|d| <= 2^-10` (the usual step of RK4's
/// third stage and of the step's end from the stage before).
#[inline]
fn sin_cosm1_small(d: f64) -> Option<(f64, f64)> {
    let a = d.abs();
    let d2 = d * d;
    if a <= 1.0 / 1024.0 {
        // Omitted: d^5/120, d^6/720 (below 8e-18).
        let s = d + d * d2 * (-1.0 / 6.0);
        let cm1 = d2 * (-0.5 + d2 * (1.0 / 24.0));
        Some((s, cm1))
    } else if a <= 1.0 / 32.0 {
        // Omitted: d^9/9!, d^10/10! (below 1e-19).
        let s = d + d * d2 * (-1.0 / 6.0 + d2 * (1.0 / 120.0 + d2 * (-1.0 / 5040.0)));
        let cm1 = d2 * (-0.5 + d2 * (1.0 / 24.0 + d2 * (-1.0 / 720.0 + d2 * (1.0 / 40_320.0))));
        Some((s, cm1))
    } else {
        None
    }
}

/// What the paper plant holds over a step (the input and `J` are constant over a controller
/// tick, spec 3.3: `J' = 0` under the zero-order hold), computed once per held input.
#[derive(Clone, Copy, Debug)]
struct PaperHeld {
    thrust: f64,
    /// `tau_B = (beta T1 l_x, -beta T1 l_y, M_psi)` (spec 3.4).
    tau_b: [f64; 3],
    /// `J` (spec 3.2, scaled by the plant model): `Ixx, Ixy, Iyy, Izz`.
    ixx: f64,
    ixy: f64,
    iyy: f64,
    izz: f64,
    /// `J^-1`: the inverse of the `x-y` block and `1/Izz`; NaN when `J` is singular.
    inv_xx: f64,
    inv_xy: f64,
    inv_yy: f64,
    inv_zz: f64,
    inv_mass: f64,
    gravity: f64,
}

impl PaperHeld {
    fn new(params: &Params<f64>, model: &PlantModel, input: &Actuation) -> Self {
        let input = model.rotor_output(input);
        let j = model.scale_inertia(&params.inertia(input.l_x, input.l_y));
        let tau = model::swash_torque_body(params, input.thrust, input.l_x, input.l_y, input.m_psi);
        let det = j.m11 * j.m22 - j.m12 * j.m21;
        let ok = det > 0.0 && j.m33 > 0.0;
        let nan_unless_ok = |v: f64| if ok { v } else { f64::NAN };
        PaperHeld {
            thrust: input.thrust,
            tau_b: [tau.x, tau.y, tau.z],
            ixx: j.m11,
            ixy: j.m12,
            iyy: j.m22,
            izz: j.m33,
            inv_xx: nan_unless_ok(j.m22 / det),
            inv_xy: nan_unless_ok(-j.m12 / det),
            inv_yy: nan_unless_ok(j.m11 / det),
            inv_zz: nan_unless_ok(1.0 / j.m33),
            inv_mass: 1.0 / params.mass_total,
            gravity: params.gravity,
        }
    }

    /// `(p'', eta'')` of the paper plant at the angles `tr`, Euler rates `ed`, disturbance `d`:
    /// spec 3.1 and 3.5 written out entry by entry, skipping the zeros of `E'` and `W` and
    /// sharing the products (the same values as `model::translational_accel` and
    /// `model::paper_euler_accel_with_inertia`, to rounding).
    #[inline(always)]
    fn accel(&self, tr: &AngleTrig, ed: &[f64; 3], d: &Disturbance) -> ([f64; 3], [f64; 3]) {
        let [s, st, sp] = tr.s;
        let [c, ct, cp] = tr.c;
        let [pd, td, yd] = *ed;
        if ct == 0.0 {
            return ([f64::NAN; 3], [f64::NAN; 3]);
        }
        // 3.1: p'' = (T1 R e3 + d_t) / m_t - g e3, R e3 the third column of R (spec 2).
        let st_c = st * c;
        let re3 = [cp * st_c + sp * s, sp * st_c - cp * s, ct * c];
        let f = &d.force;
        let acc = [
            (re3[0] * self.thrust + f.x) * self.inv_mass,
            (re3[1] * self.thrust + f.y) * self.inv_mass,
            (re3[2] * self.thrust + f.z) * self.inv_mass - self.gravity,
        ];
        // 3.4: Mc tau = R tau_B, applied one elementary rotation at a time (R = Rz Ry Rx).
        let [tx, ty, tz] = self.tau_b;
        let (y1, z1) = (c * ty - s * tz, s * ty + c * tz);
        let (x2, z2) = (ct * tx + st * z1, ct * z1 - st * tx);
        let torque = [cp * x2 - sp * y1, sp * x2 + cp * y1, z2];
        // 3.5 as in model::paper_euler_accel:
        //   eta'' = W J^-1 W^T (R tau_B - E'^T J omega) - W E' eta' + d_r,  omega = E eta'.
        let q = 1.0 / ct;
        let t = st * q;
        let q2 = q * q;
        let (s_pd, c_pd, s_td, c_td) = (s * pd, c * pd, s * td, c * td);
        // omega = E eta' (E of spec 2): a = s theta' + c psi'.
        let a = s_td + c * yd;
        let om = [pd + t * a, c_td - s * yd, q * a];
        let jw = [
            self.ixx * om[0] + self.ixy * om[1],
            self.ixy * om[0] + self.iyy * om[1],
            self.izz * om[2],
        ];
        // E' = dE/dphi phi' + dE/dtheta theta' (spec 3.3): its first column is zero.
        let e01 = t * c_pd + q2 * s_td;
        let e02 = q2 * c_td - t * s_pd;
        let (e11, e12) = (-s_pd, -c_pd);
        let e21 = q * (c_pd + t * s_td);
        let e22 = q * (t * c_td - s_pd);
        // r = R tau_B - E'^T J omega; v = W^T r.
        let r0 = torque[0];
        let r1 = torque[1] - (e01 * jw[0] + e11 * jw[1] + e21 * jw[2]);
        let r2 = torque[2] - (e02 * jw[0] + e12 * jw[1] + e22 * jw[2]);
        let (s_ct, c_ct) = (s * ct, c * ct);
        let v0 = r0;
        let v1 = c * r1 - s * r2;
        let v2 = s_ct * r1 + c_ct * r2 - st * r0;
        // y = J^-1 v - E' eta'.
        let y0 = self.inv_xx * v0 + self.inv_xy * v1 - (e01 * td + e02 * yd);
        let y1 = self.inv_xy * v0 + self.inv_yy * v1 - (e11 * td + e12 * yd);
        let y2 = self.inv_zz * v2 - (e21 * td + e22 * yd);
        // eta'' = W y + d_r.
        let dr = &d.euler_accel;
        let edd = [
            y0 - st * y2 + dr.x,
            c * y1 + s_ct * y2 + dr.y,
            c_ct * y2 - s * y1 + dr.z,
        ];
        (acc, edd)
    }
}

/// The paper plant (spec 3): state `(p, p', eta, eta')`; `l` is an algebraic input held by
/// the zero-order hold, so `J' = 0` between updates.
#[derive(Clone, Debug)]
pub struct PaperPlant {
    pub params: Params<f64>,
    model: PlantModel,
    x: SVector<f64, 12>,
    servo: Vector2<f64>,
}

impl PaperPlant {
    pub fn new(params: Params<f64>, initial: &TrueState) -> Self {
        PaperPlant::with_model(
            &PlantModel {
                params,
                ..PlantModel::nominal()
            },
            initial,
        )
    }

    /// A paper plant with the physics of `model` (its servo lag is not used: no lag here).
    pub fn with_model(model: &PlantModel, initial: &TrueState) -> Self {
        let mut p = PaperPlant {
            params: model.params,
            model: *model,
            x: SVector::zeros(),
            servo: Vector2::zeros(),
        };
        p.set_state(initial);
        p
    }

    /// One classic RK4 step (the stage order and sums of [`rk4`]) with the disturbances `d` at
    /// `t`, `t + h/2` and `t + h`. The state splits: `p` and `p'` do not feed back, so only
    /// the stage velocities are formed; `eta` enters through `tr` (the step's angles' trig,
    /// carried to each stage). Returns the trig of the new angles.
    #[inline(always)]
    fn rk4_step(
        &mut self,
        held: &PaperHeld,
        tr: &AngleTrig,
        h: f64,
        d: &[Disturbance; 3],
    ) -> AngleTrig {
        let x = &mut self.x;
        let v = [x[3], x[4], x[5]];
        let eta = [x[6], x[7], x[8]];
        let ed = [x[9], x[10], x[11]];
        let hh = 0.5 * h;
        let lin = |base: &[f64; 3], k: &[f64; 3], c: f64| {
            [base[0] + k[0] * c, base[1] + k[1] * c, base[2] + k[2] * c]
        };
        let at = |delta: [f64; 3]| move |i: usize| eta[i] + delta[i];

        let (a1, dd1) = held.accel(tr, &ed, &d[0]);
        let (v2, ed2) = (lin(&v, &a1, hh), lin(&ed, &dd1, hh));
        let del2 = [ed[0] * hh, ed[1] * hh, ed[2] * hh];
        let tr2 = tr.add(&del2, at(del2));
        let (a2, dd2) = held.accel(&tr2, &ed2, &d[1]);
        let (v3, ed3) = (lin(&v, &a2, hh), lin(&ed, &dd2, hh));
        let del3 = [ed2[0] * hh, ed2[1] * hh, ed2[2] * hh];
        // Stage 3's angles are stage 2's plus (h/2)^2 eta'': a tiny rotation from tr2.
        let tr3 = tr2.add(
            &[del3[0] - del2[0], del3[1] - del2[1], del3[2] - del2[2]],
            at(del3),
        );
        let (a3, dd3) = held.accel(&tr3, &ed3, &d[1]);
        let (v4, ed4) = (lin(&v, &a3, h), lin(&ed, &dd3, h));
        let del4 = [ed3[0] * h, ed3[1] * h, ed3[2] * h];
        let tr4 = tr.add(&del4, at(del4));
        let (a4, dd4) = held.accel(&tr4, &ed4, &d[2]);

        let h6 = h / 6.0;
        let comb = |k1: f64, k2: f64, k3: f64, k4: f64| (k1 + k2 * 2.0 + k3 * 2.0 + k4) * h6;
        for i in 0..3 {
            x[i] += comb(v[i], v2[i], v3[i], v4[i]);
            x[3 + i] += comb(a1[i], a2[i], a3[i], a4[i]);
            x[6 + i] += comb(ed[i], ed2[i], ed3[i], ed4[i]);
            x[9 + i] += comb(dd1[i], dd2[i], dd3[i], dd4[i]);
        }
        // The new angles: stage 4's plus a small rotation.
        let new_eta = [x[6], x[7], x[8]];
        let e = [
            (new_eta[0] - eta[0]) - del4[0],
            (new_eta[1] - eta[1]) - del4[1],
            (new_eta[2] - eta[2]) - del4[2],
        ];
        tr4.add(&e, |i| new_eta[i])
    }

    fn eta(&self) -> [f64; 3] {
        [self.x[6], self.x[7], self.x[8]]
    }

    /// `n` RK4 steps of `h` with `input` and the disturbance `d` held: one controller tick of
    /// [`crate::closed_loop::ClosedLoop`]. The same as `n` calls of [`Plant::step`] with a
    /// constant disturbance (to rounding), with the held input's constants computed once.
    pub fn step_held(&mut self, input: &Actuation, h: f64, n: u32, d: &Disturbance) {
        self.servo = Vector2::new(input.l_x, input.l_y);
        let held = PaperHeld::new(&self.params, &self.model, input);
        let d = [*d; 3];
        let mut tr = AngleTrig::of(&self.eta());
        for _ in 0..n {
            tr = self.rk4_step(&held, &tr, h, &d);
        }
    }
}

impl Plant for PaperPlant {
    fn state(&self) -> TrueState {
        TrueState {
            pos: v3(&self.x, 0),
            vel: v3(&self.x, 3),
            eta: v3(&self.x, 6),
            eta_dot: v3(&self.x, 9),
            servo: self.servo,
        }
    }

    fn step(
        &mut self,
        input: &Actuation,
        t: f64,
        h: f64,
        disturbance: &dyn Fn(f64) -> Disturbance,
    ) {
        self.servo = Vector2::new(input.l_x, input.l_y);
        let held = PaperHeld::new(&self.params, &self.model, input);
        // The stage times of rk4.
        let d = [disturbance(t), disturbance(t + 0.5 * h), disturbance(t + h)];
        let tr = AngleTrig::of(&self.eta());
        self.rk4_step(&held, &tr, h, &d);
    }

    fn step_held(&mut self, input: &Actuation, h: f64, n: u32, d: &Disturbance) {
        PaperPlant::step_held(self, input, h, n, d)
    }

    fn measures_servo(&self) -> bool {
        false
    }

    fn set_state(&mut self, s: &TrueState) {
        put3(&mut self.x, 0, &s.pos);
        put3(&mut self.x, 3, &s.vel);
        put3(&mut self.x, 6, &s.eta);
        put3(&mut self.x, 9, &s.eta_dot);
        self.servo = s.servo;
    }
}

/// Rigid-body plant (spec 8): Newton-Euler with the exact point-mass inertia about the CM and
/// first-order servos. State `(p_CM, v, eta, omega_B, l_x, l_y)`.
#[derive(Clone, Debug)]
pub struct RigidPlant {
    pub params: Params<f64>,
    /// Servo time constant [s]; 0 makes the servos ideal (the input is applied at once).
    pub servo_tau: f64,
    model: PlantModel,
    x: SVector<f64, 14>,
}

impl RigidPlant {
    /// The spec's servo lag: 20 ms.
    pub const SERVO_TAU: f64 = 0.02;

    pub fn new(params: Params<f64>, servo_tau: f64, initial: &TrueState) -> Self {
        RigidPlant::with_model(
            &PlantModel {
                params,
                servo_tau_s: servo_tau,
                ..PlantModel::nominal()
            },
            initial,
        )
    }

    /// A rigid plant with the physics of `model`.
    pub fn with_model(model: &PlantModel, initial: &TrueState) -> Self {
        let mut p = RigidPlant {
            params: model.params,
            servo_tau: model.servo_tau_s,
            model: *model,
            x: SVector::zeros(),
        };
        p.set_state(initial);
        p
    }

    /// Exact inertia about the CM (spec 8) and its rate for servo rates `l'`.
    fn inertia(&self, l: &Vector2<f64>, l_dot: &Vector2<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
        let p = &self.params;
        let k = p.mass_swash * (0.5 - p.beta());
        let m_beta = p.mass_swash * p.beta();
        let (lx, ly) = (l.x, l.y);
        let ixx = p.i0() + k * lx * lx;
        let iyy = p.i0() + k * ly * ly;
        let ixy = m_beta * lx * ly;
        let j = Matrix3::new(ixx, ixy, 0.0, ixy, iyy, 0.0, 0.0, 0.0, ixx + iyy);
        let dxx = 2.0 * k * lx * l_dot.x;
        let dyy = 2.0 * k * ly * l_dot.y;
        let dxy = m_beta * (l_dot.x * ly + lx * l_dot.y);
        let j_dot = Matrix3::new(dxx, dxy, 0.0, dxy, dyy, 0.0, 0.0, 0.0, dxx + dyy);
        (
            self.model.scale_inertia(&j),
            self.model.scale_inertia(&j_dot),
        )
    }

    fn servo_rate(&self, l: &Vector2<f64>, input: &Actuation) -> Vector2<f64> {
        if self.servo_tau > 0.0 {
            (Vector2::new(input.l_x, input.l_y) - l) / self.servo_tau
        } else {
            Vector2::zeros()
        }
    }

    fn derivative(
        &self,
        x: &SVector<f64, 14>,
        input: &Actuation,
        d: &Disturbance,
    ) -> SVector<f64, 14> {
        let p = &self.params;
        let eta = v3(x, 6);
        let omega = v3(x, 9);
        let l = Vector2::new(x[12], x[13]);
        let l_dot = self.servo_rate(&l, input);
        let (j, j_dot) = self.inertia(&l, &l_dot);
        let trig = model::Trig::new(&eta);
        let acc = model::translational_accel(p, &trig, input.thrust, &d.force);
        let tau_t = Vector3::new(
            p.beta() * input.thrust * l.x,
            -p.beta() * input.thrust * l.y,
            0.0,
        );
        let w = model::euler_w(&trig);
        let rhs =
            tau_t + Vector3::new(0.0, 0.0, input.m_psi) - omega.cross(&(j * omega)) - j_dot * omega
                + j * (w * d.euler_accel);
        let omega_dot = model::solve_inertia(&j, &rhs).unwrap_or(Vector3::repeat(f64::NAN));
        let eta_dot = model::euler_e(&trig) * omega;
        let mut dx = SVector::<f64, 14>::zeros();
        put3(&mut dx, 0, &v3(x, 3));
        put3(&mut dx, 3, &acc);
        put3(&mut dx, 6, &eta_dot);
        put3(&mut dx, 9, &omega_dot);
        dx[12] = l_dot.x;
        dx[13] = l_dot.y;
        dx
    }
}

impl Plant for RigidPlant {
    fn state(&self) -> TrueState {
        let eta = v3(&self.x, 6);
        let omega = v3(&self.x, 9);
        TrueState {
            pos: v3(&self.x, 0),
            vel: v3(&self.x, 3),
            eta,
            eta_dot: model::euler_e(&model::Trig::new(&eta)) * omega,
            servo: Vector2::new(self.x[12], self.x[13]),
        }
    }

    fn step(
        &mut self,
        input: &Actuation,
        t: f64,
        h: f64,
        disturbance: &dyn Fn(f64) -> Disturbance,
    ) {
        if self.servo_tau <= 0.0 {
            self.x[12] = input.l_x;
            self.x[13] = input.l_y;
        }
        let input = &self.model.rotor_output(input);
        self.x = rk4(&self.x, t, h, |ts, x| {
            self.derivative(x, input, &disturbance(ts))
        });
    }

    fn measures_servo(&self) -> bool {
        true
    }

    fn set_state(&mut self, s: &TrueState) {
        put3(&mut self.x, 0, &s.pos);
        put3(&mut self.x, 3, &s.vel);
        put3(&mut self.x, 6, &s.eta);
        put3(
            &mut self.x,
            9,
            &(model::euler_w(&model::Trig::new(&s.eta)) * s.eta_dot),
        );
        self.x[12] = s.servo.x;
        self.x[13] = s.servo.y;
    }
}
