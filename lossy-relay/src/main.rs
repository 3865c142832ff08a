//! `lossy-relay`: a seeded UDP relay that drops, duplicates, reorders, delays and corrupts
//! datagrams between one SITL link and one client (see the `lossy_relay` library).
//!
//! Typical use, MAVSDK on `udpin://127.0.0.1:14541` behind the SITL's API link (which binds
//! 14580 and sends to 14540):
//!
//! ```text
//! lossy-relay --listen 127.0.0.1:14540 --vehicle 127.0.0.1:14580 --client 127.0.0.1:14541 \
//!             --loss 0.2 --dup 0.05 --reorder 0.1 --seed 7 --stats relay.json
//! ```

use clap::Parser;
use lossy_relay::{
    parse_addr, parse_remote, Delay, Direction, Impairment, Probability, Relay, RelayConfig,
    RelayStats,
};
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    name = "lossy-relay",
    version,
    about = "Seeded lossy UDP relay between a SITL link and a MAVLink client",
    long_about = "Seeded lossy UDP relay between a SITL link and a MAVLink client.\n\n\
        The SITL sends to --listen (the vehicle side); what arrives goes to --client from the \
        relay's client-side socket (--client-bind), so a client in udpin mode works unchanged \
        and answers to that socket; its datagrams go back to --vehicle from the vehicle side. \
        Probabilities are 0..1 (or 0%..100%); delays are milliseconds, fixed (50) or a \
        uniform range (20-80). The options without a direction apply to both; --to-client-* \
        (vehicle to client) and --to-vehicle-* override them. Decisions are deterministic \
        given the seed and the order of the datagrams of each direction. Counts are printed \
        at exit (SIGTERM, SIGINT, --duration)."
)]
struct Cli {
    /// Vehicle-side address to bind: where the SITL link sends (HOST:PORT or PORT).
    #[arg(long, value_name = "ADDR", value_parser = parse_addr)]
    listen: SocketAddr,
    /// The SITL link's bound address, where the client's datagrams go [default: the last
    /// source heard on --listen].
    #[arg(long, value_name = "ADDR", value_parser = parse_remote)]
    vehicle: Option<SocketAddr>,
    /// The client's address, where the vehicle's datagrams go [default: the last source heard
    /// on --client-bind].
    #[arg(long, value_name = "ADDR", value_parser = parse_remote)]
    client: Option<SocketAddr>,
    /// Client-side address to bind (port 0: any free port).
    #[arg(long, value_name = "ADDR", value_parser = parse_addr, default_value = "127.0.0.1:0")]
    client_bind: SocketAddr,

    /// Loss probability, both directions.
    #[arg(
        long,
        value_name = "P",
        allow_negative_numbers = true,
        default_value = "0"
    )]
    loss: Probability,
    /// Duplicate probability, both directions.
    #[arg(
        long,
        alias = "duplicate",
        value_name = "P",
        allow_negative_numbers = true,
        default_value = "0"
    )]
    dup: Probability,
    /// Reorder probability (hold a datagram back until --reorder-gap later ones passed it),
    /// both directions.
    #[arg(
        long,
        value_name = "P",
        allow_negative_numbers = true,
        default_value = "0"
    )]
    reorder: Probability,
    /// Corrupt probability (flip one random bit), both directions.
    #[arg(
        long,
        value_name = "P",
        allow_negative_numbers = true,
        default_value = "0"
    )]
    corrupt: Probability,
    /// Delay in ms, fixed (50) or uniform (20-80), both directions.
    #[arg(
        long,
        value_name = "MS",
        allow_negative_numbers = true,
        default_value = "0"
    )]
    delay: Delay,
    /// How many later datagrams pass a held-back one.
    #[arg(
        long,
        value_name = "N",
        default_value_t = 1,
        value_parser = clap::value_parser!(u32).range(1..=1000)
    )]
    reorder_gap: u32,
    /// The longest a held-back datagram waits for them [ms].
    #[arg(
        long,
        value_name = "MS",
        allow_negative_numbers = true,
        default_value_t = 100,
        value_parser = clap::value_parser!(u64).range(1..=60_000)
    )]
    reorder_max: u64,

    /// Loss probability, vehicle to client only.
    #[arg(
        long,
        alias = "down-loss",
        value_name = "P",
        allow_negative_numbers = true
    )]
    to_client_loss: Option<Probability>,
    /// Duplicate probability, vehicle to client only.
    #[arg(
        long,
        alias = "down-dup",
        value_name = "P",
        allow_negative_numbers = true
    )]
    to_client_dup: Option<Probability>,
    /// Reorder probability, vehicle to client only.
    #[arg(
        long,
        alias = "down-reorder",
        value_name = "P",
        allow_negative_numbers = true
    )]
    to_client_reorder: Option<Probability>,
    /// Corrupt probability, vehicle to client only.
    #[arg(
        long,
        alias = "down-corrupt",
        value_name = "P",
        allow_negative_numbers = true
    )]
    to_client_corrupt: Option<Probability>,
    /// Delay [ms], vehicle to client only.
    #[arg(
        long,
        alias = "down-delay",
        value_name = "MS",
        allow_negative_numbers = true
    )]
    to_client_delay: Option<Delay>,
    /// Loss probability, client to vehicle only.
    #[arg(
        long,
        alias = "up-loss",
        value_name = "P",
        allow_negative_numbers = true
    )]
    to_vehicle_loss: Option<Probability>,
    /// Duplicate probability, client to vehicle only.
    #[arg(
        long,
        alias = "up-dup",
        value_name = "P",
        allow_negative_numbers = true
    )]
    to_vehicle_dup: Option<Probability>,
    /// Reorder probability, client to vehicle only.
    #[arg(
        long,
        alias = "up-reorder",
        value_name = "P",
        allow_negative_numbers = true
    )]
    to_vehicle_reorder: Option<Probability>,
    /// Corrupt probability, client to vehicle only.
    #[arg(
        long,
        alias = "up-corrupt",
        value_name = "P",
        allow_negative_numbers = true
    )]
    to_vehicle_corrupt: Option<Probability>,
    /// Delay [ms], client to vehicle only.
    #[arg(
        long,
        alias = "up-delay",
        value_name = "MS",
        allow_negative_numbers = true
    )]
    to_vehicle_delay: Option<Delay>,

    /// Seed of both directions' random streams (each direction derives its own).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seed of the to-client stream, overriding the one derived from --seed.
    #[arg(long, value_name = "SEED")]
    to_client_seed: Option<u64>,
    /// Seed of the to-vehicle stream, overriding the one derived from --seed.
    #[arg(long, value_name = "SEED")]
    to_vehicle_seed: Option<u64>,

    /// Write the counts as JSON to FILE at exit.
    #[arg(long, value_name = "FILE")]
    stats: Option<PathBuf>,
    /// Stop by itself after this many seconds.
    #[arg(long, value_name = "SECONDS", value_parser = parse_seconds)]
    duration: Option<f64>,
}

