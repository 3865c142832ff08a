//! The node's sensing path driven through MAVLink bytes: HIL_SENSOR (107), ATT_POS_MOCAP (138),
//! HIL_GPS (113), VISION_POSITION_ESTIMATE (102) and ODOMETRY (331) in, the estimator aligned
//! and fused, the estimated tick, and what the node says about it (LOCAL_POSITION_NED,
//! SYS_STATUS health, ESTIMATOR_STATUS, STATUSTEXT, arming refusals, the navigation failsafe).
//!
//! The simulated vehicle is deterministic: the time is the sample index, and the sensors carry
//! a small cyclic jitter (a real sensor is never bit-identical twice; the estimator refuses
//! frozen IMUs and repeated position fixes).

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use smh_dialect::smh::*;
use smh_dialect::{write_v2_msg, MavHeader, MavlinkReader, MavlinkVersion, Message};
use smh_firmware::flight::FlightMode;
use smh_firmware::frames::{self, flu_from_frd, frd_from_flu, GeoOrigin};
use smh_firmware::model::{self, Trig};
use smh_firmware::node::Node;
use smh_firmware::params::Settings;
use smh_firmware::VehicleState;

const G: f32 = 9.80665;
const IMU_US: u64 = 2_000;
const TICK_US: u64 = 10_000;

// SYS_STATUS sensor bits.
const GYRO: u32 = 0x1;
const ACCEL: u32 = 0x2;
const GPS: u32 = 0x20;
const AHRS: u32 = 0x20_0000;
const PREARM: u32 = 0x1000_0000;

// ---------------------------------------------------------------------------------------------
// 1. Frames
// ---------------------------------------------------------------------------------------------

fn rx_pi() -> Matrix3<f32> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0)
}

fn wrap(a: f32) -> f32 {
    let mut a = a;
    while a > core::f32::consts::PI {
        a -= 2.0 * core::f32::consts::PI;
    }
    while a <= -core::f32::consts::PI {
        a += 2.0 * core::f32::consts::PI;
    }
    a
}

#[test]
fn flu_from_frd_flips_y_and_z_and_is_its_own_inverse() {
    let v = Vector3::new(1.0f32, 2.0, 3.0);
    assert_eq!(flu_from_frd(&v), Vector3::new(1.0, -2.0, -3.0));
    assert_eq!(frd_from_flu(&v), Vector3::new(1.0, -2.0, -3.0));
    assert_eq!(flu_from_frd(&flu_from_frd(&v)), v);
    assert_eq!(frd_from_flu(&flu_from_frd(&v)), v);
    // f64 (the simulator side) goes through the same function.
    let w = Vector3::new(-0.5f64, 0.25, 9.8);
    assert_eq!(flu_from_frd(&flu_from_frd(&w)), w);
    // It is the rotation Rx(pi).
    assert_eq!(rx_pi() * v, flu_from_frd(&v));
}

#[test]
fn ned_quaternion_is_unit_the_same_rotation_and_gives_back_the_paper_yaw() {
    let cases = [
        Vector3::new(0.0f32, 0.0, 0.0),
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::new(0.0, 0.0, -2.9),
        Vector3::new(0.0, 0.0, 3.1),
        Vector3::new(0.3, -0.2, 1.0),
        Vector3::new(-0.7, 0.5, -2.5),
        Vector3::new(0.1, 1.2, 3.0),
        Vector3::new(1.0, -1.0, 0.4),
        Vector3::new(-0.4, 0.9, -0.1),
    ];
    for eta in cases {
        let q = frames::ned_quat_from_paper(&eta);
        let norm = q.iter().map(|c| c * c).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-5, "{eta:?}: |q| = {norm}");
        let psi = frames::paper_yaw_from_ned_quat(&q);
        assert!(
            wrap(psi - eta.z).abs() < 1e-5,
            "{eta:?}: yaw back {psi}, expected {}",
            eta.z
        );
        // The quaternion is the body (FRD) -> NED rotation of the same physical attitude.
        let uq = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
        let r_ned = uq.to_rotation_matrix().into_inner();
        let r_paper = model::rotation(&Trig::new(&eta));
        let d = (r_ned - rx_pi() * r_paper * rx_pi()).amax();
        assert!(d < 1e-5, "{eta:?}: rotation mismatch {d}");
    }
}

