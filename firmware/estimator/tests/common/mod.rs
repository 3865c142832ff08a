//! Test support: an f64 truth (a rotorcraft on a smooth 3-D curve), exact IMU samples plus
//! seeded noise, motion capture / GNSS / baro / mag fixes with latency, and a driver that
//! runs the estimator tick by tick and records the errors.
#![allow(dead_code, clippy::type_complexity)]

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use smh_estimator::*;

pub const G: f64 = 9.80665;
pub const IMU_US: u64 = 2_000;
pub const TICK_US: u64 = 10_000;

/// xorshift64* and Box-Muller.
pub struct Rng(u64, Option<f64>);
impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1, None)
    }
    pub fn u(&mut self) -> f64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        ((x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    pub fn n(&mut self) -> f64 {
        if let Some(v) = self.1.take() {
            return v;
        }
        let (u1, u2) = (self.u(), self.u());
        let r = (-2.0 * u1.ln()).sqrt();
        let a = 2.0 * std::f64::consts::PI * u2;
        self.1 = Some(r * a.sin());
        r * a.cos()
    }
    pub fn v3(&mut self, s: f64) -> Vector3<f64> {
        Vector3::new(self.n() * s, self.n() * s, self.n() * s)
    }
}

/// The truth: at rest for `rest_s`, then a smooth ramp into sinusoids.
#[derive(Clone, Copy)]
pub struct Truth {
    pub rest_s: f64,
    pub p0: Vector3<f64>,
    pub yaw0: f64,
    /// Scale of the motion (1: accelerations ~2-3 m/s^2, tilts up to ~17 deg).
    pub scale: f64,
}

impl Default for Truth {
    fn default() -> Self {
        Truth {
            rest_s: 1.0,
            p0: Vector3::new(0.5, -0.3, 1.0),
            yaw0: 0.4,
            scale: 1.0,
        }
    }
}

fn smooth(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
}

pub fn rot_zyx(phi: f64, theta: f64, psi: f64) -> Matrix3<f64> {
    let (sf, cf) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = psi.sin_cos();
    Matrix3::new(
        cp * ct,
        cp * st * sf - sp * cf,
        cp * st * cf + sp * sf,
        sp * ct,
        sp * st * sf + cp * cf,
        sp * st * cf - cp * sf,
        -st,
        ct * sf,
        ct * cf,
    )
}

impl Truth {
    fn env(&self, t: f64) -> f64 {
        smooth((t - self.rest_s) / 2.0)
    }
    pub fn pos(&self, t: f64) -> Vector3<f64> {
        let tau = (t - self.rest_s).max(0.0);
        let e = self.env(t) * self.scale;
        self.p0
            + e * Vector3::new(
                1.5 * (1.2 * tau).sin(),
                1.2 * (1.5 * tau + 0.5).sin() - 1.2 * 0.5f64.sin(),
                0.5 * (0.8 * tau).sin(),
            )
    }
    pub fn yaw(&self, t: f64) -> f64 {
        let tau = (t - self.rest_s).max(0.0);
        self.yaw0 + self.env(t) * 0.8 * (0.5 * tau).sin()
    }
    pub fn vel(&self, t: f64) -> Vector3<f64> {
        let h = 1.0e-4;
        (self.pos(t + h) - self.pos(t - h)) / (2.0 * h)
    }
    pub fn acc(&self, t: f64) -> Vector3<f64> {
        let h = 1.0e-3;
        (self.pos(t + h) - 2.0 * self.pos(t) + self.pos(t - h)) / (h * h)
    }
    /// Body -> world: body z along the needed specific force, yaw as given.
    pub fn rot(&self, t: f64) -> Matrix3<f64> {
        let f = self.acc(t) + Vector3::new(0.0, 0.0, G);
        let psi = self.yaw(t);
        let (sp, cp) = psi.sin_cos();
        // Into the yaw frame: b = Rz(-psi) f.
        let b = Vector3::new(cp * f.x + sp * f.y, -sp * f.x + cp * f.y, f.z);
        let phi = (-b.y).atan2((b.x * b.x + b.z * b.z).sqrt());
        let theta = b.x.atan2(b.z);
        rot_zyx(phi, theta, psi)
    }
    pub fn quat(&self, t: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_matrix(&self.rot(t))
    }
    pub fn omega(&self, t: f64) -> Vector3<f64> {
        let h = 1.0e-4;
        let rd = (self.rot(t + h) - self.rot(t - h)) / (2.0 * h);
        let w = self.rot(t).transpose() * rd;
        Vector3::new(
            0.5 * (w[(2, 1)] - w[(1, 2)]),
            0.5 * (w[(0, 2)] - w[(2, 0)]),
            0.5 * (w[(1, 0)] - w[(0, 1)]),
        )
    }
    pub fn specific_force(&self, t: f64) -> Vector3<f64> {
        self.rot(t).transpose() * (self.acc(t) + Vector3::new(0.0, 0.0, G))
    }
}

#[derive(Clone, Copy, PartialEq)]
pub enum Aiding {
    Mocap,
    Gnss,
}

/// Scenario settings.
#[derive(Clone)]
pub struct Scenario {
    pub truth: Truth,
    pub seed: u64,
    pub duration_s: f64,
    pub aiding: Aiding,
    pub gyro_bias: Vector3<f64>,
    pub accel_bias: Vector3<f64>,
    /// Noise densities.
    pub gyro_nd: f64,
    pub accel_nd: f64,
    pub gyro_bias_rw: f64,
    /// Mocap settings.
    pub mocap_latency_us: u64,
    pub mocap_pos_sigma: f64,
    pub mocap_yaw_sigma: f64,
    /// Fixes taken in these windows [s] are not delivered.
    pub dropouts: Vec<(f64, f64)>,
    /// Mocap lost from this time on [s].
    pub lost_from_s: Option<f64>,
    /// A position outlier (added offset) on the fix taken at the first mocap time after [s].
    pub outlier: Option<(f64, Vector3<f64>)>,
    /// GNSS latency.
    pub gnss_latency_us: u64,
    /// GNSS profile: barometer and magnetometer on.
    pub baro: bool,
    pub mag: bool,
    pub cfg: EstimatorConfig,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            truth: Truth::default(),
            seed: 1,
            duration_s: 20.0,
            aiding: Aiding::Mocap,
            gyro_bias: Vector3::new(0.01, -0.012, 0.008),
            accel_bias: Vector3::new(0.03, -0.04, 0.05),
            gyro_nd: 1.0e-4,
            accel_nd: 7.0e-4,
            gyro_bias_rw: 1.0e-5,
            mocap_latency_us: 8_000,
            mocap_pos_sigma: 0.001,
            mocap_yaw_sigma: 0.5f64.to_radians(),
            dropouts: Vec::new(),
            lost_from_s: None,
            outlier: None,
            gnss_latency_us: 100_000,
            baro: true,
            mag: true,
            cfg: EstimatorConfig::default(),
        }
    }
}

