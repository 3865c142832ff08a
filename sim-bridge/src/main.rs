//! `sim-bridge`: the SMH simulator's command line.

use clap::{Args, Parser, Subcommand};
use sim_bridge::closed_loop::{SensorsKind, StateSource};
use sim_bridge::hil::{HilTarget, HilVehicle};
use sim_bridge::report;
use sim_bridge::scenario::{
    self, ControllerKind, DecouplingKind, DisturbanceStep, PlantKind, RunSpec, ScenarioKind,
    SensorNoise,
};
use sim_bridge::sensors::SensorProfile;
use sim_bridge::sitl::links::{self, LinkSpec};
use sim_bridge::sitl::pacing::Speed;
use sim_bridge::sitl::session::{self, Console, SitlOptions};
use sim_bridge::sitl::store::{DataDir, FileStorage, PersistentVehicle};
use sim_bridge::sitl::vehicle::{InProcess, Vehicle};
use smh_firmware::node::GeoOrigin;
use smh_firmware::params::Settings;
use smh_firmware::Decoupling;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

mod sweep_cli;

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
    /// Software in the loop: the simulated SMH with the firmware's flight controller, over
    /// MAVLink/UDP for MAVSDK, pymavlink, MAVProxy and ground stations (PX4 SITL ports).
    Sitl(SitlArgs),
    /// Hardware in the loop: the same session with the flight controller on a serial line (a
    /// board, or the Cortex-M4F image under QEMU); the plant stays here, in lockstep.
    Hil(HilArgs),
    /// Fly a test mission closed loop over MAVLink (in-process firmware, lockstep plant) and
    /// report the tracking RMSE and the closest approach to each waypoint.
    Mission(MissionArgs),
    /// Monte-Carlo robustness sweeps: many scenario runs over distributions or grids of the
    /// model, disturbance, noise and gains, on all cores; `sweep merge` joins shards.
    Sweep(sweep_cli::SweepArgs),
    /// Flight-log tools for tlogs (the SITL's --log, MAVProxy's, QGC's): stats, dump, plot.
    Log(sim_bridge::logtool::LogArgs),
}

/// What the flight controller flies on, and the simulated sensors.
#[derive(Args, Clone)]
struct SensingArgs {
    /// State source: the on-board estimator on simulated sensors, or the plant's truth
    /// [default: estimated for sitl and hil, truth for scenario and mission].
    #[arg(long, value_enum)]
    state: Option<StateSource>,
    /// Sensor profile (with --state estimated): motion capture or GNSS + baro + magnetometer.
    #[arg(long, value_enum, default_value = "mocap")]
    sensors: SensorsKind,
    /// A sensor profile file (TOML) replacing --sensors (see tools/sensors/).
    #[arg(long, value_name = "FILE.toml")]
    sensor_file: Option<PathBuf>,
    /// Override one sensor parameter, KEY=VALUE (repeatable), e.g. mocap.latency_us=20000,
    /// imu.gyro_noise_density=1e-4, faults.dropout=20:1 (START_S:DURATION_S).
    #[arg(long = "sensor", value_name = "KEY=VALUE")]
    sensor_overrides: Vec<String>,
    /// Seed of the simulated sensors.
    #[arg(long, default_value_t = 1)]
    sensor_seed: u64,
}

impl SensingArgs {
    fn source(&self, default: StateSource) -> StateSource {
        self.state.unwrap_or(default)
    }

