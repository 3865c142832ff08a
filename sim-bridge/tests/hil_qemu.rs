//! Hardware in the loop under QEMU: each board image (firmware/boards: the mps2-an386 and the
//! STM32F405 under netduinoplus2) flies the same MAVLink-driven helix as the in-process node,
//! over its emulated UART in lockstep. Every flight test runs once per board (`per_board!`).
//!
//! Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` target: the test builds the images
//! itself (tools/build-board.sh does the same) and FAILS when either is missing.

use sim_bridge::hil::{HilBoard, HilVehicle};
use sim_bridge::hil_sensors::SensorEncoding;
use sim_bridge::runs::harness::{fly_helix, fly_helix_with};
use sim_bridge::simulated::closed_loop::StateSource;
use sim_bridge::simulated::sensors::SensorProfile;
use sim_bridge::vehicle::InProcess;
use smh_firmware::node::GeoOrigin;
use smh_firmware::params::Settings;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

/// One QEMU flight at a time (the machine may have two cores), with a reply timeout that
/// tolerates a loaded CI machine (the default is 500 ms).
fn serial_test() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}
const TEST_REPLY_TIMEOUT: Duration = Duration::from_secs(5);

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Builds a board's image (a no-op when it is up to date).
fn build(board: HilBoard, features: &[&str], target_dir: &str) -> Result<PathBuf, String> {
    let repo = repo();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(&repo)
        .args(["build", "--release", "--target", "thumbv7em-none-eabihf"])
        .args(["--manifest-path", "firmware/boards/Cargo.toml"])
        .args(["-p", &format!("smh-board-{}", board.name())])
        .args(["--target-dir", target_dir])
        // The outer cargo's settings must not leak into the cross build.
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .env_remove("CARGO_TARGET_DIR")
        .env_remove("CARGO_BUILD_TARGET");
    if !features.is_empty() {
        cmd.args(["--features", &features.join(",")]);
    }
    let status = cmd.status().map_err(|e| format!("running cargo: {e}"))?;
    if !status.success() {
        return Err(format!(
            "building the {} image failed ({status}); needs `rustup target add thumbv7em-none-eabihf`",
            board.name()
        ));
    }
    let img = repo.join(target_dir).join(format!(
        "thumbv7em-none-eabihf/release/smh-board-{}",
        board.name()
    ));
    if img.is_file() {
        Ok(img)
    } else {
        Err(format!("{} missing after the build", img.display()))
    }
}

/// The image the HIL flights use (built once per board and test binary).
fn image(board: HilBoard) -> PathBuf {
    static BUILT: Mutex<BTreeMap<&'static str, Result<PathBuf, String>>> =
        Mutex::new(BTreeMap::new());
    let mut built = BUILT.lock().unwrap_or_else(|e| e.into_inner());
    built
        .entry(board.name())
        .or_insert_with(|| build(board, &[], "target/board"))
        .clone()
        .unwrap_or_else(|e| panic!("{e}"))
}

fn qemu(board: HilBoard) -> HilVehicle {
    let mut hil = HilVehicle::qemu(board, &image(board)).unwrap_or_else(|e| panic!("{e}"));
    hil.set_reply_timeout(TEST_REPLY_TIMEOUT);
    hil
}

/// One `#[test]` per board for a flight test `fn(HilBoard)`.
macro_rules! per_board {
    ($($test:ident),* $(,)?) => {
        $(
            mod $test {
                #[test]
                fn mps2_an386() {
                    super::$test(sim_bridge::hil::HilBoard::Mps2An386)
                }
                #[test]
                fn stm32f405() {
                    super::$test(sim_bridge::hil::HilBoard::Stm32f405)
                }
            }
        )*
    };
}

per_board!(
    helix_tracks_within_5_percent_of_sitl_and_the_board_meets_its_budgets,
    on_its_estimator_the_board_flies_the_helix_within_5_percent_of_sitl,
    a_panic_on_the_board_is_reported_and_leaves_the_outputs_safe,
    the_serial_path_through_a_qemu_pty_flies_the_same_flight,
    a_udp_client_arms_the_board_through_the_sitl_session_loop,
    a_mission_flown_on_the_board_matches_sitl,
);

