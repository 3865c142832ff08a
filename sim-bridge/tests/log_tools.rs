//! `sim-bridge log stats|dump|plot` on tlogs the real SITL wrote (loopback, free ports), on
//! damaged copies of them, on MAVLink 1 / signed / unknown-id frames, and on random bytes.

use sim_bridge::logtool::{self, TlogReader};
use sim_bridge::sitl::tlog::{parse_tlog, split_frames, Chunk};
use smh_dialect::smh::{MavMessage, HEARTBEAT_DATA, SMH_ACTUATORS_DATA};
use smh_dialect::{write_v1_msg, write_v2_msg, MavHeader, MavlinkVersion, Message};
use std::collections::BTreeMap;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::sim;

fn temp_dir(name: &str) -> PathBuf {
    common::scratch_dir("smh-log-tools", name)
}

fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

fn stats_json(path: &Path) -> serde_json::Value {
    json(&sim(&["log", "stats", "--json", path.to_str().unwrap()]))
}

/// The `name` of every entry of a `log stats --json` object's `types`.
fn type_names(st: &serde_json::Value) -> Vec<&str> {
    st["types"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect()
}

/// Count per message id in a `log stats --json` object.
fn type_counts(st: &serde_json::Value) -> BTreeMap<u32, u64> {
    st["types"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["id"].as_u64().unwrap() as u32,
                t["count"].as_u64().unwrap(),
            )
        })
        .collect()
}

/// Message id of a raw frame (MAVLink 1 or 2).
fn msgid(frame: &[u8]) -> u32 {
    if frame[0] == 0xFD {
        u32::from_le_bytes([frame[7], frame[8], frame[9], 0])
    } else {
        frame[5] as u32
    }
}

/// A 5 s `--speed max` SITL flight on the truth (no boot phase: every frame it logs also goes
/// out on the GCS link), logged into `dir`; returns the frames the test's GCS socket received.
fn sitl_flight(dir: &Path) -> Vec<Vec<u8>> {
    let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
    gcs.set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    let me = gcs.local_addr().unwrap().port();
    // The API link's remote: a port nobody listens on.
    let closed = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_sim-bridge"))
        .args([
            "sitl",
            "--speed",
            "max",
            "--duration",
            "5",
            "--quiet",
            "--no-data-dir",
            "--no-web",
        ])
        .args(["--state", "truth", "--log"])
        .arg(dir)
        .args(["--gcs", &format!("0:127.0.0.1:{me}")])
        .args(["--api", &format!("0:127.0.0.1:{closed}")])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .expect("sim-bridge sitl starts");
    let mut frames = Vec::new();
    let mut buf = [0u8; 65536];
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut exited = false;
    loop {
        match gcs.recv(&mut buf) {
            Ok(n) => {
                for c in split_frames(&buf[..n]) {
                    if let Chunk::Frame(f) = c {
                        frames.push(f.to_vec());
                    }
                }
            }
            // Quiet for 300 ms after the SITL exited: everything has arrived.
            Err(_) if exited => break,
            Err(_) => {}
        }
        if !exited {
            exited = matches!(child.try_wait(), Ok(Some(_)));
            if !exited && Instant::now() > deadline {
                let _ = child.kill();
                break;
            }
        }
    }
    let status = child.wait().expect("sitl reaped");
    assert!(
        exited && status.success(),
        "sitl exited with {status} (or did not end a 5 s --speed max flight within 60 s)"
    );
    frames
}

/// The SITL's tlog, written once per test binary run and shared by the tests.
fn flight() -> &'static (PathBuf, Vec<Vec<u8>>) {
    static FLIGHT: std::sync::OnceLock<(PathBuf, Vec<Vec<u8>>)> = std::sync::OnceLock::new();
    FLIGHT.get_or_init(|| {
        let dir = temp_dir("sitl");
        let seen = sitl_flight(&dir);
        (dir.join("sitl.tlog"), seen)
    })
}

