//! The arguments that describe one flight (what the controller flies on, the plant, the
//! disturbance) and the [`RunSpec`] they make; `scenario`, `mission`, `sitl` and `sweep` share
//! them.

use clap::Args;
use sim_bridge::runs::scenario::{
    ControllerKind, DecouplingKind, RunSpec, ScenarioKind, SensorNoise,
};
use sim_bridge::simulated::closed_loop::{SensorsKind, StateSource};
use sim_bridge::simulated::plant::{DisturbanceStep, PlantKind};
use sim_bridge::simulated::sensors::SensorProfile;
use sim_bridge::vehicle::FaultEvent;
use std::path::PathBuf;

#[derive(Args, Clone)]
pub struct SensingArgs {
    /// State source: the on-board estimator on simulated sensors, or the plant's truth
    /// [default: estimated for sitl and hil, truth for scenario and mission].
    #[arg(long, value_enum)]
    pub state: Option<StateSource>,
    /// Sensor profile (with --state estimated): motion capture or GNSS + baro + magnetometer.
    #[arg(long, value_enum, default_value = "mocap")]
    pub sensors: SensorsKind,
    /// A sensor profile file (TOML) replacing --sensors (see tools/sensors/).
    #[arg(long, value_name = "FILE.toml")]
    pub sensor_file: Option<PathBuf>,
    /// Override one sensor parameter, KEY=VALUE (repeatable), e.g. mocap.latency_us=20000,
    /// imu.gyro_noise_density=1e-4, faults.dropout=20:1 (START_S:DURATION_S).
    #[arg(long = "sensor", value_name = "KEY=VALUE")]
    pub sensor_overrides: Vec<String>,
    /// Seed of the simulated sensors.
    #[arg(long, default_value_t = 1)]
    pub sensor_seed: u64,
}

impl SensingArgs {
    pub fn source(&self, default: StateSource) -> StateSource {
        self.state.unwrap_or(default)
    }

    /// The sensor profile the arguments describe; the error names the argument.
    pub fn profile(&self) -> Result<SensorProfile, String> {
        let mut p = match &self.sensor_file {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .map_err(|e| format!("--sensor-file {}: {e}", path.display()))?;
                SensorProfile::from_toml_str(&text)
                    .map_err(|e| format!("--sensor-file {}: {e}", path.display()))?
            }
            None => self.sensors.profile(),
        };
        for kv in &self.sensor_overrides {
            p.set(kv).map_err(|e| format!("--sensor {kv}: {e}"))?;
        }
        p.validate().map_err(|e| format!("sensor profile: {e}"))?;
        Ok(p)
    }
}

/// The options of one flight that `scenario` and `sweep` share.
#[derive(Args, Clone)]
pub struct FlightArgs {
    /// Plant: the paper's model or the rigid-body model with servo lag.
    #[arg(long, value_enum, default_value = "paper")]
    pub plant: PlantKind,
    /// Decoupling mode [default: the one that matches the plant: paper->paper, rigid->body].
    #[arg(long, value_enum)]
    pub decoupling: Option<DecouplingKind>,
    /// Matched disturbance VALUE@TIME (all six channels from TIME s on) or `none`
    /// [default: none for rest-to-rest, 0.8@20 for helix].
    #[arg(long, value_parser = parse_disturbance, allow_negative_numbers = true)]
    pub disturbance: Option<Disturbance>,
    /// Simulated duration [s] [default: 10 for rest-to-rest, 60 for helix].
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Plant integration step [s]; must divide the 0.01 s controller period.
    #[arg(long, default_value_t = 0.001, allow_negative_numbers = true)]
    pub plant_dt: f64,
    /// Gaussian sensor noise: standard deviation of position [m] (velocity gets the same
    /// per second, angles a tenth in rad, rates the same in rad/s); 0 = off.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub noise: f64,
    /// Inject a failure at a flight time, UNIT:TYPE[:INSTANCE]@SECONDS in PX4's `failure`
    /// vocabulary (repeatable), e.g. servo:stuck:1@30 (the l_x swash pair), motor:off:2@20,
    /// gps:off@15 (sensors need --state estimated).
    #[arg(long = "fault", value_name = "UNIT:TYPE[:I]@S", value_parser = FaultEvent::parse)]
    pub faults: Vec<FaultEvent>,
}

#[derive(Clone, Copy, Debug)]
pub enum Disturbance {
    None,
    Step(DisturbanceStep),
}

pub fn parse_disturbance(s: &str) -> Result<Disturbance, String> {
    if s.eq_ignore_ascii_case("none") {
        return Ok(Disturbance::None);
    }
    let (v, t) = s
        .split_once('@')
        .ok_or_else(|| format!("expected VALUE@TIME (e.g. 0.8@20) or none, got `{s}`"))?;
    let value: f64 = v
        .trim()
        .parse()
        .map_err(|_| format!("VALUE `{v}` is not a number"))?;
    let start_s: f64 = t
        .trim()
        .parse()
        .map_err(|_| format!("TIME `{t}` is not a number"))?;
    if !value.is_finite() || !start_s.is_finite() || start_s < 0.0 {
        return Err(format!(
            "VALUE and TIME must be finite and TIME >= 0, got `{s}`"
        ));
    }
    Ok(Disturbance::Step(DisturbanceStep::uniform(value, start_s)))
}

