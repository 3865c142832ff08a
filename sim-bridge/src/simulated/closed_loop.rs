//! The one closed loop every runner drives (scenario, SITL, HIL, the mission report):
//! plant -> sensors -> (vehicle: estimator -> controller) -> zero-order hold -> plant.
//!
//! Per 10 ms tick the runner asks [`ClosedLoop::input`] for what the vehicle gets (the true
//! state as the controller reads it, and the sensor readings that have *arrived* by now), runs
//! its vehicle, and hands the vehicle's output back to [`ClosedLoop::advance`], which holds it
//! (rotor off and masses centred while the motors are off) for the plant's RK4 substeps, with
//! ground contact if the loop has ground, and lets the sensors observe the truth after every
//! substep. The vehicle clock is `now_us`, an integer count of microseconds.

use crate::simulated::battery::{Battery, BatteryParams, BatteryReading};
use crate::simulated::ground::apply_ground;
use crate::simulated::plant::{
    make_plant_with, Actuation, Disturbance, DisturbanceStep, Plant, PlantKind, PlantModel,
    TrueState,
};
use crate::simulated::sensors::{Reading, SensorProfile, SensorSuite, SensorTruth};
use nalgebra::Vector3;
use smh_firmware::node::ActuatorOutput;
use smh_firmware::{Params, VehicleState};

/// Where the flight controller's state comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StateSource {
    /// The on-board estimator, fed by the simulated sensors.
    Estimated,
    /// The plant's exact state (the paper's setting).
    Truth,
}

/// Which position source the simulated vehicle carries (the IMU is always there).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensorsKind {
    /// Motion capture: position and yaw at 100 Hz, millimetre noise, 8 ms latency.
    Mocap,
    /// GNSS position and velocity at 10 Hz, barometer, magnetometer.
    Gps,
}

impl SensorsKind {
    pub fn profile(self) -> SensorProfile {
        match self {
            SensorsKind::Mocap => SensorProfile::mocap(),
            SensorsKind::Gps => SensorProfile::gps(),
        }
    }
}

/// Everything that defines the simulated side of a loop.
#[derive(Clone, Debug)]
pub struct LoopConfig {
    pub plant: PlantKind,
    pub initial: TrueState,
    /// Flat ground at this height (SITL, HIL); `None` flies without ground (the scenarios).
    pub ground_z: Option<f64>,
    /// Plant integration step [s]; divides the tick.
    pub plant_dt_s: f64,
    /// Controller tick [us].
    pub tick_us: u64,
    /// The matched disturbance, timed from [`ClosedLoop::start_flight`].
    pub disturbance: Option<DisturbanceStep>,
    /// Simulated sensors and their seed; `None` when the vehicle flies on the truth.
    pub sensors: Option<(SensorProfile, u64)>,
    /// The simulated vehicle's physics.
    pub model: PlantModel,
    /// The flight battery (SITL and HIL sessions); `None`: thrust as commanded, no battery
    /// (the paper's model: scenarios, the scripted flights).
    pub battery: Option<BatteryParams>,
}

impl LoopConfig {
    /// A vehicle on flat ground at z = 0, the plant at 1 kHz, the 10 ms tick, no disturbance:
    /// the scripted MAVLink flights (harness, mission report).
    pub fn on_ground(
        plant: PlantKind,
        initial: TrueState,
        sensors: Option<(SensorProfile, u64)>,
    ) -> Self {
        LoopConfig {
            plant,
            initial,
            ground_z: Some(0.0),
            plant_dt_s: 0.001,
            tick_us: crate::simulated::CONTROL_PERIOD_US,
            disturbance: None,
            sensors,
            model: PlantModel::nominal(),
            battery: None,
        }
    }
}

/// What the vehicle gets at one tick.
#[derive(Clone, Debug)]
pub struct VehicleInput {
    pub now_us: u64,
    /// The true state as the controller reads it (with the servo measurement if the plant
    /// gives one): the truth path, and the servo positions for the estimated one.
    pub truth: VehicleState,
    /// Sensor readings that arrived since the last tick, in arrival order.
    pub readings: Vec<Reading>,
    /// The power module's voltage and current now, with a battery.
    pub battery: Option<BatteryReading>,
}