    /// The sensor profile the arguments describe; the error names the argument.
    fn profile(&self) -> Result<SensorProfile, String> {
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

#[derive(Args)]
struct MissionArgs {
    /// Which mission: a 20 m square or a zig-zag.
    #[arg(value_enum)]
    mission: sim_bridge::mission_report::MissionKind,
    /// How: the smooth AUTO.MISSION path, the PX4-style chain of OFFBOARD steps, or both.
    #[arg(long, value_enum)]
    mode: Option<sim_bridge::mission_report::FlyMode>,
    /// Plant: the paper's model or the rigid-body model with servo lag.
    #[arg(long, value_enum, default_value = "paper")]
    plant: PlantKind,
    /// Acceptance radius of every waypoint [m] (how far a corner may be cut).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    acceptance_radius: f64,
    /// Print one JSON object per flight instead of the table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    sensing: SensingArgs,
}

#[derive(Args)]
struct HilArgs {
    /// Serial device of the board (a real UART or a pseudo-terminal).
    #[arg(
        long,
        value_name = "PATH",
        conflicts_with = "qemu",
        required_unless_present = "qemu"
    )]
    serial: Option<String>,
    /// Baud rate of --serial.
    #[arg(long, default_value_t = 921_600, requires = "serial")]
    baud: u32,
    /// Start QEMU with this image [default: the --board's image tools/build-board.sh builds].
    #[arg(long, value_name = "IMAGE", num_args = 0..=1)]
    qemu: Option<Option<PathBuf>>,
    /// The board QEMU emulates (mps2-an386: QEMU mps2-an386; stm32f405: QEMU netduinoplus2)
    /// [default: mps2-an386].
    #[arg(long, value_enum)]
    board: Option<sim_bridge::hil::HilBoard>,
    /// Wall-clock limit for the firmware's answer to one lockstep tick [ms].
    #[arg(long, value_name = "MS", default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    reply_timeout: u64,
    #[command(flatten)]
    session: SitlArgs,
}

#[derive(Args)]
struct SitlArgs {
    /// Plant: the paper's model or the rigid-body model with servo lag.
    #[arg(long, value_enum, default_value = "paper")]
    plant: PlantKind,
    /// Simulation speed: N times real time (e.g. 1, 10, 0.5) or `max`.
    #[arg(long, default_value = "1")]
    speed: Speed,
    /// GCS link, replacing the default 18570 -> 127.0.0.1:14550. Forms: BIND_PORT:HOST:PORT,
    /// BIND_PORT (learned peers only), BIND_ADDR:PORT,REMOTE_ADDR:PORT.
    #[arg(long, value_name = "SPEC")]
    gcs: Option<String>,
    /// API link, replacing the default 14580 -> 127.0.0.1:14540 (same forms as --gcs).
    #[arg(long, value_name = "SPEC")]
    api: Option<String>,
    /// An extra link (repeatable; same forms as --gcs).
    #[arg(long, value_name = "SPEC")]
    udp: Vec<String>,
    /// Address the links bind to (default 127.0.0.1; 0.0.0.0 to accept other hosts).
    #[arg(long, value_name = "ADDR")]
    bind: Option<String>,
    /// Write sitl.tlog (every MAVLink frame in and out) and sitl.csv (true state, reference,
    /// command at the controller rate) into this folder (DIR/<sysid>/ with --instances).
    #[arg(long, value_name = "DIR")]
    log: Option<PathBuf>,
    /// Draw the flight into this SVG at exit (FILE-<sysid>.svg with --instances).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    /// No status line or log lines (errors only).
    #[arg(long)]
    quiet: bool,
    /// Stop after this many simulated seconds (default: run until Ctrl-C).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// MAVLink system id of the vehicle (1-254).
    #[arg(long, default_value_t = 1)]
    sysid: u8,
    /// Home (the local origin) as LAT,LON,ALT in degrees and metres AMSL.
    #[arg(long, value_name = "LAT,LON,ALT", value_parser = parse_home)]
    home: Option<GeoOrigin>,
    /// Print a JSON report at exit (speed reached, datagram counts).
    #[arg(long)]
    json: bool,
    /// Keep the vehicle's parameters and mission/fence/rally plans in this folder across
    /// restarts (params.bin, plans.bin; created if missing; DIR/<sysid>/ with --instances).
    /// sitl only: a HIL board keeps its own.
    #[arg(long, value_name = "DIR")]
    data_dir: Option<PathBuf>,
    /// Fly N vehicles in one lockstep session, PX4 multi-instance style: instance i (0-based)
    /// is sysid --sysid + i, binds GCS 18570+i -> 14550 and API 14580+i -> 14540+i (with
    /// --gcs/--api/--udp: bind port + i, API and --udp remote port + i). sitl only.
    #[arg(long, value_name = "N", default_value_t = 1)]
    instances: u32,
    /// Start offset between consecutive instances [m East]: instance i's home is i*M East of
    /// --home (each flies in its own local frame from its own home) [default: 3, as PX4's
    /// gazebo-classic sitl_multiple_run.sh spaces its vehicles].
    #[arg(long, value_name = "M", allow_negative_numbers = true)]
    spacing: Option<f64>,
    /// The home of one instance relative to --home, NORTH,EAST [m]; give it once per
    /// instance, in order (replaces --spacing).
    #[arg(long, value_name = "NORTH,EAST", allow_hyphen_values = true, value_parser = parse_offset)]
    offset: Vec<(f64, f64)>,
    #[command(flatten)]
    sensing: SensingArgs,
}

