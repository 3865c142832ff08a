//! The `sim-bridge scenario` command line: JSON output, files, bad arguments, divergence.

mod common;

use common::sim;
use std::process::Output;

fn json_of(out: &Output) -> serde_json::Value {
    let text = String::from_utf8(out.stdout.clone()).unwrap();
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let first = lines.next().expect("one line of JSON");
    assert!(
        lines.next().is_none(),
        "more than one line on stdout: {text}"
    );
    serde_json::from_str(first).expect("valid JSON")
}

#[test]
fn json_has_the_promised_fields_and_nothing_else_on_stdout() {
    let out = sim(&["scenario", "rest-to-rest", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json_of(&out);
    for key in [
        "scenario",
        "controller",
        "plant",
        "decoupling",
        "rmse",
        "final_error_m",
        "max_abs_lx",
        "max_abs_ly",
        "t1_min",
        "t1_max",
        "max_abs_mpsi",
        "saturated_ticks",
        "diverged",
        "sim_seconds",
        "wall_seconds",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(v["scenario"], "rest-to-rest");
    assert_eq!(v["controller"], "robust");
    assert_eq!(v["plant"], "paper");
    assert_eq!(v["decoupling"], "paper");
    assert_eq!(v["diverged"], false);
    assert_eq!(v["sim_seconds"], 10.0);
    for axis in ["x", "y", "z"] {
        assert!(v["rmse"][axis].as_f64().unwrap() < 0.05);
    }
}

#[test]
fn rigid_plant_defaults_to_body_decoupling() {
    let v = json_of(&sim(&[
        "scenario",
        "rest-to-rest",
        "--plant",
        "rigid",
        "--duration",
        "2",
        "--json",
    ]));
    assert_eq!(v["decoupling"], "body");
}

#[test]
fn compare_prints_table_1_with_the_papers_numbers() {
    let out = sim(&["scenario", "helix", "--compare", "--duration", "5"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("Robust IDA-PBC") && text.contains("IDA-PBC"));
    assert!(
        text.contains("0.2022 0.1410 0.0604") && text.contains("1.3338 0.2719 0.0950"),
        "{text}"
    );
}

#[test]
fn divergence_is_reported_plainly_with_a_non_zero_exit() {
    let out = sim(&[
        "scenario",
        "rest-to-rest",
        "--plant",
        "rigid",
        "--decoupling",
        "paper",
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(3));
    let v = json_of(&out);
    assert_eq!(v["diverged"], true);
    assert!(v["divergence"].as_str().unwrap().contains("at t ="));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        !text.contains("NaN") && !text.contains("null,\"rmse\""),
        "{text}"
    );
    for axis in ["x", "y", "z"] {
        assert!(v["rmse"][axis].as_f64().unwrap().is_finite());
    }
    assert!(String::from_utf8_lossy(&out.stderr).contains("diverged"));
}

#[test]
fn csv_and_plot_are_written() {
    let dir = std::env::temp_dir().join(format!("smh-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("run.csv");
    let svg = dir.join("run.svg");
    let out = sim(&[
        "scenario",
        "helix",
        "--duration",
        "3",
        "--csv",
        csv.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("t_s,x,y,z"));
    let columns = header.split(',').count();
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 301, "one row per controller tick, 0..=3 s");
    assert!(rows.iter().all(|r| r.split(',').count() == columns));
    let svg_text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        svg_text.starts_with("<svg")
            && svg_text.contains("T1 [N]")
            && svg_text.contains("top view")
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_arguments_name_the_argument_and_exit_2() {
    let cases: &[(&[&str], &str)] = &[
        (&["scenario", "loop"], "loop"),
        (
            &["scenario", "helix", "--controller", "pid"],
            "--controller",
        ),
        (&["scenario", "helix", "--plant", "real"], "--plant"),
        (
            &["scenario", "helix", "--disturbance", "0.8"],
            "--disturbance",
        ),
        (
            &["scenario", "helix", "--disturbance", "x@20"],
            "--disturbance",
        ),
        (
            &["scenario", "helix", "--disturbance", "nan@20"],
            "--disturbance",
        ),
        (&["scenario", "helix", "--duration", "-1"], "--duration"),
        (&["scenario", "helix", "--duration", "inf"], "--duration"),
        (&["scenario", "helix", "--plant-dt", "0.003"], "--plant-dt"),
        (&["scenario", "helix", "--noise", "-0.1"], "--noise"),
        (&["scenario", "helix", "--bogus"], "--bogus"),
        (&["fly"], "fly"),
    ];
    for (args, name) in cases {
        let out = sim(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(name),
            "{args:?}: stderr does not name {name}: {err}"
        );
        assert!(out.stdout.is_empty(), "{args:?} printed on stdout");
    }
}

#[test]
fn mission_report_flies_both_ways_and_reports_per_waypoint() {
    for mission in ["square", "zigzag"] {
        let out = sim(&["mission", mission, "--acceptance-radius", "0.5", "--json"]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8(out.stdout).unwrap();
        let flights: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).expect("JSON line"))
            .collect();
        assert_eq!(flights.len(), 2, "smooth and steps: {text}");
        for f in &flights {
            let closest = f["closest_approach_m"].as_array().unwrap();
            assert_eq!(closest.len(), if mission == "square" { 5 } else { 7 });
            // Every waypoint passed within the radius plus the tracking error.
            let worst = f["largest_waypoint_distance_m"].as_f64().unwrap();
            assert!(
                worst <= 0.5 + f["tracking_max_error_m"].as_f64().unwrap(),
                "{f}"
            );
            for axis in f["tracking_rmse_m"].as_array().unwrap() {
                assert!(axis.as_f64().unwrap() < 0.1, "{f}");
            }
        }
        assert_eq!(flights[0]["mode"], "Smooth");
        assert_eq!(flights[1]["mode"], "Steps");
    }
}

#[test]
fn mission_report_refuses_a_bad_radius_naming_it() {
    let out = sim(&["mission", "square", "--acceptance-radius", "-1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--acceptance-radius"));
}

#[test]
fn hil_names_a_bad_board_and_refuses_board_without_qemu() {
    let out = sim(&["hil", "--qemu", "--board", "f405"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--board") && err.contains("f405") && err.contains("stm32f405"),
        "{err}"
    );
    let out = sim(&["hil", "--serial", "/dev/null", "--board", "stm32f405"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--qemu"), "{err}");
}
