//! The arguments of a `sitl` (and `hil`) session and where they place each vehicle: its
//! sysid, home, links and files.

use crate::flight_args::SensingArgs;
use clap::Args;
use sim_bridge::simulated::battery::BatteryParams;
use sim_bridge::simulated::closed_loop::StateSource;
use sim_bridge::simulated::plant::PlantKind;
use sim_bridge::sitl::links::{self, LinkSpec};
use sim_bridge::sitl::pacing::Speed;
use sim_bridge::sitl::session::{Console, SitlOptions, WebSpec};
use sim_bridge::vehicle::FaultEvent;
use smh_firmware::node::GeoOrigin;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct SitlArgs {
    /// Plant: the paper's model or the rigid-body model with servo lag.
    #[arg(long, value_enum, default_value = "paper")]
    pub plant: PlantKind,
    /// Simulation speed: N times real time (e.g. 1, 10, 0.5) or `max`.
    #[arg(long, default_value = "1")]
    pub speed: Speed,
    /// The simulated flight battery, KEY=VALUE (repeatable) over a 3S 2,200 mAh LiPo: cells,
    /// capacity_mah, r_internal_ohm, hover_power_w, avionics_w, initial_pct, min_pct (the
    /// charge it stops draining at, PX4's SIM_BAT_MIN_PCT: 50); `none` for no battery.
    #[arg(long, value_name = "KEY=VALUE")]
    pub battery: Vec<String>,
    /// GCS link, replacing the default 18570 -> 127.0.0.1:14550. Forms: BIND_PORT:HOST:PORT,
    /// BIND_PORT (learned peers only), BIND_ADDR:PORT,REMOTE_ADDR:PORT.
    #[arg(long, value_name = "SPEC")]
    pub gcs: Option<String>,
    /// API link, replacing the default 14580 -> 127.0.0.1:14540 (same forms as --gcs).
    #[arg(long, value_name = "SPEC")]
    pub api: Option<String>,
    /// An extra link (repeatable; same forms as --gcs).
    #[arg(long, value_name = "SPEC")]
    pub udp: Vec<String>,
    /// Address the links bind to (default 127.0.0.1; 0.0.0.0 to accept other hosts).
    #[arg(long, value_name = "ADDR")]
    pub bind: Option<String>,
    /// Write sitl.tlog (every MAVLink frame in and out) and sitl.csv (true state, reference,
    /// command at the controller rate) into this folder (DIR/<sysid>/ with --instances).
    #[arg(long, value_name = "DIR")]
    pub log: Option<PathBuf>,
    /// Draw the flight into this SVG at exit (FILE-<sysid>.svg with --instances).
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// No status line or log lines (errors only).
    #[arg(long)]
    pub quiet: bool,
    /// Stop after this many simulated seconds (default: run until Ctrl-C).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// MAVLink system id of the vehicle (1-254).
    #[arg(long, default_value_t = 1)]
    pub sysid: u8,
    /// Home (the local origin) as LAT,LON,ALT in degrees and metres AMSL.
    #[arg(long, value_name = "LAT,LON,ALT", value_parser = parse_home)]
    pub home: Option<GeoOrigin>,
    /// Print a JSON report at exit (speed reached, datagram counts).
    #[arg(long)]
    pub json: bool,
    /// Keep the vehicle's parameters, mission/fence/rally plans and flight logs in this folder
    /// across restarts (params.bin, plans.bin, log/; created if missing; DIR/<sysid>/ with
    /// --instances; the MAVLink FTP root) [sitl default: ./sitl-data]. sitl only: a HIL board
    /// keeps its own.
    #[arg(long, value_name = "DIR")]
    pub data_dir: Option<PathBuf>,
    /// Keep nothing: no data directory, no flight log (every run starts from the defaults).
    #[arg(long, conflicts_with = "data_dir")]
    pub no_data_dir: bool,
    /// Serve the live view in the browser here (instance i of --instances on port + i; port 0:
    /// any free port) [default: 127.0.0.1:8080; a default port that is taken is a warning,
    /// one given here an error]
    #[arg(long, value_name = "ADDR:PORT")]
    pub web: Option<std::net::SocketAddr>,
    /// No web view.
    #[arg(long, conflicts_with = "web")]
    pub no_web: bool,
    /// Fly N vehicles in one lockstep session, PX4 multi-instance style: instance i (0-based)
    /// is sysid --sysid + i, binds GCS 18570+i -> 14550 and API 14580+i -> 14540+i (with
    /// --gcs/--api/--udp: bind port + i, API and --udp remote port + i). sitl only.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub instances: u32,
    /// Start offset between consecutive instances [m East]: instance i's home is i*M East of
    /// --home (each flies in its own local frame from its own home) [default: 3, as PX4's
    /// gazebo-classic sitl_multiple_run.sh spaces its vehicles].
    #[arg(long, value_name = "M", allow_negative_numbers = true)]
    pub spacing: Option<f64>,
    /// The home of one instance relative to --home, NORTH,EAST [m]; give it once per
    /// instance, in order (replaces --spacing).
    #[arg(long, value_name = "NORTH,EAST", allow_hyphen_values = true, value_parser = parse_offset)]
    pub offset: Vec<(f64, f64)>,
    /// Inject a failure at a simulated time, UNIT:TYPE[:INSTANCE]@SECONDS in PX4's `failure`
    /// vocabulary (repeatable), e.g. gps:off@12, motor:off:1@5, servo:stuck:2@20, vio:ok@30.
    /// As the operator: SYS_FAILURE_EN is not needed. sitl only.
    #[arg(long = "fault", value_name = "UNIT:TYPE[:I]@S", value_parser = FaultEvent::parse)]
    pub faults: Vec<FaultEvent>,
    #[command(flatten)]
    pub sensing: SensingArgs,
}