#[test]
fn level_ned_quaternion_is_a_rotation_about_z_by_minus_psi() {
    for psi in [0.0f32, 0.5, -1.2, 2.0, 3.0, -3.0] {
        let q = frames::ned_quat_from_paper(&Vector3::new(0.0, 0.0, psi));
        let yaw_ned = -psi;
        let expect = [(0.5 * yaw_ned).cos(), 0.0, 0.0, (0.5 * yaw_ned).sin()];
        for i in 0..4 {
            assert!(
                (q[i] - expect[i]).abs() < 1e-6,
                "psi {psi}: q {q:?}, expected {expect:?}"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The simulated vehicle and its links
// ---------------------------------------------------------------------------------------------

/// A small deterministic zero-mean jitter, period 7 (consecutive values always differ).
fn jitter(k: u64, amp: f32) -> f32 {
    ((k % 7) as f32 - 3.0) / 3.0 * amp
}

fn frame(seq: &mut u8, msg: &MavMessage) -> Vec<u8> {
    let mut wire = Vec::new();
    let header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    write_v2_msg(&mut wire, header, msg).expect("encode");
    wire
}

fn drain(node: &mut Node) -> Vec<MavMessage> {
    let mut out = Vec::new();
    loop {
        let mut buf = [0u8; 1500];
        let n = node.transmit(&mut buf);
        if n == 0 {
            return out;
        }
        let mut r = MavlinkReader::new(&buf[..n]);
        while let Ok((_, m)) = r.read_message::<MavMessage>(MavlinkVersion::V2) {
            out.push(m);
        }
    }
}

fn text_of(t: &STATUSTEXT_DATA) -> String {
    String::from_utf8_lossy(&t.text[..])
        .trim_end_matches('\0')
        .to_string()
}

fn ned_quat_of_yaw(yaw_ned: f32) -> [f32; 4] {
    [(0.5 * yaw_ned).cos(), 0.0, 0.0, (0.5 * yaw_ned).sin()]
}

/// A vehicle level at rest (or climbing vertically), 500 Hz IMU, 100 Hz motion capture, the node
/// ticked on the estimate at every HIL_SENSOR that ends a lockstep tick.
struct Sim {
    node: Node,
    /// IMU sample index: the sample time is `IMU_US * k`.
    k: u64,
    seq: u8,
    /// Everything the node sent, with the time it was collected.
    inbox: Vec<(u64, MavMessage)>,
    /// Truth: NED position at the start, NED yaw.
    start_ned: Vector3<f32>,
    yaw_ned: f32,
    /// Vertical climb starting at this time (1 m/s^2 for 0.5 s, then 0.5 m/s).
    climb_from_us: Option<u64>,
    /// Mocap on/off.
    mocap: bool,
    /// An IMU sample time whose accelerometer is sent as NaN.
    nan_at: Vec<u64>,
    /// The times `take_hil_sensor_tick` returned, and the ticks run.
    hil_ticks: Vec<u64>,
    /// HIL_SENSOR times after which `take_hil_sensor_tick` returned None.
    no_tick: Vec<u64>,
}

impl Sim {
    fn new(start_ned: Vector3<f32>, yaw_ned: f32) -> Self {
        Sim {
            node: Node::new(1, GeoOrigin::default(), Settings::default()),
            k: 0,
            seq: 0,
            inbox: Vec::new(),
            start_ned,
            yaw_ned,
            climb_from_us: None,
            mocap: true,
            nan_at: Vec::new(),
            hil_ticks: Vec::new(),
            no_tick: Vec::new(),
        }
    }

    fn now(&self) -> u64 {
        self.k * IMU_US
    }

    /// Truth (up acceleration, up offset) at `t_us`.
    fn climb(&self, t_us: u64) -> (f32, f32) {
        let Some(t0) = self.climb_from_us else {
            return (0.0, 0.0);
        };
        if t_us < t0 {
            return (0.0, 0.0);
        }
        let s = (t_us - t0) as f32 * 1e-6;
        if s < 0.5 {
            (1.0, 0.5 * s * s)
        } else {
            (0.0, 0.125 + 0.5 * (s - 0.5))
        }
    }

    fn truth_ned(&self, t_us: u64) -> Vector3<f32> {
        let (_, up) = self.climb(t_us);
        self.start_ned - Vector3::new(0.0, 0.0, up)
    }

    fn send(&mut self, msg: &MavMessage) {
        let wire = frame(&mut self.seq, msg);
        let now = self.now();
        self.node.receive_datagram(0, &wire, now);
        self.collect();
    }

    fn collect(&mut self) {
        let now = self.now();
        for m in drain(&mut self.node) {
            self.inbox.push((now, m));
        }
    }

    fn hil_sensor(&self, t: u64, extra_flags: u32) -> HIL_SENSOR_DATA {
        let (a_up, _) = self.climb(t);
        let k = t / IMU_US;
        let mut m = HIL_SENSOR_DATA {
            time_usec: t,
            xacc: jitter(k, 2e-3),
            yacc: jitter(k + 3, 2e-3),
            zacc: -(G + a_up) + jitter(k + 5, 2e-3),
            xgyro: jitter(k + 1, 1e-4),
            ygyro: jitter(k + 2, 1e-4),
            zgyro: jitter(k + 4, 1e-4),
            fields_updated: HilSensorUpdatedFlags::from_bits_truncate(0x3F | extra_flags),
            ..Default::default()
        };
        if self.nan_at.contains(&t) {
            m.xacc = f32::NAN;
        }
        m
    }

    fn mocap_msg(&self, t: u64) -> MavMessage {
        let p = self.truth_ned(t);
        let k = t / IMU_US;
        let mut covariance = [0.0f32; 21];
        covariance[0] = 1e-6;
        covariance[20] = 1e-4;
        MavMessage::ATT_POS_MOCAP(ATT_POS_MOCAP_DATA {
            time_usec: t,
            q: ned_quat_of_yaw(self.yaw_ned),
            x: p.x + jitter(k, 2e-4),
            y: p.y + jitter(k + 2, 2e-4),
            z: p.z + jitter(k + 4, 2e-4),
            covariance,
        })
    }

    /// One IMU sample (and a mocap fix on the 10 ms boundary minus 8 ms); the estimated tick
    /// when the sample ends a lockstep tick.
    fn step(&mut self) {
        self.k += 1;
        let t = self.now();
        let m = self.hil_sensor(t, 0);
        self.send(&MavMessage::HIL_SENSOR(m));
        let tick = self.node.take_hil_sensor_tick();
        match tick {
            Some(tt) => {
                assert_eq!(tt, t, "tick for the sample just sent");
                self.hil_ticks.push(tt);
            }
            None => self.no_tick.push(t),
        }
        if self.mocap && t % TICK_US == TICK_US - 8_000 {
            let msg = self.mocap_msg(t);
            self.send(&msg);
        }
        if let Some(tt) = tick {
            self.node.tick_estimated(tt, None);
            self.collect();
        }
    }

    fn run_us(&mut self, us: u64) {
        let end = self.now() + us;
        while self.now() < end {
            self.step();
        }
    }

    /// Runs until the node's navigation is valid (aligned, position fused), at most `max_us`.
    fn align(&mut self, max_us: u64) {
        let end = self.now() + max_us;
        while self.now() < end {
            self.step();
            if self.node.flight().navigation_ok() && self.node.estimator().estimate().is_some() {
                return;
            }
        }
        panic!("no valid estimate within {max_us} us");
    }

    /// Sends a COMMAND_LONG and returns its COMMAND_ACK result and the STATUSTEXTs it caused.
    fn command(&mut self, command: MavCmd, p: [f32; 7]) -> (MavResult, Vec<String>) {
        self.inbox.clear();
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        });
        self.send(&msg);
        let acks: Vec<_> = self
            .inbox
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.clone()),
                _ => None,
            })
            .collect();
        assert_eq!(acks.len(), 1, "one ack for {command:?}: {acks:?}");
        assert_eq!(
            (acks[0].target_system, acks[0].target_component),
            (255, 190)
        );
        (acks[0].result, texts(&self.inbox))
    }

    fn arm(&mut self) -> (MavResult, Vec<String>) {
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
    }
}

fn texts(inbox: &[(u64, MavMessage)]) -> Vec<String> {
    inbox
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::STATUSTEXT(t) => Some(text_of(t)),
            _ => None,
        })
        .collect()
}

fn sys_status(inbox: &[(u64, MavMessage)]) -> Vec<SYS_STATUS_DATA> {
    inbox
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::SYS_STATUS(s) => Some(s.clone()),
            _ => None,
        })
        .collect()
}

