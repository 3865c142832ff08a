//! Replays, through the same harness bodies libFuzzer runs, every file under
//! `regressions/<target>/` (minimised crashes, kept once fixed) and `seeds/<target>/` (the
//! committed seed corpus), and a few thousand pseudo-random inputs per target. Plain
//! `cargo test`: no libFuzzer, no instrumentation.

use smh_firmware_fuzz::{target, TARGETS};
use std::fs;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Files directly under `dir/<name>/`, sorted (none if the folder does not exist).
fn inputs(dir: &str, name: &str) -> Vec<PathBuf> {
    let d = root().join(dir).join(name);
    let mut v: Vec<PathBuf> = match fs::read_dir(&d) {
        Ok(rd) => rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && !is_note(p))
            .filter(|p| {
                !p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
            })
            .collect(),
        Err(_) => Vec::new(),
    };
    v.sort();
    v
}

/// A reproducer of a bug not fixed yet (`*.known`); `*.known.md` notes are not inputs.
fn is_known(file: &Path) -> bool {
    file.extension().is_some_and(|e| e == "known")
}

fn is_note(file: &Path) -> bool {
    file.extension().is_some_and(|e| e == "md")
}

fn replay(name: &str, file: &Path) {
    let f = target(name).expect("a target");
    let data = fs::read(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    eprintln!("replaying {}", file.display());
    f(&data);
}

/// Every target has a fuzz_targets file, every fuzz_targets file a target, and every folder
/// of regressions/ and seeds/ names a target.
#[test]
fn targets_files_and_folders_agree() {
    let mut files: Vec<String> = fs::read_dir(root().join("fuzz_targets"))
        .expect("fuzz_targets/")
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            e.file_name()
                .to_string_lossy()
                .strip_suffix(".rs")
                .map(str::to_owned)
        })
        .collect();
    files.sort();
    let mut names: Vec<String> = TARGETS.iter().map(|(n, _)| n.to_string()).collect();
    names.sort();
    assert_eq!(files, names, "fuzz_targets/*.rs and TARGETS differ");
    let manifest = fs::read_to_string(root().join("Cargo.toml")).unwrap();
    for n in &names {
        assert!(
            manifest.contains(&format!("path = \"fuzz_targets/{n}.rs\"")),
            "no [[bin]] for {n} in Cargo.toml"
        );
    }
    for dir in ["regressions", "seeds"] {
        if let Ok(rd) = fs::read_dir(root().join(dir)) {
            for e in rd.filter_map(|e| e.ok()) {
                if e.path().is_dir() {
                    let n = e.file_name().to_string_lossy().to_string();
                    assert!(target(&n).is_some(), "{dir}/{n} names no target");
                }
            }
        }
    }
}

macro_rules! replay_tests {
    ($($name:ident),* $(,)?) => {$(
        mod $name {
            use super::*;

            /// regressions/<target>/*: each once crashed the firmware or the harness.
            #[test]
            fn regressions() {
                for f in inputs("regressions", stringify!($name)) {
                    if !is_known(&f) {
                        replay(stringify!($name), &f);
                    }
                }
            }

            /// regressions/<target>/*.known: a bug found and not fixed yet (its fix is
            /// someone else's; the reason is in a `.known.md` file beside it).
            #[test]
            #[ignore = "known bugs, not fixed yet: see regressions/<target>/*.known.md"]
            fn known_bugs() {
                for f in inputs("regressions", stringify!($name)) {
                    if is_known(&f) {
                        replay(stringify!($name), &f);
                    }
                }
            }

            /// seeds/<target>/*: the committed seed corpus.
            #[test]
            fn seeds() {
                for f in inputs("seeds", stringify!($name)) {
                    replay(stringify!($name), &f);
                }
            }

            /// Pseudo-random inputs (a fixed xorshift seed), up to 2 KiB each.
            #[test]
            fn random_inputs() {
                let f = target(stringify!($name)).unwrap();
                let mut x: u64 = 0x9E37_79B9_7F4A_7C15 ^ stringify!($name).len() as u64;
                let mut next = || {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x
                };
                for _ in 0..300 {
                    let len = (next() % 2048) as usize;
                    let data: Vec<u8> = (0..len).map(|_| next() as u8).collect();
                    f(&data);
                }
                f(&[]);
                f(&[0; 64]);
                f(&[0xFF; 64]);
            }
        }
    )*};
}

replay_tests!(parser, node, node_frames, mission, params, signing, ftp);

/// A `replay_tests!` entry for every target.
#[test]
fn every_target_is_replayed() {
    let listed = [
        "parser",
        "node",
        "node_frames",
        "mission",
        "params",
        "signing",
        "ftp",
    ];
    for (n, _) in TARGETS {
        assert!(listed.contains(n), "add {n} to replay_tests!");
    }
}

/// The seeds do what their names say (they follow the decoders: a change there shows here).
mod seed_scenarios {
    use super::*;
    use smh_firmware::flight::FlightMode;

    fn seed(target: &str, name: &str) -> Vec<u8> {
        fs::read(root().join("seeds").join(target).join(name)).expect("seed")
    }

    #[test]
    fn mission_upload_arm_fly() {
        let sim = smh_firmware_fuzz::mission::run(&seed("mission", "upload-arm-fly"));
        let m = sim.node.missions();
        assert_eq!(m.plans().mission.len(), 5, "{:?}", m.stats());
        assert_eq!(sim.node.flight().mode(), FlightMode::Mission);
        assert!(sim.state.pos.z > 1.0, "flew: {:?}", sim.state.pos);
    }

    #[test]
    fn mission_fence_rally_download() {
        let sim = smh_firmware_fuzz::mission::run(&seed("mission", "fence-rally-download"));
        let p = sim.node.missions().plans();
        assert_eq!(
            (p.fence.len(), p.rally.len(), p.mission.len()),
            (1, 1, 3),
            "{:?}",
            sim.node.missions().stats()
        );
    }

    #[test]
    fn node_frames_arm_takeoff_land() {
        let sim = smh_firmware_fuzz::node::run_frames(&seed("node_frames", "arm-takeoff-land"));
        let s = sim.node.stats();
        assert!(s.commands >= 3, "{s:?}");
        assert!(sim.ticks >= 384);
    }

    #[test]
    fn node_frames_sensors_estimator() {
        let sim = smh_firmware_fuzz::node::run_frames(&seed("node_frames", "sensors-estimator"));
        assert!(sim.node.flies_estimated());
        assert!(
            sim.node.estimator().estimate().is_some(),
            "the estimator aligned"
        );
    }

    #[test]
    fn params_list_read_set_roundtrip() {
        let sim = smh_firmware_fuzz::params::run(&seed("params", "list-read-set-roundtrip"));
        let i = smh_firmware::params::find(b"SMH_THR_MIN").unwrap();
        assert_eq!(sim.node.settings().get(i), Some(0.1));
        assert_eq!(sim.node.stats().params_rejected, 0);
    }
}