/// Default East spacing of the instances [m].
const DEFAULT_SPACING_M: f64 = 3.0;

fn parse_offset(s: &str) -> Result<(f64, f64), String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [n, e] = parts[..] else {
        return Err(format!("expected NORTH,EAST in metres, got `{s}`"));
    };
    let num = |v: &str| {
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && x.abs() <= 100_000.0)
            .ok_or(format!("`{v}` is not a number of metres within 100 km"))
    };
    Ok((num(n)?, num(e)?))
}

/// One vehicle of a `sitl` session as the command line places it.
struct InstancePlan {
    sysid: u8,
    home: GeoOrigin,
    links: Vec<LinkSpec>,
    log_dir: Option<PathBuf>,
    plot: Option<PathBuf>,
    sensor_seed: u64,
}

/// The sysids of the instances: --sysid, --sysid + 1, ... (all within 1-254).
fn instance_sysids(args: &SitlArgs) -> Result<Vec<u8>, String> {
    if args.sysid == 0 || args.sysid == 255 {
        return Err(format!("--sysid must be 1-254, got {}", args.sysid));
    }
    let n = args.instances;
    if n == 0 {
        return Err("--instances must be at least 1, got 0".into());
    }
    let last = args.sysid as u32 + n - 1;
    if last > 254 {
        return Err(format!(
            "--instances {n} from --sysid {} needs sysids up to {last}: MAVLink system ids end at 254",
            args.sysid
        ));
    }
    Ok((args.sysid..=last as u8).collect())
}

/// A vehicle's folder of `dir` (logs, data): `dir` itself, or `dir/<sysid>` when there are
/// several vehicles.
fn instance_dir(dir: &Path, sysid: u8, several: bool) -> PathBuf {
    if several {
        dir.join(sysid.to_string())
    } else {
        dir.to_path_buf()
    }
}

/// Where each instance is: its links (PX4's port rule), its home (offset from --home), its
/// logs (one subfolder per sysid when there are several).
fn instance_plans(
    args: &SitlArgs,
    base_links: &[LinkSpec],
    base_home: GeoOrigin,
) -> Result<Vec<InstancePlan>, String> {
    let sysids = instance_sysids(args)?;
    let several = sysids.len() > 1;
    if !args.offset.is_empty() {
        if args.spacing.is_some() {
            return Err("--offset and --spacing both place the instances: give one".into());
        }
        if args.offset.len() != sysids.len() {
            return Err(format!(
                "--offset given {} times for --instances {}: give it once per instance",
                args.offset.len(),
                sysids.len()
            ));
        }
    }
    let spacing = args.spacing.unwrap_or(DEFAULT_SPACING_M);
    if !(spacing.is_finite() && spacing.abs() <= 10_000.0) {
        return Err(format!(
            "--spacing must be a number of metres within 10 km, got {spacing}"
        ));
    }
    let mut plans = Vec::with_capacity(sysids.len());
    for (i, &sysid) in sysids.iter().enumerate() {
        let mut links = Vec::with_capacity(base_links.len());
        for (k, l) in base_links.iter().enumerate() {
            // Link 0 is the GCS link: every vehicle reports to the one ground station.
            let shifted = l.for_instance(i as u16, k != 0).map_err(|e| {
                let arg = match k {
                    0 => "--gcs".to_string(),
                    1 => "--api".to_string(),
                    _ => "--udp".to_string(),
                };
                format!("{arg} with --instances {}: {e}", sysids.len())
            })?;
            links.push(shifted);
        }
        let (north, east) = match args.offset.get(i) {
            Some(&o) => o,
            None => (0.0, spacing * i as f64),
        };
        let (lat_e7, lon_e7) = base_home.global_from_ned(north as f32, east as f32);
        plans.push(InstancePlan {
            sysid,
            home: GeoOrigin {
                lat_e7,
                lon_e7,
                alt_mm: base_home.alt_mm,
            },
            links,
            log_dir: args.log.as_ref().map(|d| instance_dir(d, sysid, several)),
            plot: args.plot.as_ref().map(|p| {
                if several {
                    let stem = p.file_stem().unwrap_or_default().to_string_lossy();
                    let ext = p.extension().map(|e| format!(".{}", e.to_string_lossy()));
                    p.with_file_name(format!("{stem}-{sysid}{}", ext.unwrap_or_default()))
                } else {
                    p.clone()
                }
            }),
            sensor_seed: args.sensing.sensor_seed.wrapping_add(i as u64),
        });
    }
    Ok(plans)
}

