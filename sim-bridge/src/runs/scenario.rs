//! The paper's two scenarios (spec 6) run closed loop: plant at 1 kHz (RK4, f64), controller
//! at 100 Hz (f32) with a zero-order hold, matched disturbance schedule; the controller flies on
//! the truth (optionally noisy) or on the on-board estimator fed by the simulated sensors.

use crate::simulated::closed_loop::{ClosedLoop, LoopConfig, StateSource, VehicleInput};
use crate::simulated::plant::{Actuation, DisturbanceStep, PlantKind, PlantModel, TrueState};
use crate::simulated::sensors::SensorProfile;
use crate::simulated::CONTROL_PERIOD_US;
use crate::vehicle::{FaultEvent, PendingFaults};
use nalgebra::Vector3;
use rand::{rngs::StdRng, SeedableRng};
use rand_distr::{Distribution, Normal};
use smh_firmware::node::failure::Failures;
use smh_firmware::trajectory::{Helix, Quintic};
use smh_firmware::{
    Controller, ControllerConfig, Decoupling, Gains, ReferenceSample, TickOutput, Trajectory,
    VehicleState, YawMode,
};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ScenarioKind {
    /// Scenario A: quintic rest-to-rest from (0,0,0) to (5,5,5) m in 10 s.
    RestToRest,
    /// Scenario B: the paper's 3-D curve for 60 s, with a disturbance from 20 s.
    Helix,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// IDA-PBC with the robust PI outer loop.
    Robust,
    /// Plain IDA-PBC (no outer loop).
    IdaPbc,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DecouplingKind {
    Paper,
    Body,
}

impl From<DecouplingKind> for Decoupling {
    fn from(d: DecouplingKind) -> Self {
        match d {
            DecouplingKind::Paper => Decoupling::Paper,
            DecouplingKind::Body => Decoupling::Body,
        }
    }
}

impl PlantKind {
    /// The decoupling that matches the plant (spec 8).
    pub fn matching_decoupling(self) -> DecouplingKind {
        match self {
            PlantKind::Paper => DecouplingKind::Paper,
            PlantKind::Rigid => DecouplingKind::Body,
        }
    }
}

/// Standard deviations of additive Gaussian sensor noise (zero disables a channel).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorNoise {
    pub pos_m: f64,
    pub vel_m_s: f64,
    pub angle_rad: f64,
    pub rate_rad_s: f64,
    pub seed: u64,
}

impl SensorNoise {
    /// `--noise SD`: SD on position [m] and velocity [m/s], a tenth of it on the angles [rad]
    /// and rates [rad/s].
    pub fn from_sd(sd: f64, seed: u64) -> Self {
        SensorNoise {
            pos_m: sd,
            vel_m_s: sd,
            angle_rad: sd * 0.1,
            rate_rad_s: sd * 0.1,
            seed,
        }
    }
}

/// Everything that defines one closed-loop run.
#[derive(Clone, Debug)]
pub struct RunSpec {
    pub scenario: ScenarioKind,
    pub controller: ControllerKind,
    pub plant: PlantKind,
    pub decoupling: DecouplingKind,
    pub disturbance: Option<DisturbanceStep>,
    pub duration_s: f64,
    /// Plant integration step [s]; must divide the 10 ms controller period.
    pub plant_dt_s: f64,
    pub noise: SensorNoise,
    /// Truth (the paper's setting) or the on-board estimator on `sensors`.
    pub state: StateSource,
    /// The simulated sensors and their seed (used with [`StateSource::Estimated`]).
    pub sensors: SensorProfile,
    pub sensor_seed: u64,
    /// The simulated vehicle's physics (the controller keeps its nominal model).
    pub model: PlantModel,
    /// Failures injected at flight times (`--fault`), as the vehicle's failure injection does
    /// them: sensors before the estimator, actuators after the controller.
    pub faults: Vec<FaultEvent>,
}