/// One recorded tick.
#[derive(Clone, Copy, Debug)]
pub struct Rec {
    pub t: f64,
    pub est: Option<Estimate>,
    pub health: Health,
    pub pos_err: f64,
    pub vel_err: f64,
    /// Attitude error angle [deg].
    pub att_err: f64,
    pub gyro_bias_err: Vector3<f64>,
    pub failsafe: bool,
}

pub struct Run {
    pub recs: Vec<Rec>,
    pub est: Estimator,
}

impl Run {
    /// RMS of a recorded error over `[t0, t1]`.
    pub fn rms(&self, t0: f64, t1: f64, f: impl Fn(&Rec) -> f64) -> f64 {
        let v: Vec<f64> = self
            .recs
            .iter()
            .filter(|r| r.t >= t0 && r.t <= t1 && r.est.is_some())
            .map(|r| f(r).powi(2))
            .collect();
        assert!(!v.is_empty(), "no aligned ticks in [{t0}, {t1}]");
        (v.iter().sum::<f64>() / v.len() as f64).sqrt()
    }
    pub fn max(&self, t0: f64, t1: f64, f: impl Fn(&Rec) -> f64) -> f64 {
        self.recs
            .iter()
            .filter(|r| r.t >= t0 && r.t <= t1 && r.est.is_some())
            .map(f)
            .fold(0.0, f64::max)
    }
}

/// A pending fix (delivered at `due_us`).
#[derive(Clone, Copy)]
pub enum Fix {
    Pos(PositionFix),
    Vel(VelocityFix),
    Yaw(YawFix),
    Height(HeightFix),
    Mag(MagSample),
}

fn v32(v: &Vector3<f64>) -> Vector3<f32> {
    v.map(|x| x as f32)
}