#[test]
fn stats_of_a_sitl_log_match_the_frames_seen_on_the_link() {
    let (tlog, seen) = flight();
    assert!(seen.len() > 500, "only {} frames seen", seen.len());
    let st = stats_json(tlog);
    let bytes = std::fs::read(tlog).unwrap();
    assert_eq!(st["bytes"], bytes.len());
    assert_eq!(st["records"], seen.len());
    assert_eq!(st["v2"], seen.len());
    assert_eq!(
        (st["v1"].as_u64(), st["signed"].as_u64()),
        (Some(0), Some(0))
    );
    assert_eq!(st["unknown_id"], 0);
    let d = &st["damage"];
    for k in ["bad_crc", "truncated_tail", "garbage_runs", "skipped_bytes"] {
        assert_eq!(d[k], 0, "{k} on a clean log");
    }
    let mut by_id: BTreeMap<u32, u64> = BTreeMap::new();
    for f in seen {
        *by_id.entry(msgid(f)).or_default() += 1;
    }
    assert_eq!(type_counts(&st), by_id);
    // The same frames, byte for byte, as the tlog module's strict parser reads them.
    let recs = parse_tlog(&bytes).unwrap();
    let logged: Vec<&[u8]> = recs.iter().map(|r| r.1).collect();
    let seen_refs: Vec<&[u8]> = seen.iter().map(|f| &f[..]).collect();
    assert_eq!(logged, seen_refs);
    // One component, no sequence gaps; names from the dialect.
    let comps = st["components"].as_array().unwrap();
    assert_eq!(comps.len(), 1);
    assert_eq!(
        (comps[0]["sysid"].as_u64(), comps[0]["compid"].as_u64()),
        (Some(1), Some(1))
    );
    assert_eq!(comps[0]["frames"], seen.len());
    assert_eq!(comps[0]["seq_losses"], 0);
    assert_eq!(comps[0]["seq_repeats"], 0);
    let names = type_names(&st);
    for n in [
        "HEARTBEAT",
        "LOCAL_POSITION_NED",
        "ATTITUDE",
        "SMH_ACTUATORS",
    ] {
        assert!(names.contains(&n), "{n} in {names:?}");
    }
    let (first, last) = (recs[0].0, recs[recs.len() - 1].0);
    assert_eq!(st["first_us"], first);
    // (serde_json's float parsing may be one ulp off.)
    assert!((st["duration_s"].as_f64().unwrap() - (last - first) as f64 * 1e-6).abs() < 1e-9);
    // The human table names the same figures.
    let out = sim(&["log", "stats", tlog.to_str().unwrap()]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains(&format!("records     {}", seen.len())),
        "{text}"
    );
    assert!(text.contains("damage      none"), "{text}");
    assert!(text.contains("SMH_ACTUATORS"), "{text}");
}

#[test]
fn a_damaged_copy_loses_only_the_damaged_records() {
    let (tlog, _) = flight();
    let clean = std::fs::read(tlog).unwrap();
    let recs = parse_tlog(&clean).unwrap();
    let n = recs.len();
    // Record offsets in the clean file.
    let mut offsets = Vec::with_capacity(n + 1);
    let mut at = 0;
    for r in &recs {
        offsets.push(at);
        at += 8 + r.1.len();
    }
    offsets.push(at);
    let len_of = |i: usize| offsets[i + 1] - offsets[i];
    // A record in the middle with a payload of at least 8 bytes: one payload byte flipped.
    let k = (n / 2..n).find(|&i| recs[i].1[1] >= 8).unwrap();
    let g = n / 4;
    let mut bad = clean.clone();
    bad[offsets[k] + 8 + 10 + 3] ^= 0x5A;
    // The last record loses 5 bytes.
    bad.truncate(clean.len() - 5);
    // 37 bytes of garbage (magic bytes among them) between records g and g + 1.
    let garbage: Vec<u8> = (0..37u8)
        .map(|i| match i % 5 {
            0 => 0xFD,
            1 => 0xFE,
            _ => i.wrapping_mul(97),
        })
        .collect();
    bad.splice(offsets[g + 1]..offsets[g + 1], garbage.iter().copied());
    let dir = temp_dir("damaged");
    let path = dir.join("damaged.tlog");
    std::fs::write(&path, &bad).unwrap();

    let st = stats_json(&path);
    let d = &st["damage"];
    assert_eq!(d["bad_crc"], 1);
    assert_eq!(d["truncated_tail"], 1);
    assert_eq!(d["garbage_runs"], 1);
    assert_eq!(d["skipped_bytes"], len_of(k) + 37 + len_of(n - 1) - 5);
    assert_eq!(st["records"], n - 2);
    assert_eq!(st["unknown_id"], 0);
    // Every other record is read: the clean counts less the two damaged ones.
    let mut expect = type_counts(&stats_json(tlog));
    for i in [k, n - 1] {
        *expect.get_mut(&msgid(recs[i].1)).unwrap() -= 1;
    }
    expect.retain(|_, c| *c > 0);
    assert_eq!(type_counts(&st), expect);
    // The flipped record is missing from the sequence: one loss.
    assert_eq!(st["components"][0]["seq_losses"], 1);
    // The reader yields exactly the undamaged records, in order.
    let read: Vec<&[u8]> = TlogReader::new(&bad).map(|r| r.frame).collect();
    let want: Vec<&[u8]> = (0..n - 1).filter(|&i| i != k).map(|i| recs[i].1).collect();
    assert_eq!(read, want);
    // dump says how much it skipped.
    let out = sim(&["log", "dump", "--format", "json", path.to_str().unwrap()]);
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8(out.stdout).unwrap().lines().count(),
        n - 2
    );
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("3 damaged records"), "{err}");
}

