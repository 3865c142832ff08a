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
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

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
    /// command at the controller rate) into this folder.
    #[arg(long, value_name = "DIR")]
    log: Option<PathBuf>,
    /// Draw the flight into this SVG at exit.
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
    /// restarts (params.bin, plans.bin; created if missing). sitl only: a HIL board keeps its own.
    #[arg(long, value_name = "DIR")]
    data_dir: Option<PathBuf>,
    #[command(flatten)]
    sensing: SensingArgs,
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
    let (sysid, home) = (args.sysid, args.home.unwrap_or_default());
    let source = args.sensing.source(StateSource::Estimated);
    // The data directory is opened (created) before anything starts; loaded into the node
    // when it is built, before the links open; saved by the vehicle (store.rs).
    let data = match &args.data_dir {
        Some(dir) => match FileStorage::open(dir) {
            Ok(s) => Some(DataDir::new(s)),
            Err(e) => return usage_error(&format!("--data-dir {}: {e}", dir.display())),
        },
        None => None,
    };
    let verbose = !args.quiet;
    run_session(args, move |settings| {
        let vehicle = InProcess::with_state(sysid, home, settings, source);
        Ok(match data {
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
    run_session(args.session, move |_| {
        HilVehicle::open(&target).map(|mut v| {
            v.set_reply_timeout(timeout);
            v.set_state_source(source, GeoOrigin::default());
            Box::new(v) as Box<dyn Vehicle>
        })
    })
}

fn run_session(
    args: SitlArgs,
    make_vehicle: impl FnOnce(Settings) -> Result<Box<dyn Vehicle>, String>,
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
    if args.sysid == 0 || args.sysid == 255 {
        return usage_error(&format!("--sysid must be 1-254, got {}", args.sysid));
    }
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
    let opts = SitlOptions {
        state,
        sensors,
        sensor_seed: args.sensing.sensor_seed,
        plant: args.plant,
        speed: args.speed,
        links: specs,
        log_dir: args.log,
        plot: args.plot,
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
    let mut vehicle = match make_vehicle(settings) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    if !args.quiet {
        print_connect_help(&opts);
    }
    match session::run(&opts, vehicle.as_mut(), &stop) {
        Ok(report) => {
            if args.json {
                println!(
                    "{}",
                    serde_json::to_string(&report).expect("report serialises")
                );
            } else if !args.quiet {
                println!(
                    "stopped: {:.1} s simulated in {:.1} s ({:.1}x real time), {} datagrams in, {} out",
                    report.sim_seconds, report.wall_seconds, report.achieved_speed, report.datagrams_in, report.datagrams_out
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

fn print_connect_help(opts: &SitlOptions) {
    println!(
        "SMH SITL: {:?} plant, speed {}, vehicle compid 1 (PX4 flavour)",
        opts.plant, opts.speed
    );
    for l in &opts.links {
        println!("  link {l}");
    }
    println!("Connect with:");
    println!("  pymavlink : mavutil.mavlink_connection('udpin:0.0.0.0:14540')");
    println!("  MAVSDK    : System().connect(system_address='udpin://0.0.0.0:14540')");
    println!("  MAVProxy  : mavproxy.py --master=udpin:0.0.0.0:14550");
    println!("  QGC       : listens on 14550 by default");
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
    #[command(flatten)]
    sensing: SensingArgs,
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

fn spec_from(args: &ScenarioArgs, controller: ControllerKind) -> Result<RunSpec, String> {
    let mut spec = RunSpec::paper(args.scenario);
    spec.state = args.sensing.source(StateSource::Truth);
    spec.sensors = args.sensing.profile()?;
    spec.sensor_seed = args.sensing.sensor_seed;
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
    spec.noise = SensorNoise {
        pos_m: args.noise,
        vel_m_s: args.noise,
        angle_rad: args.noise * 0.1,
        rate_rad_s: args.noise * 0.1,
        seed: args.seed,
    };
    Ok(spec)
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
        let spec = match spec_from(&args, c) {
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
