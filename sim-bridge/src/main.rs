//! `sim-bridge`: the SMH simulator's command line.

use clap::{Args, Parser, Subcommand};
use sim_bridge::report;
use sim_bridge::scenario::{
    self, ControllerKind, DecouplingKind, DisturbanceStep, PlantKind, RunSpec, ScenarioKind,
    SensorNoise,
};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "sim-bridge",
    version,
    about = "Swash mass helicopter simulator"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fly one of the paper's scenarios closed loop and report the tracking figures.
    Scenario(ScenarioArgs),
}

#[derive(Args)]
struct ScenarioArgs {
    /// Which scenario: rest-to-rest (paper's A) or helix (paper's B).
    #[arg(value_enum)]
    scenario: ScenarioKind,
    /// Controller: robust (IDA-PBC + PI outer loop) or plain ida-pbc.
    #[arg(long, value_enum, default_value = "robust")]
    controller: ControllerKind,
    /// Plant: the paper's model or the rigid-body model with servo lag.
    #[arg(long, value_enum, default_value = "paper")]
    plant: PlantKind,
    /// Decoupling mode [default: the one that matches the plant: paper->paper, rigid->body].
    #[arg(long, value_enum)]
    decoupling: Option<DecouplingKind>,
    /// Matched disturbance VALUE@TIME (all six channels from TIME s on) or `none`
    /// [default: none for rest-to-rest, 0.8@20 for helix].
    #[arg(long, value_parser = parse_disturbance, allow_negative_numbers = true)]
    disturbance: Option<Disturbance>,
    /// Simulated duration [s] [default: 10 for rest-to-rest, 60 for helix].
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Plant integration step [s]; must divide the 0.01 s controller period.
    #[arg(long, default_value_t = 0.001, allow_negative_numbers = true)]
    plant_dt: f64,
    /// Gaussian sensor noise: standard deviation of position [m] (velocity gets the same
    /// per second, angles a tenth in rad, rates the same in rad/s); 0 = off.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    noise: f64,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write every controller tick (time, state, reference, command) to this CSV file.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Draw the paper's figure panels (states, inputs, top view) into this SVG file.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Print exactly one JSON object with the run's figures.
    #[arg(long)]
    json: bool,
    /// Run both controllers and print Table 1's layout with the paper's numbers beside ours.
    #[arg(long)]
    compare: bool,
}

#[derive(Clone, Copy, Debug)]
enum Disturbance {
    None,
    Step(DisturbanceStep),
}

fn parse_disturbance(s: &str) -> Result<Disturbance, String> {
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
    Ok(Disturbance::Step(DisturbanceStep { value, start_s }))
}

fn spec_from(args: &ScenarioArgs, controller: ControllerKind) -> RunSpec {
    let mut spec = RunSpec::paper(args.scenario);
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
    spec.noise = SensorNoise {
        pos_m: args.noise,
        vel_m_s: args.noise,
        angle_rad: args.noise * 0.1,
        rate_rad_s: args.noise * 0.1,
        seed: args.seed,
    };
    spec
}

fn usage_error(msg: &str) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(2)
}

fn run_scenario(args: ScenarioArgs) -> ExitCode {
    if !(args.noise.is_finite() && args.noise >= 0.0) {
        return usage_error(&format!(
            "--noise must be a finite number >= 0, got {}",
            args.noise
        ));
    }
    let controllers: &[ControllerKind] = if args.compare {
        &[ControllerKind::Robust, ControllerKind::IdaPbc]
    } else {
        &[args.controller]
    };
    let mut summaries = Vec::new();
    for &c in controllers {
        let spec = spec_from(&args, c);
        if let Err(e) = spec.validate() {
            return usage_error(&e);
        }
        let mut log = report::RunLog::default();
        let want_log = args.csv.is_some() || args.plot.is_some();
        let summary = scenario::run(&spec, |r| {
            if want_log {
                log.push(r)
            }
        });
        // With --compare the files hold the robust run (the first one).
        if summaries.is_empty() {
            if let Some(path) = &args.csv {
                if let Err(e) = log.write_csv(path) {
                    eprintln!("error: --csv {}: {e}", path.display());
                    return ExitCode::from(1);
                }
            }
            if let Some(path) = &args.plot {
                if let Err(e) = report::plot_run(&log, &summary, path) {
                    eprintln!("error: --plot {}: {e}", path.display());
                    return ExitCode::from(1);
                }
            }
        }
        summaries.push(summary);
    }
    if args.json {
        let value = if args.compare {
            serde_json::json!({ "runs": summaries })
        } else {
            serde_json::to_value(&summaries[0]).expect("summary serialises")
        };
        println!("{value}");
    } else if args.compare {
        print!("{}", report::table1(&summaries));
    } else {
        print!("{}", report::text_summary(&summaries[0]));
    }
    if summaries.iter().any(|s| s.stats.diverged) {
        for s in summaries.iter().filter(|s| s.stats.diverged) {
            eprintln!(
                "diverged: {:?} controller, {:?} plant: {}",
                s.controller,
                s.plant,
                s.stats.divergence.as_deref().unwrap_or("")
            );
        }
        return ExitCode::from(3);
    }
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return match e.kind() {
                clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion => {
                    ExitCode::SUCCESS
                }
                _ => ExitCode::from(2),
            };
        }
    };
    match cli.command {
        Command::Scenario(args) => run_scenario(args),
    }
}
