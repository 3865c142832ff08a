//! `sim-bridge`: the SMH simulator's command line. One module per subcommand; the arguments
//! they share are in `flight_args` and `sitl_args`.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod flight_args;
mod hil;
mod log;
mod mission;
mod scenario;
mod sitl;
mod sitl_args;
mod sweep;
mod usage;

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
    Scenario(scenario::ScenarioArgs),
    /// Software in the loop: the simulated SMH with the firmware's flight controller, over
    /// MAVLink/UDP for MAVSDK, pymavlink, MAVProxy and ground stations (PX4 SITL ports).
    Sitl(sitl_args::SitlArgs),
    /// Hardware in the loop: the same session with the flight controller on a serial line (a
    /// board, or the Cortex-M4F image under QEMU); the plant stays here, in lockstep.
    Hil(hil::HilArgs),
    /// Fly a test mission closed loop over MAVLink (in-process firmware, lockstep plant) and
    /// report the tracking RMSE and the closest approach to each waypoint.
    Mission(mission::MissionArgs),
    /// Monte-Carlo robustness sweeps: many scenario runs over distributions or grids of the
    /// model, disturbance, noise and gains, on all cores; `sweep merge` joins shards.
    Sweep(sweep::SweepArgs),
    /// Flight-log tools for tlogs (the SITL's --log, MAVProxy's, QGC's) and the vehicle's ULogs:
    /// stats, dump, plot.
    Log(log::LogArgs),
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
        Command::Scenario(args) => scenario::run_scenario(args),
        Command::Sitl(args) => sitl::run_sitl(args),
        Command::Hil(args) => hil::run_hil(args),
        Command::Mission(args) => mission::run_mission(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Log(args) => log::run(&args),
    }
}