fn parse_seconds(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("'{s}' is not a positive number of seconds")),
    }
}

impl Cli {
    fn impairment(&self, dir: Direction) -> Impairment {
        let (loss, dup, reorder, corrupt, delay) = match dir {
            Direction::ToClient => (
                self.to_client_loss,
                self.to_client_dup,
                self.to_client_reorder,
                self.to_client_corrupt,
                self.to_client_delay,
            ),
            Direction::ToVehicle => (
                self.to_vehicle_loss,
                self.to_vehicle_dup,
                self.to_vehicle_reorder,
                self.to_vehicle_corrupt,
                self.to_vehicle_delay,
            ),
        };
        Impairment {
            loss: loss.unwrap_or(self.loss),
            duplicate: dup.unwrap_or(self.dup),
            reorder: reorder.unwrap_or(self.reorder),
            corrupt: corrupt.unwrap_or(self.corrupt),
            delay: delay.unwrap_or(self.delay),
            reorder_gap: self.reorder_gap,
            reorder_max: Duration::from_millis(self.reorder_max),
        }
    }

    fn config(&self) -> RelayConfig {
        RelayConfig {
            listen: self.listen,
            vehicle: self.vehicle,
            client_bind: self.client_bind,
            client: self.client,
            to_client: self.impairment(Direction::ToClient),
            to_vehicle: self.impairment(Direction::ToVehicle),
            seed: self.seed,
            to_client_seed: self.to_client_seed,
            to_vehicle_seed: self.to_vehicle_seed,
        }
    }
}

fn show(addr: Option<SocketAddr>) -> String {
    addr.map_or_else(|| "learned".to_string(), |a| a.to_string())
}

fn print_stats(stats: &RelayStats) {
    println!("lossy-relay: to-client:  {}", stats.to_client);
    println!("lossy-relay: to-vehicle: {}", stats.to_vehicle);
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let config = cli.config();
    let relay = match Relay::bind(config.clone()) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("lossy-relay: error: {e}");
            return ExitCode::from(2);
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed)) {
            eprintln!("lossy-relay: warning: no signal handler: {e}");
        }
    }
    let (vside, cside) = match (relay.vehicle_side_addr(), relay.client_side_addr()) {
        (Ok(v), Ok(c)) => (v, c),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("lossy-relay: error: {e}");
            return ExitCode::from(2);
        }
    };
    let handle = match relay.spawn(stop.clone()) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("lossy-relay: error: cannot start: {e}");
            return ExitCode::from(1);
        }
    };
    println!(
        "lossy-relay: ready: vehicle {} <-> {vside} | {cside} <-> client {} (seed {})",
        show(config.vehicle),
        show(config.client),
        config.seed
    );
    println!("lossy-relay: to-client:  {}", config.to_client);
    println!("lossy-relay: to-vehicle: {}", config.to_vehicle);
    let _ = std::io::stdout().flush();

    let started = Instant::now();
    let limit = cli.duration.map(Duration::from_secs_f64);
    while !stop.load(Ordering::Relaxed) && handle.running() {
        if limit.is_some_and(|l| started.elapsed() >= l) {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let stats = handle.stop();
    print_stats(&stats);
    let _ = std::io::stdout().flush();
    if let Some(path) = &cli.stats {
        if let Err(e) = std::fs::write(path, stats.to_json(config.seed)) {
            eprintln!("lossy-relay: error: --stats {}: {e}", path.display());
            return ExitCode::from(1);
        }
    }
    ExitCode::SUCCESS
}
