//! `sim-bridge hil`: the session with the flight controller on a serial line or under QEMU.

use crate::sitl::run_session;
use crate::sitl_args::SitlArgs;
use crate::usage::usage_error;
use clap::Args;
use sim_bridge::hil::{HilBoard, HilTarget, HilVehicle};
use sim_bridge::hil_sensors::SensorEncoding;
use sim_bridge::simulated::closed_loop::StateSource;
use sim_bridge::vehicle::Vehicle;
use smh_firmware::node::GeoOrigin;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct HilArgs {
    /// Serial device of the board (a real UART or a pseudo-terminal).
    #[arg(
        long,
        value_name = "PATH",
        conflicts_with = "qemu",
        required_unless_present = "qemu"
    )]
    pub serial: Option<String>,
    /// Baud rate of --serial.
    #[arg(long, default_value_t = 921_600, requires = "serial")]
    pub baud: u32,
    /// Start QEMU with this image [default: the --board's image tools/build-board.sh builds].
    #[arg(long, value_name = "IMAGE", num_args = 0..=1)]
    pub qemu: Option<Option<PathBuf>>,
    /// The board QEMU emulates (mps2-an386: QEMU mps2-an386; stm32f405: QEMU netduinoplus2)
    /// [default: mps2-an386].
    #[arg(long, value_enum)]
    pub board: Option<HilBoard>,
    /// Wall-clock limit for the firmware's answer to one lockstep tick [ms].
    #[arg(long, value_name = "MS", default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    pub reply_timeout: u64,
    /// How the sensor readings go to a board on its estimator: one SMH_HIL_SENSORS a tick
    /// (146 B), or PX4's HIL_SENSOR per sample and ATT_POS_MOCAP (497 B a tick).
    #[arg(long, value_enum, default_value_t = SensorEncoding::Batched)]
    pub hil_sensors: SensorEncoding,
    #[command(flatten)]
    pub session: SitlArgs,
}

pub fn run_hil(args: HilArgs) -> ExitCode {
    if !args.session.faults.is_empty() {
        return usage_error(
            "--fault is sitl only: a HIL board takes MAV_CMD_INJECT_FAILURE over its link (SYS_FAILURE_EN = 1)",
        );
    }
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
    let encoding = args.hil_sensors;
    run_session(args.session, move |_, _, _| {
        HilVehicle::open(&target).map(|mut v| {
            v.set_reply_timeout(timeout);
            v.set_state_source(source, GeoOrigin::default());
            v.set_sensor_encoding(encoding);
            Box::new(v) as Box<dyn Vehicle>
        })
    })
}
