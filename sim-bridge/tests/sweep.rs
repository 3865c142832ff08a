//! `sim-bridge sweep`: determinism across thread counts, shards and merge, agreement with
//! `scenario`, parameters that act, bad input (library API and the real binary).

use sim_bridge::runs::scenario::{self, ControllerKind, RunSpec, ScenarioKind};
use sim_bridge::runs::sweep::{self, Shard, SweepSpec, Table, Vary};
use std::path::{Path, PathBuf};

mod common;

use common::sim;

fn tmp(name: &str) -> PathBuf {
    common::scratch_dir("sweep-test", name)
}

fn spec(scenario: ScenarioKind, vary: &[&str], runs: usize, seed: u64) -> SweepSpec {
    let mut base = RunSpec::paper(scenario);
    base.duration_s = 4.0;
    let vary = vary
        .iter()
        .map(|v| Vary::parse(v, &base).unwrap())
        .collect();
    SweepSpec {
        base,
        controllers: vec![ControllerKind::Robust, ControllerKind::IdaPbc],
        vary,
        runs,
        seed,
    }
}

fn csv_on(threads: usize, s: &SweepSpec) -> Vec<u8> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let rows = pool
        .install(|| sweep::run(s, Shard::WHOLE, &|| {}))
        .unwrap();
    Table::from_rows(s, Shard::WHOLE, &rows).to_csv()
}

