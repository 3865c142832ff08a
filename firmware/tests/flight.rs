//! The flight-mode manager driven by a test clock and a simulated vehicle that follows the
//! reference exactly (state = reference, held up by the ground at z = 0), plus cases with a
//! stale or offset state.

#![allow(clippy::field_reassign_with_default)]

use nalgebra::Vector3;
use proptest::prelude::*;
use smh_firmware::control::{wrap_pi, VehicleState};
use smh_firmware::flight::*;
use smh_firmware::ReferenceSample;

const TICK_US: u64 = 10_000;

struct Sim {
    fm: FlightManager,
    now: u64,
    state: VehicleState,
    /// The state follows the reference (else it stays where it is).
    follow: bool,
    prev: Option<ReferenceSample>,
    outs: Vec<FlightOutput>,
    events: Vec<FlightEvent>,
    /// Largest per-tick jumps of pos and vel seen (continuity), in the air.
    max_dpos: f32,
    max_dvel: f32,
}

impl Sim {
    fn new(params: FlightParams) -> Sim {
        let fm = FlightManager::new(params, Vector3::zeros(), 0.0).unwrap();
        Sim {
            fm,
            now: 1_000_000,
            state: VehicleState::at_rest(Vector3::zeros(), 0.0),
            follow: true,
            prev: None,
            outs: Vec::new(),
            events: Vec::new(),
            max_dpos: 0.0,
            max_dvel: 0.0,
        }
    }

    fn default() -> Sim {
        Sim::new(FlightParams::default())
    }

    fn tick(&mut self) -> FlightOutput {
        self.now += TICK_US;
        let out = self.fm.update(self.now, &self.state);
        let r = out.reference;
        assert!(r.is_finite(), "non-finite reference {r:?}");
        if let Some(p) = self.prev {
            if out.armed {
                self.max_dpos = self.max_dpos.max((r.pos - p.pos).amax());
                self.max_dvel = self.max_dvel.max((r.vel - p.vel).amax());
            }
        }
        self.prev = Some(r);
        if self.follow {
            self.state.pos = r.pos;
            self.state.vel = r.vel;
            self.state.eta.z = r.yaw;
            if self.state.pos.z < 0.0 {
                self.state.pos.z = 0.0;
                self.state.vel.z = 0.0;
            }
        }
        self.events.extend(out.events.iter().copied());
        self.outs.push(out.clone());
        out
    }

    fn run_s(&mut self, s: f32) -> FlightOutput {
        let mut out = self.tick();
        for _ in 1..(s * 1e6 / TICK_US as f32) as usize {
            out = self.tick();
        }
        out
    }

    /// Runs until `pred` (or `max_s`); returns whether it happened.
    fn run_until(&mut self, max_s: f32, pred: impl Fn(&FlightOutput) -> bool) -> bool {
        for _ in 0..(max_s * 1e6 / TICK_US as f32) as usize {
            if pred(&self.tick()) {
                return true;
            }
        }
        false
    }

    fn arm(&mut self) {
        self.fm.arm(self.now, &self.state, false).unwrap();
    }

    /// Armed, taken off and hovering at the takeoff altitude in Hold.
    fn airborne() -> Sim {
        let mut s = Sim::default();
        s.tick();
        s.arm();
        s.fm.takeoff(s.now).unwrap();
        assert!(s.run_until(30.0, |o| o.mode == FlightMode::Hold));
        s.run_s(0.5);
        s
    }

    fn has(&self, e: FlightEvent) -> bool {
        self.events.contains(&e)
    }

    fn assert_continuous(&self) {
        let l = self.fm.params().shaper;
        assert!(
            self.max_dpos <= l.h_vel.max(l.up_vel) * 0.01 + 1e-3,
            "pos jump {}",
            self.max_dpos
        );
        assert!(
            self.max_dvel <= l.h_acc.max(l.v_acc) * 0.01 + 1e-3,
            "vel jump {}",
            self.max_dvel
        );
    }

    fn sp_pos(&mut self, p: Vector3<f32>) -> Result<(), Refusal> {
        let sp = OffboardSetpoint {
            pos: Some(p),
            yaw: Some(0.0),
            ..Default::default()
        };
        self.fm.offboard_setpoint(self.now, sp)
    }
}

#[test]
fn boots_disarmed_landed_in_hold() {
    let mut s = Sim::default();
    let o = s.tick();
    assert_eq!(o.mode, FlightMode::Hold);
    assert_eq!(o.landed, LandedState::OnGround);
    assert!(!o.armed && !o.motors_on && !o.failsafe);
    assert_eq!(o.reference, ReferenceSample::hold(Vector3::zeros(), 0.0));
}