fn helix_tracks_within_5_percent_of_sitl_and_the_board_meets_its_budgets(board: HilBoard) {
    let _one = serial_test();
    let segment = 20.0;
    let mut sitl = InProcess::new(1, GeoOrigin::default(), Settings::default());
    let s = fly_helix(&mut sitl, segment).expect("SITL flight");
    let mut hil = qemu(board);
    let h = fly_helix(&mut hil, segment).unwrap_or_else(|e| panic!("HIL flight: {e}"));
    eprintln!("SITL {s:?}\nHIL  {h:?}\nboard figures {:?}", hil.figures);
    eprintln!(
        "round trips {} mean {:.2} ms",
        hil.round_trips,
        hil.round_trip_time.as_secs_f64() * 1e3 / hil.round_trips.max(1) as f64
    );
    assert_eq!(h.ticks, s.ticks);
    for axis in 0..3 {
        let (a, b) = (h.rmse[axis], s.rmse[axis]);
        assert!(
            (a - b).abs() <= 0.05 * b.max(1e-3),
            "axis {axis}: HIL RMSE {a} vs SITL {b}"
        );
    }
    let fig = |name: &str| {
        *hil.figures
            .get(name)
            .unwrap_or_else(|| panic!("the board reported no {name}: {:?}", hil.figures))
    };
    assert!(
        fig("CTL_INS") > 100 && fig("CTL_MAX") <= 10_000,
        "{:?}",
        hil.figures
    );
    assert!(fig("NODE_INS") > fig("CTL_INS") / 2, "{:?}", hil.figures);
    assert!(fig("STACK_HW") > 0 && fig("STACK_HW") < fig("STACK_SZ"));
    // One sequence stream per component: every frame the board sent is in its sequence (the
    // board's figures, its replies and the node's telemetry share the node's encoder).
    assert!(
        hil.frames_in > 2 * h.ticks as u64,
        "{} frames",
        hil.frames_in
    );
    assert_eq!(
        hil.sequence_gaps, 0,
        "frames missing from the board's sequence"
    );
}

fn on_its_estimator_the_board_flies_the_helix_within_5_percent_of_sitl(board: HilBoard) {
    estimator_helix(board, SensorEncoding::Batched);
}

/// PX4's HIL messages (HIL_SENSOR per sample, ATT_POS_MOCAP) still fly the board: one board
/// (the decoding is the firmware's, the same on both).
#[test]
fn on_px4s_hil_sensor_messages_the_stm32f405_flies_the_same_helix() {
    estimator_helix(HilBoard::Stm32f405, SensorEncoding::Standard);
}

