//! The per-tick controller (spec section 5): position PD+ -> inverse kinematics -> causal
//! attitude-reference filter -> attitude PD+ -> decoupling, with the robust PI outer loop,
//! saturation at +-L and conditional anti-windup.
//!
//! Plain data in ([`VehicleState`], [`ReferenceSample`]), plain data out ([`TickOutput`]).
//! The controller keeps no clock: it runs at a fixed period `ts` and is called once per tick.

use crate::model::{self, Params};
use crate::trajectory::ReferenceSample;
use core::f32::consts::PI;
// Float math comes from nalgebra's traits in no_std; which trait supplies a method depends on
// nalgebra's features, so one of the two can look unused on some builds.
#[allow(unused_imports)]
use crate::trig;
use nalgebra::{ComplexField, Matrix2, Matrix3, RealField, Vector2, Vector3};

/// Gains of the six channels `(x, y, z, phi, theta, psi)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains {
    /// Stiffness `Kp` [1/s^2].
    pub kp: [f32; 6],
    /// Damping `Kd` [1/s].
    pub kd: [f32; 6],
    /// Robust-loop integral weights `KI` (diagonal), dimensionless.
    pub ki: [f32; 6],
}

impl Gains {
    /// The paper's scenario A gains.
    pub const SCENARIO_A: Gains = Gains {
        kp: [1.0, 1.0, 6.0, 12.0, 12.0, 3.0],
        kd: [2.5, 2.7, 3.5, 6.0, 6.0, 1.5],
        ki: [1.0; 6],
    };
    /// The paper's scenario B gains.
    pub const SCENARIO_B: Gains = Gains {
        kp: [0.8, 0.6, 5.0, 16.0, 16.0, 1.9],
        kd: [3.8, 3.8, 1.5, 10.0, 10.0, 2.0],
        ki: [1.0; 6],
    };

    /// True when every gain is finite and positive (the loop is then stable, spec 5.7).
    pub fn is_valid(&self) -> bool {
        let ok = |a: &[f32; 6]| a.iter().all(|g| g.is_finite() && *g > 0.0);
        ok(&self.kp) && ok(&self.kd) && ok(&self.ki)
    }
}

/// Actuator and reference limits (spec 1, 5.3, 5.8).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Stroke limit: `|l_x|, |l_y| <= l_max` [m].
    pub l_max: f32,
    /// Thrust floor of the controller [N].
    pub thrust_min: f32,
    /// Thrust ceiling [N].
    pub thrust_max: f32,
    /// Largest commanded tilt `phi*`, `theta*` [rad].
    pub tilt_max: f32,
    /// Yaw torque limit [N m]; infinite means none.
    pub m_psi_max: f32,
    /// Clamp of each robust-loop integrator state.
    pub zeta_max: [f32; 6],
}

impl Limits {
    /// The spec's defaults for the paper vehicle: `T_min = 0.1 m_t g`, `T_max = 2 m_t g`,
    /// tilt 30 deg, no yaw-torque limit, `zeta_max = max(10 |zeta_inf|, 1)` for scenario B's
    /// design disturbance (which gives 1.462, 1.462, 3.704, 1, 1, 4).
    pub fn paper(params: &Params<f32>) -> Self {
        let w = params.hover_thrust();
        Limits {
            l_max: params.stroke,
            thrust_min: 0.1 * w,
            thrust_max: 2.0 * w,
            tilt_max: PI / 6.0,
            m_psi_max: f32::INFINITY,
            zeta_max: [1.462, 1.462, 3.704, 1.0, 1.0, 4.0],
        }
    }
}

/// How `upsilon_bar` becomes `(l_x, l_y, M_psi)` (spec 5.6).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decoupling {
    /// The paper's (5)-(6): exact on the paper plant.
    Paper,
    /// Computed torque on the rigid body: for the Newton-Euler plant and hardware.
    Body,
}