#[test]
fn arming_is_idempotent_and_sets_home() {
    let mut s = Sim::default();
    s.state.pos = Vector3::new(3.0, -2.0, 0.1);
    s.tick();
    s.arm();
    s.arm();
    let o = s.tick();
    assert!(o.armed && o.motors_on);
    assert_eq!(
        s.events
            .iter()
            .filter(|e| **e == FlightEvent::Armed)
            .count(),
        1
    );
    assert_eq!(s.fm.home(), Vector3::new(3.0, -2.0, 0.1));
    assert_eq!(o.landed, LandedState::OnGround);
}

#[test]
fn arming_refused_with_nan_state_in_air_or_moving() {
    let mut s = Sim::default();
    s.tick();
    let mut bad = s.state;
    bad.vel.x = f32::NAN;
    assert_eq!(s.fm.arm(s.now, &bad, false), Err(Refusal::NonFiniteState));
    assert_eq!(s.fm.arm(s.now, &bad, true), Err(Refusal::NonFiniteState));
    let mut moving = s.state;
    moving.vel.x = 3.0;
    assert_eq!(s.fm.arm(s.now, &moving, false), Err(Refusal::Moving));
    assert!(!s.fm.armed());
    // Forced arming skips everything but finiteness.
    s.fm.arm(s.now, &moving, true).unwrap();
    assert!(s.fm.armed());
    // In the air: disarm refused, forced disarm ok, re-arm in the air refused.
    let mut s = Sim::airborne();
    assert_eq!(s.fm.disarm(s.now, false), Err(Refusal::InAir));
    assert!(s.fm.armed());
    s.fm.disarm(s.now, true).unwrap();
    let o = s.tick();
    assert!(!o.armed && !o.motors_on);
    assert!(s.has(FlightEvent::Disarmed(DisarmReason::Forced)));
}

#[test]
fn arming_refused_in_air_without_force() {
    let mut s = Sim::airborne();
    s.fm.disarm(s.now, true).unwrap();
    s.tick();
    // PX4-like: disarmed counts as landed, so the in-air refusal comes from the speed check
    // only when moving; at hover the land band (home altitude) is the arming position.
    let mut falling = s.state;
    falling.vel.z = -3.0;
    assert_eq!(s.fm.arm(s.now, &falling, false), Err(Refusal::Moving));
}

#[test]
fn disarm_on_ground_and_twice_is_ok() {
    let mut s = Sim::default();
    s.tick();
    s.arm();
    s.fm.disarm(s.now, false).unwrap();
    s.fm.disarm(s.now, false).unwrap();
    let o = s.tick();
    assert!(!o.armed);
    assert!(s.has(FlightEvent::Disarmed(DisarmReason::Command)));
}

#[test]
fn takeoff_needs_arming_then_climbs_smoothly_to_mis_takeoff_alt_and_holds() {
    let mut s = Sim::default();
    s.tick();
    assert_eq!(s.fm.takeoff(s.now), Err(Refusal::NotArmed));
    assert_eq!(
        s.fm.set_mode(s.now, FlightMode::Takeoff),
        Err(Refusal::NotArmed)
    );
    s.arm();
    s.fm.set_mode(s.now, FlightMode::Takeoff).unwrap();
    let o = s.tick();
    assert_eq!(o.landed, LandedState::Takeoff);
    assert!(s.run_until(30.0, |o| o.mode == FlightMode::Hold));
    assert!(s.has(FlightEvent::TakeoffComplete));
    assert!(s.has(FlightEvent::LiftOff));
    let o = s.run_s(1.0);
    assert!((o.reference.pos.z - 2.5).abs() < 0.06, "{:?}", o.reference);
    assert_eq!(o.landed, LandedState::InAir);
    let max_z = s.outs.iter().map(|o| o.reference.pos.z).fold(0.0, f32::max);
    assert!(max_z < 2.5 * 1.01 + 0.05, "overshoot {max_z}");
    s.assert_continuous();
}

#[test]
fn land_descends_lands_and_auto_disarms_after_com_disarm_land() {
    let mut s = Sim::airborne();
    s.fm.land(s.now).unwrap();
    let o = s.tick();
    assert_eq!(o.landed, LandedState::Landing);
    s.run_s(1.5);
    let vz = s.outs.last().unwrap().reference.vel.z;
    assert!((vz + 0.7).abs() < 0.01, "land speed {vz}");
    assert!(s.run_until(20.0, |o| o.events.contains(&FlightEvent::Landed)));
    let t_landed = s.now;
    assert_eq!(s.fm.landed_state(), LandedState::OnGround);
    assert!(s.fm.armed());
    assert!(s.run_until(5.0, |o| !o.armed));
    let dt = s.now - t_landed;
    assert!(
        (1_990_000..=2_020_000).contains(&dt),
        "disarmed after {dt} us"
    );
    assert!(s.has(FlightEvent::Disarmed(DisarmReason::AutoLand)));
    s.assert_continuous();
    // After the auto-disarm, disarm and arm are accepted on the ground.
    s.fm.disarm(s.now, false).unwrap();
    s.tick();
    s.arm();
}

