//! `sim-bridge sitl --instances N` as a process on real loopback UDP: every vehicle's HEARTBEAT
//! reaches the one GCS port, each API port carries only its own vehicle, a command to one
//! vehicle acts on it alone, the homes are spaced East, logs and the JSON report are per
//! vehicle, and bad values are usage errors naming the argument. Free port ranges only; every
//! wait has a deadline, and the SITL is killed if a test fails.

#![allow(deprecated)]

use smh_dialect::smh::*;
use smh_dialect::{write_v2_msg, MavHeader, MavlinkReader, MavlinkVersion, Message};
use std::collections::BTreeMap;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicU16, Ordering};
use std::time::{Duration, Instant};

const DEADLINE: Duration = Duration::from_secs(20);

mod common;

use common::{param_id, param_value, sim};

fn temp_dir(name: &str) -> PathBuf {
    common::scratch_path("smh-multi", name)
}

/// Where the next search for a free port range starts (tests run in parallel threads).
static NEXT_PORT: AtomicU16 = AtomicU16::new(0);

/// `n` consecutive free loopback UDP ports, bound (the caller keeps or drops them).
fn port_range(n: u16) -> Vec<UdpSocket> {
    let _ = NEXT_PORT.compare_exchange(
        0,
        20_000 + (std::process::id() % 20_000) as u16,
        Ordering::SeqCst,
        Ordering::SeqCst,
    );
    loop {
        let base = NEXT_PORT.fetch_add(n, Ordering::SeqCst);
        assert!(base < 60_000, "no free port range found");
        let socks: Vec<_> = (0..n)
            .map_while(|i| UdpSocket::bind(("127.0.0.1", base + i)).ok())
            .collect();
        if socks.len() == n as usize {
            return socks;
        }
    }
}

fn port(s: &UdpSocket) -> u16 {
    s.local_addr().unwrap().port()
}

/// A running `sim-bridge sitl --instances N` with a GCS socket (every vehicle's GCS remote)
/// and one API socket per vehicle (its API remote).
struct Group {
    child: common::SimChild,
    gcs: UdpSocket,
    api: Vec<UdpSocket>,
    gcs_bind: u16,
    api_bind: u16,
    seq: u8,
}

impl Group {
    fn start(n: u16, extra: &[&str]) -> Group {
        // One range: the vehicles' GCS binds, their API binds, our API sockets, our GCS socket.
        let mut socks = port_range(3 * n + 1);
        let gcs = socks.pop().unwrap();
        let api: Vec<_> = socks.drain(2 * n as usize..).collect();
        let (gcs_bind, api_bind) = (port(&socks[0]), port(&socks[n as usize]));
        drop(socks);
        for s in api.iter().chain([&gcs]) {
            s.set_read_timeout(Some(Duration::from_millis(100)))
                .unwrap();
        }
        let child = common::SimChild::spawn(
            Command::new(env!("CARGO_BIN_EXE_sim-bridge"))
                .args(["sitl", "--quiet", "--no-web", "--instances", &n.to_string()])
                // Nothing kept between test runs, unless the test names a data directory.
                .args((!extra.contains(&"--data-dir")).then_some("--no-data-dir"))
                .args(["--gcs", &format!("{gcs_bind}:127.0.0.1:{}", port(&gcs))])
                .args(["--api", &format!("{api_bind}:127.0.0.1:{}", port(&api[0]))])
                .args(extra)
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped()),
        );
        Group {
            child,
            gcs,
            api,
            gcs_bind,
            api_bind,
            seq: 0,
        }
    }

    fn alive(&mut self) {
        if let Some(status) = self.child.exited() {
            panic!("sim-bridge exited early ({status})");
        }
    }

    fn send(&mut self, sock: &UdpSocket, to_port: u16, msg: &MavMessage) {
        let mut wire = Vec::new();
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        write_v2_msg(&mut wire, header, msg).unwrap();
        sock.send_to(&wire, ("127.0.0.1", to_port)).unwrap();
    }

    /// Every message the socket receives for `secs` of wall time: (sender, sysid, message).
    fn collect(&mut self, sock: usize, secs: f64) -> Vec<(SocketAddr, u8, MavMessage)> {
        let end = Instant::now() + Duration::from_secs_f64(secs);
        let mut got = Vec::new();
        let mut buf = [0u8; 2048];
        while Instant::now() < end {
            self.alive();
            let s = if sock == usize::MAX {
                &self.gcs
            } else {
                &self.api[sock]
            };
            let Ok((n, from)) = s.recv_from(&mut buf) else {
                continue;
            };
            let mut reader = MavlinkReader::new(&buf[..n]);
            while let Ok((h, m)) = reader.read_message::<MavMessage>(MavlinkVersion::V2) {
                got.push((from, h.system_id as u8, m));
            }
        }
        got
    }

    /// The first message from `sysid` on the socket that `f` picks, within [`DEADLINE`].
    fn wait_for<T>(
        &mut self,
        sock: usize,
        sysid: u8,
        what: &str,
        mut f: impl FnMut(&MavMessage) -> Option<T>,
    ) -> T {
        let end = Instant::now() + DEADLINE;
        while Instant::now() < end {
            for (_, s, m) in self.collect(sock, 0.1) {
                if s == sysid {
                    if let Some(v) = f(&m) {
                        return v;
                    }
                }
            }
        }
        panic!("no {what} from sysid {sysid} within {DEADLINE:?}");
    }

    fn param_read(&mut self, i: usize, name: &str) -> f32 {
        let sysid = i as u8 + 1;
        let (sock, to) = (self.api[i].try_clone().unwrap(), self.api_bind + i as u16);
        self.send(
            &sock,
            to,
            &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: sysid,
                target_component: 1,
                param_id: param_id(name).into(),
            }),
        );
        self.wait_for(i, sysid, "PARAM_VALUE", |m| param_value(m, name))
    }

    fn stop(self) -> Output {
        self.child.stop(DEADLINE)
    }
}