/// Whether a sensor profile fits the loop: valid, and the IMU period a whole number of plant
/// steps dividing the tick (every sample falls on a plant step and every tick on a sample:
/// HIL's lockstep starts the board's tick with the IMU sample stamped on it).
pub fn check_sensor_timing(
    profile: &SensorProfile,
    tick_us: u64,
    plant_dt_s: f64,
) -> Result<(), String> {
    profile.validate()?;
    let step_us = (plant_dt_s * 1e6).round().max(1.0) as u64;
    let p = (1e6 / profile.imu.rate_hz).round() as u64;
    if p == 0 || !p.is_multiple_of(step_us) || !tick_us.is_multiple_of(p) {
        return Err(format!(
            "imu.rate_hz = {}: the IMU period ({p} us) must be a multiple of the plant step \
             ({step_us} us) and divide the {tick_us} us controller tick (e.g. 500 or 1000 Hz)",
            profile.imu.rate_hz
        ));
    }
    Ok(())
}

impl VehicleInput {
    /// A tick with a given state and no sensor readings (tests, soak runs).
    pub fn of_state(now_us: u64, truth: VehicleState) -> Self {
        VehicleInput {
            now_us,
            truth,
            readings: Vec::new(),
            battery: None,
        }
    }
}

pub struct ClosedLoop {
    plant: Box<dyn Plant>,
    ground_z: Option<f64>,
    params: Params<f64>,
    thrust_max: f64,
    tick_us: u64,
    substeps: u64,
    h: f64,
    now_us: u64,
    /// The vehicle clock at the flight's t = 0 (after the sensors' alignment, if any).
    flight_start_us: u64,
    disturbance: Option<DisturbanceStep>,
    sensors: Option<SensorSuite>,
    /// World acceleration of the last substep, for the accelerometer [m/s^2].
    accel: Vector3<f64>,
    battery: Option<Battery>,
}

impl ClosedLoop {
    /// Refused when the IMU's period is not a whole number of plant steps dividing the tick
    /// (every sample must fall on a plant step, and every tick on a sample: HIL's lockstep
    /// starts the board's tick with the IMU sample stamped on it).
    pub fn new(cfg: &LoopConfig) -> Result<Self, String> {
        let params = cfg.model.params;
        let mut plant = make_plant_with(cfg.plant, &cfg.model, &cfg.initial);
        if let Some(z) = cfg.ground_z {
            apply_ground(plant.as_mut(), z, f64::INFINITY);
        }
        let tick_s = cfg.tick_us as f64 * 1e-6;
        let substeps = (tick_s / cfg.plant_dt_s).round().max(1.0) as u64;
        let mut sensors = match &cfg.sensors {
            Some((profile, seed)) => {
                check_sensor_timing(profile, cfg.tick_us, cfg.plant_dt_s)?;
                Some(SensorSuite::new(profile, *seed))
            }
            None => None,
        };
        // The first samples, at t = 0: the vehicle's first tick has an IMU sample too.
        if let Some(s) = sensors.as_mut() {
            let st = plant.state();
            s.observe(&SensorTruth {
                t_us: 0,
                pos: st.pos,
                vel: st.vel,
                eta: st.eta,
                eta_dot: st.eta_dot,
                accel: Vector3::zeros(),
            });
        }
        Ok(ClosedLoop {
            plant,
            ground_z: cfg.ground_z,
            thrust_max: 2.0 * params.hover_thrust(),
            params,
            tick_us: cfg.tick_us,
            substeps,
            h: tick_s / substeps as f64,
            now_us: 0,
            flight_start_us: 0,
            disturbance: cfg.disturbance,
            sensors,
            accel: Vector3::zeros(),
            battery: cfg.battery.as_ref().map(Battery::new),
        })
    }

    /// Overrides the thrust limit of the zero-order hold (a controller with its own limit).
    pub fn set_thrust_max(&mut self, t: f64) {
        self.thrust_max = t;
    }

    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    /// Simulated time since [`ClosedLoop::start_flight`] [us].
    pub fn flight_time_us(&self) -> u64 {
        self.now_us.saturating_sub(self.flight_start_us)
    }

    /// The flight's t = 0 is now (the disturbance schedule counts from here).
    pub fn start_flight(&mut self) {
        self.flight_start_us = self.now_us;
    }

    pub fn truth(&self) -> TrueState {
        self.plant.state()
    }

    pub fn has_sensors(&self) -> bool {
        self.sensors.is_some()
    }

    pub fn sensors(&self) -> Option<&SensorSuite> {
        self.sensors.as_ref()
    }

    /// Whether the vehicle stands on the ground (within the contact tolerances).
    pub fn on_ground(&self) -> bool {
        self.ground_z
            .is_some_and(|z| crate::simulated::ground::on_ground_at(&self.plant.state(), z))
    }