#[test]
fn preflight_auto_disarm_after_com_disarm_prflt() {
    let mut s = Sim::default();
    s.tick();
    s.arm();
    let t0 = s.now;
    assert!(s.run_until(15.0, |o| !o.armed));
    let dt = s.now - t0;
    assert!((10_000_000..=10_020_000).contains(&dt), "{dt}");
    assert!(s.has(FlightEvent::Disarmed(DisarmReason::AutoPreflight)));
}

#[test]
fn hold_and_posctl_on_the_ground_stay_landed() {
    let mut s = Sim::default();
    s.tick();
    s.arm();
    s.fm.set_mode(s.now, FlightMode::Posctl).unwrap();
    let o = s.run_s(2.0);
    assert_eq!(o.mode, FlightMode::Posctl);
    assert_eq!(o.landed, LandedState::OnGround);
    assert_eq!(o.reference.pos, Vector3::zeros());
    s.fm.set_mode(s.now, FlightMode::Hold).unwrap();
    s.fm.set_mode(s.now, FlightMode::Hold).unwrap();
    assert_eq!(s.run_s(1.0).landed, LandedState::OnGround);
}

#[test]
fn rtl_climbs_above_home_returns_and_lands() {
    let mut s = Sim::airborne();
    assert_eq!(
        Sim::default().fm.set_mode(0, FlightMode::Rtl),
        Err(Refusal::NotArmed)
    );
    // Fly away in offboard first.
    s.sp_pos(Vector3::new(8.0, -6.0, 4.0)).unwrap();
    s.fm.set_mode(s.now, FlightMode::Offboard).unwrap();
    for _ in 0..1500 {
        s.sp_pos(Vector3::new(8.0, -6.0, 4.0)).unwrap();
        s.tick();
    }
    s.fm.set_mode(s.now, FlightMode::Rtl).unwrap();
    let start = s.outs.len();
    assert!(s.run_until(120.0, |o| !o.armed));
    let path = &s.outs[start..];
    let max_z = path.iter().map(|o| o.reference.pos.z).fold(0.0, f32::max);
    assert!(
        (10.0 - 0.06..10.2).contains(&max_z),
        "return altitude {max_z}"
    );
    // Never moves horizontally below the return altitude before it is over home.
    for o in path {
        let away = o.reference.pos.xy().norm() > 0.1;
        let low = o.reference.pos.z < 9.9;
        let still_out = (o.reference.pos.xy() - Vector3::new(8.0f32, -6.0, 0.0).xy()).norm() > 0.05;
        assert!(
            !(away && low && still_out),
            "moved low: {:?}",
            o.reference.pos
        );
    }
    assert!(s.state.pos.xy().norm() < 0.06 && s.state.pos.z == 0.0);
    assert!(s.has(FlightEvent::Landed));
    assert!(s.has(FlightEvent::Disarmed(DisarmReason::AutoLand)));
    s.assert_continuous();
}

#[test]
fn offboard_refused_without_a_recent_setpoint_and_accepted_after_one() {
    let mut s = Sim::airborne();
    assert_eq!(
        s.fm.set_mode(s.now, FlightMode::Offboard),
        Err(Refusal::NoOffboardSignal)
    );
    assert_eq!(s.fm.mode(), FlightMode::Hold);
    s.sp_pos(Vector3::new(0.0, 0.0, 3.0)).unwrap();
    s.run_s(1.5); // stale now
    assert_eq!(
        s.fm.set_mode(s.now, FlightMode::Offboard),
        Err(Refusal::NoOffboardSignal)
    );
    s.sp_pos(Vector3::new(0.0, 0.0, 3.0)).unwrap();
    s.fm.set_mode(s.now, FlightMode::Offboard).unwrap();
    s.fm.set_mode(s.now, FlightMode::Offboard).unwrap();
    assert_eq!(s.tick().mode, FlightMode::Offboard);
    // Disarmed entry is allowed too (as PX4).
    let mut g = Sim::default();
    g.tick();
    g.sp_pos(Vector3::new(0.0, 0.0, 2.0)).unwrap();
    g.fm.set_mode(g.now, FlightMode::Offboard).unwrap();
    g.arm();
    for _ in 0..300 {
        g.sp_pos(Vector3::new(0.0, 0.0, 2.0)).unwrap();
        g.tick();
    }
    assert!(g.state.pos.z > 1.0);
    assert_eq!(g.fm.landed_state(), LandedState::InAir);
}