impl RunSpec {
    /// The paper's settings for a scenario: robust controller, paper plant, its disturbance
    /// (none for A, 0.8 from 20 s for B) and duration (10 s for A, 60 s for B).
    pub fn paper(scenario: ScenarioKind) -> Self {
        let (disturbance, duration_s) = match scenario {
            ScenarioKind::RestToRest => (None, 10.0),
            ScenarioKind::Helix => (Some(DisturbanceStep::uniform(0.8, 20.0)), 60.0),
        };
        RunSpec {
            scenario,
            controller: ControllerKind::Robust,
            plant: PlantKind::Paper,
            decoupling: DecouplingKind::Paper,
            disturbance,
            duration_s,
            plant_dt_s: 0.001,
            noise: SensorNoise::default(),
            state: StateSource::Truth,
            sensors: SensorProfile::mocap(),
            sensor_seed: 1,
            model: PlantModel::nominal(),
            faults: Vec::new(),
        }
    }

    pub fn controller_config(&self) -> ControllerConfig {
        let (gains, yaw) = match self.scenario {
            ScenarioKind::RestToRest => (Gains::SCENARIO_A, YawMode::Heading),
            ScenarioKind::Helix => (Gains::SCENARIO_B, YawMode::Given),
        };
        let mut c = ControllerConfig::paper(gains, yaw);
        c.robust = self.controller == ControllerKind::Robust;
        c.decoupling = self.decoupling.into();
        c
    }

    pub fn trajectory(&self) -> Trajectory {
        match self.scenario {
            ScenarioKind::RestToRest => Trajectory::Quintic(Quintic::scenario_a()),
            ScenarioKind::Helix => Trajectory::Helix(Helix::scenario_b(Vector3::zeros())),
        }
    }

    /// Initial state: at rest at the origin; scenario B starts with `psi = pi/3`.
    pub fn initial_state(&self) -> TrueState {
        let psi = match self.scenario {
            ScenarioKind::RestToRest => 0.0,
            ScenarioKind::Helix => core::f64::consts::FRAC_PI_3,
        };
        TrueState::at_rest(Vector3::zeros(), Vector3::new(0.0, 0.0, psi))
    }

    /// Checks the numbers a user can get wrong; the message names the argument.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= 86_400.0) {
            return Err(format!(
                "--duration must be in (0, 86400] s, got {}",
                self.duration_s
            ));
        }
        let period = CONTROL_PERIOD_US as f64 * 1e-6;
        let n = period / self.plant_dt_s;
        if !(self.plant_dt_s.is_finite() && self.plant_dt_s > 0.0 && (n - n.round()).abs() < 1e-9) {
            return Err(format!(
                "--plant-dt must divide the 0.01 s controller period (e.g. 0.001), got {}",
                self.plant_dt_s
            ));
        }
        if let Some(d) = self.disturbance {
            if !d.value.is_finite() || !d.start_s.is_finite() || d.start_s < 0.0 {
                return Err(
                    "--disturbance must be VALUE@TIME with finite numbers, TIME >= 0".into(),
                );
            }
            if !d.channels.iter().all(|c| c.is_finite()) {
                return Err("disturbance channels must be finite".into());
            }
        }
        self.model.validate()?;
        if self.state == StateSource::Estimated {
            crate::simulated::closed_loop::check_sensor_timing(
                &self.sensors,
                CONTROL_PERIOD_US,
                self.plant_dt_s,
            )
            .map_err(|e| format!("sensors: {e}"))?;
        }
        Ok(())
    }
}

/// One controller tick as logged: time, true state, reference, controller output.
#[derive(Clone, Copy, Debug)]
pub struct TickRecord {
    pub t_us: u64,
    pub state: TrueState,
    pub reference: ReferenceSample,
    pub output: TickOutput,
    /// The command as the plant applied it.
    pub applied: Actuation,
    /// What the controller flew on, when it was not the truth (the estimate).
    pub estimate: Option<VehicleState>,
}

/// Figures of one scenario run: what was flown, and how well.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunSummary {
    pub scenario: ScenarioKind,
    pub controller: ControllerKind,
    pub plant: PlantKind,
    pub decoupling: DecouplingKind,
    #[serde(flatten)]
    pub stats: FlightStats,
}