fn estimator_status(inbox: &[(u64, MavMessage)]) -> Vec<(u64, ESTIMATOR_STATUS_DATA)> {
    inbox
        .iter()
        .filter_map(|(t, m)| match m {
            MavMessage::ESTIMATOR_STATUS(s) => Some((*t, s.clone())),
            _ => None,
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// 2. Alignment and the estimated tick
// ---------------------------------------------------------------------------------------------

#[test]
fn hil_sensor_ticks_on_10_ms_boundaries_and_the_estimate_matches_the_mocap() {
    // NED (1, 2, -3), NED yaw 0.5 rad: paper (1, -2, 3), psi -0.5.
    let mut sim = Sim::new(Vector3::new(1.0, 2.0, -3.0), 0.5);
    assert!(!sim.node.flies_estimated());
    sim.run_us(1_500_000);

    // Lockstep: a tick exactly for the samples stamped on a multiple of 10 ms.
    assert_eq!(sim.hil_ticks.len(), 150);
    assert!(sim.hil_ticks.iter().all(|t| t % TICK_US == 0));
    assert!(sim.hil_ticks.windows(2).all(|w| w[1] == w[0] + TICK_US));
    assert_eq!(sim.no_tick.len(), 600);
    assert!(sim.no_tick.iter().all(|t| t % TICK_US != 0));
    // Taken once.
    assert_eq!(sim.node.take_hil_sensor_tick(), None);

    assert!(sim.node.flies_estimated());
    let e = sim.node.estimator().estimate().expect("aligned");
    let paper = Vector3::new(1.0f32, -2.0, 3.0);
    assert!(
        (e.pos - paper).amax() < 0.01,
        "estimate {:?}, mocap (paper) {paper:?}",
        e.pos
    );
    let psi = -0.5f32;
    assert!(
        wrap(e.eta.z - psi).abs() < 1f32.to_radians(),
        "yaw {} vs {psi}",
        e.eta.z
    );
    assert!(e.eta.x.abs() < 1f32.to_radians() && e.eta.y.abs() < 1f32.to_radians());
    assert!(e.vel.amax() < 0.05, "at rest: {:?}", e.vel);
    let st = sim.node.estimator().status();
    assert_eq!(st.imu.refused_frozen, 0);
    assert_eq!(st.imu.refused_non_finite, 0);
    assert_eq!(st.pos.refused, 0);
    assert!(st.pos.fused > 50, "{:?}", st.pos);
    assert!(st.yaw.fused > 50, "{:?}", st.yaw);

    // What the node tells the ground: LOCAL_POSITION_NED of the estimate.
    sim.inbox.clear();
    sim.run_us(100_000);
    let lp: Vec<_> = sim
        .inbox
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::LOCAL_POSITION_NED(p) => Some(p.clone()),
            _ => None,
        })
        .collect();
    assert!(lp.len() >= 4, "LOCAL_POSITION_NED at 50 Hz: {}", lp.len());
    for p in &lp {
        let d = Vector3::new(p.x - 1.0, p.y - 2.0, p.z + 3.0).amax();
        assert!(d < 0.01, "LOCAL_POSITION_NED {p:?}");
        assert!(p.vx.abs() < 0.05 && p.vy.abs() < 0.05 && p.vz.abs() < 0.05);
    }
    let att = sim.inbox.iter().rev().find_map(|(_, m)| match m {
        MavMessage::ATTITUDE(a) => Some(a.clone()),
        _ => None,
    });
    let att = att.expect("ATTITUDE streamed");
    assert!((att.yaw - 0.5).abs() < 1f32.to_radians(), "{att:?}");
}

#[test]
fn only_an_imu_sample_on_a_tick_boundary_ends_a_lockstep_tick() {
    let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
    let mut seq = 0u8;
    // A HIL_SENSOR with only the magnetometer flagged is not an IMU sample: no tick.
    let m = HIL_SENSOR_DATA {
        time_usec: 10_000,
        xmag: 0.21,
        zmag: 0.42,
        fields_updated: HilSensorUpdatedFlags::from_bits_truncate(0x7 << 6),
        ..Default::default()
    };
    node.receive_datagram(0, &frame(&mut seq, &MavMessage::HIL_SENSOR(m)), 10_000);
    assert_eq!(node.take_hil_sensor_tick(), None);
    let m = HIL_SENSOR_DATA {
        time_usec: 20_000,
        zacc: -G,
        fields_updated: HilSensorUpdatedFlags::from_bits_truncate(0x3F),
        ..Default::default()
    };
    node.receive_datagram(0, &frame(&mut seq, &MavMessage::HIL_SENSOR(m)), 20_000);
    assert!(
        node.flies_estimated(),
        "the first HIL_SENSOR switches to the estimate"
    );
    assert_eq!(node.take_hil_sensor_tick(), Some(20_000));
    assert_eq!(node.take_hil_sensor_tick(), None);
}

// ---------------------------------------------------------------------------------------------
// 3. Arming waits for a valid estimate
// ---------------------------------------------------------------------------------------------

#[test]
fn arming_is_refused_before_alignment_and_accepted_after() {
    let mut sim = Sim::new(Vector3::new(0.5, -0.5, 0.0), 0.0);
    sim.run_us(50_000);
    assert!(sim.node.flies_estimated());
    assert!(sim.node.estimator().estimate().is_none(), "not aligned yet");
    let (r, texts) = sim.arm();
    assert_ne!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(
        texts.iter().any(|t| t == "Denied: no valid state estimate"),
        "{texts:?}"
    );
    assert!(!sim.node.flight().armed());

    sim.align(2_000_000);
    let (r, texts) = sim.arm();
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "{texts:?}");
    sim.run_us(20_000);
    assert!(sim.node.flight().armed());
    // Home is where the estimate was at arming (paper frame).
    let home = sim.node.flight().home();
    assert!(
        (home - Vector3::new(0.5, 0.5, 0.0)).amax() < 0.01,
        "{home:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// 4. Refused samples
// ---------------------------------------------------------------------------------------------

#[test]
fn nan_accel_is_refused_counted_and_reported_at_most_once_a_second() {
    let mut sim = Sim::new(Vector3::zeros(), 0.0);
    sim.align(2_000_000);
    sim.run_us(100_000);
    // Off the tick boundaries: 4 ms into the next tick, 100 ms later, and 1.2 s later.
    let a = (sim.now() / TICK_US + 1) * TICK_US + 4_000;
    let b = a + 100_000;
    let c = a + 1_200_000;
    assert!(!a.is_multiple_of(TICK_US) && !b.is_multiple_of(TICK_US) && !c.is_multiple_of(TICK_US));
    sim.nan_at = vec![a, b, c];
    sim.inbox.clear();
    sim.run_us(200_000);
    let st = sim.node.estimator().status();
    assert_eq!(st.imu.refused_non_finite, 2);
    let refused: Vec<_> = texts(&sim.inbox)
        .into_iter()
        .filter(|t| t.starts_with("sample refused"))
        .collect();
    assert_eq!(refused, vec!["sample refused: not finite".to_string()]);
    // A second later the next refusal is reported again.
    sim.run_us(1_100_000);
    assert_eq!(sim.node.estimator().status().imu.refused_non_finite, 3);
    let refused = texts(&sim.inbox)
        .into_iter()
        .filter(|t| t.starts_with("sample refused"))
        .count();
    assert_eq!(refused, 2);
    // The estimate carried on through the refused samples.
    assert!(sim.node.flight().navigation_ok());
    assert!(sim.node.estimator().estimate().is_some());
}

#[test]
fn a_frozen_imu_and_a_repeated_mocap_position_are_refused() {
    // What the jitter of the simulated sensors avoids: 8 bit-identical IMU samples in a row
    // are a frozen sensor, and a position fix bit-identical to the previous one is refused.
    let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
    let mut seq = 0u8;
    let mut inbox = Vec::new();
    for k in 1..=20u64 {
        let t = k * IMU_US;
        let m = HIL_SENSOR_DATA {
            time_usec: t,
            zacc: -G,
            fields_updated: HilSensorUpdatedFlags::from_bits_truncate(0x3F),
            ..Default::default()
        };
        node.receive_datagram(0, &frame(&mut seq, &MavMessage::HIL_SENSOR(m)), t);
        if k % 5 == 1 {
            let mocap = MavMessage::ATT_POS_MOCAP(ATT_POS_MOCAP_DATA {
                time_usec: t,
                q: [1.0, 0.0, 0.0, 0.0],
                x: 1.0,
                y: 2.0,
                z: -3.0,
                covariance: [f32::NAN; 21],
            });
            node.receive_datagram(0, &frame(&mut seq, &mocap), t);
        }
        for m in drain(&mut node) {
            inbox.push((t, m));
        }
    }
    let st = node.estimator().status();
    assert_eq!(st.imu.refused_frozen, 13, "{:?}", st.imu);
    assert_eq!(st.imu.accepted, 7, "{:?}", st.imu);
    assert_eq!((st.pos.accepted, st.pos.refused), (1, 3), "{:?}", st.pos);
    // NaN covariance: the default sigma; the yaw fixes (no frozen check) all accepted.
    assert_eq!(st.yaw.accepted, 4, "{:?}", st.yaw);
    let t = texts(&inbox);
    assert!(t.iter().any(|s| s.starts_with("sample refused")), "{t:?}");
}

// ---------------------------------------------------------------------------------------------
// 5. SYS_STATUS health and ESTIMATOR_STATUS
// ---------------------------------------------------------------------------------------------

#[test]
fn sys_status_health_and_estimator_status_follow_the_estimator() {
    let mut sim = Sim::new(Vector3::new(1.0, 2.0, 0.0), 0.3);
    sim.align(2_000_000);
    sim.run_us(500_000);
    sim.inbox.clear();
    sim.run_us(3_000_000);
    let ss = sys_status(&sim.inbox);
    assert!(
        (2..=4).contains(&ss.len()),
        "SYS_STATUS at 1 Hz: {}",
        ss.len()
    );
    for s in &ss {
        let present = s.onboard_control_sensors_present.bits();
        let health = s.onboard_control_sensors_health.bits();
        for bit in [GYRO, ACCEL, AHRS, GPS, PREARM] {
            assert_ne!(present & bit, 0, "present {present:#x} lacks {bit:#x}");
            assert_ne!(health & bit, 0, "health {health:#x} lacks {bit:#x}");
        }
        assert_eq!(health, present, "all healthy on a valid estimate");
    }
    let es = estimator_status(&sim.inbox);
    assert!(
        (2..=4).contains(&es.len()),
        "ESTIMATOR_STATUS at 1 Hz: {}",
        es.len()
    );
    for (_, e) in &es {
        assert!(e.flags.contains(EstimatorStatusFlags::ESTIMATOR_ATTITUDE));
        assert!(e
            .flags
            .contains(EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_ABS));
        assert!(e
            .flags
            .contains(EstimatorStatusFlags::ESTIMATOR_VELOCITY_HORIZ));
        assert!(e.pos_horiz_accuracy.is_finite() && e.pos_horiz_accuracy < 0.05);
    }

    // The position source stops; IMU and ticks go on.
    sim.mocap = false;
    sim.inbox.clear();
    sim.run_us(5_500_000);
    assert!(!sim.node.flight().navigation_ok());
    let h = sim.node.estimator().health();
    assert!(
        !h.position_valid && h.position_source_lost && h.attitude_valid,
        "{h:?}"
    );
    sim.inbox.clear();
    sim.run_us(2_000_000);
    let ss = sys_status(&sim.inbox);
    assert!(!ss.is_empty());
    for s in &ss {
        let present = s.onboard_control_sensors_present.bits();
        let health = s.onboard_control_sensors_health.bits();
        assert_ne!(present & GPS, 0);
        assert_ne!(present & PREARM, 0);
        assert_eq!(health & GPS, 0, "health {health:#x}");
        assert_eq!(health & PREARM, 0, "health {health:#x}");
        assert_ne!(health & GYRO, 0);
        assert_ne!(health & ACCEL, 0);
        assert_ne!(health & AHRS, 0);
    }
    let es = estimator_status(&sim.inbox);
    assert!((1..=3).contains(&es.len()), "{}", es.len());
    for (_, e) in &es {
        assert!(e.flags.contains(EstimatorStatusFlags::ESTIMATOR_ATTITUDE));
        assert!(!e
            .flags
            .contains(EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_ABS));
        assert!(!e
            .flags
            .contains(EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_REL));
    }
}

#[test]
fn a_node_ticked_on_the_truth_sends_no_estimator_status_and_is_all_healthy() {
    let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
    let state = VehicleState::at_rest(Vector3::new(1.0, 0.0, 0.0), 0.2);
    let mut inbox = Vec::new();
    for i in 1..=300u64 {
        node.tick(i * TICK_US, &state);
        for m in drain(&mut node) {
            inbox.push((i * TICK_US, m));
        }
    }
    assert!(!node.flies_estimated());
    assert!(estimator_status(&inbox).is_empty());
    let ss = sys_status(&inbox);
    assert!(ss.len() >= 2);
    for s in &ss {
        assert_eq!(
            s.onboard_control_sensors_health,
            s.onboard_control_sensors_present
        );
        assert_eq!(s.onboard_control_sensors_present.bits(), 0x1220_002F);
    }
}

// ---------------------------------------------------------------------------------------------
// 6. HIL_GPS, magnetometer, barometer
// ---------------------------------------------------------------------------------------------

#[test]
fn hil_gps_mag_and_baro_are_accepted_and_fused() {
    let origin = GeoOrigin::default();
    let mut node = Node::new(1, origin, Settings::default());
    let mut seq = 0u8;
    let (north, east, up) = (3.0f32, -4.0f32, 1.5f32);
    let mut gps_sent = 0u32;
    let mut mag_sent = 0u32;
    for k in 1..=1000u64 {
        let t = k * IMU_US;
        // Level, facing North: FRD field (0.21, 0, 0.42) of the world field (0.21, 0, -0.42)
        // NWU, with a little jitter.
        let with_aux = k % 10 == 0;
        let flags = 0x3F | if with_aux { (0x7 << 6) | (1 << 11) } else { 0 };
        let m = HIL_SENSOR_DATA {
            time_usec: t,
            xacc: jitter(k, 2e-3),
            yacc: jitter(k + 3, 2e-3),
            zacc: -G + jitter(k + 5, 2e-3),
            xgyro: jitter(k + 1, 1e-4),
            ygyro: jitter(k + 2, 1e-4),
            zgyro: jitter(k + 4, 1e-4),
            xmag: 0.21 + jitter(k, 1e-3),
            ymag: jitter(k + 1, 1e-3),
            zmag: 0.42 + jitter(k + 2, 1e-3),
            pressure_alt: origin.alt_mm as f32 * 1e-3 + up + jitter(k, 0.02),
            fields_updated: HilSensorUpdatedFlags::from_bits_truncate(flags),
            ..Default::default()
        };
        node.receive_datagram(0, &frame(&mut seq, &MavMessage::HIL_SENSOR(m)), t);
        if with_aux {
            mag_sent += 1;
        }
        // GNSS at 10 Hz, on the tick boundary minus 8 ms.
        if t % 100_000 == 2_000 {
            let n = gps_sent as u64;
            let (lat, lon) = origin.global_from_ned(north, east);
            let g = HIL_GPS_DATA {
                time_usec: t,
                lat: lat + (n % 3) as i32 - 1,
                lon,
                alt: origin.alt_mm + (up * 1000.0) as i32 + (n % 5) as i32 - 2,
                eph: 50,
                epv: 80,
                vel: 0,
                vn: 0,
                ve: 0,
                vd: 0,
                cog: 0,
                fix_type: 3,
                satellites_visible: 12,
                ..Default::default()
            };
            node.receive_datagram(0, &frame(&mut seq, &MavMessage::HIL_GPS(g)), t);
            gps_sent += 1;
        }
        if let Some(tt) = node.take_hil_sensor_tick() {
            node.tick_estimated(tt, None);
            drain(&mut node);
        }
    }
    let st = node.estimator().status();
    assert_eq!(st.pos.accepted, gps_sent, "{:?}", st.pos);
    assert_eq!(st.vel.accepted, gps_sent, "{:?}", st.vel);
    assert_eq!(st.mag.accepted, mag_sent, "{:?}", st.mag);
    assert_eq!(st.height.accepted, mag_sent, "{:?}", st.height);
    assert_eq!(
        st.pos.refused + st.vel.refused + st.mag.refused + st.height.refused,
        0
    );
    assert!(st.pos.fused > 0 && st.vel.fused > 0, "{st:?}");
    assert!(st.mag.fused > 0 && st.height.fused > 0, "{st:?}");
    // Aligned on the magnetometer heading (North) and the GNSS position.
    let e = node.estimator().estimate().expect("aligned on GNSS + mag");
    let paper = Vector3::new(north, -east, up);
    assert!((e.pos - paper).amax() < 0.3, "{:?} vs {paper:?}", e.pos);
    assert!(wrap(e.eta.z).abs() < 2f32.to_radians(), "yaw {}", e.eta.z);
    assert!(node.flight().navigation_ok());
}

#[test]
fn hil_gps_without_a_3d_fix_is_ignored() {
    let origin = GeoOrigin::default();
    let mut node = Node::new(1, origin, Settings::default());
    let mut seq = 0u8;
    let m = HIL_SENSOR_DATA {
        time_usec: 10_000,
        zacc: -G,
        fields_updated: HilSensorUpdatedFlags::from_bits_truncate(0x3F),
        ..Default::default()
    };
    node.receive_datagram(0, &frame(&mut seq, &MavMessage::HIL_SENSOR(m)), 10_000);
    let g = HIL_GPS_DATA {
        time_usec: 10_000,
        lat: origin.lat_e7,
        lon: origin.lon_e7,
        alt: origin.alt_mm,
        eph: 50,
        epv: 80,
        fix_type: 2,
        ..Default::default()
    };
    node.receive_datagram(0, &frame(&mut seq, &MavMessage::HIL_GPS(g)), 10_000);
    let st = node.estimator().status();
    assert_eq!(st.pos.accepted + st.pos.refused, 0);
    assert_eq!(st.vel.accepted + st.vel.refused, 0);
}

// ---------------------------------------------------------------------------------------------
// 7. External vision
// ---------------------------------------------------------------------------------------------

fn vision(k: u64) -> MavMessage {
    let mut covariance = [f32::NAN; 21];
    covariance[0] = 1e-4;
    covariance[20] = 1e-3;
    MavMessage::VISION_POSITION_ESTIMATE(VISION_POSITION_ESTIMATE_DATA {
        usec: 0,
        x: 1.0 + jitter(k, 2e-4),
        y: 2.0 + jitter(k + 1, 2e-4),
        z: -0.5 + jitter(k + 2, 2e-4),
        roll: 0.0,
        pitch: 0.0,
        yaw: 0.4,
        covariance,
        reset_counter: 0,
    })
}

fn odometry(k: u64, frame_id: MavFrame) -> MavMessage {
    let mut pose_covariance = [0.0f32; 21];
    pose_covariance[0] = 1e-4;
    pose_covariance[20] = 1e-3;
    MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec: 0,
        x: 1.0 + jitter(k, 2e-4),
        y: 2.0 + jitter(k + 1, 2e-4),
        z: -0.5 + jitter(k + 2, 2e-4),
        q: ned_quat_of_yaw(0.4),
        vx: f32::NAN,
        vy: f32::NAN,
        vz: f32::NAN,
        rollspeed: f32::NAN,
        pitchspeed: f32::NAN,
        yawspeed: f32::NAN,
        pose_covariance,
        velocity_covariance: [f32::NAN; 21],
        frame_id,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        reset_counter: 0,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION,
        quality: 100,
    })
}