/// Where `psi*` comes from (spec 5.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum YawMode {
    /// `psi*` and its derivatives from the reference sample.
    Given,
    /// Along the reference velocity; the sample's yaw before any motion.
    Heading,
    /// The paper's (15): along the position error, held when the error is small.
    Error,
}

/// Which yaw the inverse kinematics aims the thrust with (spec 5.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IkYaw {
    /// `psi*` (the paper).
    Reference,
    /// The measured yaw: the force is aimed correctly even while yaw lags.
    Measured,
}

/// Everything that configures the controller. Every gain and limit is a plain field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerConfig {
    pub params: Params<f32>,
    pub gains: Gains,
    pub limits: Limits,
    /// Robust PI outer loop on (`true`) or plain IDA-PBC.
    pub robust: bool,
    pub decoupling: Decoupling,
    pub yaw_mode: YawMode,
    pub ik_yaw: IkYaw,
    /// Bandwidth of the attitude-reference filter [rad/s] (spec 5.5).
    pub filter_bandwidth: f32,
    /// Controller period [s].
    pub ts: f32,
}

impl ControllerConfig {
    /// The paper's controller with the given gains: robust loop on, Paper decoupling, 100 Hz.
    pub fn paper(gains: Gains, yaw_mode: YawMode) -> Self {
        let params = Params::paper();
        ControllerConfig {
            params,
            gains,
            limits: Limits::paper(&params),
            robust: true,
            decoupling: Decoupling::Paper,
            yaw_mode,
            ik_yaw: IkYaw::Reference,
            filter_bandwidth: 20.0,
            ts: 0.01,
        }
    }
}

/// What the controller knows of the vehicle (paper frame: z up, ZYX Euler angles).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleState {
    /// Position `p` [m].
    pub pos: Vector3<f32>,
    /// Velocity `p'` [m/s].
    pub vel: Vector3<f32>,
    /// `(phi, theta, psi)` [rad].
    pub eta: Vector3<f32>,
    /// Euler-angle rates `eta'` [rad/s] (from body rates: `E omega`).
    pub eta_dot: Vector3<f32>,
    /// Measured servo positions `(l_x, l_y)` [m], if the hardware reports them; otherwise
    /// the controller uses the values it applied on its previous tick.
    pub servo: Option<Vector2<f32>>,
}

impl VehicleState {
    /// At rest at `pos` with yaw `psi`.
    pub fn at_rest(pos: Vector3<f32>, psi: f32) -> Self {
        VehicleState {
            pos,
            vel: Vector3::zeros(),
            eta: Vector3::new(0.0, 0.0, psi),
            eta_dot: Vector3::zeros(),
            servo: None,
        }
    }

    fn is_finite(&self) -> bool {
        let v = |x: &Vector3<f32>| x.iter().all(|c| c.is_finite());
        v(&self.pos)
            && v(&self.vel)
            && v(&self.eta)
            && v(&self.eta_dot)
            && self.servo.is_none_or(|s| s.iter().all(|c| c.is_finite()))
    }
}

/// The physical command (spec 2), in named fields rather than the paper's order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// Rotor thrust `T1` [N].
    pub thrust: f32,
    /// Swash-pair position `l_x` [m] (torques about `+x_B`).
    pub l_x: f32,
    /// Swash-pair position `l_y` [m] (torques about `-y_B`).
    pub l_y: f32,
    /// Yaw torque `M_psi` [N m].
    pub m_psi: f32,
}

impl Command {
    /// Hover thrust, masses centred, no yaw torque.
    pub fn safe(params: &Params<f32>) -> Self {
        Command {
            thrust: params.hover_thrust(),
            l_x: 0.0,
            l_y: 0.0,
            m_psi: 0.0,
        }
    }

    pub fn is_finite(&self) -> bool {
        self.thrust.is_finite()
            && self.l_x.is_finite()
            && self.l_y.is_finite()
            && self.m_psi.is_finite()
    }
}

/// Which limits were active on a tick (bit values match the dialect's `SMH_LIMIT_FLAGS`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SatFlags(pub u8);