#[test]
fn pva_setpoint_passes_through_exactly() {
    let mut s = Sim::airborne();
    let sp = OffboardSetpoint {
        pos: Some(Vector3::new(0.1, 0.2, 2.6)),
        vel: Some(Vector3::new(0.5, -0.3, 0.1)),
        acc: Some(Vector3::new(0.2, 0.1, -0.05)),
        yaw: Some(0.3),
        yaw_rate: Some(0.1),
    };
    s.fm.offboard_setpoint(s.now, sp).unwrap();
    s.fm.set_mode(s.now, FlightMode::Offboard).unwrap();
    let r = s.tick().reference;
    assert_eq!(r.pos, sp.pos.unwrap());
    assert_eq!(r.vel, sp.vel.unwrap());
    assert_eq!(r.acc, sp.acc.unwrap());
    assert!((r.yaw - 0.3).abs() < 1e-6 && r.yaw_rate == 0.1);
    // Then a position-only setpoint: shaped from there, bumpless.
    s.sp_pos(Vector3::new(0.0, 0.0, 2.5)).unwrap();
    let r2 = s.tick().reference;
    assert!((r2.vel - r.vel).amax() < 0.03 && (r2.pos - r.pos).amax() < 0.01);
}

#[test]
fn position_only_setpoint_is_shaped_within_limits_for_a_100_m_step() {
    let mut s = Sim::airborne();
    let target = Vector3::new(100.0, 0.0, 2.5);
    s.sp_pos(target).unwrap();
    s.fm.set_mode(s.now, FlightMode::Offboard).unwrap();
    for _ in 0..8000 {
        s.sp_pos(target).unwrap();
        s.tick();
    }
    let l = s.fm.params().shaper;
    for o in &s.outs {
        assert!(o.reference.acc.norm() <= l.h_acc + 1e-3);
        assert!(o.reference.vel.xy().norm() <= l.h_vel + 1e-3);
        assert!(o.reference.pos.x <= 100.0 * 1.01);
    }
    assert!((s.state.pos - target).norm() < 0.01);
    s.assert_continuous();
}

#[test]
fn velocity_only_setpoints_move_the_position_reference() {
    let mut s = Sim::airborne();
    let sp = OffboardSetpoint {
        vel: Some(Vector3::new(1.0, 0.0, 0.0)),
        yaw_rate: Some(0.2),
        ..Default::default()
    };
    s.fm.offboard_setpoint(s.now, sp).unwrap();
    s.fm.set_mode(s.now, FlightMode::Offboard).unwrap();
    for _ in 0..500 {
        s.fm.offboard_setpoint(s.now, sp).unwrap();
        s.tick();
    }
    let r = s.outs.last().unwrap().reference;
    assert!((r.vel.x - 1.0).abs() < 1e-3 && r.pos.x > 3.0);
    assert!((r.yaw_rate - 0.2).abs() < 1e-3);
    s.assert_continuous();
}

#[test]
fn acceleration_only_setpoints_are_flown_on_the_measured_state() {
    let mut s = Sim::airborne();
    // The vehicle moves on its own (the state does not follow the reference): the reference
    // is its measured position and velocity, with the setpoint's acceleration.
    s.follow = false;
    s.state.pos = Vector3::new(1.0, 2.0, 2.5);
    s.state.vel = Vector3::new(0.3, 0.0, 0.0);
    let sp = OffboardSetpoint {
        acc: Some(Vector3::new(1.0, -0.5, 0.0)),
        ..Default::default()
    };
    s.fm.offboard_setpoint(s.now, sp).unwrap();
    s.fm.set_mode(s.now, FlightMode::Offboard).unwrap();
    let yaw0 = s.outs.last().unwrap().reference.yaw;
    for _ in 0..50 {
        s.fm.offboard_setpoint(s.now, sp).unwrap();
        s.tick();
    }
    let r = s.outs.last().unwrap().reference;
    assert_eq!((r.pos, r.vel), (s.state.pos, s.state.vel));
    assert_eq!(r.acc, Vector3::new(1.0, -0.5, 0.0));
    assert!(
        (r.yaw - yaw0).abs() < 1e-6,
        "yaw held: {} -> {}",
        yaw0,
        r.yaw
    );
    // With a yaw rate the heading turns; with a yaw it is that yaw.
    let turning = OffboardSetpoint {
        yaw_rate: Some(0.5),
        ..sp
    };
    for _ in 0..100 {
        s.fm.offboard_setpoint(s.now, turning).unwrap();
        s.tick();
    }
    let r = s.outs.last().unwrap().reference;
    assert!(
        (r.yaw - yaw0 - 0.5).abs() < 0.02,
        "turned: {}",
        r.yaw - yaw0
    );
    assert_eq!(r.yaw_rate, 0.5);
    let pointed = OffboardSetpoint {
        yaw: Some(-1.0),
        ..sp
    };
    s.fm.offboard_setpoint(s.now, pointed).unwrap();
    s.tick();
    assert_eq!(s.outs.last().unwrap().reference.yaw, -1.0);
    // A position setpoint takes over from where the vehicle is.
    s.sp_pos(Vector3::new(1.0, 2.0, 2.5)).unwrap();
    s.tick();
    let r = s.outs.last().unwrap().reference;
    assert!((r.pos - s.state.pos).norm() < 0.01, "bumpless: {:?}", r.pos);
    assert_eq!(s.fm.mode(), FlightMode::Offboard);
}