#[test]
fn vision_and_local_ned_odometry_are_position_and_yaw_fixes_other_frames_are_ignored() {
    let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
    let mut seq = 0u8;
    let imu = |node: &mut Node, seq: &mut u8, k: u64| {
        let t = k * IMU_US;
        let m = HIL_SENSOR_DATA {
            time_usec: t,
            xacc: jitter(k, 2e-3),
            yacc: jitter(k + 3, 2e-3),
            zacc: -G + jitter(k + 5, 2e-3),
            xgyro: jitter(k + 1, 1e-4),
            ygyro: jitter(k + 2, 1e-4),
            zgyro: jitter(k + 4, 1e-4),
            fields_updated: HilSensorUpdatedFlags::from_bits_truncate(0x3F),
            ..Default::default()
        };
        node.receive_datagram(0, &frame(seq, &MavMessage::HIL_SENSOR(m)), t);
        if let Some(tt) = node.take_hil_sensor_tick() {
            node.tick_estimated(tt, None);
            drain(node);
        }
    };
    // 1.2 s of IMU and VISION_POSITION_ESTIMATE at 50 Hz: counted, aligned on it.
    let mut k = 0u64;
    let mut sent = 0u32;
    while k < 600 {
        k += 1;
        imu(&mut node, &mut seq, k);
        if k % 10 == 3 {
            node.receive_datagram(0, &frame(&mut seq, &vision(k)), k * IMU_US);
            sent += 1;
        }
    }
    let st = node.estimator().status();
    assert_eq!(st.pos.accepted, sent, "{:?}", st.pos);
    assert_eq!(st.yaw.accepted, sent, "{:?}", st.yaw);
    assert_eq!(st.pos.refused + st.yaw.refused, 0);
    let e = node.estimator().estimate().expect("aligned on vision");
    assert!(
        (e.pos - Vector3::new(1.0, -2.0, 0.5)).amax() < 0.02,
        "{:?}",
        e.pos
    );
    assert!(wrap(e.eta.z + 0.4).abs() < 1f32.to_radians(), "{}", e.eta.z);

    // ODOMETRY in LOCAL_NED: position and yaw fixes.
    let before = node.estimator().status();
    let mut sent = 0u32;
    for _ in 0..250 {
        k += 1;
        imu(&mut node, &mut seq, k);
        if k % 10 == 3 {
            let m = odometry(k, MavFrame::MAV_FRAME_LOCAL_NED);
            node.receive_datagram(0, &frame(&mut seq, &m), k * IMU_US);
            sent += 1;
        }
    }
    let st = node.estimator().status();
    assert_eq!(st.pos.accepted - before.pos.accepted, sent);
    assert_eq!(st.yaw.accepted - before.yaw.accepted, sent);
    assert_eq!(st.pos.refused + st.yaw.refused, 0);
    assert!(st.pos.fused > before.pos.fused);

    // ODOMETRY in a body frame: ignored, the counters do not move.
    let before = node.estimator().status();
    for _ in 0..250 {
        k += 1;
        imu(&mut node, &mut seq, k);
        if k % 10 == 3 {
            let m = odometry(k, MavFrame::MAV_FRAME_BODY_FRD);
            node.receive_datagram(0, &frame(&mut seq, &m), k * IMU_US);
        }
    }
    let st = node.estimator().status();
    assert_eq!(st.pos.accepted, before.pos.accepted);
    assert_eq!(st.yaw.accepted, before.yaw.accepted);
    assert_eq!(st.pos.refused, before.pos.refused);
    assert_eq!(st.yaw.refused, before.yaw.refused);
}