impl SatFlags {
    pub const THRUST: u8 = 1;
    pub const TILT: u8 = 2;
    pub const L_X: u8 = 4;
    pub const L_Y: u8 = 8;
    pub const YAW_TORQUE: u8 = 16;
    /// At least one integrator channel was frozen.
    pub const ANTI_WINDUP: u8 = 32;
    /// Non-finite input or result: the safe command was output.
    pub const INPUT_FAULT: u8 = 64;

    pub fn has(self, bit: u8) -> bool {
        self.0 & bit != 0
    }
    fn set(&mut self, bit: u8, on: bool) {
        if on {
            self.0 |= bit;
        }
    }
    /// Any actuator or reference limit (not anti-windup or fault).
    pub fn any_limit(self) -> bool {
        self.has(Self::THRUST | Self::TILT | Self::L_X | Self::L_Y | Self::YAW_TORQUE)
    }
}

/// An attitude demand for the attitude loop alone (offboard attitude, PX4's
/// SET_ATTITUDE_TARGET): Euler angles [rad] in the paper frame, the yaw rate fed forward
/// [rad/s] and the collective thrust `T1` [N]. The position loop is not run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeDemand {
    pub phi: f32,
    pub theta: f32,
    pub psi: f32,
    pub psi_rate: f32,
    pub thrust: f32,
}

impl AttitudeDemand {
    pub fn is_finite(&self) -> bool {
        [self.phi, self.theta, self.psi, self.psi_rate, self.thrust]
            .iter()
            .all(|v| v.is_finite())
    }
}

/// Result of one tick: the command plus the internal signals telemetry publishes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickOutput {
    pub command: Command,
    pub flags: SatFlags,
    /// Robust-loop state `zeta` (after this tick's update).
    pub zeta: [f32; 6],
    /// Tracking errors `q - q*` of `(x, y, z, phi, theta, psi)` (attitude against `eta_r`,
    /// yaw wrapped into `(-pi, pi]`).
    pub error: [f32; 6],
    /// Attitude reference `(phi*, theta*, psi*)` [rad] from the inverse kinematics and yaw.
    pub attitude_ref: Vector3<f32>,
}

impl TickOutput {
    pub fn input_fault(&self) -> bool {
        self.flags.has(SatFlags::INPUT_FAULT)
    }
}

/// Critically damped, strictly causal second-order reference filter (spec 5.5).
#[derive(Clone, Copy, Debug, PartialEq)]
struct RefFilter {
    r: f32,
    r_dot: f32,
    u_prev: f32,
}

impl RefFilter {
    fn new(u0: f32) -> Self {
        RefFilter {
            r: u0,
            r_dot: 0.0,
            u_prev: u0,
        }
    }

    /// Advances one period with the previous tick's input held, then latches `u`.
    /// Returns `(r, r', r'')` at this tick.
    fn step(&mut self, phi: &Matrix2<f32>, wf: f32, u: f32) -> (f32, f32, f32) {
        let x = *phi * Vector2::new(self.r - self.u_prev, self.r_dot);
        self.r = x.x + self.u_prev;
        self.r_dot = x.y;
        let r_ddot = wf * wf * (self.u_prev - self.r) - 2.0 * wf * self.r_dot;
        self.u_prev = u;
        (self.r, self.r_dot, r_ddot)
    }
}

/// Wraps an angle into `(-pi, pi]`.
pub fn wrap_pi(a: f32) -> f32 {
    let mut w = a % (2.0 * PI);
    if w > PI {
        w -= 2.0 * PI;
    } else if w <= -PI {
        w += 2.0 * PI;
    }
    w
}

/// `x.clamp(lo, hi)` without its panic path: `f32::clamp` asserts `lo <= hi` with a message
/// that formats both bounds, which links core::fmt's float formatting (about 11 KB of flash)
/// into the board images (tools/check-firmware-symbols.sh). The same value as `f32::clamp`
/// whenever that does not panic (a NaN `x` stays NaN); with `lo > hi` or a NaN bound it
/// returns a value instead of panicking.
#[inline]
pub fn clampf(x: f32, lo: f32, hi: f32) -> f32 {
    let mut x = x;
    if x < lo {
        x = lo;
    }
    if x > hi {
        x = hi;
    }
    x
}

