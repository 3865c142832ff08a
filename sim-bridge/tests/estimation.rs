//! The sensing path end to end: simulated sensors -> the firmware's estimator -> controller,
//! in the one closed loop. Figures of issue 9 that are deterministic for a seed, and the faults.

use sim_bridge::runs::harness::fly_hover;
use sim_bridge::runs::scenario::{self, EstimatorStats, RunSpec, RunSummary, ScenarioKind};
use sim_bridge::simulated::closed_loop::StateSource;
use sim_bridge::simulated::sensors::SensorProfile;
use sim_bridge::vehicle::InProcess;
use smh_firmware::node::GeoOrigin;
use smh_firmware::params::Settings;

fn helix(state: StateSource, sensors: SensorProfile) -> RunSummary {
    let mut spec = RunSpec::paper(ScenarioKind::Helix);
    spec.state = state;
    spec.sensors = sensors;
    spec.validate().expect("valid");
    scenario::run(&spec, |_| {})
}

fn with(mut p: SensorProfile, kv: &[&str]) -> SensorProfile {
    for s in kv {
        p.set(s).unwrap_or_else(|e| panic!("{s}: {e}"));
    }
    p
}

fn est(s: &RunSummary) -> &EstimatorStats {
    s.stats.estimator.as_ref().expect("estimator figures")
}

/// Table 1's robust-controller RMSE for scenario B [m].
const TABLE1: [f64; 3] = [0.2022, 0.1410, 0.0604];

#[test]
fn scenario_b_on_motion_capture_tracks_within_25_percent_of_the_truth_run() {
    let truth = helix(StateSource::Truth, SensorProfile::mocap());
    let e = helix(StateSource::Estimated, SensorProfile::mocap());
    assert!(!e.stats.diverged, "{:?}", e.stats.divergence);
    let (t, r) = (&truth.stats.rmse, &e.stats.rmse);
    for (axis, tv, ev, paper) in [
        ("x", t.x, r.x, TABLE1[0]),
        ("y", t.y, r.y, TABLE1[1]),
        ("z", t.z, r.z, TABLE1[2]),
    ] {
        assert!(
            (ev - tv).abs() <= 0.25 * tv,
            "{axis}: estimated {ev} vs truth {tv}"
        );
        assert!(ev <= paper, "{axis}: {ev} above Table 1's {paper}");
    }
    let s = est(&e);
    assert!(s.attitude_rmse_deg <= 0.5, "{s:?}");
    assert!(s.position_rmse_m <= 0.01, "{s:?}");
}

#[test]
fn gnss_flies_scenario_b_without_diverging() {
    let e = helix(StateSource::Estimated, SensorProfile::gps());
    assert!(!e.stats.diverged, "{:?}", e.stats.divergence);
    let s = est(&e);
    assert!(s.position_rmse_m < 1.5, "{s:?}");
    assert!(s.attitude_rmse_deg < 2.0, "{s:?}");
}

#[test]
fn a_1_deg_s_gyro_turn_on_bias_is_learned() {
    let d = 1f64.to_radians();
    let p = with(
        SensorProfile::mocap(),
        &[&format!("faults.gyro_bias={d},{d},{d}")],
    );
    let e = helix(StateSource::Estimated, p);
    assert!(!e.stats.diverged);
    let b = &est(&e).counters["gyro_bias_rad_s"];
    for k in 0..3 {
        let v = b[k].as_f64().unwrap();
        assert!(
            (v - d).abs() < 0.1f64.to_radians(),
            "axis {k}: learned {v} of {d}"
        );
    }
    assert!(est(&e).attitude_rmse_deg <= 0.5);
}

#[test]
fn a_1_s_motion_capture_dropout_is_flown_through_on_dead_reckoning() {
    let e = helix(
        StateSource::Estimated,
        with(SensorProfile::mocap(), &["faults.dropout=30:1"]),
    );
    assert!(!e.stats.diverged);
    let s = est(&e);
    assert!(s.dead_reckoning_ticks >= 80, "{s:?}");
    assert_eq!(s.failsafe_ticks, 0);
    assert!(s.position_max_error_m < 0.1, "{s:?}");
    assert!(e.stats.rmse.x <= TABLE1[0] && e.stats.rmse.y <= TABLE1[1]);
}