    /// What the vehicle gets now.
    pub fn input(&mut self) -> VehicleInput {
        let truth = self.plant.state();
        let mut readings = Vec::new();
        if let Some(s) = self.sensors.as_mut() {
            s.drain_arrived(self.now_us, &mut readings);
        }
        VehicleInput {
            now_us: self.now_us,
            truth: truth.to_vehicle_state(self.plant.measures_servo()),
            readings,
            battery: self.battery.as_ref().map(Battery::reading),
        }
    }

    /// The vehicle's output as the plant applies it.
    pub fn actuation(&self, out: &ActuatorOutput) -> Actuation {
        Actuation::from_output(out, &self.params, self.thrust_max)
    }

    /// A controller command as the plant applies it (motors on).
    pub fn actuation_of(&self, cmd: &smh_firmware::Command) -> Actuation {
        Actuation::from_command(cmd, &self.params, self.thrust_max)
    }

    pub fn battery(&self) -> Option<&Battery> {
        self.battery.as_ref()
    }

    /// Holds the vehicle's command for one tick: the plant's substeps, ground contact, the
    /// sensors. With a battery the rotors give the command's thrust times the battery's
    /// factor, and the battery supplies their power for the tick.
    pub fn advance(&mut self, commanded: &Actuation) {
        let mut held = *commanded;
        if let Some(b) = self.battery.as_mut() {
            held.thrust *= b.thrust_factor();
            let power = b.power_for(held.thrust, self.params.hover_thrust());
            b.step(power, self.tick_us as f64 * 1e-6);
        }
        let applied = &held;
        let step = self.disturbance;
        let t0 = self.flight_start_us as f64 * 1e-6;
        let started = move |t: f64| step.is_some_and(|d| t - t0 >= d.start_s);
        let disturbance = move |t: f64| match step {
            Some(d) if started(t) => d.applied(),
            _ => Disturbance::default(),
        };
        let h_us = self.tick_us / self.substeps;
        if self.ground_z.is_none() && self.sensors.is_none() {
            // Nothing looks at the substeps: the plant takes them in runs with the disturbance
            // constant (a step that starts it on a stage time in between goes alone).
            let mut s = 0;
            while s < self.substeps {
                let t = (self.now_us + s * h_us) as f64 * 1e-6;
                let on = started(t);
                if on != started(t + self.h) {
                    self.plant.step(applied, t, self.h, &disturbance);
                    s += 1;
                    continue;
                }
                let mut n = 1;
                while s + n < self.substeps {
                    let tn = (self.now_us + (s + n) * h_us) as f64 * 1e-6;
                    if started(tn) != on || started(tn + self.h) != on {
                        break;
                    }
                    n += 1;
                }
                let d = if on {
                    disturbance(t)
                } else {
                    Disturbance::default()
                };
                self.plant.step_held(applied, self.h, n as u32, &d);
                s += n;
            }
            self.now_us += self.tick_us;
            return;
        }
        for s in 0..self.substeps {
            let t = (self.now_us + s * h_us) as f64 * 1e-6;
            let before = self.plant.state();
            self.plant.step(applied, t, self.h, &disturbance);
            if let Some(z) = self.ground_z {
                apply_ground(self.plant.as_mut(), z, self.h);
            }
            let after = self.plant.state();
            // The mean acceleration over the step: what an accelerometer integrating over the
            // step reads (ground contact included: at rest it reads gravity only).
            self.accel = (after.vel - before.vel) / self.h;
            let t_us = self.now_us + (s + 1) * h_us;
            self.observe(t_us, &after);
        }
        self.now_us += self.tick_us;
    }

    /// One tick with the plant held at its state (the vehicle on a stand or on the ground
    /// before the flight): time passes, the sensors observe it at rest.
    pub fn hold(&mut self) {
        if let Some(b) = self.battery.as_mut() {
            b.step(b.power_for(0.0, 1.0), self.tick_us as f64 * 1e-6);
        }
        let state = self.plant.state();
        let h_us = self.tick_us / self.substeps;
        self.accel = Vector3::zeros();
        for s in 0..self.substeps {
            self.observe(self.now_us + (s + 1) * h_us, &state);
        }
        self.now_us += self.tick_us;
    }

    fn observe(&mut self, t_us: u64, s: &TrueState) {
        if let Some(sensors) = self.sensors.as_mut() {
            let truth = SensorTruth {
                t_us,
                pos: s.pos,
                vel: s.vel,
                eta: s.eta,
                eta_dot: s.eta_dot,
                accel: self.accel,
            };
            sensors.observe(&truth);
        }
    }
}