/// The controller: configuration plus its state (`zeta`, two filters, `psi*_prev`,
/// the applied `l`).
#[derive(Clone, Debug)]
pub struct Controller {
    config: ControllerConfig,
    /// Filter transition matrix, rebuilt when the bandwidth or period changes.
    filter_phi: Matrix2<f32>,
    zeta: [f32; 6],
    filters: Option<[RefFilter; 2]>,
    psi_ref_prev: Option<f32>,
    l_applied: Vector2<f32>,
    /// Tracking errors and their rates of the last tick, for a bumpless configuration change.
    last_error: Option<([f32; 6], [f32; 6])>,
}

/// Intermediate results of the position loop and inverse kinematics.
struct ThrustAim {
    thrust: f32,
    phi_ref: f32,
    theta_ref: f32,
}

impl Controller {
    pub fn new(config: ControllerConfig) -> Self {
        Controller {
            filter_phi: filter_matrix(config.filter_bandwidth, config.ts),
            config,
            zeta: [0.0; 6],
            filters: None,
            psi_ref_prev: None,
            l_applied: Vector2::zeros(),
            last_error: None,
        }
    }

    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Replaces the configuration; takes effect at the next tick, bumplessly: the filter states
    /// are kept and, with the robust loop on in the new configuration, the integrator `zeta` is
    /// re-solved per channel so that the feedback part of the virtual input (PD plus robust
    /// term, at the last tick's errors) is what the old configuration produced. Switching the
    /// robust loop *off* cannot be made bumpless (its contribution simply ends).
    pub fn set_config(&mut self, config: ControllerConfig) {
        if let Some((e, e_dot)) = self.last_error {
            if config.robust {
                let old = self.config;
                for i in 0..6 {
                    let before = feedback(&old, i, e[i], e_dot[i], self.zeta[i]);
                    let ig = inv_g(&config, i);
                    let g = &config.gains;
                    let pd = -ig * (g.kp[i] * e[i] + g.kd[i] * e_dot[i]);
                    let coef = g.kd[i] * g.ki[i] * ig * ig;
                    let zeta = (pd - g.ki[i] * ig * ig * ig * g.kp[i] * e[i] - before) / coef;
                    let m = config.limits.zeta_max[i];
                    if zeta.is_finite() {
                        self.zeta[i] = clampf(zeta, -m, m);
                    }
                }
            }
        }
        self.filter_phi = filter_matrix(config.filter_bandwidth, config.ts);
        self.config = config;
    }

    /// Forgets all dynamic state (integrator, filters, yaw memory, applied `l`).
    pub fn reset(&mut self) {
        self.zeta = [0.0; 6];
        self.filters = None;
        self.psi_ref_prev = None;
        self.l_applied = Vector2::zeros();
        self.last_error = None;
    }

    /// Robust-loop integrator state.
    pub fn zeta(&self) -> [f32; 6] {
        self.zeta
    }

    /// Sets the integrator state (used for a bumpless hand-over, clamped to `zeta_max`).
    pub fn set_zeta(&mut self, zeta: [f32; 6]) {
        for (i, z) in zeta.iter().enumerate() {
            let m = self.config.limits.zeta_max[i];
            self.zeta[i] = if z.is_finite() {
                clampf(*z, -m, m)
            } else {
                0.0
            };
        }
    }

    fn safe_output(&self) -> TickOutput {
        TickOutput {
            command: Command::safe(&self.config.params),
            flags: SatFlags(SatFlags::INPUT_FAULT),
            zeta: self.zeta,
            error: [0.0; 6],
            attitude_ref: Vector3::new(0.0, 0.0, self.psi_ref_prev.unwrap_or(0.0)),
        }
    }