#[test]
fn every_cut_of_a_sitl_log_is_read_without_panic() {
    let (tlog, _) = flight();
    let clean = std::fs::read(tlog).unwrap();
    let mut ends = Vec::new();
    let mut at = 0;
    for r in parse_tlog(&clean).unwrap() {
        at += 8 + r.1.len();
        ends.push(at);
    }
    for cut in (0..clean.len()).step_by(97) {
        // The head keeps the records that end before the cut; the tail resynchronises on the
        // first record that starts after it.
        let whole_before = ends.iter().filter(|&&e| e <= cut).count();
        let starts: Vec<usize> = std::iter::once(0).chain(ends.iter().copied()).collect();
        let whole_after = starts[..ends.len()].iter().filter(|&&s| s >= cut).count();
        for (part, want) in [(&clean[..cut], whole_before), (&clean[cut..], whole_after)] {
            let st = logtool::stats("cut", part);
            let read: u64 = TlogReader::new(part)
                .map(|r| 8 + r.frame.len() as u64)
                .sum();
            assert_eq!(read + st.damage.skipped_bytes, part.len() as u64);
            assert_eq!(st.records, want as u64, "cut at {cut}");
            assert!(st.damage.records() <= 1, "cut at {cut}: {:?}", st.damage);
        }
    }
}

