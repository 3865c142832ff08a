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

    fn derivative(
        &self,
        x: &SVector<f64, 12>,
        input: &Actuation,
        d: &Disturbance,
    ) -> SVector<f64, 12> {
        let trig = model::Trig::new(&v3(x, 6));
        let eta_dot = v3(x, 9);
        let acc = model::translational_accel(&self.params, &trig, input.thrust, &d.force);
        let j = self
            .model
            .scale_inertia(&self.params.inertia(input.l_x, input.l_y));
        let eta_ddot = model::paper_euler_accel_with_inertia(
            &self.params,
            &j,
            &trig,
            &eta_dot,
            input.thrust,
            input.l_x,
            input.l_y,
            input.m_psi,
            &d.euler_accel,
        )
        .unwrap_or(Vector3::repeat(f64::NAN));
        let mut dx = SVector::<f64, 12>::zeros();
        put3(&mut dx, 0, &v3(x, 3));
        put3(&mut dx, 3, &acc);
        put3(&mut dx, 6, &eta_dot);
        put3(&mut dx, 9, &eta_ddot);
        dx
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
        let input = &self.model.rotor_output(input);
        self.x = rk4(&self.x, t, h, |ts, x| {
            self.derivative(x, input, &disturbance(ts))
        });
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