fn estimator_helix(board: HilBoard, encoding: SensorEncoding) {
    let _one = serial_test();
    let segment = 10.0;
    let sensors = Some((SensorProfile::mocap(), 1));
    let mut sitl = InProcess::with_state(
        1,
        GeoOrigin::default(),
        Settings::default(),
        StateSource::Estimated,
    );
    let s = fly_helix_with(&mut sitl, segment, sensors.clone()).expect("SITL flight");
    let mut hil = qemu(board);
    hil.set_state_source(StateSource::Estimated, GeoOrigin::default());
    hil.set_sensor_encoding(encoding);
    let h = fly_helix_with(&mut hil, segment, sensors).unwrap_or_else(|e| panic!("HIL: {e}"));
    eprintln!(
        "SITL {s:?}\nHIL ({encoding:?}) {h:?}, {:.0} B a tick\nboard figures {:?}",
        hil.bytes_out as f64 / hil.round_trips.max(1) as f64,
        hil.figures
    );
    let total = |r: &[f64; 3]| (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let (a, b) = (total(&h.rmse), total(&s.rmse));
    assert!((a - b).abs() <= 0.05 * b, "3-D RMSE: HIL {a} vs SITL {b}");
    let fig = |name: &str| {
        *hil.figures
            .get(name)
            .unwrap_or_else(|| panic!("the board reported no {name}: {:?}", hil.figures))
    };
    // The budget for estimator + controller per 10 ms tick (instructions, exact under
    // -icount): 60,000.
    assert!(
        fig("EST_INS") > 1_000 && fig("EST_MAX") + fig("CTL_MAX") <= 60_000,
        "{:?}",
        hil.figures
    );
}

#[test]
fn qemu_that_cannot_start_is_an_error_not_a_pass() {
    let e = HilVehicle::qemu(HilBoard::Stm32f405, Path::new("target/no-such-image"))
        .err()
        .expect("must fail");
    assert!(e.contains("no-such-image"), "{e}");
}

fn a_panic_on_the_board_is_reported_and_leaves_the_outputs_safe(board: HilBoard) {
    let _one = serial_test();
    // The panic-test image panics on its 300th lockstep tick (in the climb).
    let img = build(board, &["panic-test"], "target/board-panic").unwrap_or_else(|e| panic!("{e}"));
    let mut hil = HilVehicle::qemu(board, &img).unwrap_or_else(|e| panic!("{e}"));
    hil.set_reply_timeout(TEST_REPLY_TIMEOUT);
    let e = fly_helix(&mut hil, 20.0).expect_err("the board panics");
    assert!(e.contains("panicked") && e.contains("PANIC"), "{e}");
    assert!(
        e.contains("lib.rs:"),
        "names the place (the bsp's loop): {e}"
    );
    if board == HilBoard::Stm32f405 {
        // The panic path put the PWM outputs in the safe state: read back from TIM3.
        hil.listen(Duration::from_millis(300))
            .expect("frames after the panic");
        let pwm: Vec<i32> = (1..=4).map(|i| hil.figures[&format!("PWM{i}")]).collect();
        assert_eq!(pwm, [1000, 1000, 1500, 1500], "PWM after the panic");
    }
    // It keeps answering in lockstep, with the safe outputs: masses centred, rotor cut.
    let s = smh_firmware::VehicleState::at_rest(nalgebra::Vector3::new(0.0, 0.0, 1.0), 0.0);
    let input = sim_bridge::simulated::closed_loop::VehicleInput::of_state(10_000_000, s);
    let out = sim_bridge::vehicle::Vehicle::tick(&mut hil, &input).expect("safe reply");
    assert!(!out.motors_on);
    assert_eq!(
        (
            out.command.thrust,
            out.command.l_x,
            out.command.l_y,
            out.command.m_psi
        ),
        (0.0, 0.0, 0.0, 0.0)
    );
}

fn the_serial_path_through_a_qemu_pty_flies_the_same_flight(board: HilBoard) {
    use sim_bridge::hil::QemuLink;
    let _one = serial_test();
    let segment = 3.0;
    let mut sitl = InProcess::new(1, GeoOrigin::default(), Settings::default());
    let s = fly_helix(&mut sitl, segment).expect("SITL flight");
    let mut hil = HilVehicle::qemu_with(board, &image(board), QemuLink::Pty)
        .unwrap_or_else(|e| panic!("{e}"));
    hil.set_reply_timeout(TEST_REPLY_TIMEOUT);
    let h = fly_helix(&mut hil, segment).unwrap_or_else(|e| panic!("HIL flight over the pty: {e}"));
    eprintln!(
        "pty: {} round trips, mean {:.2} ms",
        hil.round_trips,
        hil.round_trip_time.as_secs_f64() * 1e3 / hil.round_trips.max(1) as f64
    );
    assert_eq!(h.ticks, s.ticks);
    for axis in 0..3 {
        assert!(
            (h.rmse[axis] - s.rmse[axis]).abs() <= 0.05 * s.rmse[axis].max(1e-3),
            "axis {axis}: {:?} vs {:?}",
            h.rmse,
            s.rmse
        );
    }
}

#[test]
fn a_missing_qemu_is_an_error_naming_the_package() {
    let _one = serial_test();
    let img = image(HilBoard::Mps2An386);
    // Only this test touches SMH_QEMU, under the lock every QEMU test takes.
    std::env::set_var("SMH_QEMU", "no-such-qemu-system-arm");
    let r = HilVehicle::qemu(HilBoard::Mps2An386, &img);
    std::env::remove_var("SMH_QEMU");
    let e = r.err().expect("must fail without QEMU");
    assert!(
        e.contains("not found") && e.contains("qemu-system-arm"),
        "{e}"
    );
}

/// The SITL session loop with the HIL vehicle: a UDP client sees the board's HEARTBEAT and
/// arms it through the bridge, exactly as against SITL.
fn a_udp_client_arms_the_board_through_the_sitl_session_loop(board: HilBoard) {
    use sim_bridge::simulated::plant::PlantKind;
    use sim_bridge::sitl::links::LinkSpec;
    use sim_bridge::sitl::pacing::Speed;
    use sim_bridge::sitl::session::{self, Console, SitlOptions};
    use smh_dialect::smh::*;
    use smh_dialect::{write_v2_msg, MavHeader, MavlinkReader, MavlinkVersion};
    use std::net::UdpSocket;
    use std::sync::atomic::{AtomicBool, Ordering};

    let _one = serial_test();
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    client
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let vehicle_port = {
        let probe = UdpSocket::bind("127.0.0.1:0").unwrap();
        probe.local_addr().unwrap().port()
    };
    let opts = SitlOptions {
        plant: PlantKind::Paper,
        speed: Speed::RealTime(1.0),
        console: Console::Quiet,
        duration_s: Some(30.0),
        plant_dt_s: 0.001,
        state: StateSource::Truth,
        sensors: SensorProfile::mocap(),
        faults: Vec::new(),
        battery: None,
    };
    let links = vec![LinkSpec::new(
        "gcs",
        format!("127.0.0.1:{vehicle_port}").parse().unwrap(),
        Some(client.local_addr().unwrap()),
    )];
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let img = image(board);
    let stop2 = stop.clone();
    let bridge = std::thread::spawn(move || {
        let mut hil = HilVehicle::qemu(board, &img).unwrap_or_else(|e| panic!("{e}"));
        hil.set_reply_timeout(TEST_REPLY_TIMEOUT);
        let member = session::Member {
            vehicle: &mut hil,
            links,
            log_dir: None,
            plot: None,
            sensor_seed: 1,
            label: String::new(),
            web: None,
        };
        session::run(&opts, member, &stop2)
    });
    let arm = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let mut wire = Vec::new();
    write_v2_msg(
        &mut wire,
        MavHeader {
            system_id: 245,
            component_id: 190,
            sequence: 0,
        },
        &arm,
    )
    .unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(25);
    let (mut heartbeat, mut acked, mut armed) = (false, false, false);
    let mut buf = [0u8; 2048];
    while std::time::Instant::now() < deadline && !(acked && armed) {
        if heartbeat && !acked {
            client.send_to(&wire, ("127.0.0.1", vehicle_port)).unwrap();
        }
        let Ok((n, _)) = client.recv_from(&mut buf) else {
            continue;
        };
        let mut r = MavlinkReader::new(&buf[..n]);
        while let Ok((h, m)) = r.read_message::<MavMessage>(MavlinkVersion::V2) {
            match m {
                MavMessage::HEARTBEAT(hb) if h.system_id == 1 => {
                    heartbeat = true;
                    armed |= hb
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                }
                MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                    acked |= a.result == MavResult::MAV_RESULT_ACCEPTED;
                }
                _ => {}
            }
        }
    }
    stop.store(true, Ordering::Relaxed);
    let report = bridge.join().expect("bridge thread").expect("session");
    assert!(heartbeat, "no HEARTBEAT from the board through the bridge");
    assert!(
        acked && armed,
        "arming through the bridge: ack {acked}, armed {armed}"
    );
    assert!(report.ticks > 0 && report.datagrams_in > 0 && report.datagrams_out > 0);
}

