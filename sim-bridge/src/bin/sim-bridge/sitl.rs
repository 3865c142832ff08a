//! `sim-bridge sitl`: the session of in-process vehicles, and the session loop `hil` shares.

use crate::sitl_args::{instance_dir, instance_sysids, plan_session, InstancePlan, SitlArgs};
use crate::usage::usage_error;
use sim_bridge::simulated::closed_loop::StateSource;
use sim_bridge::simulated::plant::PlantKind;
use sim_bridge::sitl::session::{self, SitlOptions};
use sim_bridge::sitl::store::{DataDir, FileStorage, PersistentVehicle};
use sim_bridge::vehicle::{InProcess, Vehicle};
use smh_firmware::params::Settings;
use smh_firmware::Decoupling;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The data directory of a run that names none (relative to the working directory).
pub const DEFAULT_DATA_DIR: &str = "sitl-data";

pub fn run_sitl(args: SitlArgs) -> ExitCode {
    let source = args.sensing.source(StateSource::Estimated);
    let sysids = match instance_sysids(&args) {
        Ok(s) => s,
        Err(e) => return usage_error(&e),
    };
    // The data directories are opened (created) before anything starts; loaded into the node
    // when it is built, before the links open; saved by the vehicle (store.rs). Several
    // vehicles keep theirs in DIR/<sysid>.
    let mut data = Vec::new();
    // As PX4's SITL keeps its parameters and logs in its build folder, a run keeps them here
    // unless told not to.
    let base = match (&args.data_dir, args.no_data_dir) {
        (Some(dir), _) => Some(dir.clone()),
        (None, false) => Some(PathBuf::from(DEFAULT_DATA_DIR)),
        (None, true) => None,
    };
    if let Some(base) = &base {
        for &sysid in &sysids {
            let dir = instance_dir(base, sysid, sysids.len() > 1);
            match FileStorage::open(&dir) {
                Ok(s) => data.push(Some(DataDir::new(s))),
                Err(e) => return usage_error(&format!("--data-dir {}: {e}", dir.display())),
            }
        }
    }
    let verbose = !args.quiet;
    run_session(args, move |i, plan, settings| {
        let vehicle = InProcess::with_state(plan.sysid, plan.home, settings, source);
        Ok(match data.get_mut(i).and_then(Option::take) {
            Some(d) => Box::new(PersistentVehicle::load(vehicle, d, verbose)),
            None => Box::new(vehicle),
        })
    })
}

pub fn run_session(
    args: SitlArgs,
    mut make_vehicle: impl FnMut(usize, &InstancePlan, Settings) -> Result<Box<dyn Vehicle>, String>,
) -> ExitCode {
    let (plans, opts) = match plan_session(&args) {
        Ok(p) => p,
        Err(e) => return usage_error(&e),
    };
    let mut settings = Settings::default();
    settings.controller.decoupling = match args.plant {
        PlantKind::Paper => Decoupling::Paper,
        PlantKind::Rigid => Decoupling::Body,
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed)) {
            eprintln!("warning: no Ctrl-C handler: {e}");
        }
    }
    let mut vehicles = Vec::with_capacity(plans.len());
    for (i, plan) in plans.iter().enumerate() {
        match make_vehicle(i, plan, settings) {
            Ok(v) => vehicles.push(v),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
        }
    }
    if !args.quiet {
        print_connect_help(&opts, &plans);
    }
    let members = vehicles
        .iter_mut()
        .zip(&plans)
        .map(|(v, p)| session::Member {
            vehicle: v.as_mut(),
            links: p.links.clone(),
            log_dir: p.log_dir.clone(),
            plot: p.plot.clone(),
            sensor_seed: p.sensor_seed,
            label: p.sysid.to_string(),
            web: p.web,
        })
        .collect();
    match session::run_group(&opts, members, &stop) {
        Ok(reports) => {
            print_reports(&args, &reports, &plans);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

/// What a session prints at its end: the `--json` report, or one line of totals.
fn print_reports(args: &SitlArgs, reports: &[session::SitlReport], plans: &[InstancePlan]) {
    if args.json {
        // One vehicle: its report as it always was; several: the common figures
        // and one report per vehicle, with its sysid.
        let value = match reports {
            [one] => serde_json::to_value(one),
            all => group_json(all, plans),
        };
        println!("{}", value.expect("report serialises"));
    } else if !args.quiet {
        let (datagrams_in, datagrams_out) = reports.iter().fold((0, 0), |(i, o), r| {
            (i + r.datagrams_in, o + r.datagrams_out)
        });
        let r = &reports[0];
        println!(
            "stopped: {:.1} s simulated in {:.1} s ({:.1}x real time), {} datagrams in, {} out",
            r.sim_seconds, r.wall_seconds, r.achieved_speed, datagrams_in, datagrams_out
        );
    }
}

/// The `--json` report of several vehicles: the group's clock figures, then one report per
/// vehicle (the single-vehicle report with its `sysid`).
pub fn group_json(
    reports: &[session::SitlReport],
    plans: &[InstancePlan],
) -> Result<serde_json::Value, serde_json::Error> {
    let mut vehicles = Vec::with_capacity(reports.len());
    for (r, p) in reports.iter().zip(plans) {
        let mut v = serde_json::to_value(r)?;
        v["sysid"] = p.sysid.into();
        vehicles.push(v);
    }
    let r = &reports[0];
    Ok(serde_json::json!({
        "instances": reports.len(),
        "sim_seconds": r.sim_seconds,
        "wall_seconds": r.wall_seconds,
        "achieved_speed": r.achieved_speed,
        "pacing_lag_events": r.pacing_lag_events,
        "vehicles": vehicles,
    }))
}

pub fn print_connect_help(opts: &SitlOptions, plans: &[InstancePlan]) {
    println!(
        "SMH SITL: {:?} plant, speed {}, vehicle compid 1 (PX4 flavour)",
        opts.plant, opts.speed
    );
    if let [one] = plans {
        for l in &one.links {
            println!("  link {l}");
        }
        println!("Connect with:");
        println!("  pymavlink : mavutil.mavlink_connection('udpin:0.0.0.0:14540')");
        println!("  MAVSDK    : System().connect(system_address='udpin://0.0.0.0:14540')");
        println!("  MAVProxy  : mavproxy.py --master=udpin:0.0.0.0:14550");
        println!("  QGC       : listens on 14550 by default");
    } else {
        println!("{} vehicles:", plans.len());
        for p in plans {
            let (lat, lon) = (p.home.lat_e7 as f64 * 1e-7, p.home.lon_e7 as f64 * 1e-7);
            println!("  sysid {} (home {lat:.7}, {lon:.7}):", p.sysid);
            for l in &p.links {
                println!("    link {l}");
            }
            if let Some(port) = p.links.get(1).and_then(|l| l.remote).map(|r| r.port()) {
                println!(
                    "    MAVSDK: System().connect(system_address='udpin://0.0.0.0:{port}'), \
                     pymavlink: 'udpin:0.0.0.0:{port}'"
                );
            }
        }
        if let Some(port) = plans[0]
            .links
            .first()
            .and_then(|l| l.remote)
            .map(|r| r.port())
        {
            println!(
                "MAVProxy (mavproxy.py --master=udpin:0.0.0.0:{port}) and QGC on {port} see \
                 every vehicle."
            );
        }
    }
    println!("Ctrl-C stops and flushes the logs.");
}