fn offboard_loss(action: OffboardLossAction) -> Sim {
    let mut p = FlightParams::default();
    p.offboard_loss_action = action;
    let mut s = Sim::new(p);
    s.tick();
    s.arm();
    s.fm.takeoff(s.now).unwrap();
    assert!(s.run_until(30.0, |o| o.mode == FlightMode::Hold));
    s.sp_pos(Vector3::new(1.0, 1.0, 3.0)).unwrap();
    s.fm.set_mode(s.now, FlightMode::Offboard).unwrap();
    for _ in 0..200 {
        s.sp_pos(Vector3::new(1.0, 1.0, 3.0)).unwrap();
        s.tick();
    }
    let last = s.now;
    assert!(s.run_until(2.0, |o| o.mode != FlightMode::Offboard));
    let dt = s.now - last;
    assert!(
        (1_000_000..=1_020_000).contains(&dt),
        "left offboard after {dt} us"
    );
    assert!(s.has(FlightEvent::OffboardLost));
    let o = s.tick();
    assert!(o.armed && o.failsafe);
    s
}

#[test]
fn offboard_loss_goes_to_hold_stays_armed_and_needs_a_new_mode_command() {
    let mut s = offboard_loss(OffboardLossAction::Hold);
    assert_eq!(s.fm.mode(), FlightMode::Hold);
    let z = s.state.pos.z;
    s.sp_pos(Vector3::new(1.0, 1.0, 3.0)).unwrap(); // setpoints resume
    let o = s.run_s(3.0);
    assert_eq!(o.mode, FlightMode::Hold, "no automatic return to offboard");
    assert!((s.state.pos.z - z).abs() < 1.5);
    // Clears on the next commanded mode change (MAVSDK's offboard.stop() = Hold).
    s.fm.set_mode(s.now, FlightMode::Hold).unwrap();
    assert!(!s.tick().failsafe);
    s.assert_continuous();
}

#[test]
fn offboard_loss_can_land() {
    let mut s = offboard_loss(OffboardLossAction::Land);
    assert_eq!(s.fm.mode(), FlightMode::Land);
    assert!(s.run_until(30.0, |o| !o.armed));
    assert!(s.has(FlightEvent::Landed));
    s.assert_continuous();
}

#[test]
fn rejected_setpoints_are_counted_and_are_not_proof_of_life() {
    let mut s = Sim::airborne();
    let bad = [
        OffboardSetpoint {
            pos: Some(Vector3::new(f32::NAN, 0.0, 0.0)),
            ..Default::default()
        },
        OffboardSetpoint {
            pos: Some(Vector3::new(20_000.0, 0.0, 0.0)),
            ..Default::default()
        },
        OffboardSetpoint {
            vel: Some(Vector3::new(0.0, 60.0, 0.0)),
            ..Default::default()
        },
        OffboardSetpoint {
            vel: Some(Vector3::new(0.0, f32::INFINITY, 0.0)),
            ..Default::default()
        },
        OffboardSetpoint {
            pos: Some(Vector3::zeros()),
            yaw: Some(f32::NAN),
            ..Default::default()
        },
        OffboardSetpoint {
            acc: Some(Vector3::new(0.0, 0.0, 60.0)),
            ..Default::default()
        },
        OffboardSetpoint::default(),
    ];
    for sp in bad {
        assert!(s.fm.offboard_setpoint(s.now, sp).is_err());
    }
    assert_eq!(s.fm.rejected_setpoints(), bad.len() as u32);
    assert_eq!(
        s.fm.set_mode(s.now, FlightMode::Offboard),
        Err(Refusal::NoOffboardSignal)
    );
    // In offboard, a stream of rejected setpoints does not keep it alive.
    s.sp_pos(Vector3::new(0.0, 0.0, 3.0)).unwrap();
    s.fm.set_mode(s.now, FlightMode::Offboard).unwrap();
    for _ in 0..150 {
        let _ = s.fm.offboard_setpoint(s.now, bad[0]);
        s.tick();
    }
    assert_eq!(s.fm.mode(), FlightMode::Hold);
    assert!(s.fm.failsafe());
}