// ---------------------------------------------------------------------------------------------
// 8. Losing the position source
// ---------------------------------------------------------------------------------------------

#[test]
fn losing_the_position_source_in_the_air_lands() {
    let mut sim = Sim::new(Vector3::new(1.0, 2.0, 0.0), 0.0);
    sim.align(2_000_000);
    sim.run_us(500_000);
    let (r, t) = sim.arm();
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "{t:?}");
    let (r, t) = sim.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7]);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "{t:?}");
    // The vehicle climbs (the mocap and the accelerometer agree).
    sim.climb_from_us = Some(sim.now());
    sim.run_us(2_000_000);
    let e = sim.node.estimator().estimate().expect("valid");
    assert!(e.pos.z > 0.6, "climbed: {:?}", e.pos);
    assert!(sim.node.flight().armed());
    assert_eq!(
        sim.node.flight().landed_state(),
        smh_firmware::flight::LandedState::Takeoff
    );
    assert_ne!(sim.node.flight().mode(), FlightMode::Land);

    sim.mocap = false;
    sim.inbox.clear();
    // Within the no-aid timeout the estimate is still flown on.
    sim.run_us(4_500_000);
    assert!(sim.node.flight().navigation_ok());
    assert_ne!(sim.node.flight().mode(), FlightMode::Land);
    sim.run_us(1_000_000);
    assert!(!sim.node.flight().navigation_ok());
    assert_eq!(sim.node.flight().mode(), FlightMode::Land);
    assert!(sim.node.flight().failsafe());
    let t = texts(&sim.inbox);
    assert!(
        t.iter()
            .any(|s| s == "Failsafe: no valid position estimate, landing"),
        "{t:?}"
    );
    // HEARTBEAT: armed, AUTO.LAND, MAV_STATE_CRITICAL (failsafe).
    sim.inbox.clear();
    sim.run_us(1_100_000);
    let hb = sim
        .inbox
        .iter()
        .rev()
        .find_map(|(_, m)| match m {
            MavMessage::HEARTBEAT(h) => Some(h.clone()),
            _ => None,
        })
        .expect("heartbeat");
    assert_eq!(hb.custom_mode, 0x0604_0000);
    assert_eq!(hb.system_status, MavState::MAV_STATE_CRITICAL);
}

#[test]
fn losing_the_position_source_on_the_ground_keeps_the_mode_and_refuses_arming() {
    let mut sim = Sim::new(Vector3::new(1.0, 2.0, 0.0), 0.0);
    sim.align(2_000_000);
    sim.run_us(500_000);
    let mode = sim.node.flight().mode();
    sim.mocap = false;
    sim.inbox.clear();
    sim.run_us(5_500_000);
    // The loss is reported. (The text, from FlightEvent::NavigationLost, also says
    // "landing" here although nothing lands on the ground: only the prefix is checked.)
    let t = texts(&sim.inbox);
    assert!(
        t.iter()
            .any(|s| s.starts_with("Failsafe: no valid position estimate")),
        "{t:?}"
    );
    assert!(!sim.node.flight().navigation_ok());
    assert_eq!(sim.node.flight().mode(), mode, "no landing on the ground");
    assert!(!sim.node.flight().failsafe());
    let (r, refusal) = sim.arm();
    assert_ne!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(
        refusal
            .iter()
            .any(|t| t == "Denied: no valid state estimate"),
        "{refusal:?}"
    );
    assert!(!sim.node.flight().armed());

    // The source comes back: the estimate is valid again and arming is accepted.
    sim.mocap = true;
    sim.inbox.clear();
    sim.run_us(1_500_000);
    assert!(sim.node.flight().navigation_ok());
    let t = texts(&sim.inbox);
    assert!(t.iter().any(|s| s == "Position estimate valid"), "{t:?}");
    let (r, t) = sim.arm();
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "{t:?}");
}