/// Figures of one closed-loop flight (spec 6 metrics plus actuator envelopes).
#[derive(Clone, Debug, serde::Serialize)]
pub struct FlightStats {
    pub rmse: Rmse,
    pub final_error_m: f64,
    pub final_position: [f64; 3],
    pub max_abs_lx: f64,
    pub max_abs_ly: f64,
    pub t1_min: f64,
    pub t1_max: f64,
    pub max_abs_mpsi: f64,
    pub max_tilt_deg: f64,
    pub saturated_ticks: u64,
    pub input_fault_ticks: u64,
    pub ticks: u64,
    pub diverged: bool,
    /// Why and when the run was stopped, if it diverged.
    pub divergence: Option<String>,
    pub sim_seconds: f64,
    pub wall_seconds: f64,
    pub real_time_factor: f64,
    /// The estimate against the truth, when the controller flew on the estimate.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimator: Option<EstimatorStats>,
}

/// How close the on-board estimate stayed to the truth, over the controller ticks.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct EstimatorStats {
    pub position_rmse_m: f64,
    pub velocity_rmse_m_s: f64,
    /// RMS of the rotation angle between estimated and true attitude.
    pub attitude_rmse_deg: f64,
    pub position_max_error_m: f64,
    pub attitude_max_error_deg: f64,
    /// Per-axis position RMSE (paper frame).
    pub position_rmse_xyz_m: [f64; 3],
    /// Ticks on which the estimator flagged dead reckoning, and its failsafe.
    pub dead_reckoning_ticks: u64,
    pub failsafe_ticks: u64,
    /// The estimator's own counters at the end (fixes fused, rejected, refused samples).
    pub counters: serde_json::Value,
}

#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Rmse {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// The envelope outside which a run counts as diverged.
fn divergence(s: &TrueState) -> Option<&'static str> {
    if !s.is_finite() {
        Some("non-finite state")
    } else if s.pos.amax() > 1_000.0 || s.vel.amax() > 200.0 {
        Some("position or velocity left the envelope (1 km, 200 m/s)")
    } else if s.eta.x.abs() > 1.4 || s.eta.y.abs() > 1.4 {
        Some("roll or pitch beyond 80 deg")
    } else if s.eta_dot.amax() > 100.0 {
        Some("angular rate beyond 100 rad/s")
    } else {
        None
    }
}

/// A closed-loop flight in general terms: any controller configuration, trajectory, start.
#[derive(Clone, Debug)]
pub struct Flight {
    pub controller: ControllerConfig,
    pub plant: PlantKind,
    pub trajectory: Trajectory,
    pub initial: TrueState,
    pub disturbance: Option<DisturbanceStep>,
    pub duration_s: f64,
    /// Plant integration step [s]; must divide the 10 ms controller period.
    pub plant_dt_s: f64,
    pub noise: SensorNoise,
    /// `Some`: the controller flies on the on-board estimator fed by these sensors (seed).
    pub sensors: Option<(SensorProfile, u64)>,
    /// The simulated vehicle's physics.
    pub model: PlantModel,
    /// Failures injected at flight times.
    pub faults: Vec<FaultEvent>,
}

impl RunSpec {
    pub fn flight(&self) -> Flight {
        Flight {
            controller: self.controller_config(),
            plant: self.plant,
            trajectory: self.trajectory(),
            initial: self.initial_state(),
            disturbance: self.disturbance,
            duration_s: self.duration_s,
            plant_dt_s: self.plant_dt_s,
            noise: self.noise,
            sensors: (self.state == StateSource::Estimated)
                .then(|| (self.sensors.clone(), self.sensor_seed)),
            model: self.model,
            faults: self.faults.clone(),
        }
    }
}

/// Runs one scenario; `on_tick` sees every controller tick (for CSV and plots).
pub fn run(spec: &RunSpec, on_tick: impl FnMut(&TickRecord)) -> RunSummary {
    RunSummary {
        scenario: spec.scenario,
        controller: spec.controller,
        plant: spec.plant,
        decoupling: spec.decoupling,
        stats: fly(&spec.flight(), on_tick),
    }
}