pub struct Sim {
    pub sc: Scenario,
    pub rng: Rng,
    pub est: Estimator,
    pub pending: Vec<(u64, Fix)>,
    pub next_imu_us: u64,
    pub bg: Vector3<f64>,
    pub mag_ref: Vector3<f64>,
    /// Hook: replaces an IMU sample before it is pushed (for fault injection).
    pub imu_hook: Option<Box<dyn FnMut(&mut ImuSample)>>,
    outlier_done: bool,
}

impl Sim {
    pub fn new(sc: Scenario) -> Self {
        let est = Estimator::new(sc.cfg);
        let m = sc.cfg.mag_world_field;
        Sim {
            rng: Rng::new(sc.seed),
            bg: sc.gyro_bias,
            est,
            pending: Vec::new(),
            next_imu_us: 0,
            mag_ref: Vector3::new(m.x as f64, m.y as f64, m.z as f64),
            sc,
            imu_hook: None,
            outlier_done: false,
        }
    }

    fn in_dropout(&self, t: f64) -> bool {
        self.sc.dropouts.iter().any(|&(a, b)| t >= a && t < b)
            || self.sc.lost_from_s.is_some_and(|l| t >= l)
    }

    /// Generates the fixes taken in `(t_prev, t_now]` and queues them with their delivery time.
    fn gen_fixes(&mut self, t0_us: u64, t1_us: u64) {
        let tr = self.sc.truth;
        match self.sc.aiding {
            Aiding::Mocap => {
                // Taken at 3 ms past each 10 ms.
                let mut t = (t0_us / 10_000) * 10_000 + 3_000;
                while t <= t1_us {
                    if t > t0_us {
                        let ts = t as f64 * 1e-6;
                        if !self.in_dropout(ts) {
                            let mut p = tr.pos(ts) + self.rng.v3(self.sc.mocap_pos_sigma);
                            if let Some((to, off)) = self.sc.outlier {
                                if !self.outlier_done && ts >= to {
                                    p += off;
                                    self.outlier_done = true;
                                }
                            }
                            let psi = tr.yaw(ts) + self.rng.n() * self.sc.mocap_yaw_sigma;
                            let due = t + self.sc.mocap_latency_us;
                            let s = self.sc.mocap_pos_sigma as f32;
                            self.pending.push((
                                due,
                                Fix::Pos(PositionFix {
                                    t_us: t,
                                    pos: v32(&p),
                                    sigma: Vector3::repeat(s),
                                }),
                            ));
                            self.pending.push((
                                due,
                                Fix::Yaw(YawFix {
                                    t_us: t,
                                    psi: psi as f32,
                                    sigma: self.sc.mocap_yaw_sigma as f32,
                                }),
                            ));
                        }
                    }
                    t += 10_000;
                }
            }
            Aiding::Gnss => {
                // GNSS 10 Hz at 5 ms past each 100 ms.
                let mut t = (t0_us / 100_000) * 100_000 + 5_000;
                while t <= t1_us {
                    if t > t0_us {
                        let ts = t as f64 * 1e-6;
                        if !self.in_dropout(ts) {
                            let n = Vector3::new(
                                self.rng.n() * 0.5,
                                self.rng.n() * 0.5,
                                self.rng.n() * 0.8,
                            );
                            let p = tr.pos(ts) + n;
                            let v = tr.vel(ts) + self.rng.v3(0.1);
                            let due = t + self.sc.gnss_latency_us;
                            self.pending.push((
                                due,
                                Fix::Pos(PositionFix {
                                    t_us: t,
                                    pos: v32(&p),
                                    sigma: Vector3::new(0.5, 0.5, 0.8),
                                }),
                            ));
                            self.pending.push((
                                due,
                                Fix::Vel(VelocityFix {
                                    t_us: t,
                                    vel: v32(&v),
                                    sigma: Vector3::repeat(0.1),
                                }),
                            ));
                        }
                    }
                    t += 100_000;
                }
                // Baro and mag at 50 Hz (7 ms past each 20 ms), a few ms of latency.
                let mut t = (t0_us / 20_000) * 20_000 + 7_000;
                while t <= t1_us {
                    if t > t0_us {
                        let ts = t as f64 * 1e-6;
                        let drift = 0.3 + 0.01 * ts; // slowly drifting offset
                        let z = tr.pos(ts).z - tr.p0.z + drift + self.rng.n() * 0.1;
                        if self.sc.baro {
                            self.pending.push((
                                t + 5_000,
                                Fix::Height(HeightFix {
                                    t_us: t,
                                    z: z as f32,
                                    sigma: 0.1,
                                }),
                            ));
                        }
                        let mb = tr.rot(ts).transpose() * self.mag_ref + self.rng.v3(0.003);
                        if self.sc.mag || self.est.estimate().is_none() {
                            self.pending.push((
                                t + 2_000,
                                Fix::Mag(MagSample {
                                    t_us: t,
                                    field: v32(&mb),
                                }),
                            ));
                        }
                    }
                    t += 20_000;
                }
            }
        }
    }

