//! `sim-bridge mission`: a test mission flown closed loop over MAVLink.

use crate::flight_args::SensingArgs;
use crate::usage::usage_error;
use clap::Args;
use sim_bridge::runs::mission_report::{fly_mission, FlyMode, MissionKind};
use sim_bridge::simulated::closed_loop::StateSource;
use sim_bridge::simulated::plant::PlantKind;
use sim_bridge::vehicle::InProcess;
use smh_firmware::node::GeoOrigin;
use smh_firmware::params::Settings;
use smh_firmware::Decoupling;
use std::process::ExitCode;

#[derive(Args)]
pub struct MissionArgs {
    /// Which mission: a 20 m square or a zig-zag.
    #[arg(value_enum)]
    pub mission: MissionKind,
    /// How: the smooth AUTO.MISSION path, the PX4-style chain of OFFBOARD steps, or both.
    #[arg(long, value_enum)]
    pub mode: Option<FlyMode>,
    /// Plant: the paper's model or the rigid-body model with servo lag.
    #[arg(long, value_enum, default_value = "paper")]
    pub plant: PlantKind,
    /// Acceptance radius of every waypoint [m] (how far a corner may be cut).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub acceptance_radius: f64,
    /// Print one JSON object per flight instead of the table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub sensing: SensingArgs,
}

pub fn run_mission(args: MissionArgs) -> ExitCode {
    let r = args.acceptance_radius;
    if !(r.is_finite() && r > 0.0 && r <= 100.0) {
        return usage_error(&format!(
            "--acceptance-radius must be in (0, 100] m, got {r}"
        ));
    }
    let modes = match args.mode {
        Some(m) => vec![m],
        None => vec![FlyMode::Smooth, FlyMode::Steps],
    };
    let mut settings = Settings::default();
    if args.plant == PlantKind::Rigid {
        settings.controller.decoupling = Decoupling::Body;
    }
    let source = args.sensing.source(StateSource::Truth);
    let sensors = match args.sensing.profile() {
        Ok(p) => (source == StateSource::Estimated).then_some((p, args.sensing.sensor_seed)),
        Err(e) => return usage_error(&e),
    };
    for mode in modes {
        let mut vehicle = InProcess::with_state(1, GeoOrigin::default(), settings, source);
        match fly_mission(
            &mut vehicle,
            args.mission,
            mode,
            args.plant,
            r,
            sensors.clone(),
        ) {
            Ok(f) => {
                if args.json {
                    println!("{}", serde_json::to_string(&f).unwrap_or_default());
                } else {
                    println!(
                        "{:?} {:?}: tracking RMSE N {:.4} E {:.4} D {:.4} m (max {:.4}), \
                         largest waypoint distance {:.3} m, closest {:?}, {:.1} s, max speed {:.2} m/s",
                        f.mission,
                        f.mode,
                        f.tracking_rmse_m[0],
                        f.tracking_rmse_m[1],
                        f.tracking_rmse_m[2],
                        f.tracking_max_error_m,
                        f.largest_waypoint_distance_m,
                        f.closest_approach_m
                            .iter()
                            .map(|d| (d * 1000.0).round() / 1000.0)
                            .collect::<Vec<_>>(),
                        f.duration_s,
                        f.max_speed_m_s
                    );
                }
            }
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
        }
    }
    ExitCode::SUCCESS
}