/// How long the estimator aligns before the flight, the vehicle held at its initial state (on
/// a stand) [us]: its tilt from the accelerometer, yaw and position from the first fixes.
pub const ALIGN_US: u64 = 2_000_000;

/// The controller's side of a scenario: the controller, and the estimator when it flies on one.
struct OnBoard {
    controller: Controller,
    estimator: Option<smh_firmware::estimator::Estimator>,
    noise: NoiseSource,
    measurements: Vec<smh_firmware::node::sensors::Measurement>,
    /// The injected failures (`--fault`).
    failures: Failures,
}

impl OnBoard {
    /// Feeds the tick's readings to the estimator and runs its update; the state the
    /// controller gets (the estimate, or the possibly noisy truth).
    fn state(&mut self, input: &VehicleInput) -> Option<VehicleState> {
        match self.estimator.as_mut() {
            None => {
                let mut m = input.truth;
                self.noise.apply(&mut m);
                Some(m)
            }
            Some(est) => {
                for r in &input.readings {
                    self.measurements.clear();
                    crate::vehicle::measurements_of(r, &mut self.measurements);
                    let sensor = crate::vehicle::sensor_of(r);
                    for m in &self.measurements {
                        if let Some(m) = self.failures.sample(sensor, m) {
                            smh_firmware::node::sensors::push_to(est, &m);
                        }
                    }
                }
                est.update(input.now_us);
                est.estimate().map(|e| VehicleState {
                    pos: e.pos,
                    vel: e.vel,
                    eta: e.eta,
                    eta_dot: e.eta_dot,
                    servo: input.truth.servo,
                })
            }
        }
    }
}

/// Flies `flight` closed loop through [`ClosedLoop`]: at each 10 ms tick the controller reads
/// the (optionally noisy) truth or the estimate, its command is held while the plant takes RK4
/// steps of `plant_dt_s`. With sensors the estimator first aligns for [`ALIGN_US`] with the
/// vehicle held at its initial state; the flight's t = 0 follows.
pub fn fly(flight: &Flight, mut on_tick: impl FnMut(&TickRecord)) -> FlightStats {
    let wall = std::time::Instant::now();
    let thrust_max = flight.controller.limits.thrust_max as f64;
    // The controller's own period sets the tick (100 Hz for every preset).
    let period_us = ((flight.controller.ts as f64) * 1e6).round().max(1.0) as u64;
    let mut sim = ClosedLoop::new(&LoopConfig {
        plant: flight.plant,
        initial: flight.initial,
        ground_z: None,
        plant_dt_s: flight.plant_dt_s,
        tick_us: period_us,
        disturbance: flight.disturbance,
        model: flight.model,
        battery: None,
        // Fault times count from the flight's t = 0, after the alignment.
        sensors: flight.sensors.as_ref().map(|(p, seed)| {
            let mut p = p.clone();
            p.faults = p.faults.shifted(ALIGN_US);
            (p, *seed)
        }),
    })
    .expect("RunSpec::validate checks the sensor timing");
    sim.set_thrust_max(thrust_max);
    let mut onboard = OnBoard {
        controller: Controller::new(flight.controller),
        estimator: flight
            .sensors
            .as_ref()
            .map(|_| smh_firmware::estimator::Estimator::new(Default::default())),
        noise: NoiseSource::new(&flight.noise),
        measurements: Vec::new(),
        failures: Failures::new(),
    };
    let mut faults = PendingFaults::new(&flight.faults);
    let outputs = smh_firmware::outputs::OutputParams::default();
    if onboard.estimator.is_some() {
        while sim.now_us() < ALIGN_US {
            let input = sim.input();
            let _ = onboard.state(&input);
            sim.hold();
        }
    }
    sim.start_flight();
    let n_ticks = (flight.duration_s * 1e6 / period_us as f64).round() as u64;

    let mut acc = Metrics::new(flight.duration_s, period_us);
    let mut est_acc = onboard
        .estimator
        .as_ref()
        .map(|_| EstimatorMetrics::default());
    let mut diverged = None;
    for k in 0..=n_ticks {
        let t_us = k * period_us;
        let t = t_us as f64 * 1e-6;
        let state = sim.truth();
        if let Some(why) = divergence(&state) {
            diverged = Some(format!("{why} at t = {t:.2} s"));
            break;
        }
        let reference = flight.trajectory.sample(t_us);
        while let Some(injection) = faults.next_due(t_us) {
            onboard.failures.apply(&injection);
        }
        let input = sim.input();
        let Some(measured) = onboard.state(&input) else {
            diverged = Some(format!("no state estimate at t = {t:.2} s"));
            break;
        };
        let output = onboard.controller.tick(&measured, &reference);
        let command = onboard.failures.actuate(&output.command, &outputs);
        let applied = sim.actuation_of(&command);
        let estimate = onboard.estimator.as_ref().map(|_| measured);
        if let (Some(m), Some(est)) = (est_acc.as_mut(), onboard.estimator.as_ref()) {
            m.add(&state, &measured, est);
        }
        let record = TickRecord {
            t_us,
            state,
            reference,
            output,
            applied,
            estimate,
        };
        acc.add(&record);
        on_tick(&record);
        if k == n_ticks {
            break;
        }
        sim.advance(&applied);
    }
    let wall_seconds = wall.elapsed().as_secs_f64();
    let mut stats = acc.finish(diverged, wall_seconds, sim.truth());
    if let (Some(m), Some(est)) = (est_acc, onboard.estimator.as_ref()) {
        stats.estimator = Some(m.finish(est));
    }
    stats
}