    /// Runs one controller tick ending at `now_us`.
    pub fn tick(&mut self, now_us: u64, prev_us: u64) {
        let tr = self.sc.truth;
        let dt = IMU_US as f64 * 1e-6;
        while self.next_imu_us <= now_us {
            let t = self.next_imu_us;
            let ts = t as f64 * 1e-6;
            self.bg += self.rng.v3(self.sc.gyro_bias_rw * dt.sqrt());
            let gyro = tr.omega(ts) + self.bg + self.rng.v3(self.sc.gyro_nd / dt.sqrt());
            let acc = tr.specific_force(ts)
                + self.sc.accel_bias
                + self.rng.v3(self.sc.accel_nd / dt.sqrt());
            let mut s = ImuSample {
                t_us: t,
                gyro: v32(&gyro),
                accel: v32(&acc),
            };
            if let Some(h) = self.imu_hook.as_mut() {
                h(&mut s);
            }
            self.est.push_imu(&s);
            self.next_imu_us += IMU_US;
        }
        self.gen_fixes(prev_us, now_us);
        let mut keep = Vec::new();
        for (due, f) in self.pending.drain(..) {
            if due <= now_us {
                match f {
                    Fix::Pos(f) => {
                        self.est.push_position(&f);
                    }
                    Fix::Vel(f) => {
                        self.est.push_velocity(&f);
                    }
                    Fix::Yaw(f) => {
                        self.est.push_yaw(&f);
                    }
                    Fix::Height(f) => {
                        self.est.push_height(&f);
                    }
                    Fix::Mag(f) => {
                        self.est.push_mag(&f);
                    }
                }
            } else {
                keep.push((due, f));
            }
        }
        self.pending = keep;
        self.est.update(now_us);
    }

    pub fn record(&self, now_us: u64) -> Rec {
        let tr = self.sc.truth;
        let est = self.est.estimate();
        let (pos_err, vel_err, att_err) = match est {
            Some(e) => {
                let ts = e.t_us as f64 * 1e-6;
                let pe = (v64(&e.pos) - tr.pos(ts)).norm();
                let ve = (v64(&e.vel) - tr.vel(ts)).norm();
                let q = e.quat;
                let qe = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    q[0] as f64,
                    q[1] as f64,
                    q[2] as f64,
                    q[3] as f64,
                ));
                let ae = qe.angle_to(&tr.quat(ts)).to_degrees();
                (pe, ve, ae)
            }
            None => (f64::NAN, f64::NAN, f64::NAN),
        };
        let gb = self.est.status().gyro_bias;
        Rec {
            t: now_us as f64 * 1e-6,
            est,
            health: self.est.health(),
            pos_err,
            vel_err,
            att_err,
            gyro_bias_err: v64(&gb) - self.bg,
            failsafe: self.est.failsafe(),
        }
    }
}

pub fn v64(v: &Vector3<f32>) -> Vector3<f64> {
    v.map(|x| x as f64)
}

/// Runs a scenario; `each` is called after every tick (for fault injection and checks).
pub fn run_with(sc: Scenario, mut each: impl FnMut(&mut Sim, u64)) -> Run {
    let mut sim = Sim::new(sc);
    let n = (sim.sc.duration_s * 1e6 / TICK_US as f64) as u64;
    let mut recs = Vec::with_capacity(n as usize);
    let mut prev = 0;
    for k in 1..=n {
        let now = k * TICK_US;
        sim.tick(now, prev);
        prev = now;
        each(&mut sim, now);
        recs.push(sim.record(now));
    }
    Run { recs, est: sim.est }
}

pub fn run(sc: Scenario) -> Run {
    run_with(sc, |_, _| {})
}
