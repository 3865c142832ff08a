//! Flies the MAVLink-driven helix (20 s of it by default) in SITL and in HIL under QEMU, on
//! the truth and then on the estimator (same sensor seed), and prints the tracking figures and the board's own figures (instructions per controller and
//! node tick, stack high-water mark). Used by tools/firmware-report.sh.
//!
//! `cargo run -p sim-bridge --example hil_figures -- [--board mps2-an386|stm32f405] [IMAGE] [SEGMENT_S]`

use sim_bridge::hil::{HilBoard, HilVehicle};
use sim_bridge::runs::harness::fly_helix_with;
use sim_bridge::simulated::closed_loop::StateSource;
use sim_bridge::simulated::sensors::SensorProfile;
use sim_bridge::vehicle::InProcess;
use smh_firmware::node::GeoOrigin;
use smh_firmware::params::Settings;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// One helix flight in SITL and on the board, on the truth or on the estimator (same sensor
/// seed); prints both figures and returns the HIL vehicle (for its figures).
fn compare(
    board: HilBoard,
    image: &Path,
    segment: f64,
    source: StateSource,
) -> Result<HilVehicle, String> {
    let sensors = (source == StateSource::Estimated).then(|| (SensorProfile::mocap(), 1));
    let mut sitl = InProcess::with_state(1, GeoOrigin::default(), Settings::default(), source);
    let s = fly_helix_with(&mut sitl, segment, sensors.clone())
        .map_err(|e| format!("SITL flight: {e}"))?;
    let mut hil = HilVehicle::qemu(board, image)?;
    hil.set_state_source(source, GeoOrigin::default());
    let h = fly_helix_with(&mut hil, segment, sensors).map_err(|e| format!("HIL flight: {e}"))?;
    let total = |r: &[f64; 3]| (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    println!(
        "helix on the {source:?} state, {segment} s after MAV_CMD_SMH_FLY_TRAJECTORY (started at {:.2} s)",
        h.helix_start_s
    );
    for (name, r) in [("SITL", &s.rmse), ("HIL ", &h.rmse)] {
        println!(
            "  RMSE x/y/z [m]  {name} {:.6} {:.6} {:.6} (3-D {:.6})",
            r[0],
            r[1],
            r[2],
            total(r)
        );
    }
    println!(
        "  HIL/SITL 3-D RMSE ratio {:.6}",
        total(&h.rmse) / total(&s.rmse)
    );
    println!(
        "  lockstep round trips {} in {:.1} s wall (mean {:.2} ms)",
        hil.round_trips,
        h.wall_seconds,
        hil.round_trip_time.as_secs_f64() * 1e3 / hil.round_trips.max(1) as f64
    );
    Ok(hil)
}

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1).peekable();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut board = HilBoard::default();
    if args.peek().map(String::as_str) == Some("--board") {
        args.next();
        let name = args.next().unwrap_or_default();
        match HilBoard::from_name(&name) {
            Some(b) => board = b,
            None => {
                eprintln!("--board: unknown board {name:?} (mps2-an386 or stm32f405)");
                return ExitCode::from(2);
            }
        }
    }
    let image = args
        .next()
        .map(PathBuf::from)
        .unwrap_or_else(|| HilVehicle::default_image(board, &repo));
    let segment: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(20.0);
    if let Err(e) = compare(board, &image, segment, StateSource::Truth) {
        eprintln!("{e}");
        return ExitCode::FAILURE;
    }
    let hil = match compare(board, &image, segment, StateSource::Estimated) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let f = |n: &str| hil.figures.get(n).copied().unwrap_or(-1);
    println!(
        "board {} (QEMU {}, -icount shift=0; instructions exact to {}, one SysTick cycle):",
        board.name(),
        board.machine(),
        (f("IPC_Q10") + 1023) / 1024
    );
    println!(
        "  controller tick: mean {} max {} instructions (boot bench, 200 helix ticks)",
        f("CTL_INS"),
        f("CTL_MAX")
    );
    println!(
        "  estimator tick:  mean {} max {} instructions (boot bench, 200 ticks: 5 IMU samples, \
         one mocap fix, the update)",
        f("EST_INS"),
        f("EST_MAX")
    );
    println!(
        "  estimator + controller: mean {} max {} instructions per 10 ms tick",
        f("EST_INS") + f("CTL_INS"),
        f("EST_MAX") + f("CTL_MAX")
    );
    println!(
        "  node tick:       mean {} max {} instructions (the estimated flight: estimator update, \
         flight modes, controller, telemetry; IMU pushes not included)",
        f("NODE_INS"),
        f("NODE_MAX")
    );
    println!(
        "  MAVLink signing: verify {} / sign {} instructions per HEARTBEAT (9 B payload), \
         verify {} / sign {} per 255 B payload (boot bench, 50 frames each)",
        f("SIG_VFY9"),
        f("SIG_SGN9"),
        f("SIG_VFY255"),
        f("SIG_SGN255")
    );
    println!(
        "  stack high-water mark {} B of {} B ({} B at boot, before the HIL loop)",
        f("STACK_HW"),
        f("STACK_SZ"),
        f("STACK_BOOT")
    );
    println!(
        "  frames from the board {}, missing from its sequence {}",
        hil.frames_in, hil.sequence_gaps
    );
    ExitCode::SUCCESS
}
