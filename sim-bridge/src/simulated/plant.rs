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

/// The rotors' drag-torque constant `kq` [m]: `M_psi = kq (T_upper - T_lower)` (the
/// mixer's default `SMH_MIX_KQ`, `docs/model.md` section 2).
const ROTOR_KQ_M: f64 = 0.05;

/// The command as the plant applies it: thrust in `[0, T_max]`, `l` within `+-L`, `M_psi`
/// within what the rotors can make, `kq T_max` (one rotor at all the thrust, the other off).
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
            // A runaway yaw loop asked for 1e4 N m once (a crash without a position fix): the
            // plant spun to NaN.
            m_psi: (cmd.m_psi as f64).clamp(-ROTOR_KQ_M * thrust_max, ROTOR_KQ_M * thrust_max),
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

/// What the paper plant holds over a step (the input, so `J` too: `J' = 0` under the
/// zero-order hold, spec 3.3), computed once per held input instead of at every RK4 stage.
#[derive(Clone, Copy, Debug)]
struct PaperHeld {
    thrust: f64,
    /// `tau_B = (beta T1 l_x, -beta T1 l_y, M_psi)` (spec 3.4).
    tau_b: [f64; 3],
    /// `J` (spec 3.2, scaled by the plant model): `Ixx, Ixy, Iyy, Izz`, and `det` of its
    /// `x-y` block.
    ixx: f64,
    ixy: f64,
    iyy: f64,
    izz: f64,
    det: f64,
    /// `J` is singular: `eta''` is NaN (as `model::solve_inertia` gives `None`).
    singular: bool,
    mass: f64,
    gravity: f64,
}

impl PaperHeld {
    fn new(params: &Params<f64>, model: &PlantModel, input: &Actuation) -> Self {
        let input = model.rotor_output(input);
        let j = model.scale_inertia(&params.inertia(input.l_x, input.l_y));
        let tau = model::swash_torque_body(params, input.thrust, input.l_x, input.l_y, input.m_psi);
        let det = j.m11 * j.m22 - j.m12 * j.m21;
        PaperHeld {
            thrust: input.thrust,
            tau_b: [tau.x, tau.y, tau.z],
            ixx: j.m11,
            ixy: j.m12,
            iyy: j.m22,
            izz: j.m33,
            det,
            singular: det <= 0.0 || j.m33 <= 0.0,
            mass: params.mass_total,
            gravity: params.gravity,
        }
    }