    /// One controller tick (spec 5.9). Never panics; non-finite input or a non-finite result
    /// gives the safe command with `INPUT_FAULT` set and leaves the controller state untouched.
    pub fn tick(&mut self, state: &VehicleState, reference: &ReferenceSample) -> TickOutput {
        let inputs_finite = state.is_finite() && reference.is_finite();
        self.guarded(inputs_finite, |c| c.tick_inner(state, reference))
    }

    /// Runs `step` on a copy of the controller when the inputs and the configuration are
    /// finite, and keeps the copy only when every output is finite: a fault half-way leaves
    /// the state as it was and gives the safe command with `INPUT_FAULT`.
    fn guarded(
        &mut self,
        inputs_finite: bool,
        step: impl FnOnce(&mut Controller) -> TickOutput,
    ) -> TickOutput {
        if !inputs_finite || !self.config_is_finite() {
            return self.safe_output();
        }
        let mut next = self.clone();
        let out = step(&mut next);
        let finite = out.command.is_finite()
            && out
                .zeta
                .iter()
                .chain(out.error.iter())
                .all(|v| v.is_finite())
            && out.attitude_ref.iter().all(|v| v.is_finite());
        if finite {
            *self = next;
            out
        } else {
            self.safe_output()
        }
    }

    /// One tick of the attitude loop alone on `demand` (steps 4-6 of spec 5.9 with the aim
    /// given instead of computed): roll and pitch clamped to `tilt_max`, the thrust to its
    /// limits (flags TILT / THRUST), the robust state `zeta` used as it stands but not
    /// integrated (no position error exists to integrate). Never panics; a non-finite input
    /// or result gives the safe command with `INPUT_FAULT`, the state untouched.
    pub fn tick_attitude(&mut self, state: &VehicleState, demand: &AttitudeDemand) -> TickOutput {
        let inputs_finite = state.is_finite() && demand.is_finite();
        self.guarded(inputs_finite, |c| c.tick_attitude_inner(state, demand))
    }

    fn tick_attitude_inner(&mut self, state: &VehicleState, d: &AttitudeDemand) -> TickOutput {
        let cfg = self.config;
        let lim = &cfg.limits;
        let mut flags = SatFlags::default();
        let thrust = clampf(d.thrust, lim.thrust_min, lim.thrust_max);
        flags.set(SatFlags::THRUST, thrust != d.thrust);
        let tilt = |a: f32, flags: &mut SatFlags| {
            let c = clampf(a, -lim.tilt_max, lim.tilt_max);
            if c != a {
                flags.set(SatFlags::TILT, true);
            }
            c
        };
        let aim = ThrustAim {
            thrust,
            phi_ref: tilt(d.phi, &mut flags),
            theta_ref: tilt(d.theta, &mut flags),
        };
        let psi = match self.psi_ref_prev {
            Some(p) => p + wrap_pi(d.psi - p),
            None => d.psi,
        };
        self.psi_ref_prev = Some(psi);
        let (command, e_att, e_att_dot) =
            self.attitude_loop(state, &aim, (psi, d.psi_rate, 0.0), &mut flags);
        let error = stack6(&Vector3::zeros(), &e_att);
        let error_rate = stack6(&Vector3::zeros(), &e_att_dot);
        self.last_error = Some((error, error_rate));
        TickOutput {
            command,
            flags,
            zeta: self.zeta,
            error,
            attitude_ref: Vector3::new(aim.phi_ref, aim.theta_ref, psi),
        }
    }

    fn config_is_finite(&self) -> bool {
        let c = &self.config;
        let l = &c.limits;
        c.ts.is_finite()
            && c.ts > 0.0
            && l.l_max.is_finite()
            && l.thrust_min > 0.0
            && l.thrust_max >= l.thrust_min
            && l.thrust_max.is_finite()
            && l.tilt_max > 0.0
            && l.tilt_max < PI / 2.0
            && c.gains
                .kp
                .iter()
                .chain(&c.gains.kd)
                .chain(&c.gains.ki)
                .all(|g| g.is_finite())
    }

