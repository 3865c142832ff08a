//! The estimator's figures (issue 9): scenario B on the truth and on the on-board estimator
//! with motion capture and with GNSS, a 60 s GNSS hover through the firmware's node, and the
//! fault runs. Deterministic for the seeds (sensor seed 1, hover seed 3). The board's
//! instruction counts come from tools/firmware-report.sh.
//!
//! `cargo run --release -p sim-bridge --example estimator_report`

use sim_bridge::runs::harness::fly_hover;
use sim_bridge::runs::scenario::{self, RunSpec, RunSummary, ScenarioKind};
use sim_bridge::simulated::closed_loop::StateSource;
use sim_bridge::simulated::sensors::SensorProfile;
use sim_bridge::vehicle::InProcess;
use smh_firmware::node::GeoOrigin;
use smh_firmware::params::Settings;
use std::process::ExitCode;

fn helix(state: StateSource, sensors: SensorProfile) -> Result<RunSummary, String> {
    let mut spec = RunSpec::paper(ScenarioKind::Helix);
    spec.state = state;
    spec.sensors = sensors;
    spec.validate()?;
    Ok(scenario::run(&spec, |_| {}))
}

fn with(mut p: SensorProfile, kv: &[&str]) -> Result<SensorProfile, String> {
    for s in kv {
        p.set(s)?;
    }
    Ok(p)
}

fn row(name: &str, s: &RunSummary, truth: &RunSummary) {
    let r = &s.stats.rmse;
    let t = &truth.stats.rmse;
    let pct = |a: f64, b: f64| 100.0 * (a - b) / b;
    print!(
        "  {name:<26} {:.4} {:.4} {:.4}   {:+6.1}% {:+6.1}% {:+6.1}%",
        r.x,
        r.y,
        r.z,
        pct(r.x, t.x),
        pct(r.y, t.y),
        pct(r.z, t.z)
    );
    match &s.stats.estimator {
        Some(e) => println!(
            "   pos {:.4} m  vel {:.4} m/s  att {:.3} deg (max {:.3})  {:.0}x real time",
            e.position_rmse_m,
            e.velocity_rmse_m_s,
            e.attitude_rmse_deg,
            e.attitude_max_error_deg,
            s.stats.real_time_factor
        ),
        None => println!(
            "   (truth)  {:.0}x real time{}",
            s.stats.real_time_factor,
            if s.stats.diverged { "  DIVERGED" } else { "" }
        ),
    }
}

fn run() -> Result<(), String> {
    let truth = helix(StateSource::Truth, SensorProfile::mocap())?;
    let mocap = helix(StateSource::Estimated, SensorProfile::mocap())?;
    let gps = helix(StateSource::Estimated, SensorProfile::gps())?;
    println!("Scenario B (robust controller, paper plant, 60 s, disturbance 0.8 from 20 s)");
    println!(
        "  {:<26} RMSE x/y/z [m]            vs truth                  estimate vs truth (RMS)",
        ""
    );
    println!("  {:<26} 0.2022 0.1410 0.0604", "paper's Table 1");
    row("truth", &truth, &truth);
    row("estimated, mocap", &mocap, &truth);
    row("estimated, gps", &gps, &truth);

    println!("Faults (scenario B, estimated, mocap):");
    let d = 1f64.to_radians();
    let bias = helix(
        StateSource::Estimated,
        with(
            SensorProfile::mocap(),
            &[&format!("faults.gyro_bias={d},{d},{d}")],
        )?,
    )?;
    let e = bias
        .stats
        .estimator
        .as_ref()
        .ok_or("no estimator figures")?;
    let b = &e.counters["gyro_bias_rad_s"];
    let learned: Vec<f64> = (0..3)
        .map(|k| b[k].as_f64().unwrap_or(f64::NAN).to_degrees())
        .collect();
    println!(
        "  1 deg/s gyro bias on every axis: learned {:.3} {:.3} {:.3} deg/s; attitude {:.3} deg RMS",
        learned[0], learned[1], learned[2], e.attitude_rmse_deg
    );
    row("  with the bias", &bias, &truth);
    let drop = helix(
        StateSource::Estimated,
        with(SensorProfile::mocap(), &["faults.dropout=30:1"])?,
    )?;
    let e = drop
        .stats
        .estimator
        .as_ref()
        .ok_or("no estimator figures")?;
    println!(
        "  1 s mocap dropout at 30 s: {} ticks dead reckoning, max position error {:.4} m",
        e.dead_reckoning_ticks, e.position_max_error_m
    );
    row("  with the dropout", &drop, &truth);
    let out = helix(
        StateSource::Estimated,
        with(SensorProfile::mocap(), &["faults.outlier=25:1,0,0"])?,
    )?;
    let e = out.stats.estimator.as_ref().ok_or("no estimator figures")?;
    println!(
        "  1 m outlier at 25 s: {} position fixes rejected, max position error {:.4} m",
        e.counters["position"]["rejected"], e.position_max_error_m
    );

    println!("Through the firmware's node (MAVLink arm and take-off, ground contact):");
    let mut v = InProcess::with_state(
        1,
        GeoOrigin::default(),
        Settings::default(),
        StateSource::Estimated,
    );
    let h = fly_hover(&mut v, 60.0, 70.0, Some((SensorProfile::gps(), 3)))?;
    println!(
        "  60 s GNSS hover: RMS {:.3} m, max {:.3} m from the hover point (truth)",
        h.hover_rmse_m, h.hover_max_error_m
    );
    let mut v = InProcess::with_state(
        1,
        GeoOrigin::default(),
        Settings::default(),
        StateSource::Estimated,
    );
    let lost = with(SensorProfile::mocap(), &["faults.position_lost=12"])?;
    let h = fly_hover(&mut v, 3.0, 60.0, Some((lost, 1)))?;
    println!(
        "  mocap lost for good at 12 s: {:?}; commands finite: {}; final height {:.3} m",
        h.texts
            .iter()
            .filter(|t| t.contains("Failsafe") || t.starts_with("Mode") || t.contains("Landing"))
            .collect::<Vec<_>>(),
        h.commands_finite,
        h.final_position[2]
    );
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