    /// `(p'', eta'')` of the paper plant at the angles' trig `a`, Euler rates `ed` and
    /// disturbance `d`: `model::translational_accel` (spec 3.1) and
    /// `model::paper_euler_accel_with_inertia` (spec 3.5) written out entry by entry. Only the
    /// products with the zeros and ones of `E`, `E'`, `W` and `J` are left out, and every
    /// other operation is done in the order nalgebra does it there (matrix-vector products
    /// column by column, `tr_mul` as dot products from the first row), so the values are
    /// bit-identical: the f32 controller turns a one-ulp difference into 1e-7 by the end of a
    /// flight (see README, Speed).
    #[inline(always)]
    fn accel(&self, a: &model::Trig<f64>, ed: &[f64; 3], d: &Disturbance) -> ([f64; 3], [f64; 3]) {
        let (sf, cf, st, ct, sp, cp) = (a.s_phi, a.c_phi, a.s_theta, a.c_theta, a.s_psi, a.c_psi);
        let [pd, td, yd] = *ed;
        // R (spec 2), its third column is R e3.
        let (cp_st, sp_st) = (cp * st, sp * st);
        let r = [
            [cp * ct, cp_st * sf - sp * cf, cp_st * cf + sp * sf],
            [sp * ct, sp_st * sf + cp * cf, sp_st * cf - cp * sf],
            [-st, ct * sf, ct * cf],
        ];
        // 3.1: p'' = (T1 R e3 + d_t) / m_t - g e3.
        let f = &d.force;
        let acc = [
            (r[0][2] * self.thrust + f.x) / self.mass,
            (r[1][2] * self.thrust + f.y) / self.mass,
            (r[2][2] * self.thrust + f.z) / self.mass - self.gravity,
        ];
        if ct == 0.0 || self.singular {
            return (acc, [f64::NAN; 3]);
        }
        // 3.5: eta'' = W J^-1 W^T (R tau_B - E'^T J omega) - W E' eta' + d_r, omega = E eta'.
        // E (spec 2) and E' = dE/dphi phi' + dE/dtheta theta' (spec 3.3); their first
        // columns are (1, 0, 0) and 0.
        let tt = st / ct;
        let (sf_ct, cf_ct) = (sf / ct, cf / ct);
        let c2 = ct * ct;
        let (e01, e02) = (sf * tt, cf * tt);
        let (e21, e22) = (sf_ct, cf_ct);
        let ed01 = (cf * tt) * pd + (sf / c2) * td;
        let ed02 = (-sf * tt) * pd + (cf / c2) * td;
        let ed11 = -sf * pd;
        let ed12 = -cf * pd;
        let ed21 = cf_ct * pd + (sf * st / c2) * td;
        let ed22 = (-sf_ct) * pd + (cf * st / c2) * td;
        // W = E^-1 (spec 2).
        let (w02, w12, w22) = (-st, sf * ct, cf * ct);
        let om = [
            pd + e01 * td + e02 * yd,
            cf * td + (-sf) * yd,
            e21 * td + e22 * yd,
        ];
        let jw = [
            self.ixx * om[0] + self.ixy * om[1],
            self.ixy * om[0] + self.iyy * om[1],
            self.izz * om[2],
        ];
        // R tau_B - E'^T J omega.
        let [tx, ty, tz] = self.tau_b;
        let torque = |row: &[f64; 3]| row[0] * tx + row[1] * ty + row[2] * tz;
        let r0 = torque(&r[0]);
        let r1 = torque(&r[1]) - (ed01 * jw[0] + ed11 * jw[1] + ed21 * jw[2]);
        let r2 = torque(&r[2]) - (ed02 * jw[0] + ed12 * jw[1] + ed22 * jw[2]);
        // v = W^T (...), then J^-1 v as model::solve_inertia.
        let v0 = r0;
        let v1 = cf * r1 + (-sf) * r2;
        let v2 = w02 * r0 + w12 * r1 + w22 * r2;
        let x0 = (self.iyy * v0 - self.ixy * v1) / self.det;
        let x1 = (self.ixx * v1 - self.ixy * v0) / self.det;
        let x2 = v2 / self.izz;
        // y = J^-1 v - E' eta', eta'' = W y + d_r.
        let y0 = x0 - (ed01 * td + ed02 * yd);
        let y1 = x1 - (ed11 * td + ed12 * yd);
        let y2 = x2 - (ed21 * td + ed22 * yd);
        let dr = &d.euler_accel;
        let edd = [
            (y0 + w02 * y2) + dr.x,
            (cf * y1 + w12 * y2) + dr.y,
            ((-sf) * y1 + w22 * y2) + dr.z,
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

    /// One classic RK4 step, the stages and sums of [`rk4`] in the same order, with the
    /// disturbances `d` at `t`, `t + h/2` and `t + h`. `p` does not enter the derivative, so
    /// the stage positions are not formed.
    #[inline(always)]
    fn rk4_step(&mut self, held: &PaperHeld, h: f64, d: &[Disturbance; 3]) {
        let x = &mut self.x;
        let v = [x[3], x[4], x[5]];
        let eta = [x[6], x[7], x[8]];
        let ed = [x[9], x[10], x[11]];
        let hh = 0.5 * h;
        let lin = |base: &[f64; 3], k: &[f64; 3], c: f64| {
            [base[0] + k[0] * c, base[1] + k[1] * c, base[2] + k[2] * c]
        };
        let trig = |e: [f64; 3]| model::Trig::new(&Vector3::from(e));

        let (a1, dd1) = held.accel(&trig(eta), &ed, &d[0]);
        let (v2, ed2) = (lin(&v, &a1, hh), lin(&ed, &dd1, hh));
        let (a2, dd2) = held.accel(&trig(lin(&eta, &ed, hh)), &ed2, &d[1]);
        let (v3, ed3) = (lin(&v, &a2, hh), lin(&ed, &dd2, hh));
        let (a3, dd3) = held.accel(&trig(lin(&eta, &ed2, hh)), &ed3, &d[1]);
        let (v4, ed4) = (lin(&v, &a3, h), lin(&ed, &dd3, h));
        let (a4, dd4) = held.accel(&trig(lin(&eta, &ed3, h)), &ed4, &d[2]);

        let h6 = h / 6.0;
        let comb = |k1: f64, k2: f64, k3: f64, k4: f64| (k1 + k2 * 2.0 + k3 * 2.0 + k4) * h6;
        for i in 0..3 {
            x[i] += comb(v[i], v2[i], v3[i], v4[i]);
            x[3 + i] += comb(a1[i], a2[i], a3[i], a4[i]);
            x[6 + i] += comb(ed[i], ed2[i], ed3[i], ed4[i]);
            x[9 + i] += comb(dd1[i], dd2[i], dd3[i], dd4[i]);
        }
    }

    /// `n` RK4 steps of `h` with `input` and the disturbance `d` held: one controller tick of
    /// [`crate::simulated::closed_loop::ClosedLoop`]. The same as `n` calls of [`Plant::step`] with a
    /// constant disturbance (bit for bit), with the held input's constants computed once.
    pub fn step_held(&mut self, input: &Actuation, h: f64, n: u32, d: &Disturbance) {
        self.servo = Vector2::new(input.l_x, input.l_y);
        let held = PaperHeld::new(&self.params, &self.model, input);
        let d = [*d; 3];
        for _ in 0..n {
            self.rk4_step(&held, h, &d);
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
        self.rk4_step(&held, h, &d);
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

    /// One classic RK4 step, the stages and sums of [`rk4`] in the same order (see
    /// [`RigidHeld::deriv`]), disturbances `d` at `t`, `t + h/2`, `t + h`.
    #[inline(always)]
    fn rk4_step(&mut self, held: &RigidHeld, h: f64, d: &[Disturbance; 3]) {
        let x: [f64; 14] = self.x.into();
        let hh = 0.5 * h;
        let stage =
            |k: &[f64; 14], c: f64| -> [f64; 14] { std::array::from_fn(|i| x[i] + k[i] * c) };
        let k1 = held.deriv(&x, &d[0]);
        let k2 = held.deriv(&stage(&k1, hh), &d[1]);
        let k3 = held.deriv(&stage(&k2, hh), &d[1]);
        let k4 = held.deriv(&stage(&k3, h), &d[2]);
        let h6 = h / 6.0;
        for i in 0..14 {
            self.x[i] = x[i] + (k1[i] + k2[i] * 2.0 + k3[i] * 2.0 + k4[i]) * h6;
        }
    }

    /// `n` RK4 steps of `h` with `input` and the disturbance `d` held (one controller tick):
    /// the same as `n` calls of [`Plant::step`] with a constant disturbance, bit for bit.
    pub fn step_held(&mut self, input: &Actuation, h: f64, n: u32, d: &Disturbance) {
        self.apply_ideal_servos(input);
        let held = RigidHeld::new(self, input);
        let d = [*d; 3];
        for _ in 0..n {
            self.rk4_step(&held, h, &d);
        }
    }

    /// With ideal servos (`servo_tau <= 0`) the masses are where the input puts them.
    fn apply_ideal_servos(&mut self, input: &Actuation) {
        if self.servo_tau <= 0.0 {
            self.x[12] = input.l_x;
            self.x[13] = input.l_y;
        }
    }
}

/// What the rigid plant holds over a step: the rotor output, the servo targets and the
/// constants of the inertia (spec 8), computed once per held input.
#[derive(Clone, Copy, Debug)]
struct RigidHeld {
    thrust: f64,
    /// `beta T1` and `-beta T1`: the torque arms' factors.
    beta_t: f64,
    neg_beta_t: f64,
    m_psi: f64,
    l_in: [f64; 2],
    servo_tau: f64,
    /// `J = J0 + ...`: `m L^2/2`, `m (1/2 - beta)`, `2 m (1/2 - beta)`, `m beta`.
    i0: f64,
    k: f64,
    two_k: f64,
    m_beta: f64,
    /// [`PlantModel::scale_inertia`]'s factors `sx, sqrt(sx sy), sy, sz`.
    scale: [f64; 4],
    mass: f64,
    gravity: f64,
}

impl RigidHeld {
    fn new(plant: &RigidPlant, input: &Actuation) -> Self {
        let p = &plant.params;
        let input = plant.model.rotor_output(input);
        let [sx, sy, sz] = plant.model.inertia_scale;
        let k = p.mass_swash * (0.5 - p.beta());
        RigidHeld {
            thrust: input.thrust,
            beta_t: p.beta() * input.thrust,
            neg_beta_t: -p.beta() * input.thrust,
            m_psi: input.m_psi,
            l_in: [input.l_x, input.l_y],
            servo_tau: plant.servo_tau,
            i0: p.i0(),
            k,
            two_k: 2.0 * k,
            m_beta: p.mass_swash * p.beta(),
            scale: [sx, (sx * sy).sqrt(), sy, sz],
            mass: p.mass_total,
            gravity: p.gravity,
        }
    }

    /// The derivative of `(p, v, eta, omega_B, l)` (spec 8): Newton-Euler
    /// `J omega' = tau_T + M_psi e3 - omega x J omega - J' omega + J W d_r` with the exact
    /// point-mass `J(l)` about the CM, `eta' = E omega`, first-order servos. Written out entry
    /// by entry in nalgebra's operation order (matrix-vector products column by column, the
    /// structural zeros and ones of `J`, `J'`, `E`, `W` left out), so bit-identical to the
    /// matrix form; see [`PaperHeld::accel`] for why that matters.
    #[inline(always)]
    fn deriv(&self, x: &[f64; 14], d: &Disturbance) -> [f64; 14] {
        let (wx, wy, wz) = (x[9], x[10], x[11]);
        let (lx, ly) = (x[12], x[13]);
        let (ldx, ldy) = if self.servo_tau > 0.0 {
            (
                (self.l_in[0] - lx) / self.servo_tau,
                (self.l_in[1] - ly) / self.servo_tau,
            )
        } else {
            (0.0, 0.0)
        };
        // J(l) and J'(l, l') about the CM, scaled by the plant model.
        let [sx, sxy, sy, sz] = self.scale;
        let ixx = self.i0 + self.k * lx * lx;
        let iyy = self.i0 + self.k * ly * ly;
        let ixy = self.m_beta * lx * ly;
        let (jxx, jxy, jyy, jzz) = (ixx * sx, ixy * sxy, iyy * sy, (ixx + iyy) * sz);
        let dxx = self.two_k * lx * ldx;
        let dyy = self.two_k * ly * ldy;
        let dxy = self.m_beta * (ldx * ly + lx * ldy);
        let (dxx_s, dxy_s, dyy_s, dzz_s) = (dxx * sx, dxy * sxy, dyy * sy, (dxx + dyy) * sz);

        let a = model::Trig::new(&Vector3::new(x[6], x[7], x[8]));
        let (sf, cf, st, ct, sp, cp) = (a.s_phi, a.c_phi, a.s_theta, a.c_theta, a.s_psi, a.c_psi);
        // 3.1: p'' = (T1 R e3 + d_t) / m_t - g e3.
        let re3 = [cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf];
        let f = &d.force;
        // Right-hand side of Newton-Euler.
        let jw = [jxx * wx + jxy * wy, jxy * wx + jyy * wy, jzz * wz];
        let cross = [
            wy * jw[2] - wz * jw[1],
            wz * jw[0] - wx * jw[2],
            wx * jw[1] - wy * jw[0],
        ];
        let jdw = [dxx_s * wx + dxy_s * wy, dxy_s * wx + dyy_s * wy, dzz_s * wz];
        // W d_r, W = E^-1 (spec 2).
        let dr = &d.euler_accel;
        let wd = [
            dr.x + dr.z * -st,
            cf * dr.y + (sf * ct) * dr.z,
            (-sf) * dr.y + (cf * ct) * dr.z,
        ];
        let jwd = [
            jxx * wd[0] + jxy * wd[1],
            jxy * wd[0] + jyy * wd[1],
            jzz * wd[2],
        ];
        let rhs = [
            self.beta_t * lx - cross[0] - jdw[0] + jwd[0],
            self.neg_beta_t * ly - cross[1] - jdw[1] + jwd[1],
            self.m_psi - cross[2] - jdw[2] + jwd[2],
        ];
        // omega' = J^-1 rhs as model::solve_inertia.
        let det = jxx * jyy - jxy * jxy;
        let omega_dot = if det <= 0.0 || jzz <= 0.0 {
            [f64::NAN; 3]
        } else {
            [
                (jyy * rhs[0] - jxy * rhs[1]) / det,
                (jxx * rhs[1] - jxy * rhs[0]) / det,
                rhs[2] / jzz,
            ]
        };
        // eta' = E omega.
        let tt = st / ct;
        [
            x[3],
            x[4],
            x[5],
            (re3[0] * self.thrust + f.x) / self.mass,
            (re3[1] * self.thrust + f.y) / self.mass,
            (re3[2] * self.thrust + f.z) / self.mass - self.gravity,
            wx + (sf * tt) * wy + (cf * tt) * wz,
            cf * wy + (-sf) * wz,
            (sf / ct) * wy + (cf / ct) * wz,
            omega_dot[0],
            omega_dot[1],
            omega_dot[2],
            ldx,
            ldy,
        ]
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
        self.apply_ideal_servos(input);
        let held = RigidHeld::new(self, input);
        // The stage times of rk4.
        let d = [disturbance(t), disturbance(t + 0.5 * h), disturbance(t + h)];
        self.rk4_step(&held, h, &d);
    }

    fn step_held(&mut self, input: &Actuation, h: f64, n: u32, d: &Disturbance) {
        RigidPlant::step_held(self, input, h, n, d)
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

// --------------------------------------------------------------------------- kinds

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlantKind {
    /// The paper's model (spec 3).
    Paper,
    /// Rigid-body Newton-Euler with 20 ms servo lag (spec 8).
    Rigid,
}

/// A step disturbance: `value` times `channels` (x, y, z force; phi, theta, psi Euler
/// acceleration) from `start_s` seconds on. The paper's has `value` in all six channels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DisturbanceStep {
    pub value: f64,
    pub start_s: f64,
    pub channels: [f64; 6],
}

impl DisturbanceStep {
    /// Every channel (the paper's form).
    pub const ALL: [f64; 6] = [1.0; 6];

    /// `value` in all six channels from `start_s` on.
    pub fn uniform(value: f64, start_s: f64) -> Self {
        DisturbanceStep {
            value,
            start_s,
            channels: Self::ALL,
        }
    }

    /// The disturbance it applies once started.
    pub fn applied(&self) -> Disturbance {
        let c = self.channels;
        let v = self.value;
        Disturbance {
            force: Vector3::new(v * c[0], v * c[1], v * c[2]),
            euler_accel: Vector3::new(v * c[3], v * c[4], v * c[5]),
        }
    }
}

/// The nominal plant of a kind.
pub fn make_plant(kind: PlantKind, initial: &TrueState) -> Box<dyn Plant> {
    make_plant_with(kind, &PlantModel::nominal(), initial)
}

/// A plant of a kind with the physics of `model`.
pub fn make_plant_with(kind: PlantKind, model: &PlantModel, initial: &TrueState) -> Box<dyn Plant> {
    match kind {
        PlantKind::Paper => Box::new(PaperPlant::with_model(model, initial)),
        PlantKind::Rigid => Box::new(RigidPlant::with_model(model, initial)),
    }
}
