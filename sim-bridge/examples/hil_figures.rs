//! Flies the MAVLink-driven helix (20 s of it by default) in SITL and in HIL under QEMU and
//! prints both tracking figures and the board's own figures (instructions per controller and
//! node tick, stack high-water mark). Used by tools/firmware-report.sh.
//!
//! `cargo run -p sim-bridge --example hil_figures -- [IMAGE] [SEGMENT_S]`

use sim_bridge::hil::{fly_helix, HilVehicle, InProcess};
use smh_firmware::node::GeoOrigin;
use smh_firmware::params::Settings;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let image = args
        .next()
        .map(PathBuf::from)
        .unwrap_or_else(|| HilVehicle::default_image(&repo));
    let segment: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(20.0);
    let mut sitl = InProcess::new(1, GeoOrigin::default(), Settings::default());
    let s = match fly_helix(&mut sitl, segment) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("SITL flight: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut hil = match HilVehicle::qemu(&image) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let h = match fly_helix(&mut hil, segment) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("HIL flight: {e}");
            return ExitCode::FAILURE;
        }
    };
    let total = |r: &[f64; 3]| (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    println!(
        "helix, {segment} s after MAV_CMD_SMH_FLY_TRAJECTORY (started at {:.2} s)",
        h.helix_start_s
    );
    println!(
        "  RMSE x/y/z [m]  SITL {:.6} {:.6} {:.6} (3-D {:.6})",
        s.rmse[0],
        s.rmse[1],
        s.rmse[2],
        total(&s.rmse)
    );
    println!(
        "                  HIL  {:.6} {:.6} {:.6} (3-D {:.6})",
        h.rmse[0],
        h.rmse[1],
        h.rmse[2],
        total(&h.rmse)
    );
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
    let f = |n: &str| hil.figures.get(n).copied().unwrap_or(-1);
    println!("board (QEMU mps2-an386, -icount shift=0; instructions exact to 40):");
    println!(
        "  controller tick: mean {} max {} instructions (boot bench, 200 helix ticks)",
        f("CTL_INS"),
        f("CTL_MAX")
    );
    println!(
        "  node tick:       mean {} max {} instructions (this flight)",
        f("NODE_INS"),
        f("NODE_MAX")
    );
    println!(
        "  stack high-water mark {} B of {} B",
        f("STACK_HW"),
        f("STACK_SZ")
    );
    ExitCode::SUCCESS
}