#[test]
fn same_rows_on_one_two_and_three_threads() {
    let s = spec(
        ScenarioKind::RestToRest,
        &[
            "mass=uniform:-10%,10%",
            "noise=uniform:0,0.01",
            "gains.kp=normal:0%,5%",
        ],
        7,
        3,
    );
    s.validate().unwrap();
    let one = csv_on(1, &s);
    assert_eq!(one, csv_on(2, &s));
    assert_eq!(one, csv_on(3, &s));
    let t = Table::parse(std::str::from_utf8(&one).unwrap()).unwrap();
    assert_eq!(t.rows.len(), 14);
    // The draws differ between runs, and both controllers fly the same ones.
    let mass = t.header.iter().position(|h| h == "mass").unwrap();
    assert_ne!(t.rows[0][mass], t.rows[2][mass]);
    assert_eq!(t.rows[0][mass], t.rows[1][mass]);
    assert_eq!(
        (t.rows[0][1].as_str(), t.rows[1][1].as_str()),
        ("robust", "ida-pbc")
    );
    // Another seed gives other draws.
    let other = spec(ScenarioKind::RestToRest, &["mass=uniform:-10%,10%"], 1, 4);
    assert_ne!(other.draw(0).values[0], s.draw(0).values[0]);
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn three_shards_merge_to_the_unsharded_csv() {
    let d = tmp("shards");
    let base = [
        "sweep",
        "rest-to-rest",
        "--duration",
        "3",
        "--runs",
        "7",
        "--seed",
        "11",
        "--controller",
        "robust,ida-pbc",
        "--vary",
        "mass=uniform:-20%,20%",
        "--vary",
        "disturbance=values:0,0.3",
        "--quiet",
    ];
    let out = |name: &str| d.join(name).to_str().unwrap().to_string();
    // 7 runs are not a multiple of the 2 grid points: refused.
    let o = sim(&base);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--runs 7"));
    let mut base = base.to_vec();
    base[5] = "8";
    let base = base;
    let run = |extra: &[&str]| {
        let mut a: Vec<&str> = base.clone();
        a.extend_from_slice(extra);
        let o = sim(&a);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let full = out("full.csv");
    run(&["--out", &full]);
    let shard = |k: usize| out(&format!("s{k}.csv"));
    for k in 1..=3 {
        run(&[
            "--shard",
            &format!("{k}/3"),
            "--out",
            &shard(k),
            "--threads",
            "1",
        ]);
    }
    let merged = out("merged.csv");
    let plots = out("plots");
    let o = sim(&[
        "sweep",
        "merge",
        &shard(3),
        &shard(1),
        &shard(2),
        "--out",
        &merged,
        "--json",
        "--plot-dir",
        &plots,
        "--map",
        "mass,disturbance",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let full_bytes = std::fs::read(&full).unwrap();
    assert_eq!(std::fs::read(&merged).unwrap(), full_bytes);
    // The shards hold the full run's rows (run i in shard i % 3 + 1).
    let s2 = Table::parse(&std::fs::read_to_string(shard(2)).unwrap()).unwrap();
    let runs: Vec<&str> = s2.rows.iter().map(|r| r[0].as_str()).collect();
    assert_eq!(runs, ["1", "1", "4", "4", "7", "7"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["runs"], 8);
    assert_eq!(v["flights"], 16);
    assert_eq!(v["controllers"][0]["controller"], "robust");
    for f in ["rmse.svg", "map.svg"] {
        let svg = std::fs::read_to_string(Path::new(&plots).join(f)).unwrap();
        assert!(svg.contains("<svg"), "{f}");
    }

    // A missing shard, a shard given twice, a shard of another sweep: refused, exit 2.
    let o = sim(&["sweep", "merge", &shard(1), &shard(2)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("shard 3/3 is missing"));
    let o = sim(&["sweep", "merge", &shard(1), &shard(2), &shard(2)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("given twice"));
    let other = out("other.csv");
    let mut a: Vec<&str> = base.clone();
    a[7] = "12";
    a.extend_from_slice(&["--shard", "3/3", "--out", &other]);
    assert!(sim(&a).status.success());
    let o = sim(&["sweep", "merge", &shard(1), &shard(2), &other]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("another sweep"));
    // A shard with a row removed: the run is missing.
    let text = std::fs::read_to_string(shard(1)).unwrap();
    let cut: String = text.lines().take(4).map(|l| format!("{l}\n")).collect();
    let cut = write(&d, "cut.csv", cut.as_bytes());
    let o = sim(&["sweep", "merge", &cut, &shard(2), &shard(3)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing"));
    let _ = std::fs::remove_dir_all(&d);
}

/// A number of the JSON text as Rust parses it (serde_json's default float parser may be one
/// unit in the last place off; the CSV's text is exact).
fn json_number(text: &str, key: &str) -> f64 {
    let k = format!("\"{key}\":");
    let i = text.find(&k).unwrap() + k.len();
    let end = text[i..].find([',', '}']).unwrap();
    text[i..i + end].parse().unwrap()
}

#[test]
fn disturbance_values_reproduce_the_scenario_command() {
    let d = tmp("dist");
    let csv = d.join("runs.csv");
    let o = sim(&[
        "sweep",
        "helix",
        "--duration",
        "25",
        "--vary",
        "disturbance=values:0,0.4,0.8",
        "--out",
        csv.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = Table::parse(&std::fs::read_to_string(&csv).unwrap()).unwrap();
    assert_eq!(t.rows.len(), 3);
    let col = |n: &str| t.header.iter().position(|h| h == n).unwrap();
    for (i, value) in ["0", "0.4", "0.8"].iter().enumerate() {
        assert_eq!(t.rows[i][col("disturbance")], *value);
        let o = sim(&[
            "scenario",
            "helix",
            "--duration",
            "25",
            "--disturbance",
            &format!("{value}@20"),
            "--json",
        ]);
        assert!(o.status.success());
        let text = String::from_utf8(o.stdout).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let num = |s: &str| s.parse::<f64>().unwrap();
        let rmse = &text[text.find("\"rmse\":{").unwrap()..];
        for axis in ["x", "y", "z"] {
            assert_eq!(
                num(&t.rows[i][col(&format!("rmse_{axis}"))]),
                json_number(rmse, axis),
                "{value} {axis}"
            );
        }
        for f in [
            "final_error_m",
            "max_abs_lx",
            "max_abs_ly",
            "t1_min",
            "t1_max",
            "max_abs_mpsi",
            "max_tilt_deg",
            "saturated_ticks",
            "ticks",
        ] {
            assert_eq!(
                num(&t.rows[i][col(f)]),
                json_number(&text, f),
                "{value} {f}"
            );
        }
        assert_eq!(t.rows[i][col("diverged")], v["diverged"].to_string());
    }
    // The disturbance acts: the three runs differ.
    assert_ne!(t.rows[0][col("rmse_x")], t.rows[2][col("rmse_x")]);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn varied_parameters_act_and_nominal_values_change_nothing() {
    let plain = |c: ControllerKind| {
        let mut s = RunSpec::paper(ScenarioKind::Helix);
        s.duration_s = 25.0;
        s.controller = c;
        scenario::run(&s, |_| {}).stats
    };
    let mut nominal = spec(
        ScenarioKind::Helix,
        &[
            "mass=0%",
            "mass_swash=0.1",
            "stroke=0%",
            "ixx=1",
            "iyy=1",
            "izz=1",
            "thrust_gain=1",
            "yaw_gain=0%",
            "disturbance=0.8",
            "disturbance_time=20",
            "disturbance_axis=all",
            "gains.kp=1",
            "gains.kd.phi=0%",
            "l_max=0.2",
        ],
        1,
        5,
    );
    nominal.base.duration_s = 25.0;
    nominal.validate().unwrap();
    let rows = sweep::run(&nominal, Shard::WHOLE, &|| {}).unwrap();
    for r in &rows {
        let p = plain(r.controller);
        assert_eq!(format!("{:?}", r.stats.rmse), format!("{:?}", p.rmse));
        assert_eq!(r.stats.max_abs_lx, p.max_abs_lx);
        assert_eq!(r.stats.t1_max, p.t1_max);
        assert_eq!(r.stats.ticks, p.ticks);
    }
    let mut heavy = spec(ScenarioKind::Helix, &["mass=10%"], 1, 5);
    heavy.base.duration_s = 25.0;
    let rows = sweep::run(&heavy, Shard::WHOLE, &|| {}).unwrap();
    let p = plain(ControllerKind::Robust);
    assert_eq!(rows[0].draw.values[0], sweep::Value::Num(1.2 * 1.1));
    assert_ne!(rows[0].stats.rmse.x, p.rmse.x);
    assert_ne!(rows[0].stats.rmse.z, p.rmse.z);
    // Gains act on the controller, the axis on the disturbance.
    for v in ["gains.kp.z=2.5", "disturbance_axis=x"] {
        let mut s = spec(ScenarioKind::Helix, &[v], 1, 5);
        s.base.duration_s = 25.0;
        let rows = sweep::run(&s, Shard::WHOLE, &|| {}).unwrap();
        assert_ne!(rows[0].stats.rmse.z, p.rmse.z, "{v}");
    }
}

#[test]
fn grids_take_the_cartesian_product() {
    let s = spec(
        ScenarioKind::RestToRest,
        &["mass=grid:1,2,3", "disturbance_axis=values:x,all"],
        6,
        1,
    );
    assert_eq!(s.grid_points(), 6);
    let seen: Vec<String> = (0..6)
        .map(|i| {
            let d = s.draw(i);
            format!("{}/{}", d.values[0], d.values[1])
        })
        .collect();
    assert_eq!(seen, ["1/x", "1/all", "1.5/x", "1.5/all", "2/x", "2/all"]);
}

#[test]
fn bad_vary_and_unknown_names_exit_2_naming_them() {
    for (args, needle) in [
        (&["--vary", "mass=uniform:1"][..], "--vary mass=uniform:1"),
        (&["--vary", "weight=1"][..], "weight"),
        (&["--vary", "weight=1"][..], "mass_swash"),
        (&["--vary", "mass=triangle:1,2"][..], "triangle"),
        (&["--vary", "disturbance_axis=w"][..], "disturbance_axis=w"),
        (&["--vary", "mass=normal:0,-1"][..], "SD"),
        (&["--vary", "mass=-1"][..], "mass"),
        (&["--shard", "4/3"][..], "--shard"),
        (&["--controller", "pid"][..], "pid"),
        (&["--map", "mass,noise"][..], "--map"),
    ] {
        let mut a = vec!["sweep", "rest-to-rest", "--duration", "1"];
        a.extend_from_slice(args);
        let o = sim(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

#[test]
fn a_config_file_and_flags_that_override_it() {
    let d = tmp("config");
    let toml = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/sweeps/mass-robustness.toml"),
    )
    .unwrap();
    let cfg = write(&d, "sweep.toml", toml.as_bytes());
    let csv = d.join("runs.csv");
    // The file's grids (65 points) replaced by two masses and one value; 2 s flights.
    let o = sim(&[
        "sweep",
        "--config",
        &cfg,
        "--vary",
        "mass=values:1.2,1.3",
        "--vary",
        "disturbance=0.8",
        "--duration",
        "2",
        "--out",
        csv.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = Table::parse(&std::fs::read_to_string(&csv).unwrap()).unwrap();
    assert_eq!(&t.header[..4], ["run", "controller", "mass", "disturbance"]);
    assert_eq!(t.meta.controllers, ["robust", "ida-pbc"]);
    assert_eq!(t.rows.len(), 4);
    assert_eq!(t.rows[3][2], "1.3");
    let sim_seconds = t.header.iter().position(|h| h == "sim_seconds").unwrap();
    assert_eq!(t.rows[3][sim_seconds], "2");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["runs"], 2);
    // Dotted names are nested tables in TOML: `gains.kp` and `gains.kd.x` under [vary].
    let dotted = write(
        &d,
        "dotted.toml",
        b"scenario = \"helix\"\nduration = 2\n[vary]\ngains.kp = [1, 1.1]\ngains.kd.x = 2\n",
    );
    let o = sim(&[
        "sweep",
        "--config",
        &dotted,
        "--out",
        csv.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = Table::parse(&std::fs::read_to_string(&csv).unwrap()).unwrap();
    assert_eq!(&t.header[2..4], ["gains.kp", "gains.kd.x"]);
    assert_eq!(t.rows.len(), 2);
    assert_eq!((&t.rows[1][2][..], &t.rows[1][3][..]), ("1.1", "2"));
    // A key the sweep does not know: the error names the file.
    let bad = write(&d, "bad.toml", b"scenario = \"helix\"\nweight = 3\n");
    let o = sim(&["sweep", "--config", &bad]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("--weight"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