fn a_mission_flown_on_the_board_matches_sitl(board: HilBoard) {
    use sim_bridge::runs::mission_report::{fly_mission, FlyMode, MissionKind};
    use sim_bridge::simulated::plant::PlantKind;
    let _one = serial_test();
    let mut sitl = InProcess::new(1, GeoOrigin::default(), Settings::default());
    let s = fly_mission(
        &mut sitl,
        MissionKind::Zigzag,
        FlyMode::Smooth,
        PlantKind::Paper,
        1.0,
        None,
    )
    .expect("SITL mission");
    let mut hil = qemu(board);
    let h = fly_mission(
        &mut hil,
        MissionKind::Zigzag,
        FlyMode::Smooth,
        PlantKind::Paper,
        1.0,
        None,
    )
    .unwrap_or_else(|e| panic!("HIL mission: {e}"));
    eprintln!("SITL {s:?}\nHIL  {h:?}\nboard figures {:?}", hil.figures);
    assert!(
        (h.duration_s - s.duration_s).abs() <= 0.011,
        "{h:?} vs {s:?}"
    );
    for axis in 0..3 {
        let (a, b) = (h.tracking_rmse_m[axis], s.tracking_rmse_m[axis]);
        assert!(
            (a - b).abs() <= 0.05 * b.max(1e-3),
            "axis {axis}: HIL {a} vs SITL {b}"
        );
    }
    for (a, b) in h.closest_approach_m.iter().zip(&s.closest_approach_m) {
        assert!(
            (a - b).abs() <= 0.01,
            "closest approach HIL {a} vs SITL {b}"
        );
    }
}