/// Default East spacing of the instances [m].
pub const DEFAULT_SPACING_M: f64 = 3.0;

pub fn parse_offset(s: &str) -> Result<(f64, f64), String> {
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
pub struct InstancePlan {
    pub sysid: u8,
    pub web: Option<WebSpec>,
    pub home: GeoOrigin,
    pub links: Vec<LinkSpec>,
    pub log_dir: Option<PathBuf>,
    pub plot: Option<PathBuf>,
    pub sensor_seed: u64,
}

/// The sysids of the instances: --sysid, --sysid + 1, ... (all within 1-254).
pub fn instance_sysids(args: &SitlArgs) -> Result<Vec<u8>, String> {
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
pub fn instance_dir(dir: &Path, sysid: u8, several: bool) -> PathBuf {
    if several {
        dir.join(sysid.to_string())
    } else {
        dir.to_path_buf()
    }
}

/// Where each instance is: its links (PX4's port rule), its home (offset from --home), its
/// logs (one subfolder per sysid when there are several).
pub fn instance_plans(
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
            web: web_spec(args, i)?,
        });
    }
    Ok(plans)
}

/// The default web view (loopback, as PX4 and ArduPilot keep their consoles).
pub const DEFAULT_WEB: &str = "127.0.0.1:8080";

/// Instance `i`'s web view: `--web` or the default, port + i (0 stays 0: any free port).
fn web_spec(args: &SitlArgs, i: usize) -> Result<Option<WebSpec>, String> {
    if args.no_web {
        return Ok(None);
    }
    let (mut addr, required) = match args.web {
        Some(a) => (a, true),
        None => (DEFAULT_WEB.parse().expect("a valid address"), false),
    };
    if addr.port() != 0 {
        let port = addr.port() as usize + i;
        let port =
            u16::try_from(port).map_err(|_| format!("--web: port {port} for instance {i}"))?;
        addr.set_port(port);
    }
    Ok(Some(WebSpec { addr, required }))
}