/// Running sums behind [`EstimatorStats`].
#[derive(Default)]
struct EstimatorMetrics {
    n: u64,
    pos_sq: Vector3<f64>,
    vel_sq: f64,
    att_sq: f64,
    pos_max: f64,
    att_max: f64,
    dead_reckoning: u64,
    failsafe: u64,
}

/// The rotation angle between two ZYX attitudes [rad].
pub fn attitude_error_rad(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    use smh_firmware::model::{rotation, Trig};
    let ra = rotation(&Trig::new(a));
    let rb = rotation(&Trig::new(b));
    let c = ((ra.transpose() * rb).trace() - 1.0) * 0.5;
    c.clamp(-1.0, 1.0).acos()
}

impl EstimatorMetrics {
    fn add(
        &mut self,
        truth: &TrueState,
        est: &VehicleState,
        estimator: &smh_firmware::estimator::Estimator,
    ) {
        let f = |v: &Vector3<f32>| v.map(|c| c as f64);
        let ep = f(&est.pos) - truth.pos;
        let ev = f(&est.vel) - truth.vel;
        let ea = attitude_error_rad(&f(&est.eta), &truth.eta);
        self.n += 1;
        self.pos_sq += ep.component_mul(&ep);
        self.vel_sq += ev.norm_squared();
        self.att_sq += ea * ea;
        self.pos_max = self.pos_max.max(ep.norm());
        self.att_max = self.att_max.max(ea);
        let h = estimator.health();
        self.dead_reckoning += h.dead_reckoning as u64;
        self.failsafe += estimator.failsafe() as u64;
    }

    fn finish(self, estimator: &smh_firmware::estimator::Estimator) -> EstimatorStats {
        let n = self.n.max(1) as f64;
        let xyz = (self.pos_sq / n).map(f64::sqrt);
        EstimatorStats {
            position_rmse_m: (self.pos_sq.sum() / n).sqrt(),
            velocity_rmse_m_s: (self.vel_sq / n).sqrt(),
            attitude_rmse_deg: (self.att_sq / n).sqrt().to_degrees(),
            position_max_error_m: self.pos_max,
            attitude_max_error_deg: self.att_max.to_degrees(),
            position_rmse_xyz_m: xyz.into(),
            dead_reckoning_ticks: self.dead_reckoning,
            failsafe_ticks: self.failsafe,
            counters: crate::vehicle::estimator_counters(estimator),
        }
    }
}

/// Seeded additive Gaussian noise on the controller's measurement.
struct NoiseSource {
    rng: StdRng,
    sd: SensorNoise,
}