#[test]
fn gps_raw_int_always_highres_imu_on_request_and_px4_streams_on_request() {
    let mut s = Sim::new(Vector3::new(1.0, 2.0, -3.0), 0.3);
    s.run_us(2_000_000);
    let gps: Vec<GPS_RAW_INT_DATA> = s
        .inbox
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::GPS_RAW_INT(g) => Some(g.clone()),
            _ => None,
        })
        .collect();
    assert!(
        (2..=3).contains(&gps.len()),
        "GPS_RAW_INT at 1 Hz: {}",
        gps.len()
    );
    assert!(gps
        .iter()
        .all(|g| g.fix_type == GpsFixType::GPS_FIX_TYPE_NO_GPS && g.eph == u16::MAX));
    let imu_count = |s: &Sim| {
        s.inbox
            .iter()
            .filter(|(_, m)| matches!(m, MavMessage::HIGHRES_IMU(_)))
            .count()
    };
    assert_eq!(imu_count(&s), 0, "HIGHRES_IMU is off by default");

    // MAVSDK's set_rate_imu(200): 5000 us; one per 10 ms tick at most.
    let (r, _) = s.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [105.0, 5000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    s.inbox.clear();
    s.run_us(1_000_000);
    let n = imu_count(&s);
    assert!((95..=101).contains(&n), "HIGHRES_IMU in 1 s: {n}");
    let last = s
        .inbox
        .iter()
        .rev()
        .find_map(|(_, m)| match m {
            MavMessage::HIGHRES_IMU(i) => Some(i.clone()),
            _ => None,
        })
        .unwrap();
    let sent = s.hil_sensor(last.time_usec, 0);
    assert_eq!(
        (last.xacc, last.zacc, last.zgyro),
        (sent.xacc, sent.zacc, sent.zgyro)
    );

    // A GNSS fix: GPS_RAW_INT reports it.
    let t = s.now();
    s.send(&MavMessage::HIL_GPS(HIL_GPS_DATA {
        time_usec: t,
        lat: 473_977_500,
        lon: 85_456_000,
        alt: 490_000,
        eph: 80,
        epv: 120,
        fix_type: 3,
        satellites_visible: 12,
        ..Default::default()
    }));
    s.inbox.clear();
    s.run_us(1_100_000);
    let g = s
        .inbox
        .iter()
        .find_map(|(_, m)| match m {
            MavMessage::GPS_RAW_INT(g) => Some(g.clone()),
            _ => None,
        })
        .expect("GPS_RAW_INT");
    assert_eq!(g.fix_type, GpsFixType::GPS_FIX_TYPE_3D_FIX);
    // Through the estimator's sample (local frame, f32) and back: within 1 cm.
    assert!(
        (g.lat - 473_977_500).abs() <= 2 && (g.lon - 85_456_000).abs() <= 2,
        "{g:?}"
    );
    assert!((g.alt - 490_000).abs() <= 10, "{g:?}");
    assert_eq!((g.eph, g.epv), (80, 120));

    // ATTITUDE_QUATERNION and VFR_HUD on request.
    let request = |s: &mut Sim, id: f32| {
        let (r, _) = s.command(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "REQUEST_MESSAGE {id}");
    };
    request(&mut s, 31.0);
    let q = s
        .inbox
        .iter()
        .find_map(|(_, m)| match m {
            MavMessage::ATTITUDE_QUATERNION(q) => Some(q.clone()),
            _ => None,
        })
        .expect("ATTITUDE_QUATERNION");
    let norm = (q.q1 * q.q1 + q.q2 * q.q2 + q.q3 * q.q3 + q.q4 * q.q4).sqrt();
    assert!((norm - 1.0).abs() < 1e-5, "unit quaternion: {norm}");
    request(&mut s, 74.0);
    let hud = s
        .inbox
        .iter()
        .find_map(|(_, m)| match m {
            MavMessage::VFR_HUD(h) => Some(h.clone()),
            _ => None,
        })
        .expect("VFR_HUD");
    assert!(hud.alt.is_finite() && hud.groundspeed >= 0.0);
}

#[test]
fn altitude_scaled_imu_outputs_and_system_time_on_request() {
    let mut s = Sim::new(Vector3::new(1.0, 2.0, -3.0), 0.3);
    s.run_us(2_000_000);
    let off = [141u32, 26, 36, 375, 2];
    assert!(
        !s.inbox.iter().any(|(_, m)| off.contains(&m.message_id())),
        "off by default"
    );
    let request = |s: &mut Sim, id: f32| {
        s.inbox.clear();
        let (r, _) = s.command(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "REQUEST_MESSAGE {id}");
    };
    request(&mut s, 141.0);
    let a = s
        .inbox
        .iter()
        .find_map(|(_, m)| match m {
            MavMessage::ALTITUDE(a) => Some(a.clone()),
            _ => None,
        })
        .expect("ALTITUDE");
    let origin_alt = GeoOrigin::default().alt_mm as f32 * 1e-3;
    assert!((a.altitude_local - 3.0).abs() < 0.2, "{a:?}");
    assert!(
        (a.altitude_amsl - origin_alt - a.altitude_local).abs() < 1e-3,
        "{a:?}"
    );
    assert_eq!(a.altitude_monotonic, a.altitude_amsl);
    assert!(
        a.altitude_terrain < -1000.0 && a.bottom_clearance < 0.0,
        "unknown: {a:?}"
    );

    request(&mut s, 26.0);
    let i = s
        .inbox
        .iter()
        .find_map(|(_, m)| match m {
            MavMessage::SCALED_IMU(i) => Some(i.clone()),
            _ => None,
        })
        .expect("SCALED_IMU");
    // At rest, level: FRD specific force (0, 0, -g) = -1000 mG.
    assert!((i.zacc + 1000).abs() <= 30 && i.xacc.abs() <= 30, "{i:?}");

    // Disarmed: the safe pulses (motors at their disarmed pulse, servos centred).
    request(&mut s, 36.0);
    let o = s
        .inbox
        .iter()
        .find_map(|(_, m)| match m {
            MavMessage::SERVO_OUTPUT_RAW(o) => Some(o.clone()),
            _ => None,
        })
        .expect("SERVO_OUTPUT_RAW");
    let safe = smh_firmware::outputs::safe_pulses_us(&Settings::default().outputs);
    assert_eq!(
        [o.servo1_raw, o.servo2_raw, o.servo3_raw, o.servo4_raw],
        safe
    );
    request(&mut s, 375.0);
    let st = s
        .inbox
        .iter()
        .find_map(|(_, m)| match m {
            MavMessage::ACTUATOR_OUTPUT_STATUS(o) => Some(o.clone()),
            _ => None,
        })
        .expect("ACTUATOR_OUTPUT_STATUS");
    assert_eq!(st.active, 4);
    assert_eq!(st.actuator[..4], safe.map(|p| p as f32));

    request(&mut s, 2.0);
    let t = s
        .inbox
        .iter()
        .find_map(|(_, m)| match m {
            MavMessage::SYSTEM_TIME(t) => Some(t.clone()),
            _ => None,
        })
        .expect("SYSTEM_TIME");
    assert_eq!(t.time_unix_usec, 0);
    assert!(
        (t.time_boot_ms as i64 - (s.now() / 1000) as i64).abs() <= 20,
        "{t:?}"
    );

    // A stream at 10 Hz, then stopped.
    let (r, _) = s.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [36.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    s.inbox.clear();
    s.run_us(1_000_000);
    let count = |s: &Sim| s.inbox.iter().filter(|(_, m)| m.message_id() == 36).count();
    assert!(
        (9..=11).contains(&count(&s)),
        "SERVO_OUTPUT_RAW in 1 s: {}",
        count(&s)
    );
    let (r, _) = s.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [36.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    s.inbox.clear();
    s.run_us(1_000_000);
    assert_eq!(count(&s), 0, "stopped");
}

// ---------------------------------------------------------------------------------------------
// Failure injection on the sensing path
// ---------------------------------------------------------------------------------------------

const FAILURE_UNIT_GYRO: f32 = 0.0;
const FAILURE_UNIT_ACCEL: f32 = 1.0;
const FAILURE_UNIT_VIO: f32 = 6.0;
const FAILURE_OFF: f32 = 1.0;
const FAILURE_STUCK: f32 = 2.0;

impl Sim {
    fn inject(&mut self, unit: f32, kind: f32, instance: f32) -> (MavResult, Vec<String>) {
        self.command(
            MavCmd::MAV_CMD_INJECT_FAILURE,
            [unit, kind, instance, 0.0, 0.0, 0.0, 0.0],
        )
    }

    /// Aligned at (1, 2, 0) NED, SYS_FAILURE_EN set, armed, NAV_TAKEOFF accepted (the truth
    /// climbs once `climb_from_us` is set).
    fn taking_off_with_failure_injection() -> Sim {
        let mut sim = Sim::new(Vector3::new(1.0, 2.0, 0.0), 0.0);
        sim.align(2_000_000);
        sim.run_us(500_000);
        sim.enable_failure_injection();
        assert_eq!(sim.arm().0, MavResult::MAV_RESULT_ACCEPTED);
        let (r, _) = sim.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7]);
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
        sim
    }

    fn enable_failure_injection(&mut self) {
        let mut name = [0u8; 16];
        name[..14].copy_from_slice(b"SYS_FAILURE_EN");
        self.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: f32::from_bits(1),
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_INT32,
        }));
        assert!(self.node.settings().failure_injection);
    }
}