/// The STM32F405 image's own hardware: the PWM outputs (TIM3, read back from its registers)
/// are safe at boot (rotors at the disarmed pulse, servos centred), follow the mixer in
/// flight, and go safe again when the HIL link goes silent; the IMU probe on SPI1 finds no
/// chip under QEMU and says so; the records live in RAM under QEMU.
#[test]
fn the_stm32f405_outputs_are_safe_at_boot_follow_the_flight_and_go_safe_on_link_loss() {
    let _one = serial_test();
    let mut hil = qemu(HilBoard::Stm32f405);
    let safe = [1000, 1000, 1500, 1500];
    let pulses = |hil: &HilVehicle| -> Vec<i32> {
        (1..=4)
            .map(|i| *hil.figures.get(&format!("PWM{i}")).unwrap_or(&-1))
            .collect()
    };
    hil.listen(Duration::from_millis(500)).expect("boot frames");
    assert_eq!(pulses(&hil), safe, "at boot: {:?}", hil.figures);
    assert_eq!(hil.figures.get("QEMU"), Some(&1));
    assert_eq!(hil.figures.get("IMU_ID"), Some(&0), "{:?}", hil.figures);
    assert!(
        hil.status_texts.iter().any(|t| t.contains("WHO_AM_I")),
        "the IMU fault is reported: {:?}",
        hil.status_texts
    );
    assert!(
        hil.status_texts
            .iter()
            .any(|t| t.starts_with("Records: RAM")),
        "{:?}",
        hil.status_texts
    );
    fly_helix(&mut hil, 5.0).unwrap_or_else(|e| panic!("HIL flight: {e}"));
    let flying = pulses(&hil);
    eprintln!("in flight: {flying:?}");
    // Hovering rotors near 54 % throttle (1540 us at the defaults), the servos near the centre.
    for (ch, &p) in flying.iter().enumerate().take(2) {
        assert!((1_300..=1_800).contains(&p), "rotor ch{} at {p} us", ch + 1);
    }
    for (ch, &p) in flying.iter().enumerate().skip(2) {
        assert!((1_000..=2_000).contains(&p), "servo ch{} at {p} us", ch + 1);
    }
    hil.listen(Duration::from_millis(1_500))
        .expect("link-loss frames");
    assert!(
        hil.status_texts
            .iter()
            .any(|t| t.contains("HIL state lost")),
        "{:?}",
        hil.status_texts
    );
    assert_eq!(pulses(&hil), safe, "after link loss");
    assert_eq!(hil.sequence_gaps, 0);
}