pub fn parse_home(s: &str) -> Result<GeoOrigin, String> {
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

/// The vehicles of a session and its common options, from the arguments; the error names the
/// argument. The links, logs, plot and seed of [`SitlOptions`] are left to each vehicle's plan.
pub fn plan_session(args: &SitlArgs) -> Result<(Vec<InstancePlan>, SitlOptions), String> {
    let bind_ip = match args.bind.as_deref().map(links::parse_bind_ip).transpose() {
        Ok(ip) => ip.unwrap_or(links::DEFAULT_BIND_IP),
        Err(e) => return Err(format!("--bind: {e}")),
    };
    let link = |name: &str, spec: &Option<String>, default: LinkSpec| match spec {
        Some(s) => LinkSpec::parse(name, s, bind_ip).map_err(|e| format!("--{name}: {e}")),
        None => Ok(default),
    };
    let mut specs = vec![
        link("gcs", &args.gcs, LinkSpec::gcs(bind_ip))?,
        link("api", &args.api, LinkSpec::api(bind_ip))?,
    ];
    for (i, u) in args.udp.iter().enumerate() {
        let l = LinkSpec::parse(format!("udp{}", i + 1), u, bind_ip);
        specs.push(l.map_err(|e| format!("--udp: {e}"))?);
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(format!(
                "--duration must be a positive number of seconds, got {d}"
            ));
        }
    }
    let plans = instance_plans(args, &specs, args.home.unwrap_or_default())?;
    let opts = SitlOptions {
        state: args.sensing.source(StateSource::Estimated),
        sensors: args.sensing.profile()?,
        plant: args.plant,
        speed: args.speed,
        console: if args.quiet {
            Console::Quiet
        } else {
            Console::Auto
        },
        duration_s: args.duration,
        plant_dt_s: 0.001,
        faults: args.faults.clone(),
        battery: BatteryParams::from_args(&args.battery).map_err(|e| format!("--battery: {e}"))?,
    };
    Ok((plans, opts))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use sim_bridge::sitl::links::DEFAULT_BIND_IP;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        sitl: SitlArgs,
    }

    fn args(flags: &[&str]) -> Result<SitlArgs, String> {
        let argv = std::iter::once("sitl").chain(flags.iter().copied());
        Cli::try_parse_from(argv)
            .map(|c| c.sitl)
            .map_err(|e| e.to_string())
    }

    fn plans(flags: &[&str]) -> Result<Vec<InstancePlan>, String> {
        let links = [
            LinkSpec::gcs(DEFAULT_BIND_IP),
            LinkSpec::api(DEFAULT_BIND_IP),
        ];
        instance_plans(&args(flags)?, &links, GeoOrigin::default())
    }

    #[test]
    fn faults_parse_in_px4_vocabulary_and_bad_ones_name_what_is_wrong() {
        let a = args(&["--fault", "gps:off@12", "--fault", "motor:off:2@5.5"]).unwrap();
        assert_eq!(a.faults.len(), 2);
        assert_eq!(a.faults[0].at_us, 12_000_000);
        assert_eq!(a.faults[1].at_us, 5_500_000);
        assert_eq!(a.faults[1].injection.mask, 0b10);
        for (bad, says) in [
            ("gps:off", "UNIT:TYPE"),
            ("lidar:off@1", "unknown unit `lidar`"),
            ("gps:broken@1", "unknown type `broken`"),
            ("servo:off@1", "not a failure this vehicle simulates"),
            ("motor:off:3@1", "no instance 3"),
            ("gps:off@-1", "seconds >= 0"),
            ("gps:off@nan", "seconds >= 0"),
        ] {
            let e = args(&["--fault", bad]).err().expect(bad);
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn sysids_follow_the_first_and_stay_within_mavlink_ids() {
        assert_eq!(instance_sysids(&args(&[]).unwrap()), Ok(vec![1]));
        let three = args(&["--sysid", "7", "--instances", "3"]).unwrap();
        assert_eq!(instance_sysids(&three), Ok(vec![7, 8, 9]));
        for bad in [
            &["--sysid", "0"][..],
            &["--sysid", "255"],
            &["--instances", "0"],
            &["--sysid", "250", "--instances", "6"],
        ] {
            assert!(instance_sysids(&args(bad).unwrap()).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn one_vehicle_keeps_the_given_links_home_and_files() {
        let p = plans(&["--log", "logs", "--plot", "run.svg", "--sensor-seed", "5"]).unwrap();
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].sysid, 1);
        assert_eq!(p[0].home, GeoOrigin::default());
        assert_eq!(p[0].log_dir.as_deref(), Some(Path::new("logs")));
        assert_eq!(p[0].plot.as_deref(), Some(Path::new("run.svg")));
        assert_eq!(p[0].sensor_seed, 5);
        assert_eq!(p[0].links.len(), 2);
    }

    #[test]
    fn several_vehicles_get_their_own_folders_plots_seeds_and_homes() {
        let p = plans(&["--instances", "2", "--log", "logs", "--plot", "run.svg"]).unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(p[1].sysid, 2);
        assert_eq!(p[0].log_dir.as_deref(), Some(Path::new("logs/1")));
        assert_eq!(p[1].log_dir.as_deref(), Some(Path::new("logs/2")));
        assert_eq!(p[1].plot.as_deref(), Some(Path::new("run-2.svg")));
        assert_eq!(p[1].sensor_seed, 2);
        // The default spacing puts the second vehicle 3 m East of the first.
        assert_eq!(p[0].home.lat_e7, p[1].home.lat_e7);
        assert!(p[1].home.lon_e7 > p[0].home.lon_e7);
        assert_eq!(instance_dir(Path::new("d"), 4, false), Path::new("d"));
    }

    #[test]
    fn offsets_are_one_per_vehicle_and_exclude_spacing() {
        let p = plans(&["--instances", "2", "--offset", "10,0", "--offset", "0,-5"]).unwrap();
        assert!(p[0].home.lat_e7 > p[1].home.lat_e7);
        assert!(p[1].home.lon_e7 < GeoOrigin::default().lon_e7);
        assert!(plans(&["--instances", "2", "--offset", "1,1"]).is_err());
        let both = ["--instances", "1", "--offset", "1,1", "--spacing", "2"];
        assert!(plans(&both).is_err());
        assert!(plans(&["--spacing", "1e9"]).is_err());
    }

    #[test]
    fn offsets_and_homes_parse_and_are_range_checked() {
        assert_eq!(parse_offset("1.5, -2"), Ok((1.5, -2.0)));
        assert!(parse_offset("1").is_err());
        assert!(parse_offset("1,x").is_err());
        assert!(parse_offset("1,1e6").is_err());
        let h = parse_home("47.397742,8.545594,488").unwrap();
        assert_eq!(
            (h.lat_e7, h.lon_e7, h.alt_mm),
            (473_977_420, 85_455_940, 488_000)
        );
        assert!(parse_home("91,0,0").is_err());
        assert!(parse_home("0,0").is_err());
        assert!(parse_home("0,0,nan").is_err());
    }

    #[test]
    fn a_session_plan_checks_links_duration_and_sensors_naming_the_flag() {
        let (plans, opts) =
            plan_session(&args(&["--udp", "14600", "--duration", "2"]).unwrap()).expect("plan");
        assert_eq!(plans[0].links.len(), 3);
        assert_eq!(opts.duration_s, Some(2.0));
        assert_eq!(opts.state, StateSource::Estimated);
        for (flags, start) in [
            (&["--bind", "nowhere"][..], "--bind: "),
            (&["--gcs", "x:y"], "--gcs: "),
            (&["--udp", "x:y"], "--udp: "),
            (&["--duration", "-1"], "--duration must be"),
            (&["--sensor", "imu.nope=1"], "--sensor imu.nope=1: "),
        ] {
            let e = plan_session(&args(flags).unwrap()).err().expect("refused");
            assert!(e.starts_with(start), "{flags:?}: {e}");
        }
    }
}