impl NoiseSource {
    fn new(sd: &SensorNoise) -> Self {
        NoiseSource {
            rng: StdRng::seed_from_u64(sd.seed),
            sd: *sd,
        }
    }

    fn apply(&mut self, m: &mut smh_firmware::VehicleState) {
        let sd = self.sd;
        let rng = &mut self.rng;
        let mut add = |v: &mut Vector3<f32>, s: f64| {
            if s > 0.0 {
                let n = Normal::new(0.0, s).expect("finite positive sd");
                for c in v.iter_mut() {
                    *c += n.sample(rng) as f32;
                }
            }
        };
        add(&mut m.pos, sd.pos_m);
        add(&mut m.vel, sd.vel_m_s);
        add(&mut m.eta, sd.angle_rad);
        add(&mut m.eta_dot, sd.rate_rad_s);
    }
}

/// Running sums behind [`RunSummary`].
struct Metrics {
    duration_s: f64,
    period_us: u64,
    sq: Vector3<f64>,
    n: u64,
    final_err: f64,
    lx: f64,
    ly: f64,
    t1_min: f64,
    t1_max: f64,
    mpsi: f64,
    tilt: f64,
    saturated: u64,
    faults: u64,
}

impl Metrics {
    fn new(duration_s: f64, period_us: u64) -> Self {
        Metrics {
            duration_s,
            period_us,
            sq: Vector3::zeros(),
            n: 0,
            final_err: 0.0,
            lx: 0.0,
            ly: 0.0,
            t1_min: f64::INFINITY,
            t1_max: f64::NEG_INFINITY,
            mpsi: 0.0,
            tilt: 0.0,
            saturated: 0,
            faults: 0,
        }
    }

    fn add(&mut self, r: &TickRecord) {
        let t = r.t_us as f64 * 1e-6;
        let err = r.state.pos - r.reference.pos.map(|c| c as f64);
        self.sq += err.component_mul(&err);
        self.n += 1;
        if t >= self.duration_s - 5.0 - 1e-9 {
            self.final_err = self.final_err.max(err.norm());
        }
        let c = &r.output.command;
        self.lx = self.lx.max((c.l_x as f64).abs());
        self.ly = self.ly.max((c.l_y as f64).abs());
        self.t1_min = self.t1_min.min(c.thrust as f64);
        self.t1_max = self.t1_max.max(c.thrust as f64);
        self.mpsi = self.mpsi.max((c.m_psi as f64).abs());
        self.tilt = self.tilt.max(r.state.eta.x.abs().max(r.state.eta.y.abs()));
        if r.output.flags.any_limit() {
            self.saturated += 1;
        }
        if r.output.input_fault() {
            self.faults += 1;
        }
    }

    fn finish(self, divergence: Option<String>, wall: f64, last: TrueState) -> FlightStats {
        let n = self.n.max(1) as f64;
        let rmse = (self.sq / n).map(f64::sqrt);
        let sim_seconds = self.n.saturating_sub(1) as f64 * self.period_us as f64 * 1e-6;
        FlightStats {
            rmse: Rmse {
                x: rmse.x,
                y: rmse.y,
                z: rmse.z,
            },
            final_error_m: self.final_err,
            final_position: if last.is_finite() {
                last.pos.into()
            } else {
                [0.0; 3]
            },
            max_abs_lx: self.lx,
            max_abs_ly: self.ly,
            t1_min: if self.n > 0 { self.t1_min } else { 0.0 },
            t1_max: if self.n > 0 { self.t1_max } else { 0.0 },
            max_abs_mpsi: self.mpsi,
            max_tilt_deg: self.tilt.to_degrees(),
            saturated_ticks: self.saturated,
            input_fault_ticks: self.faults,
            ticks: self.n,
            diverged: divergence.is_some(),
            divergence,
            sim_seconds,
            estimator: None,
            wall_seconds: wall,
            real_time_factor: if wall > 0.0 {
                sim_seconds / wall
            } else {
                f64::INFINITY
            },
        }
    }
}