    fn tick_inner(&mut self, state: &VehicleState, reference: &ReferenceSample) -> TickOutput {
        let cfg = self.config;
        let p = &cfg.params;
        let g = &cfg.gains;
        let mut flags = SatFlags::default();

        // 1. Errors and yaw reference.
        let e_pos = state.pos - reference.pos;
        let e_vel = state.vel - reference.vel;
        let (psi_ref, psi_ref_rate, psi_ref_acc) = self.yaw_reference(state, reference);

        // 2. Position PD+ (u = G^-1 w) plus the robust term u_o (this tick's errors, the zeta
        //    from before the update): feed-forward and gravity, then `feedback`.
        let robust = cfg.robust;
        let mut u_t = Vector3::zeros();
        for i in 0..3 {
            let gv = if i == 2 { p.gravity } else { 0.0 };
            u_t[i] = p.mass_total * (gv + reference.acc[i])
                + feedback(&cfg, i, e_pos[i], e_vel[i], self.zeta[i]);
        }

        // 3. Inverse kinematics.
        let psi_ik = match cfg.ik_yaw {
            IkYaw::Reference => psi_ref,
            IkYaw::Measured => state.eta.z,
        };
        let aim = self.inverse_kinematics(&u_t, state, psi_ik, &mut flags);

        // 4-6. Attitude reference filters, attitude PD+ with the robust term, decoupling.
        let (command, e_att, e_att_dot) = self.attitude_loop(
            state,
            &aim,
            (psi_ref, psi_ref_rate, psi_ref_acc),
            &mut flags,
        );

        // 7. Robust integrator with conditional anti-windup.
        let error = stack6(&e_pos, &e_att);
        let error_rate = stack6(&e_vel, &e_att_dot);
        self.last_error = Some((error, error_rate));
        if robust {
            let freeze_t = flags.has(SatFlags::THRUST | SatFlags::TILT);
            let freeze_l = flags.has(SatFlags::L_X | SatFlags::L_Y);
            let freeze_psi = flags.has(SatFlags::YAW_TORQUE);
            for (i, e) in error.iter().enumerate() {
                let frozen = match i {
                    0..=2 => freeze_t,
                    3 | 4 => freeze_l,
                    _ => freeze_psi,
                };
                if frozen {
                    flags.set(SatFlags::ANTI_WINDUP, true);
                    continue;
                }
                let m = cfg.limits.zeta_max[i];
                self.zeta[i] = clampf(self.zeta[i] + cfg.ts * g.kp[i] * e * inv_g(&cfg, i), -m, m);
            }
        }

        TickOutput {
            command,
            flags,
            zeta: self.zeta,
            error,
            attitude_ref: Vector3::new(aim.phi_ref, aim.theta_ref, psi_ref),
        }
    }

    /// Steps 4-6 of spec 5.9, shared by the cascade and the attitude loop alone: the filtered
    /// attitude reference, the attitude PD+ with the robust term (the `zeta` of before this
    /// tick), the decoupling and the stroke / yaw-torque limits. Returns the command and the
    /// attitude error and its rate.
    fn attitude_loop(
        &mut self,
        state: &VehicleState,
        aim: &ThrustAim,
        yaw: (f32, f32, f32),
        flags: &mut SatFlags,
    ) -> (Command, Vector3<f32>, Vector3<f32>) {
        let cfg = self.config;
        let (eta_r, eta_r_dot, eta_r_ddot) = self.attitude_reference(aim, yaw);
        let mut e_att = state.eta - eta_r;
        e_att.z = wrap_pi(e_att.z);
        let e_att_dot = state.eta_dot - eta_r_dot;
        let mut upsilon_bar = Vector3::zeros();
        for i in 0..3 {
            let c = i + 3;
            upsilon_bar[i] =
                eta_r_ddot[i] + feedback(&cfg, c, e_att[i], e_att_dot[i], self.zeta[c]);
        }
        let command = self.decouple(&upsilon_bar, state, aim.thrust, flags);
        self.l_applied = Vector2::new(command.l_x, command.l_y);
        (command, e_att, e_att_dot)
    }