pub fn spec_from(
    scenario: ScenarioKind,
    args: &FlightArgs,
    sensing: &SensingArgs,
    controller: ControllerKind,
    seed: u64,
) -> Result<RunSpec, String> {
    if !(args.noise.is_finite() && args.noise >= 0.0) {
        return Err(format!(
            "--noise must be a finite number >= 0, got {}",
            args.noise
        ));
    }
    let mut spec = RunSpec::paper(scenario);
    spec.state = sensing.source(StateSource::Truth);
    spec.sensors = sensing.profile()?;
    spec.sensor_seed = sensing.sensor_seed;
    if spec.state == StateSource::Estimated && args.noise != 0.0 {
        return Err("--noise adds noise to the truth; with --state estimated use --sensor".into());
    }
    spec.controller = controller;
    spec.plant = args.plant;
    spec.decoupling = args.decoupling.unwrap_or(args.plant.matching_decoupling());
    match args.disturbance {
        Some(Disturbance::None) => spec.disturbance = None,
        Some(Disturbance::Step(d)) => spec.disturbance = Some(d),
        None => {}
    }
    if let Some(d) = args.duration {
        spec.duration_s = d;
    }
    spec.plant_dt_s = args.plant_dt;
    spec.noise = SensorNoise::from_sd(args.noise, seed);
    if spec.state != StateSource::Estimated {
        if let Some(f) = args.faults.iter().find(|f| f.injection.unit.is_sensor()) {
            return Err(format!(
                "--fault: a {:?} failure acts on the sensors: it needs --state estimated",
                f.injection.unit
            ));
        }
    }
    spec.faults = args.faults.clone();
    Ok(spec)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        flight: FlightArgs,
        #[command(flatten)]
        sensing: SensingArgs,
    }

    fn spec(scenario: ScenarioKind, flags: &[&str]) -> Result<RunSpec, String> {
        let argv = std::iter::once("scenario").chain(flags.iter().copied());
        let cli = Cli::try_parse_from(argv).map_err(|e| e.to_string())?;
        spec_from(
            scenario,
            &cli.flight,
            &cli.sensing,
            ControllerKind::Robust,
            1,
        )
    }

    #[test]
    fn a_sensor_fault_needs_the_estimator_an_actuator_fault_does_not() {
        let e = spec(ScenarioKind::Helix, &["--fault", "gps:off@10"])
            .err()
            .unwrap();
        assert!(e.contains("--state estimated"), "{e}");
        let s = spec(ScenarioKind::Helix, &["--fault", "servo:stuck:1@30"]).unwrap();
        assert_eq!(s.faults.len(), 1);
        let s = spec(
            ScenarioKind::Helix,
            &["--fault", "vio:off@10", "--state", "estimated"],
        )
        .unwrap();
        assert_eq!(s.faults[0].at_us, 10_000_000);
    }

    #[test]
    fn disturbances_parse_as_value_at_time_or_none() {
        assert!(matches!(parse_disturbance("None"), Ok(Disturbance::None)));
        match parse_disturbance(" -0.5 @ 3 ") {
            Ok(Disturbance::Step(d)) => assert_eq!(d, DisturbanceStep::uniform(-0.5, 3.0)),
            other => panic!("{other:?}"),
        }
        for bad in ["0.8", "x@1", "1@y", "1@-1", "inf@1"] {
            assert!(parse_disturbance(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_defaults_are_the_papers_run() {
        let helix = spec(ScenarioKind::Helix, &[]).unwrap();
        let paper = RunSpec::paper(ScenarioKind::Helix);
        assert_eq!(helix.disturbance, paper.disturbance);
        assert_eq!(helix.duration_s, paper.duration_s);
        assert_eq!(helix.state, StateSource::Truth);
        assert_eq!(helix.plant, PlantKind::Paper);
        assert_eq!(helix.decoupling, DecouplingKind::Paper);
    }

    #[test]
    fn the_flags_reach_the_spec() {
        let flags = [
            "--plant",
            "rigid",
            "--disturbance",
            "none",
            "--duration",
            "5",
        ];
        let s = spec(ScenarioKind::Helix, &flags).unwrap();
        assert_eq!(s.plant, PlantKind::Rigid);
        assert_eq!(s.decoupling, DecouplingKind::Body, "matches the plant");
        assert_eq!(s.disturbance, None);
        assert_eq!(s.duration_s, 5.0);
        let s = spec(ScenarioKind::RestToRest, &["--disturbance", "0.2@1"]).unwrap();
        assert_eq!(s.disturbance, Some(DisturbanceStep::uniform(0.2, 1.0)));
    }

    #[test]
    fn noise_is_for_the_truth_only_and_must_be_a_standard_deviation() {
        assert!(spec(ScenarioKind::Helix, &["--noise", "0.01"]).is_ok());
        assert!(spec(ScenarioKind::Helix, &["--noise", "-1"]).is_err());
        let estimated = ["--noise", "0.01", "--state", "estimated"];
        assert!(spec(ScenarioKind::Helix, &estimated).is_err());
    }

    #[test]
    fn a_bad_sensor_override_names_the_flag() {
        let e = spec(ScenarioKind::Helix, &["--sensor", "imu.nope=1"]).unwrap_err();
        assert!(e.starts_with("--sensor imu.nope=1: "), "{e}");
    }
}