/// The STM32F405 image keeps its records through the storage trait (RAM under QEMU, flash on
/// silicon): a parameter changed over MAVLink while disarmed is written within the 1 s check.
#[test]
fn the_stm32f405_saves_a_changed_parameter_to_its_records() {
    use sim_bridge::simulated::closed_loop::VehicleInput;
    use sim_bridge::vehicle::Vehicle;
    use smh_dialect::smh::*;
    use smh_dialect::{write_v2_msg, MavHeader};
    let _one = serial_test();
    let mut hil = qemu(HilBoard::Stm32f405);
    let rest = smh_firmware::VehicleState::at_rest(nalgebra::Vector3::zeros(), 0.0);
    let tick_until = |hil: &mut HilVehicle, from: u64, to: u64| {
        for k in from..to {
            Vehicle::tick(hil, &VehicleInput::of_state(k * 10_000, rest)).expect("tick");
        }
    };
    tick_until(&mut hil, 0, 210);
    assert_eq!(
        hil.figures.get("REC_SAVES"),
        Some(&0),
        "defaults are not written"
    );
    let mut id = [0u8; 16];
    id[..15].copy_from_slice(b"MIS_TAKEOFF_ALT");
    let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 3.5,
        target_system: 1,
        target_component: 1,
        param_id: id.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    let mut wire = Vec::new();
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    write_v2_msg(&mut wire, header, &set).unwrap();
    Vehicle::receive(&mut hil, 0, &wire, 2_100_000);
    tick_until(&mut hil, 210, 410);
    let mut out = vec![0u8; 1 << 16];
    let n = Vehicle::transmit(&mut hil, &mut out);
    let mut r = smh_dialect::MavlinkReader::new(&out[..n]);
    let mut echoed = None;
    while let Ok((_, m)) = r.read_message::<MavMessage>(smh_dialect::MavlinkVersion::V2) {
        if let MavMessage::PARAM_VALUE(p) = m {
            echoed = Some(p.param_value);
        }
    }
    eprintln!(
        "board figures {:?}; texts {:?}",
        hil.figures, hil.status_texts
    );
    assert_eq!(echoed, Some(3.5), "PARAM_VALUE echo of the PARAM_SET");
    assert_eq!(
        hil.figures.get("REC_SAVES"),
        Some(&1),
        "the parameters record"
    );
    assert_eq!(hil.figures.get("REC_ERRS"), Some(&0));
}

/// The STM32F405's second USART is a MAVLink link of its own (a telemetry radio, the node's
/// link 1): it carries the vehicle's frames, gap-free, and a request sent on it is answered
/// on it.
#[test]
fn the_stm32f405_telemetry_usart_is_a_second_mavlink_link() {
    use sim_bridge::simulated::closed_loop::VehicleInput;
    use sim_bridge::vehicle::Vehicle;
    use smh_dialect::smh::*;
    use smh_dialect::{write_v2_msg, MavHeader, MavlinkReader, MavlinkVersion};
    use std::io::Write;
    let _one = serial_test();
    let board = HilBoard::Stm32f405;
    let (mut hil, mut tel) =
        HilVehicle::qemu_with_telemetry(board, &image(board)).unwrap_or_else(|e| panic!("{e}"));
    hil.set_reply_timeout(TEST_REPLY_TIMEOUT);
    let rest = smh_firmware::VehicleState::at_rest(nalgebra::Vector3::zeros(), 0.0);
    for k in 0..150u64 {
        Vehicle::tick(&mut hil, &VehicleInput::of_state(k * 10_000, rest)).expect("tick");
    }
    let mut id = [0u8; 16];
    id[..15].copy_from_slice(b"MIS_TAKEOFF_ALT");
    let req = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: id.into(),
    });
    let mut wire = Vec::new();
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    write_v2_msg(&mut wire, header, &req).unwrap();
    tel.write_all(&wire).unwrap();
    for k in 150..200u64 {
        Vehicle::tick(&mut hil, &VehicleInput::of_state(k * 10_000, rest)).expect("tick");
    }
    let (mut heartbeats, mut answered, mut frames, mut gaps) = (0, false, 0u32, 0u32);
    let mut last_seq: Option<u8> = None;
    let mut r = MavlinkReader::new(tel);
    // Until the 5 ms read timeout: everything the board sent so far has been read.
    while let Ok((h, m)) = r.read_message::<MavMessage>(MavlinkVersion::V2) {
        assert_eq!((h.system_id, h.component_id), (1, 1));
        if let Some(l) = last_seq {
            gaps += u32::from(h.sequence.wrapping_sub(l).wrapping_sub(1));
        }
        last_seq = Some(h.sequence);
        frames += 1;
        match m {
            MavMessage::HEARTBEAT(_) => heartbeats += 1,
            MavMessage::PARAM_VALUE(p) => answered |= p.param_value == 2.5,
            _ => {}
        }
    }
    eprintln!("telemetry: {frames} frames, {heartbeats} heartbeats, {gaps} gaps");
    assert!(
        heartbeats >= 1 && frames > 200,
        "{frames} frames, {heartbeats} heartbeats"
    );
    assert!(answered, "PARAM_VALUE on the telemetry link");
    assert_eq!(
        gaps, 0,
        "the telemetry copy is the node's one sequence stream"
    );
}