#[test]
fn dump_json_and_csv_carry_the_decoded_fields() {
    let (tlog, seen) = flight();
    let path = tlog.to_str().unwrap();
    let want: Vec<MavMessage> = seen
        .iter()
        .filter(|f| matches!(msgid(f), 32 | 52800))
        .map(|f| {
            let len = f[1] as usize;
            MavMessage::parse(MavlinkVersion::V2, msgid(f), &f[10..10 + len]).unwrap()
        })
        .collect();
    let out = sim(&[
        "log",
        "dump",
        path,
        "--types",
        "LOCAL_POSITION_NED,smh_actuators",
        "--format",
        "json",
    ]);
    assert!(out.status.success());
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per line"))
        .collect();
    assert_eq!(lines.len(), want.len());
    let f32_of = |v: &serde_json::Value| v.as_f64().unwrap() as f32;
    for (line, msg) in lines.iter().zip(&want) {
        assert_eq!(line["type"], msg.message_name());
        assert_eq!(
            (line["sysid"].as_u64(), line["compid"].as_u64()),
            (Some(1), Some(1))
        );
        assert!(line["timestamp"].as_f64().unwrap() > 1.6e9);
        let f = &line["fields"];
        match msg {
            MavMessage::LOCAL_POSITION_NED(m) => {
                assert_eq!(f["time_boot_ms"], m.time_boot_ms);
                assert_eq!((f32_of(&f["x"]), f32_of(&f["z"])), (m.x, m.z));
                assert_eq!(f32_of(&f["vz"]), m.vz);
            }
            MavMessage::SMH_ACTUATORS(m) => {
                assert_eq!(f32_of(&f["t1"]), m.t1);
                assert_eq!(f32_of(&f["t1_cmd"]), m.t1_cmd);
                assert_eq!(f32_of(&f["m_psi"]), m.m_psi);
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    // CSV: timestamp first, the union of both types' fields, one row per message.
    let out = sim(&[
        "log",
        "dump",
        path,
        "--types",
        "LOCAL_POSITION_NED,SMH_ACTUATORS",
        "--format",
        "csv",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let mut rows = text.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    assert_eq!(&header[..4], ["timestamp", "type", "sysid", "compid"]);
    for col in [
        "time_boot_ms",
        "x",
        "y",
        "z",
        "vx",
        "t1",
        "t1_cmd",
        "l_x",
        "limits",
    ] {
        assert_eq!(header.iter().filter(|h| **h == col).count(), 1, "{col}");
    }
    let rows: Vec<Vec<&str>> = rows.map(|r| r.split(',').collect()).collect();
    assert_eq!(rows.len(), want.len());
    let x = header.iter().position(|h| *h == "x").unwrap();
    let t1 = header.iter().position(|h| *h == "t1").unwrap();
    for (row, msg) in rows.iter().zip(&want) {
        assert_eq!(row.len(), header.len());
        match msg {
            MavMessage::LOCAL_POSITION_NED(m) => {
                assert_eq!(row[1], "LOCAL_POSITION_NED");
                assert_eq!(row[x].parse::<f32>().unwrap(), m.x);
                assert_eq!(row[t1], "");
            }
            MavMessage::SMH_ACTUATORS(m) => {
                assert_eq!(row[t1].parse::<f32>().unwrap(), m.t1);
                assert_eq!(row[x], "");
            }
            _ => unreachable!(),
        }
    }
    // Unknown type names are named, exit code 2.
    let out = sim(&["log", "dump", path, "--types", "HEARTBEAT,NO_SUCH_MSG"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("NO_SUCH_MSG"));
}

#[test]
fn plot_writes_the_panels_of_a_sitl_flight() {
    let (tlog, _) = flight();
    let dir = temp_dir("plot");
    let svg = dir.join("flight.svg");
    let out = sim(&[
        "log",
        "plot",
        tlog.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg"));
    for caption in ["x [m]", "psi [deg]", "T1 [N]", "M_psi [N m]", "top view"] {
        assert!(text.contains(caption), "{caption}");
    }
    assert!(
        !text.contains("not in the log"),
        "a SITL flight has every panel"
    );
    // A system that is not in the log: a clear error, exit 1.
    let out = sim(&[
        "log",
        "plot",
        tlog.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
        "--sysid",
        "42",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing to plot"));
}

fn header(seq: u8, sysid: u8) -> MavHeader {
    MavHeader {
        system_id: sysid.into(),
        component_id: 1,
        sequence: seq,
    }
}

fn hb_msg() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
}

/// A MAVLink 2 frame turned into a signed one: incompat flag 1, CRC recomputed, 13 signature
/// bytes appended (not verified by the reader: it has no key).
fn signed(mut frame: Vec<u8>) -> Vec<u8> {
    frame[2] |= 1;
    let len = frame[1] as usize;
    let extra = MavMessage::extra_crc(msgid(&frame));
    let crc = logtool::mavlink_crc(&frame[1..10 + len], extra);
    frame[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    frame.extend([7u8; 13]);
    frame
}

#[test]
fn mavlink1_signed_and_unknown_frames_are_read() {
    let act = MavMessage::SMH_ACTUATORS(SMH_ACTUATORS_DATA {
        t1: 12.5,
        ..SMH_ACTUATORS_DATA::DEFAULT
    });
    let mut frames = Vec::new();
    for i in 0..3u8 {
        let mut w = Vec::new();
        write_v1_msg(&mut w, header(i, 1), &hb_msg()).unwrap();
        frames.push(w);
    }
    for i in 0..4u8 {
        let mut w = Vec::new();
        write_v2_msg(&mut w, header(i, 2), &act).unwrap();
        frames.push(signed(w));
    }
    // A message id the dialect does not know (its CRC cannot be checked), sysid 3.
    let mut unknown = vec![0xFD, 2, 0, 0, 0, 3, 1, 0x40, 0x9C, 0x00, 0xAA, 0xBB];
    unknown.extend(logtool::mavlink_crc(&unknown[1..], 0).to_le_bytes());
    frames.push(unknown);
    let mut log = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        log.extend((1_700_000_000_000_000u64 + i as u64 * 100_000).to_be_bytes());
        log.extend(f);
    }
    let dir = temp_dir("mixed");
    let path = dir.join("mixed.tlog");
    std::fs::write(&path, &log).unwrap();
    let st = stats_json(&path);
    assert_eq!(st["records"], 8);
    assert_eq!((st["v1"].as_u64(), st["v2"].as_u64()), (Some(3), Some(5)));
    assert_eq!(st["signed"], 4);
    assert_eq!(st["unknown_id"], 1);
    assert_eq!(st["damage"]["skipped_bytes"], 0);
    let counts = type_counts(&st);
    assert_eq!(counts[&0], 3);
    assert_eq!(counts[&52800], 4);
    assert_eq!(counts[&40000], 1);
    let names = type_names(&st);
    assert!(names.contains(&"UNKNOWN_40000"), "{names:?}");
    // 100 ms apart: 10 Hz for each type.
    let hb = st["types"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["name"] == "HEARTBEAT")
        .unwrap();
    assert!((hb["rate_hz"].as_f64().unwrap() - 10.0).abs() < 1e-9);
    assert!((st["duration_s"].as_f64().unwrap() - 0.7).abs() < 1e-9);

    let out = sim(&["log", "dump", "--format", "json", path.to_str().unwrap()]);
    assert!(out.status.success());
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // The unknown id is not decoded.
    assert_eq!(lines.len(), 7);
    assert_eq!(
        (lines[0]["version"].as_u64(), lines[0]["signed"].as_bool()),
        (Some(1), Some(false))
    );
    assert_eq!(lines[0]["fields"]["type"], "MAV_TYPE_GENERIC");
    assert_eq!(
        (lines[3]["version"].as_u64(), lines[3]["signed"].as_bool()),
        (Some(2), Some(true))
    );
    assert_eq!(lines[3]["sysid"], 2);
    assert_eq!(lines[3]["fields"]["t1"], 12.5);
    assert!(String::from_utf8_lossy(&out.stderr).contains("1 unknown ids"));

    // No vehicle messages to plot: a clear error.
    let out = sim(&[
        "log",
        "plot",
        path.to_str().unwrap(),
        "--out",
        dir.join("p.svg").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing to plot"));
}

#[test]
fn random_bytes_and_bad_paths_never_panic() {
    let dir = temp_dir("random");
    let mut x = 0x9E37_79B9_7F4A_7C15u64;
    for (i, size) in [0usize, 1, 7, 8, 9, 300, 100_000].into_iter().enumerate() {
        let bytes: Vec<u8> = (0..size)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                // Many magic bytes, so that the reader tries many frames.
                if x.is_multiple_of(5) {
                    0xFD
                } else {
                    (x >> 24) as u8
                }
            })
            .collect();
        let path = dir.join(format!("random-{i}.tlog"));
        std::fs::write(&path, &bytes).unwrap();
        let p = path.to_str().unwrap();
        let st = stats_json(&path);
        assert_eq!(st["bytes"], size);
        for fmt in ["text", "csv", "json"] {
            let out = sim(&["log", "dump", p, "--format", fmt]);
            assert!(out.status.success(), "dump {fmt} of {size} random bytes");
        }
        let out = sim(&[
            "log",
            "plot",
            p,
            "--out",
            dir.join("r.svg").to_str().unwrap(),
        ]);
        assert_eq!(out.status.code(), Some(1), "plot of {size} random bytes");
    }
    // A missing file is named, exit 1.
    let missing = dir.join("no-such.tlog");
    for args in [
        vec!["log", "stats", missing.to_str().unwrap()],
        vec!["log", "dump", missing.to_str().unwrap()],
    ] {
        let out = sim(&args);
        assert_eq!(out.status.code(), Some(1));
        assert!(String::from_utf8_lossy(&out.stderr).contains("no-such.tlog"));
    }
    // A bad argument: exit 2.
    let out = sim(&["log", "dump", "x.tlog", "--format", "xml"]);
    assert_eq!(out.status.code(), Some(2));
}
