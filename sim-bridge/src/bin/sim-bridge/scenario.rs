//! `sim-bridge scenario`: one of the paper's scenarios, closed loop, and its figures.

use crate::flight_args::{spec_from, FlightArgs, SensingArgs};
use crate::usage::usage_error;
use clap::Args;
use sim_bridge::runs::report;
use sim_bridge::runs::scenario::{self, ControllerKind, ScenarioKind};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct ScenarioArgs {
    /// Which scenario: rest-to-rest (paper's A) or helix (paper's B).
    #[arg(value_enum)]
    pub scenario: ScenarioKind,
    /// Controller: robust (IDA-PBC + PI outer loop) or plain ida-pbc.
    #[arg(long, value_enum, default_value = "robust")]
    pub controller: ControllerKind,
    #[command(flatten)]
    pub flight: FlightArgs,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write every controller tick (time, state, reference, command) to this CSV file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Draw the paper's figure panels (states, inputs, top view) into this SVG file.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Print exactly one JSON object with the run's figures.
    #[arg(long)]
    pub json: bool,
    /// Run both controllers and print Table 1's layout with the paper's numbers beside ours.
    #[arg(long)]
    pub compare: bool,
    #[command(flatten)]
    pub sensing: SensingArgs,
}

pub fn run_scenario(args: ScenarioArgs) -> ExitCode {
    let controllers: &[ControllerKind] = if args.compare {
        &[ControllerKind::Robust, ControllerKind::IdaPbc]
    } else {
        &[args.controller]
    };
    let mut summaries = Vec::new();
    for &c in controllers {
        let spec = match spec_from(args.scenario, &args.flight, &args.sensing, c, args.seed) {
            Ok(s) => s,
            Err(e) => return usage_error(&e),
        };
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
                if let Err(e) = report::plot_run(&log, &report::run_title(&summary), path) {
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
