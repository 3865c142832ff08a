//! Lockstep soak test of the HIL link: ticks the board under QEMU N times (default 5,000) with
//! the vehicle at rest on the ground and reports round trips, or the first failure with what
//! the board said. `cargo run -p sim-bridge --example hil_soak -- [TICKS] [BOARD] [IMAGE]`
//! (BOARD: mps2-an386, the default, or stm32f405)

use nalgebra::Vector3;
use sim_bridge::hil::{HilBoard, HilVehicle};
use sim_bridge::vehicle::Vehicle;
use smh_firmware::VehicleState;
use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    let ticks: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(5_000);
    let board = match args.next() {
        None => HilBoard::default(),
        Some(name) => match HilBoard::from_name(&name) {
            Some(b) => b,
            None => {
                eprintln!("BOARD: unknown board {name:?} (mps2-an386 or stm32f405)");
                return ExitCode::from(2);
            }
        },
    };
    let image = args
        .next()
        .map(PathBuf::from)
        .unwrap_or_else(|| HilVehicle::built_image(board));
    let mut hil = match HilVehicle::qemu(board, &image) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let state = VehicleState::at_rest(Vector3::zeros(), 0.0);
    let mut out = vec![0u8; 1500];
    let mut worst = std::time::Duration::ZERO;
    let mut errors_comm = 0u16;
    for k in 0..ticks {
        let t0 = std::time::Instant::now();
        if let Err(e) = hil.tick(&sim_bridge::simulated::closed_loop::VehicleInput::of_state(
            k * 10_000,
            state,
        )) {
            eprintln!(
                "tick {k}: {e}\nboard said: {:?}\nfigures: {:?}",
                hil.status_texts, hil.figures
            );
            return ExitCode::FAILURE;
        }
        worst = worst.max(t0.elapsed());
        loop {
            let n = hil.transmit(&mut out);
            if n == 0 {
                break;
            }
            let mut r = smh_dialect::MavlinkReader::new(&out[..n]);
            while let Ok((_, m)) =
                r.read_message::<smh_dialect::smh::MavMessage>(smh_dialect::MavlinkVersion::V2)
            {
                if let smh_dialect::smh::MavMessage::SYS_STATUS(s) = m {
                    errors_comm = s.errors_comm;
                }
            }
        }
    }
    println!(
        "{ticks} lockstep ticks, mean {:.2} ms, worst {:.2} ms; receive errors {errors_comm}; board said {:?}",
        hil.round_trip_time.as_secs_f64() * 1e3 / hil.round_trips.max(1) as f64,
        worst.as_secs_f64() * 1e3,
        hil.status_texts
    );
    ExitCode::SUCCESS
}