    /// The filtered attitude reference `eta_r` and its first two derivatives: roll and
    /// pitch from the aim through the reference filters (started at the first aim), yaw
    /// `(psi*, psi*', psi*'')` as given.
    fn attitude_reference(
        &mut self,
        aim: &ThrustAim,
        (psi_ref, psi_ref_rate, psi_ref_acc): (f32, f32, f32),
    ) -> (Vector3<f32>, Vector3<f32>, Vector3<f32>) {
        let wf = self.config.filter_bandwidth;
        let filters = self
            .filters
            .get_or_insert([RefFilter::new(aim.phi_ref), RefFilter::new(aim.theta_ref)]);
        let (r_phi, rd_phi, rdd_phi) = filters[0].step(&self.filter_phi, wf, aim.phi_ref);
        let (r_th, rd_th, rdd_th) = filters[1].step(&self.filter_phi, wf, aim.theta_ref);
        let eta_r = Vector3::new(r_phi, r_th, psi_ref);
        let eta_r_dot = Vector3::new(rd_phi, rd_th, psi_ref_rate);
        let eta_r_ddot = Vector3::new(rdd_phi, rdd_th, psi_ref_acc);
        (eta_r, eta_r_dot, eta_r_ddot)
    }

    /// `psi*`, `psi*'`, `psi*''` for the configured mode, unwrapped next to the previous value.
    fn yaw_reference(&mut self, state: &VehicleState, r: &ReferenceSample) -> (f32, f32, f32) {
        let prev = self.psi_ref_prev;
        let (raw, rate, acc) = match self.config.yaw_mode {
            YawMode::Given => (r.yaw, r.yaw_rate, r.yaw_acc),
            YawMode::Heading => {
                let speed2 = r.vel.x * r.vel.x + r.vel.y * r.vel.y;
                if speed2 > 1e-6 {
                    let rate = (r.vel.x * r.acc.y - r.vel.y * r.acc.x) / speed2;
                    (RealField::atan2(r.vel.y, r.vel.x), rate, 0.0)
                } else {
                    (prev.unwrap_or(r.yaw), 0.0, 0.0)
                }
            }
            YawMode::Error => {
                let dx = r.pos.x - state.pos.x;
                let dy = r.pos.y - state.pos.y;
                if dx * dx + dy * dy > 0.05 * 0.05 {
                    (RealField::atan2(dy, dx), 0.0, 0.0)
                } else {
                    (prev.unwrap_or(r.yaw), 0.0, 0.0)
                }
            }
        };
        let psi = match prev {
            Some(p) => p + wrap_pi(raw - p),
            None => raw,
        };
        self.psi_ref_prev = Some(psi);
        (psi, rate, acc)
    }

    /// Inverse kinematics (spec 5.3): thrust and desired roll/pitch from the virtual force.
    fn inverse_kinematics(
        &self,
        u: &Vector3<f32>,
        state: &VehicleState,
        psi_ik: f32,
        flags: &mut SatFlags,
    ) -> ThrustAim {
        const C_MIN: f32 = 0.5;
        let lim = &self.config.limits;
        let u_z = u.z.max(C_MIN * lim.thrust_min);
        let tilt = trig::cos(state.eta.x) * trig::cos(state.eta.y);
        let t_raw = u_z / tilt.max(C_MIN);
        let thrust = clampf(t_raw, lim.thrust_min, lim.thrust_max);
        flags.set(SatFlags::THRUST, thrust != t_raw || u_z != u.z);
        let s_max = trig::sin(lim.tilt_max);
        let (sp, cp) = trig::sin_cos(psi_ik);
        let a = (u.x * sp - u.y * cp) / thrust;
        let phi_ref = clampf(a, -s_max, s_max).asin();
        let b = (u.x * cp + u.y * sp) / (thrust * trig::cos(phi_ref));
        let theta_ref = clampf(b, -s_max, s_max).asin();
        flags.set(SatFlags::TILT, a.abs() > s_max || b.abs() > s_max);
        ThrustAim {
            thrust,
            phi_ref,
            theta_ref,
        }
    }