#[test]
fn helix_starts_from_hover_reports_progress_and_ends_in_hold() {
    let mut s = Sim::airborne();
    let hover = s.outs.last().unwrap().reference.pos;
    s.fm.fly_trajectory(s.now, &s.state.clone(), BuiltIn::Helix)
        .unwrap();
    let o = s.tick();
    assert_eq!(o.mode, FlightMode::Trajectory);
    assert!((o.reference.pos - hover).norm() < 0.02);
    assert_eq!(o.trajectory_progress.unwrap().0, BuiltInKind::Helix);
    let o = s.run_s(30.0);
    let (_, p) = o.trajectory_progress.unwrap();
    assert!((p - 0.5).abs() < 0.01, "progress {p}");
    assert!(s.run_until(31.0, |o| o.mode == FlightMode::Hold));
    assert!(s.has(FlightEvent::TrajectoryComplete));
    let o = s.run_s(5.0);
    assert!(o.reference.vel.norm() < 1e-3);
    assert!((o.reference.pos.z - (hover.z + 60.0)).abs() < 2.0);
}

#[test]
fn rest_to_rest_flies_a_quintic_and_ends_in_hold() {
    let mut s = Sim::airborne();
    let hover = s.outs.last().unwrap().reference.pos;
    let target = hover + Vector3::new(5.0, 5.0, 5.0);
    let kind = BuiltIn::RestToRest {
        target,
        duration_us: 10_000_000,
        yaw: Some(0.785),
    };
    s.fm.fly_trajectory(s.now, &s.state.clone(), kind).unwrap();
    assert!(s.run_until(11.0, |o| o.mode == FlightMode::Hold));
    let o = s.run_s(0.5);
    assert!((o.reference.pos - target).norm() < 1e-3);
    assert!((o.reference.yaw - 0.785).abs() < 1e-3);
    s.assert_continuous();
    // Invalid ones are refused.
    let bad = BuiltIn::RestToRest {
        target: Vector3::new(f32::NAN, 0.0, 0.0),
        duration_us: 1,
        yaw: None,
    };
    assert_eq!(
        s.fm.fly_trajectory(s.now, &s.state.clone(), bad),
        Err(Refusal::InvalidTrajectory)
    );
    let fast = BuiltIn::RestToRest {
        target: Vector3::new(500.0, 0.0, 3.0),
        duration_us: 1_000_000,
        yaw: None,
    };
    assert_eq!(
        s.fm.fly_trajectory(s.now, &s.state.clone(), fast),
        Err(Refusal::InvalidTrajectory)
    );
}

#[test]
fn trajectories_refused_on_ground_or_moving_and_aborted_by_land_or_mode_change() {
    let mut g = Sim::default();
    g.tick();
    g.arm();
    assert_eq!(
        g.fm.fly_trajectory(g.now, &g.state.clone(), BuiltIn::Helix),
        Err(Refusal::OnGround)
    );
    assert_eq!(
        g.fm.set_mode(g.now, FlightMode::Trajectory),
        Err(Refusal::UseFlyTrajectory)
    );

    let mut s = Sim::airborne();
    let mut moving = s.state;
    moving.vel.x = 0.5;
    assert_eq!(
        s.fm.fly_trajectory(s.now, &moving, BuiltIn::Helix),
        Err(Refusal::Moving)
    );
    s.fm.fly_trajectory(s.now, &s.state.clone(), BuiltIn::Helix)
        .unwrap();
    s.run_s(5.0);
    s.fm.land(s.now).unwrap();
    let o = s.tick();
    assert_eq!(o.mode, FlightMode::Land);
    assert!(o.trajectory_progress.is_none());
    assert!(s.run_until(60.0, |o| !o.armed));

    let mut s = Sim::airborne();
    s.fm.fly_trajectory(s.now, &s.state.clone(), BuiltIn::Helix)
        .unwrap();
    s.run_s(5.0);
    let v = s.outs.last().unwrap().reference.vel;
    s.fm.set_mode(s.now, FlightMode::Hold).unwrap();
    let o = s.tick();
    assert_eq!(o.mode, FlightMode::Hold);
    assert!((o.reference.vel - v).amax() < 0.03, "abort is bumpless");
    s.run_s(5.0);
    assert!(s.outs.last().unwrap().reference.vel.norm() < 1e-3);
}