#[test]
fn a_1_m_outlier_is_rejected() {
    let e = helix(
        StateSource::Estimated,
        with(SensorProfile::mocap(), &["faults.outlier=25:1,0,0"]),
    );
    let s = est(&e);
    assert!(
        s.counters["position"]["rejected"].as_u64().unwrap() >= 1,
        "{s:?}"
    );
    assert!(s.position_max_error_m < 0.01, "{s:?}");
}

#[test]
fn nan_and_frozen_imu_samples_are_refused_and_counted() {
    let e = helix(
        StateSource::Estimated,
        with(
            SensorProfile::mocap(),
            &["faults.imu_nan=10,10.5,11", "faults.imu_frozen=40:0.05"],
        ),
    );
    assert!(!e.stats.diverged);
    let imu = &est(&e).counters["imu"];
    assert_eq!(imu["refused_non_finite"].as_u64(), Some(3), "{imu}");
    assert!(imu["refused_frozen"].as_u64().unwrap() >= 10, "{imu}");
    assert!(est(&e).attitude_rmse_deg <= 0.5);
}

#[test]
fn a_position_source_lost_for_good_lands_the_vehicle_with_finite_commands() {
    let mut v = InProcess::with_state(
        1,
        GeoOrigin::default(),
        Settings::default(),
        StateSource::Estimated,
    );
    let p = with(SensorProfile::mocap(), &["faults.position_lost=12"]);
    let f = fly_hover(&mut v, 3.0, 60.0, Some((p, 1))).expect("flies");
    assert!(f.commands_finite);
    assert!(f.hover_start_s < 12.0, "{f:?}");
    let lost = f
        .texts
        .iter()
        .position(|t| t.contains("no valid position estimate"));
    assert!(lost.is_some(), "{:?}", f.texts);
    assert!(f.texts.iter().any(|t| t == "Mode: LAND"), "{:?}", f.texts);
    // It comes down (on dead reckoning): on the ground at the end. The land detector works on
    // the drifting height estimate, so it need not disarm by itself (see the issue note).
    assert!(f.final_position[2] < 0.05, "{f:?}");
}

#[test]
fn a_gnss_hover_holds_for_60_s() {
    let mut v = InProcess::with_state(
        1,
        GeoOrigin::default(),
        Settings::default(),
        StateSource::Estimated,
    );
    let f = fly_hover(&mut v, 60.0, 90.0, Some((SensorProfile::gps(), 3))).expect("flies");
    assert!(f.commands_finite);
    assert!(f.hover_rmse_m < 2.0, "{f:?}");
    assert!(
        !f.texts.iter().any(|t| t.contains("Failsafe")),
        "{:?}",
        f.texts
    );
}

#[test]
fn an_imu_lost_for_good_lands_the_vehicle_with_finite_commands() {
    let mut v = InProcess::with_state(
        1,
        GeoOrigin::default(),
        Settings::default(),
        StateSource::Estimated,
    );
    let p = with(SensorProfile::mocap(), &["faults.imu_lost=12"]);
    let f = fly_hover(&mut v, 3.0, 40.0, Some((p, 1))).expect("flies");
    assert!(f.commands_finite, "{f:?}");
    assert!(f.hover_start_s < 12.0, "{f:?}");
    assert!(
        f.texts
            .iter()
            .any(|t| t.contains("no valid position estimate")),
        "{:?}",
        f.texts
    );
    assert!(f.texts.iter().any(|t| t == "Mode: LAND"), "{:?}", f.texts);
    // Down and disarmed: with no estimate the land detector does not see a lift-off, so the
    // touchdown it detects stands and COM_DISARM_LAND disarms.
    assert!(f.landed_and_disarmed, "{f:?}");
}