const GCS: usize = usize::MAX;

fn armed(h: &HEARTBEAT_DATA) -> bool {
    h.base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
}

#[test]
fn three_vehicles_share_the_gcs_port_and_each_api_port_is_its_own() {
    let mut g = Group::start(3, &["--speed", "4"]);
    // The GCS port hears every vehicle, each from its own bound port (18570+i's rule).
    let mut seen: BTreeMap<u8, SocketAddr> = BTreeMap::new();
    let end = Instant::now() + DEADLINE;
    while seen.len() < 3 && Instant::now() < end {
        for (from, sysid, m) in g.collect(GCS, 0.2) {
            if matches!(m, MavMessage::HEARTBEAT(_)) {
                seen.insert(sysid, from);
            }
        }
    }
    let want: BTreeMap<u8, SocketAddr> = (0..3u16)
        .map(|i| (i as u8 + 1, ([127, 0, 0, 1], g.gcs_bind + i).into()))
        .collect();
    assert_eq!(seen, want, "HEARTBEAT senders on the GCS port");

    // Each API port gets its own vehicle's frames only, from that vehicle's API bind port.
    for i in 0..3 {
        let got = g.collect(i, 1.5);
        assert!(
            got.iter()
                .any(|(_, _, m)| matches!(m, MavMessage::HEARTBEAT(_))),
            "no HEARTBEAT on API port {i}"
        );
        let me = i as u8 + 1;
        let from: SocketAddr = ([127, 0, 0, 1], g.api_bind + i as u16).into();
        let strays: Vec<_> = got
            .iter()
            .filter(|(f, s, _)| *s != me || *f != from)
            .map(|(f, s, m)| format!("{f} sysid {s}: {}", m.message_name()))
            .take(5)
            .collect();
        assert!(
            strays.is_empty(),
            "API port {i} got other frames: {strays:?}"
        );
    }

    // LOCAL_POSITION_NED is each vehicle's own frame (all at their origin); the homes are
    // 3 m apart East (GLOBAL_POSITION_INT's longitude), on the same latitude.
    let mut global = BTreeMap::new();
    for i in 0..3usize {
        let sysid = i as u8 + 1;
        let local = g.wait_for(i, sysid, "LOCAL_POSITION_NED", |m| match m {
            MavMessage::LOCAL_POSITION_NED(p) => Some((p.x, p.y)),
            _ => None,
        });
        assert!(
            local.0.abs() < 0.05 && local.1.abs() < 0.05,
            "{sysid}: {local:?}"
        );
        let pos = g.wait_for(i, sysid, "GLOBAL_POSITION_INT", |m| match m {
            MavMessage::GLOBAL_POSITION_INT(p) => Some((p.lat, p.lon)),
            _ => None,
        });
        global.insert(sysid, pos);
    }
    let lat0 = (global[&1].0 as f64 * 1e-7).to_radians();
    let east_m = |a: u8, b: u8| {
        (global[&b].1 - global[&a].1) as f64 * 1e-7_f64.to_radians() * 6_371_000.0 * lat0.cos()
    };
    for (a, b, want) in [(1, 2, 3.0), (1, 3, 6.0)] {
        let d = east_m(a, b);
        assert!((d - want).abs() < 0.05, "sysid {b} is {d} m East of {a}");
        let dlat = (global[&b].0 - global[&a].0).abs();
        assert!(dlat <= 5, "latitudes differ by {dlat} e-7 deg");
    }

    // Arming sysid 2 through its API port arms it alone.
    let api1 = g.api[1].try_clone().unwrap();
    g.send(
        &api1,
        g.api_bind + 1,
        &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: 2,
            target_component: 1,
            ..Default::default()
        }),
    );
    let ack = g.wait_for(1, 2, "COMMAND_ACK", |m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
            Some(a.result)
        }
        _ => None,
    });
    assert_eq!(ack, MavResult::MAV_RESULT_ACCEPTED);
    let mut state = BTreeMap::new();
    let end = Instant::now() + DEADLINE;
    while state.len() < 3 && Instant::now() < end {
        for (_, sysid, m) in g.collect(GCS, 0.2) {
            if let MavMessage::HEARTBEAT(h) = m {
                state.insert(sysid, armed(&h));
            }
        }
    }
    assert_eq!(
        state,
        BTreeMap::from([(1, false), (2, true), (3, false)]),
        "armed, by sysid"
    );

    // A PARAM_SET sent to sysid 3 on the GCS link (to its bound port) changes it alone.
    let defaults: Vec<f32> = (0..3).map(|i| g.param_read(i, "MIS_TAKEOFF_ALT")).collect();
    let gcs = g.gcs.try_clone().unwrap();
    g.send(
        &gcs,
        g.gcs_bind + 2,
        &MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 4.25,
            target_system: 3,
            target_component: 1,
            param_id: param_id("MIS_TAKEOFF_ALT").into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }),
    );
    // (Earlier PARAM_VALUEs went out on every link: wait for the new value's echo.)
    g.wait_for(GCS, 3, "PARAM_VALUE echo of 4.25", |m| {
        param_value(m, "MIS_TAKEOFF_ALT").filter(|&v| v == 4.25)
    });
    let after: Vec<f32> = (0..3).map(|i| g.param_read(i, "MIS_TAKEOFF_ALT")).collect();
    assert_eq!(after, [defaults[0], defaults[1], 4.25]);
    assert_ne!(defaults[2], 4.25);

    let out = g.stop();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn logs_data_and_the_json_report_are_per_vehicle() {
    let dir = temp_dir("logs");
    let (log, data, svg) = (dir.join("log"), dir.join("data"), dir.join("flight.svg"));
    let g = Group::start(
        2,
        &[
            "--speed",
            "max",
            "--duration",
            "3",
            "--json",
            "--sysid",
            "7",
            "--log",
            log.to_str().unwrap(),
            "--data-dir",
            data.to_str().unwrap(),
            "--plot",
            svg.to_str().unwrap(),
        ],
    );
    let out = g.child.wait();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let v: serde_json::Value = serde_json::from_str(text.trim()).expect("one JSON object");
    assert_eq!(v["instances"], 2);
    assert!(v["sim_seconds"].as_f64().unwrap() >= 3.0, "{v}");
    assert!(v["achieved_speed"].as_f64().unwrap() > 0.0);
    let vehicles = v["vehicles"].as_array().expect("vehicles array");
    let sysids: Vec<_> = vehicles.iter().map(|r| r["sysid"].as_u64()).collect();
    assert_eq!(sysids, [Some(7), Some(8)]);
    for r in vehicles {
        // Every vehicle sent its own heartbeats and the common clock figures.
        assert!(r["heartbeats_sent"].as_u64().unwrap() >= 3, "{r}");
        assert!(r["datagrams_out"].as_u64().unwrap() > 0, "{r}");
        assert_eq!(r["sim_seconds"], v["sim_seconds"]);
        assert_eq!(r["ticks"], vehicles[0]["ticks"]);
    }
    for sysid in ["7", "8"] {
        let tlog = log.join(sysid).join("sitl.tlog");
        assert!(std::fs::metadata(&tlog).unwrap().len() > 0, "{tlog:?}");
        assert!(log.join(sysid).join("sitl.csv").is_file());
        assert!(data.join(sysid).is_dir(), "--data-dir {sysid}");
        assert!(dir.join(format!("flight-{sysid}.svg")).is_file());
    }
    assert!(!log.join("sitl.tlog").exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_instance_values_are_usage_errors_naming_the_argument() {
    let cases: &[(&[&str], &str)] = &[
        (&["--instances", "0"], "--instances"),
        (&["--instances", "255"], "--instances"),
        (&["--instances", "3", "--sysid", "253"], "--instances"),
        (&["--instances", "2", "--sysid", "0"], "--sysid"),
        (
            &["--instances", "3", "--api", "65534:127.0.0.1:14540"],
            "--api",
        ),
        (
            &["--instances", "3", "--api", "14000:127.0.0.1:65534"],
            "--api",
        ),
        (
            &["--instances", "2", "--gcs", "65535:127.0.0.1:14550"],
            "--gcs",
        ),
        (
            &["--instances", "2", "--udp", "65535:127.0.0.1:15000"],
            "--udp",
        ),
        (&["--instances", "2", "--offset", "0,0"], "--offset"),
        (
            &["--instances", "2", "--offset", "0,0", "--offset", "x,1"],
            "--offset",
        ),
        (
            &[
                "--instances",
                "2",
                "--offset",
                "0,0",
                "--offset",
                "1,1",
                "--spacing",
                "2",
            ],
            "--spacing",
        ),
        (&["--instances", "2", "--spacing", "nan"], "--spacing"),
        (&["--instances", "many"], "--instances"),
    ];
    for (args, name) in cases {
        let mut all = vec!["sitl", "--quiet", "--no-web", "--duration", "1"];
        all.extend_from_slice(args);
        let out = sim(&all);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(name), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    // hil flies one board.
    let out = sim(&["hil", "--serial", "/dev/null", "--instances", "2"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--instances"), "{err}");
}