#[test]
fn reference_continuous_across_every_transition() {
    let mut s = Sim::airborne();
    s.sp_pos(Vector3::new(5.0, 0.0, 4.0)).unwrap();
    s.fm.set_mode(s.now, FlightMode::Offboard).unwrap();
    for _ in 0..150 {
        s.sp_pos(Vector3::new(5.0, 0.0, 4.0)).unwrap();
        s.tick();
    }
    s.fm.set_mode(s.now, FlightMode::Hold).unwrap();
    s.run_s(0.7);
    s.fm.set_mode(s.now, FlightMode::Rtl).unwrap();
    s.run_s(2.0);
    s.fm.set_mode(s.now, FlightMode::Posctl).unwrap();
    s.run_s(0.3);
    s.fm.takeoff(s.now).unwrap();
    s.run_s(1.0);
    s.fm.land(s.now).unwrap();
    s.run_s(1.0);
    s.fm.set_mode(s.now, FlightMode::Hold).unwrap();
    s.run_s(5.0);
    s.assert_continuous();
}

#[test]
fn stale_state_and_offset_state_keep_the_reference_finite_and_sane() {
    // The vehicle does not move (stale state): takeoff reference climbs anyway, landed state
    // stays on the ground, nothing explodes.
    let mut s = Sim::default();
    s.follow = false;
    s.tick();
    s.arm();
    s.fm.takeoff(s.now).unwrap();
    assert!(s.run_until(30.0, |o| o.mode == FlightMode::Hold));
    assert_eq!(s.fm.landed_state(), LandedState::OnGround);
    assert!((s.outs.last().unwrap().reference.pos.z - 2.5).abs() < 0.06);
    // An offset state (1 m to the side, 0.5 m low) while landing: lands when the vehicle stops.
    let mut s = Sim::airborne();
    s.follow = false;
    s.state.pos += Vector3::new(1.0, 0.0, -0.5);
    s.fm.land(s.now).unwrap();
    s.run_s(3.0);
    // The vehicle reached the ground, stopped, while the reference kept descending.
    s.state.pos.z = 0.0;
    s.state.vel = Vector3::zeros();
    assert!(s.run_until(10.0, |o| !o.armed));
    // NaN state in the air: reference stays finite and continuous.
    let mut s = Sim::airborne();
    s.follow = false;
    s.state.pos.x = f32::NAN;
    s.fm.set_mode(s.now, FlightMode::Rtl).unwrap();
    s.run_s(3.0);
    s.assert_continuous();
}

#[test]
fn params_validate() {
    assert!(FlightParams::default().validate());
    let mut p = FlightParams::default();
    p.takeoff_alt_m = f32::NAN;
    assert!(!p.validate());
    assert!(FlightManager::new(p, Vector3::zeros(), 0.0).is_err());
    let mut p = FlightParams::default();
    p.land_speed_m_s = -1.0;
    assert!(!p.validate());
    let mut p = FlightParams::default();
    p.max_distance_m = f32::INFINITY;
    assert!(!p.validate());
    let mut p = FlightParams::default();
    p.shaper.h_vel = 0.0;
    assert!(!p.validate());
    let mut fm = FlightManager::new(FlightParams::default(), Vector3::zeros(), 0.0).unwrap();
    assert_eq!(fm.set_params(p), Err(Refusal::InvalidParams));
    assert!(FlightManager::new(
        FlightParams::default(),
        Vector3::new(f32::NAN, 0.0, 0.0),
        0.0
    )
    .is_err());
    assert!(fm
        .set_home(Vector3::new(0.0, f32::INFINITY, 0.0), 0.0)
        .is_err());
}

#[test]
fn yaw_setpoint_wraps_the_shortest_way() {
    let mut s = Sim::airborne();
    let sp = |y| OffboardSetpoint {
        pos: Some(Vector3::new(0.0, 0.0, 2.5)),
        yaw: Some(y),
        ..Default::default()
    };
    s.fm.offboard_setpoint(s.now, sp(3.0)).unwrap();
    s.fm.set_mode(s.now, FlightMode::Offboard).unwrap();
    for _ in 0..800 {
        s.fm.offboard_setpoint(s.now, sp(3.0)).unwrap();
        s.tick();
    }
    let n = s.outs.len();
    for _ in 0..800 {
        s.fm.offboard_setpoint(s.now, sp(-3.0)).unwrap();
        s.tick();
    }
    assert!(s.outs[n..]
        .iter()
        .all(|o| o.reference.yaw.abs() > 2.99 - 1e-3));
    assert!(wrap_pi(s.outs.last().unwrap().reference.yaw + 3.0).abs() < 2e-3);
}

#[derive(Clone, Debug)]
enum Cmd {
    Tick(u32),
    Arm(bool),
    Disarm(bool),
    Mode(u8),
    Takeoff,
    Land,
    Helix,
    RestToRest(f32, f32, f32, u64),
    Setpoint(
        Option<[f32; 3]>,
        Option<[f32; 3]>,
        Option<[f32; 3]>,
        Option<f32>,
        Option<f32>,
    ),
    State([f32; 3], [f32; 3]),
    Follow(bool),
}