fn parse_home(s: &str) -> Result<GeoOrigin, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [lat, lon, alt] = parts[..] else {
        return Err(format!("expected LAT,LON,ALT, got `{s}`"));
    };
    let num = |v: &str, what: &str| {
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or(format!("{what} `{v}` is not a number"))
    };
    let (lat, lon, alt) = (num(lat, "LAT")?, num(lon, "LON")?, num(alt, "ALT")?);
    if !(-90.0..=90.0).contains(&lat)
        || !(-180.0..=180.0).contains(&lon)
        || !(-500.0..=10_000.0).contains(&alt)
    {
        return Err(format!(
            "`{s}` is out of range (lat within 90, lon within 180, alt -500..10000 m)"
        ));
    }
    Ok(GeoOrigin {
        lat_e7: (lat * 1e7).round() as i32,
        lon_e7: (lon * 1e7).round() as i32,
        alt_mm: (alt * 1000.0).round() as i32,
    })
}

fn run_sitl(args: SitlArgs) -> ExitCode {
    let source = args.sensing.source(StateSource::Estimated);
    let sysids = match instance_sysids(&args) {
        Ok(s) => s,
        Err(e) => return usage_error(&e),
    };
    // The data directories are opened (created) before anything starts; loaded into the node
    // when it is built, before the links open; saved by the vehicle (store.rs). Several
    // vehicles keep theirs in DIR/<sysid>.
    let mut data = Vec::new();
    if let Some(base) = &args.data_dir {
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

fn run_hil(args: HilArgs) -> ExitCode {
    if args.board.is_some() && args.qemu.is_none() {
        return usage_error("--board picks the board QEMU emulates: it needs --qemu");
    }
    let target = match (&args.serial, &args.qemu) {
        (Some(path), _) => HilTarget::Serial {
            path: path.clone(),
            baud: args.baud,
        },
        (None, Some(image)) => HilTarget::Qemu {
            image: image.clone(),
            board: args.board.unwrap_or_default(),
        },
        (None, None) => return usage_error("hil needs --serial PATH or --qemu [IMAGE]"),
    };
    // The board keeps its own parameters (set them over MAVLink, e.g. SMH_DECOUPLING = 1 for
    // the rigid plant); the bridge's settings are for the in-process controller only.
    let timeout = std::time::Duration::from_millis(args.reply_timeout);
    let source = args.session.sensing.source(StateSource::Estimated);
    if args.session.data_dir.is_some() {
        return usage_error(
            "--data-dir is for sitl: with hil the parameters and plans live on the board",
        );
    }
    if args.session.home.is_some() && source == StateSource::Estimated {
        return usage_error(
            "--home with hil: the board keeps its own (default) home; HIL_GPS would disagree",
        );
    }
    if args.session.instances != 1 {
        return usage_error("--instances is for sitl: hil flies the one board on the serial line");
    }
    if args.session.spacing.is_some() || !args.session.offset.is_empty() {
        return usage_error("--spacing/--offset place several sitl vehicles: not for hil");
    }
    run_session(args.session, move |_, _, _| {
        HilVehicle::open(&target).map(|mut v| {
            v.set_reply_timeout(timeout);
            v.set_state_source(source, GeoOrigin::default());
            Box::new(v) as Box<dyn Vehicle>
        })
    })
}

fn run_session(
    args: SitlArgs,
    mut make_vehicle: impl FnMut(usize, &InstancePlan, Settings) -> Result<Box<dyn Vehicle>, String>,
) -> ExitCode {
    let bind_ip = match args.bind.as_deref().map(links::parse_bind_ip).transpose() {
        Ok(ip) => ip.unwrap_or(links::DEFAULT_BIND_IP),
        Err(e) => return usage_error(&format!("--bind: {e}")),
    };
    let link = |name: &str, spec: &Option<String>, default: LinkSpec| match spec {
        Some(s) => LinkSpec::parse(name, s, bind_ip).map_err(|e| format!("--{name}: {e}")),
        None => Ok(default),
    };
    let mut specs = Vec::new();
    for r in [
        link("gcs", &args.gcs, LinkSpec::gcs(bind_ip)),
        link("api", &args.api, LinkSpec::api(bind_ip)),
    ] {
        match r {
            Ok(l) => specs.push(l),
            Err(e) => return usage_error(&e),
        }
    }
    for (i, u) in args.udp.iter().enumerate() {
        match LinkSpec::parse(format!("udp{}", i + 1), u, bind_ip) {
            Ok(l) => specs.push(l),
            Err(e) => return usage_error(&format!("--udp: {e}")),
        }
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return usage_error(&format!(
                "--duration must be a positive number of seconds, got {d}"
            ));
        }
    }
    let plans = match instance_plans(&args, &specs, args.home.unwrap_or_default()) {
        Ok(p) => p,
        Err(e) => return usage_error(&e),
    };
    let mut settings = Settings::default();
    settings.controller.decoupling = match args.plant {
        PlantKind::Paper => Decoupling::Paper,
        PlantKind::Rigid => Decoupling::Body,
    };
    let state = args.sensing.source(StateSource::Estimated);
    let sensors = match args.sensing.profile() {
        Ok(p) => p,
        Err(e) => return usage_error(&e),
    };
    // The session's common options; the links, logs, plot and seed here are the first
    // vehicle's (each member below brings its own).
    let opts = SitlOptions {
        state,
        sensors,
        plant: args.plant,
        speed: args.speed,
        console: if args.quiet {
            Console::Quiet
        } else {
            Console::Auto
        },
        duration_s: args.duration,
        plant_dt_s: 0.001,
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
        })
        .collect();
    match session::run_group(&opts, members, &stop) {
        Ok(reports) => {
            if args.json {
                // One vehicle: its report as it always was; several: the common figures
                // and one report per vehicle, with its sysid.
                let value = match &reports[..] {
                    [one] => serde_json::to_value(one),
                    all => group_json(all, &plans),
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
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

/// The `--json` report of several vehicles: the group's clock figures, then one report per
/// vehicle (the single-vehicle report with its `sysid`).
fn group_json(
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

fn print_connect_help(opts: &SitlOptions, plans: &[InstancePlan]) {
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

#[derive(Args)]
struct ScenarioArgs {
    /// Which scenario: rest-to-rest (paper's A) or helix (paper's B).
    #[arg(value_enum)]
    scenario: ScenarioKind,
    /// Controller: robust (IDA-PBC + PI outer loop) or plain ida-pbc.
    #[arg(long, value_enum, default_value = "robust")]
    controller: ControllerKind,
    #[command(flatten)]
    flight: FlightArgs,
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
    #[command(flatten)]
    sensing: SensingArgs,
}

/// The options of one flight that `scenario` and `sweep` share.
#[derive(Args, Clone)]
struct FlightArgs {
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
    Ok(Disturbance::Step(DisturbanceStep::uniform(value, start_s)))
}

fn spec_from(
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
    Ok(spec)
}

fn usage_error(msg: &str) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(2)
}

fn run_scenario(args: ScenarioArgs) -> ExitCode {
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
        Command::Sitl(args) => run_sitl(args),
        Command::Hil(args) => run_hil(args),
        Command::Mission(args) => run_mission(args),
        Command::Sweep(args) => sweep_cli::run(args),
        Command::Log(args) => sim_bridge::logtool::run(&args),
    }
}

fn run_mission(args: MissionArgs) -> ExitCode {
    use sim_bridge::mission_report::{fly_mission, FlyMode};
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