    /// Decoupling (spec 5.6) and the stroke / yaw-torque limits.
    fn decouple(
        &self,
        upsilon_bar: &Vector3<f32>,
        state: &VehicleState,
        thrust: f32,
        flags: &mut SatFlags,
    ) -> Command {
        let cfg = &self.config;
        let p = &cfg.params;
        let l = state.servo.unwrap_or(self.l_applied);
        let j = p.inertia(l.x, l.y);
        let trig = model::Trig::new(&state.eta);
        let eta_dot = &state.eta_dot;
        let k = p.beta() * thrust;
        let (l_x, l_y, m_psi) = match cfg.decoupling {
            Decoupling::Paper => {
                let upsilon = model::paper_generalised_torque(&trig, &j, eta_dot, upsilon_bar);
                let tau = model::rotation(&trig).tr_mul(&upsilon); // R^T upsilon = tau_B
                                                                   // Mc^T upsilon = P^T R^T upsilon; tau_1 = beta T1 l_y = -tau_B,y, tau_2 = tau_B,x.
                (tau.x / k, -tau.y / k, tau.z)
            }
            Decoupling::Body => {
                let w: Matrix3<f32> = model::euler_w(&trig);
                let w_dot = model::euler_w_dot(&trig, eta_dot.x, eta_dot.y);
                let omega = w * eta_dot;
                let tau_b = j * (w * upsilon_bar + w_dot * eta_dot) + omega.cross(&(j * omega));
                (tau_b.x / k, -tau_b.y / k, tau_b.z)
            }
        };
        let lim = &cfg.limits;
        let clamp = |v: f32, m: f32, bit: u8, flags: &mut SatFlags| {
            let c = clampf(v, -m, m);
            flags.set(bit, c != v);
            c
        };
        let l_max = lim.l_max.abs();
        Command {
            thrust,
            l_x: clamp(l_x, l_max, SatFlags::L_X, flags),
            l_y: clamp(l_y, l_max, SatFlags::L_Y, flags),
            m_psi: clamp(m_psi, lim.m_psi_max.abs(), SatFlags::YAW_TORQUE, flags),
        }
    }
}

/// `(a, b)` as one 6-vector: the position axes, then the attitude axes.
fn stack6(a: &Vector3<f32>, b: &Vector3<f32>) -> [f32; 6] {
    [a.x, a.y, a.z, b.x, b.y, b.z]
}

/// `1/g_i`: `m_t` for the translational channels, 1 for the rotational ones.
fn inv_g(c: &ControllerConfig, i: usize) -> f32 {
    if i < 3 {
        c.params.mass_total
    } else {
        1.0
    }
}

/// The feedback part of channel `i`'s virtual input (without feed-forward and gravity):
/// `-(1/g)(kp e + kd e')` plus the robust term when the loop is on.
fn feedback(c: &ControllerConfig, i: usize, e: f32, e_dot: f32, zeta: f32) -> f32 {
    let g = &c.gains;
    let ig = inv_g(c, i);
    let pd = -ig * (g.kp[i] * e + g.kd[i] * e_dot);
    if c.robust {
        pd - g.ki[i] * ig * ig * ig * g.kp[i] * e - g.kd[i] * g.ki[i] * ig * ig * zeta
    } else {
        pd
    }
}

/// Exact discretisation of `r'' = wf^2 (u - r) - 2 wf r'` over one period (spec 5.5).
fn filter_matrix(wf: f32, ts: f32) -> Matrix2<f32> {
    let decay = (-wf * ts).exp();
    Matrix2::new(1.0 + wf * ts, ts, -wf * wf * ts, 1.0 - wf * ts) * decay
}