#[test]
fn failure_injection_is_denied_until_sys_failure_en_is_set() {
    let mut sim = Sim::new(Vector3::new(1.0, 2.0, 0.0), 0.0);
    sim.align(2_000_000);
    let (r, t) = sim.inject(FAILURE_UNIT_VIO, FAILURE_OFF, 0.0);
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    assert!(t.iter().any(|s| s.contains("SYS_FAILURE_EN")), "{t:?}");
    sim.enable_failure_injection();
    // Types and units the vehicle does not build: UNSUPPORTED; an instance it lacks: DENIED.
    for (unit, kind) in [(FAILURE_UNIT_VIO, 3.0), (100.0, 2.0), (5.0, FAILURE_OFF)] {
        assert_eq!(
            sim.inject(unit, kind, 0.0).0,
            MavResult::MAV_RESULT_UNSUPPORTED,
            "unit {unit} type {kind}"
        );
    }
    assert_eq!(
        sim.inject(FAILURE_UNIT_VIO, FAILURE_OFF, 2.0).0,
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(
        sim.inject(FAILURE_UNIT_VIO, FAILURE_OFF, 0.5).0,
        MavResult::MAV_RESULT_DENIED
    );
    let (r, t) = sim.inject(FAILURE_UNIT_VIO, FAILURE_OFF, 0.0);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(t.iter().any(|s| s == "Failure injected"), "{t:?}");
}

#[test]
fn vio_off_in_the_air_lands_on_the_position_loss_failsafe_and_ok_restores_the_fixes() {
    let mut sim = Sim::taking_off_with_failure_injection();
    sim.climb_from_us = Some(sim.now());
    sim.run_us(2_000_000);
    let fused = sim.node.estimator().status().pos.accepted;

    // The mocap still sends: the failure, not the sender, stops the fixes.
    assert_eq!(
        sim.inject(FAILURE_UNIT_VIO, FAILURE_OFF, 0.0).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    sim.inbox.clear();
    sim.run_us(5_500_000);
    assert_eq!(sim.node.estimator().status().pos.accepted, fused);
    assert!(!sim.node.flight().navigation_ok());
    assert_eq!(sim.node.flight().mode(), FlightMode::Land);
    assert!(texts(&sim.inbox)
        .iter()
        .any(|s| s == "Failsafe: no valid position estimate, landing"));

    assert_eq!(
        sim.inject(FAILURE_UNIT_VIO, 0.0, 0.0).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    sim.run_us(200_000);
    assert!(sim.node.estimator().status().pos.accepted > fused);
}

#[test]
fn a_stuck_imu_repeats_its_last_sample_and_the_frozen_imu_check_refuses_it() {
    let mut sim = Sim::new(Vector3::new(0.0, 0.0, 0.0), 0.0);
    sim.align(2_000_000);
    sim.enable_failure_injection();
    // The gyro alone stuck: the accelerometer half still moves, so the samples are used (the
    // estimator's frozen check looks at all six axes: a resting gyro repeats its LSBs).
    let before = sim.node.estimator().status().imu;
    assert_eq!(
        sim.inject(FAILURE_UNIT_GYRO, FAILURE_STUCK, 0.0).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    sim.run_us(100_000);
    let gyro_only = sim.node.estimator().status().imu;
    assert_eq!(gyro_only.accepted, before.accepted + 50, "{gyro_only:?}");
    assert_eq!(gyro_only.refused_frozen, 0);
    // Accelerometer stuck too: every sample bit-identical, refused from the 8th on, and the
    // estimator's IMU-loss failsafe follows.
    assert_eq!(
        sim.inject(FAILURE_UNIT_ACCEL, FAILURE_STUCK, 0.0).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    sim.run_us(200_000);
    let both = sim.node.estimator().status().imu;
    assert_eq!(both.accepted, gyro_only.accepted + 7, "{both:?}");
    assert_eq!(both.refused_frozen, 100 - 7, "{both:?}");
    assert!(sim.node.estimator().failsafe());
}

#[test]
fn vibration_at_half_a_hertz_and_odometry_on_request() {
    // At rest the jitter (+-2 mm/s^2 on a 7-sample cycle) is all the vibration there is.
    let mut s = Sim::new(Vector3::new(1.0, 2.0, -3.0), 0.3);
    s.align(2_000_000);
    s.inbox.clear();
    s.run_us(4_100_000);
    let vib: Vec<VIBRATION_DATA> = s
        .inbox
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::VIBRATION(v) => Some(v.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(vib.len(), 2, "0.5 Hz over 4.1 s");
    let v = &vib[1];
    for level in [v.vibration_x, v.vibration_y, v.vibration_z] {
        assert!(level > 1e-4 && level < 3e-3, "at rest: {v:?}");
    }
    assert_eq!(v.clipping_0, 0);

    // ODOMETRY: off by default; on request the estimate, NED pose, body-frame velocity, the
    // estimator's variances on the diagonals.
    assert!(!s.inbox.iter().any(|(_, m)| m.message_id() == 331));
    s.inbox.clear();
    let (r, _) = s.command(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [331.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let o = s
        .inbox
        .iter()
        .find_map(|(_, m)| match m {
            MavMessage::ODOMETRY(o) => Some(o.clone()),
            _ => None,
        })
        .expect("ODOMETRY");
    assert_eq!(o.frame_id, MavFrame::MAV_FRAME_LOCAL_NED);
    assert_eq!(o.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
    assert!(
        (Vector3::new(o.x, o.y, o.z) - Vector3::new(1.0, 2.0, -3.0)).norm() < 0.05,
        "{o:?}"
    );
    let yaw = 2.0 * o.q[3].atan2(o.q[0]);
    assert!(wrap(yaw - 0.3).abs() < 0.05, "NED yaw {yaw}");
    assert!(
        Vector3::new(o.vx, o.vy, o.vz).norm() < 0.05,
        "at rest: {o:?}"
    );
    for i in [0, 6, 11] {
        assert!(
            o.pose_covariance[i] > 0.0 && o.pose_covariance[i] < 1e-2,
            "{o:?}"
        );
    }
    assert!(o.velocity_covariance[0] > 0.0);
    assert_eq!(
        o.estimator_type,
        MavEstimatorType::MAV_ESTIMATOR_TYPE_AUTOPILOT
    );
}

#[test]
fn a_stuck_imu_in_the_air_lands_blind_and_is_not_declared_down_before_the_descent_time() {
    let mut sim = Sim::taking_off_with_failure_injection();
    // The truth (which does not follow the commands) climbs for 3 s, then hovers 1.5 m up,
    // in the air all along.
    sim.climb_from_us = Some(sim.now());
    sim.run_us(3_000_000);
    sim.start_ned = sim.truth_ned(sim.now());
    sim.climb_from_us = None;
    sim.run_us(2_000_000);
    for unit in [FAILURE_UNIT_GYRO, FAILURE_UNIT_ACCEL] {
        assert_eq!(
            sim.inject(unit, FAILURE_STUCK, 0.0).0,
            MavResult::MAV_RESULT_ACCEPTED
        );
    }
    sim.inbox.clear();
    // The IMU refused (frozen) 16 ms later, the estimate 100 ms after: LAND, flown blind.
    sim.run_us(5_000_000);
    assert_eq!(
        sim.node.flight().mode(),
        FlightMode::Land,
        "{:?}",
        texts(&sim.inbox)
    );
    // No sensor says the ground is there: not landed within the descent time (1.5 m at
    // 0.7 m/s, half as long again, plus 5 s: 8.2 s), although the frozen estimate is at rest.
    assert!(sim.node.flight().armed(), "{:?}", texts(&sim.inbox));
    assert_ne!(
        sim.node.flight().landed_state(),
        smh_firmware::flight::LandedState::OnGround
    );
    // After it (and the detector's 1 s): down by then, one way or another; COM_DISARM_LAND
    // (2 s) disarms.
    sim.run_us(7_000_000);
    assert!(!sim.node.flight().armed(), "{:?}", texts(&sim.inbox));
}

// ---------------------------------------------------------------------------------------------
// SMH_HIL_SENSORS: one tick's samples in one frame
// ---------------------------------------------------------------------------------------------

const GYRO_LSB: f32 = 1.0653e-3;
const ACCEL_LSB: f32 = 4.788e-3;

/// IMU sample `k` (FRD) as whole counts: gyro and accelerometer.
fn imu_counts(k: u64) -> ([i16; 3], [i16; 3]) {
    let j = |k: u64| (k % 7) as i16 - 3;
    (
        [j(k + 1), j(k + 2), j(k + 4)],
        [j(k), j(k + 3), -2048 + j(k + 5)],
    )
}

/// The motion capture of tick `n` (NED position, NED yaw), taken 8 ms before the tick.
fn mocap_of(n: u64) -> ([f32; 3], f32) {
    (
        [1.0 + jitter(n, 2e-4), 2.0 + jitter(n + 2, 2e-4), -3.0],
        0.5 + jitter(n, 1e-3),
    )
}

/// Tick `n` (time `n` x 10 ms) as PX4's messages: four HIL_SENSORs, the ATT_POS_MOCAP, a
/// magnetometer and barometer HIL_SENSOR on even ticks, the tick's HIL_SENSOR last.
fn tick_as_standard(n: u64) -> Vec<MavMessage> {
    let t = n * TICK_US;
    let imu = |k: u64| {
        let (g, a) = imu_counts(k);
        let f = |c: i16, lsb: f32| c as f32 * lsb;
        MavMessage::HIL_SENSOR(HIL_SENSOR_DATA {
            time_usec: k * IMU_US,
            xgyro: f(g[0], GYRO_LSB),
            ygyro: f(g[1], GYRO_LSB),
            zgyro: f(g[2], GYRO_LSB),
            xacc: f(a[0], ACCEL_LSB),
            yacc: f(a[1], ACCEL_LSB),
            zacc: f(a[2], ACCEL_LSB),
            fields_updated: HilSensorUpdatedFlags::from_bits_truncate(0x3F),
            ..Default::default()
        })
    };
    let k_tick = t / IMU_US;
    let mut out: Vec<_> = (k_tick - 4..k_tick).map(imu).collect();
    let (p, yaw) = mocap_of(n);
    let mut covariance = [0.0f32; 21];
    covariance[0] = 1e-6;
    covariance[20] = 1e-4;
    out.push(MavMessage::ATT_POS_MOCAP(ATT_POS_MOCAP_DATA {
        time_usec: t - 8_000,
        q: ned_quat_of_yaw(yaw),
        x: p[0],
        y: p[1],
        z: p[2],
        covariance,
    }));
    if n.is_multiple_of(2) {
        out.push(MavMessage::HIL_SENSOR(HIL_SENSOR_DATA {
            time_usec: t - 4_000,
            xmag: 0.21,
            zmag: 0.42,
            fields_updated: HilSensorUpdatedFlags::from_bits_truncate(0x7 << 6),
            ..Default::default()
        }));
        out.push(MavMessage::HIL_SENSOR(HIL_SENSOR_DATA {
            time_usec: t - 6_000,
            pressure_alt: GeoOrigin::default().alt_mm as f32 * 1e-3 + 3.0 + jitter(n, 0.02),
            fields_updated: HilSensorUpdatedFlags::from_bits_truncate(1 << 11),
            ..Default::default()
        }));
    }
    out.push(imu(k_tick));
    out
}

/// The same tick as one SMH_HIL_SENSORS.
fn tick_as_batch(n: u64) -> SMH_HIL_SENSORS_DATA {
    let t = n * TICK_US;
    let mut m = SMH_HIL_SENSORS_DATA {
        time_usec: t,
        gyro_lsb: GYRO_LSB,
        accel_lsb: ACCEL_LSB,
        period_us: IMU_US as u16,
        count: 5,
        mocap_age_us: 8_000,
        mocap_pos_sigma: 1e-3,
        mocap_yaw_sigma: 1e-2,
        flags: SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_MOCAP,
        ..Default::default()
    };
    for i in 0..5 {
        let (g, a) = imu_counts(t / IMU_US - 4 + i as u64);
        m.gyro[3 * i..3 * i + 3].copy_from_slice(&g);
        m.accel[3 * i..3 * i + 3].copy_from_slice(&a);
    }
    (m.mocap_pos, m.mocap_yaw) = mocap_of(n);
    if n.is_multiple_of(2) {
        m.flags |= SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_MAG
            | SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_BARO;
        m.mag = [0.21, 0.0, 0.42];
        m.mag_age_us = 4_000;
        m.pressure_alt = GeoOrigin::default().alt_mm as f32 * 1e-3 + 3.0 + jitter(n, 0.02);
        m.baro_age_us = 6_000;
    }
    m
}

#[test]
fn an_smh_hil_sensors_tick_gives_the_estimator_what_px4s_messages_of_that_tick_give_it() {
    let mut standard = Node::new(1, GeoOrigin::default(), Settings::default());
    let mut batched = Node::new(1, GeoOrigin::default(), Settings::default());
    let (mut seq_a, mut seq_b) = (0u8, 0u8);
    for n in 1..=300u64 {
        let t = n * TICK_US;
        for m in tick_as_standard(n) {
            standard.receive_datagram(0, &frame(&mut seq_a, &m), t);
        }
        let m = MavMessage::SMH_HIL_SENSORS(tick_as_batch(n));
        batched.receive_datagram(0, &frame(&mut seq_b, &m), t);
        // Each ends the tick at its time, once.
        assert_eq!(standard.take_hil_sensor_tick(), Some(t));
        assert_eq!(batched.take_hil_sensor_tick(), Some(t));
        assert_eq!(batched.take_hil_sensor_tick(), None);
        standard.tick_estimated(t, None);
        batched.tick_estimated(t, None);
        drain(&mut standard);
        drain(&mut batched);
    }
    let (a, b) = (standard.estimator().status(), batched.estimator().status());
    for (what, x, y) in [
        ("imu", a.imu.accepted, b.imu.accepted),
        ("pos", a.pos.accepted, b.pos.accepted),
        ("yaw", a.yaw.accepted, b.yaw.accepted),
        ("mag", a.mag.accepted, b.mag.accepted),
        ("height", a.height.accepted, b.height.accepted),
    ] {
        assert_eq!(x, y, "{what} samples accepted: {a:?} vs {b:?}");
        assert!(y > 0, "{what}: {b:?}");
    }
    assert_eq!(b.imu.accepted, 1_500);
    let (ea, eb) = (
        standard.estimator().estimate().expect("aligned"),
        batched.estimator().estimate().expect("aligned"),
    );
    // The same samples; only the yaw reaches the estimator by another f32 route (a
    // quaternion there, the angle here).
    assert!(
        (ea.pos - eb.pos).amax() < 1e-5,
        "{:?} vs {:?}",
        ea.pos,
        eb.pos
    );
    assert!(
        (ea.vel - eb.vel).amax() < 1e-5,
        "{:?} vs {:?}",
        ea.vel,
        eb.vel
    );
    assert!(
        (ea.eta - eb.eta).amax() < 1e-5,
        "{:?} vs {:?}",
        ea.eta,
        eb.eta
    );
    assert!(
        (eb.pos - Vector3::new(1.0, -2.0, 3.0)).amax() < 0.01,
        "{:?}",
        eb.pos
    );
}

#[test]
fn an_smh_hil_sensors_without_samples_or_stamped_before_zero_changes_nothing_and_never_panics() {
    let mut node = Node::new(1, GeoOrigin::default(), Settings::default());
    let mut seq = 0u8;
    let mut send = |node: &mut Node, m: SMH_HIL_SENSORS_DATA| {
        node.receive_datagram(0, &frame(&mut seq, &MavMessage::SMH_HIL_SENSORS(m)), 0);
    };
    // No IMU sample: not a tick, nothing accepted.
    let mut m = tick_as_batch(1);
    m.count = 0;
    send(&mut node, m.clone());
    assert_eq!(node.take_hil_sensor_tick(), None);
    assert_eq!(node.estimator().status().imu.accepted, 0);
    // Five samples 4 ms apart ending at 10 ms: the first would be at -6 ms and is dropped, as
    // are fixes older than the clock's zero; more than five counts is five.
    m.count = 255;
    m.period_us = 4_000;
    m.mocap_age_us = 20_000;
    send(&mut node, m);
    assert_eq!(node.take_hil_sensor_tick(), Some(TICK_US));
    let st = node.estimator().status();
    assert_eq!(st.imu.accepted, 3, "{st:?}");
    assert_eq!(st.pos.accepted + st.pos.refused, 0, "{st:?}");
}