fn wild() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -50.0f32..50.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(f32::MAX),
        1 => -1e5f32..1e5,
    ]
}

fn v3() -> impl Strategy<Value = [f32; 3]> {
    [wild(), wild(), wild()]
}

fn cmd() -> impl Strategy<Value = Cmd> {
    prop_oneof![
        6 => (1u32..300).prop_map(Cmd::Tick),
        1 => any::<bool>().prop_map(Cmd::Arm),
        1 => any::<bool>().prop_map(Cmd::Disarm),
        2 => (0u8..7).prop_map(Cmd::Mode),
        1 => Just(Cmd::Takeoff),
        1 => Just(Cmd::Land),
        1 => Just(Cmd::Helix),
        1 => (wild(), wild(), wild(), any::<u64>()).prop_map(|(a, b, c, d)| Cmd::RestToRest(a, b, c, d)),
        4 => (proptest::option::of(v3()), proptest::option::of(v3()), proptest::option::of(v3()),
              proptest::option::of(wild()), proptest::option::of(wild()))
            .prop_map(|(a, b, c, d, e)| Cmd::Setpoint(a, b, c, d, e)),
        1 => (v3(), v3()).prop_map(|(a, b)| Cmd::State(a, b)),
        1 => any::<bool>().prop_map(Cmd::Follow),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn arbitrary_command_sequences_never_panic_nor_go_non_finite(cmds in proptest::collection::vec(cmd(), 1..40)) {
        let mut s = Sim::default();
        let v = |a: [f32; 3]| Vector3::new(a[0], a[1], a[2]);
        for c in cmds {
            let now = s.now;
            let st = s.state;
            match c {
                Cmd::Tick(n) => for _ in 0..n { s.tick(); },
                Cmd::Arm(f) => { let _ = s.fm.arm(now, &st, f); }
                Cmd::Disarm(f) => { let _ = s.fm.disarm(now, f); }
                Cmd::Mode(m) => {
                    let m = [FlightMode::Hold, FlightMode::Takeoff, FlightMode::Land, FlightMode::Offboard,
                             FlightMode::Rtl, FlightMode::Trajectory, FlightMode::Posctl][m as usize];
                    let _ = s.fm.set_mode(now, m);
                }
                Cmd::Takeoff => { let _ = s.fm.takeoff(now); }
                Cmd::Land => { let _ = s.fm.land(now); }
                Cmd::Helix => { let _ = s.fm.fly_trajectory(now, &st, BuiltIn::Helix); }
                Cmd::RestToRest(x, y, z, d) => {
                    let _ = s.fm.fly_trajectory(now, &st, BuiltIn::RestToRest { target: Vector3::new(x, y, z), duration_us: d, yaw: Some(x) });
                }
                Cmd::Setpoint(p, vel, a, y, r) => {
                    let sp = OffboardSetpoint { pos: p.map(v), vel: vel.map(v), acc: a.map(v), yaw: y, yaw_rate: r };
                    let _ = s.fm.offboard_setpoint(now, sp);
                }
                Cmd::State(p, vel) => { s.state.pos = v(p); s.state.vel = v(vel); }
                Cmd::Follow(f) => s.follow = f,
            }
            let o = s.tick();
            prop_assert!(o.reference.is_finite());
        }
    }
}

#[test]
fn a_retried_trajectory_command_is_accepted_without_restarting() {
    let mut s = Sim::airborne();
    let hover = s.outs.last().unwrap().reference.pos;
    let kind = BuiltIn::RestToRest {
        target: hover + Vector3::new(3.0, 0.0, 0.0),
        duration_us: 6_000_000,
        yaw: None,
    };
    s.fm.fly_trajectory(s.now, &s.state.clone(), kind).unwrap();
    let p0 = s.run_s(0.5).trajectory_progress.unwrap().1;
    // MAVSDK's retry 0.5 s later (its first ACK lost): accepted, the flight goes on.
    s.fm.fly_trajectory(s.now, &s.state.clone(), kind).unwrap();
    let p1 = s.tick().trajectory_progress.unwrap().1;
    assert!(p1 >= p0, "restarted: progress {p0} -> {p1}");
    // Another trajectory is a new request: it starts afresh.
    let other = BuiltIn::RestToRest {
        target: hover + Vector3::new(0.0, 0.1, 0.0),
        duration_us: 6_000_000,
        yaw: None,
    };
    s.fm.fly_trajectory(s.now, &s.state.clone(), other).unwrap();
    let p2 = s.tick().trajectory_progress.unwrap().1;
    assert!(p2 < p1, "a different request did not restart: {p1} -> {p2}");
}