/// A ground station keys the board through the bridge (SETUP_SIGNING, as pymavlink's
/// `setup_signing` sends it): the board then refuses unsigned frames, and the lockstep goes on
/// only because the bridge learnt the key and signs its SMH_HIL_STATE with it.
#[test]
fn a_board_keyed_through_the_bridge_keeps_its_lockstep() {
    use sim_bridge::simulated::closed_loop::VehicleInput;
    use sim_bridge::vehicle::Vehicle;
    use smh_dialect::smh::{MavMessage, SETUP_SIGNING_DATA};
    let _one = serial_test();
    let mut hil = qemu(HilBoard::Mps2An386);
    let s = smh_firmware::VehicleState::at_rest(nalgebra::Vector3::zeros(), 0.0);
    let tick = |hil: &mut HilVehicle, t: &mut u64, n: u32| -> Result<(), String> {
        for _ in 0..n {
            *t += 10_000;
            hil.tick(&VehicleInput::of_state(*t, s))?;
        }
        Ok(())
    };
    let mut t = 0u64;
    tick(&mut hil, &mut t, 50).expect("unkeyed lockstep");
    assert!(!hil.signs());
    let setup = MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
        initial_timestamp: smh_firmware::link::signing::timestamp_from_unix_us(
            sim_bridge::vehicle::unix_now_us(),
        ),
        target_system: 1,
        target_component: 1,
        secret_key: [0x5a; 32],
    });
    let mut wire = Vec::new();
    let header = smh_dialect::MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    smh_dialect::write_v2_msg(&mut wire, header, &setup).unwrap();
    hil.receive(0, &wire, t);
    // 3 s of lockstep after the key: every tick answered (a board refusing the bridge's
    // frames would time out on the first).
    tick(&mut hil, &mut t, 300).unwrap_or_else(|e| panic!("keyed lockstep: {e}"));
    assert!(hil.signs(), "the bridge signs");
    // The board's frames of the last tick are signed (MAVLink 2 incompat flag 0x01).
    let mut out = vec![0u8; 1 << 20];
    let n = hil.transmit(&mut out);
    let (mut at, mut last_signed) = (0, None);
    while at + 12 <= n && out[at] == 0xFD {
        let signed = out[at + 2] & 1 == 1;
        last_signed = Some(signed);
        at += 12 + usize::from(out[at + 1]) + if signed { 13 } else { 0 };
    }
    assert_eq!(last_signed, Some(true), "the board signs its frames");
    // The board's answer, and one refusal: the copy of the next input that went out before
    // the answer (unsigned); the bridge sent it again, signed.
    let texts: Vec<_> = hil
        .status_texts
        .iter()
        .filter(|t| t.starts_with("Signing"))
        .collect();
    assert_eq!(
        texts,
        ["Signing key set", "Signing: unsigned frames refused"],
        "{:?}",
        hil.status_texts
    );
}
