//! `sim-bridge sitl --data-dir DIR` as a process: parameters and plans set over real UDP survive
//! a restart (saved once a second and at exit), a corrupt file boots on the defaults and says
//! so on stderr and in a STATUSTEXT, an unusable directory is a usage error. Loopback only, on
//! free ports; every wait has a deadline, and the SITL is killed if a test fails.

#![allow(deprecated)]

use smh_dialect::smh::*;
use smh_dialect::{write_v2_msg, MavHeader, MavlinkReader, MavlinkVersion};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const DEADLINE: Duration = Duration::from_secs(20);

mod common;

use common::{param_id, param_value};

fn temp_dir(name: &str) -> PathBuf {
    common::scratch_path("smh-data-dir", name)
}

/// A loopback port nobody uses (bound, then released).
fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A running `sim-bridge sitl` and a ground station socket that is its GCS link's remote.
struct Sitl {
    child: common::SimChild,
    sock: UdpSocket,
    vehicle: SocketAddr,
    seq: u8,
}

impl Sitl {
    fn start(dir: &Path) -> Sitl {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let me = sock.local_addr().unwrap().port();
        let (gcs, api) = (free_port(), free_port());
        let child = common::SimChild::spawn(
            Command::new(env!("CARGO_BIN_EXE_sim-bridge"))
                .args(["sitl", "--quiet", "--no-web", "--data-dir"])
                .arg(dir)
                .args(["--gcs", &format!("{gcs}:127.0.0.1:{me}")])
                .args(["--api", &api.to_string()])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped()),
        );
        let mut s = Sitl {
            child,
            sock,
            vehicle: format!("127.0.0.1:{gcs}").parse().unwrap(),
            seq: 0,
        };
        s.wait_for("HEARTBEAT", |m| {
            matches!(m, MavMessage::HEARTBEAT(_)).then_some(())
        });
        s.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }));
        s
    }

    fn send(&mut self, msg: &MavMessage) {
        let mut wire = Vec::new();
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        write_v2_msg(&mut wire, header, msg).unwrap();
        self.sock.send_to(&wire, self.vehicle).unwrap();
    }

    /// The first message `f` picks, within [`DEADLINE`].
    fn wait_for<T>(&mut self, what: &str, mut f: impl FnMut(&MavMessage) -> Option<T>) -> T {
        let end = Instant::now() + DEADLINE;
        let mut buf = [0u8; 2048];
        while Instant::now() < end {
            if let Some(status) = self.child.exited() {
                panic!("sim-bridge exited ({status}) while waiting for {what}");
            }
            let Ok(n) = self.sock.recv(&mut buf) else {
                continue;
            };
            let mut reader = MavlinkReader::new(&buf[..n]);
            while let Ok((_, m)) = reader.read_message::<MavMessage>(MavlinkVersion::V2) {
                if let Some(v) = f(&m) {
                    return v;
                }
            }
        }
        panic!("no {what} within {DEADLINE:?}");
    }

    fn param_set(&mut self, name: &str, value: f32) {
        self.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: param_id(name).into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }));
        let echo = self.wait_for("PARAM_VALUE echo", |m| param_value(m, name));
        assert_eq!(echo, value, "{name} accepted");
    }

    fn param_read(&mut self, name: &str) -> f32 {
        self.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: param_id(name).into(),
        }));
        self.wait_for("PARAM_VALUE", |m| param_value(m, name))
    }

    fn upload_mission(&mut self, items: &[MISSION_ITEM_INT_DATA]) {
        self.send(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        }));
        loop {
            enum Next {
                Item(u16),
                Ack(MavMissionResult),
            }
            let next = self.wait_for("MISSION_REQUEST_INT or MISSION_ACK", |m| match m {
                MavMessage::MISSION_REQUEST_INT(r) => Some(Next::Item(r.seq)),
                MavMessage::MISSION_ACK(a) => Some(Next::Ack(a.mavtype)),
                _ => None,
            });
            match next {
                Next::Item(seq) => {
                    let it = items[seq as usize].clone();
                    self.send(&MavMessage::MISSION_ITEM_INT(it));
                }
                Next::Ack(r) => {
                    assert_eq!(r, MavMissionResult::MAV_MISSION_ACCEPTED);
                    return;
                }
            }
        }
    }

    fn download_mission(&mut self) -> Vec<MISSION_ITEM_INT_DATA> {
        self.send(&MavMessage::MISSION_REQUEST_LIST(
            MISSION_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            },
        ));
        let n = self.wait_for("MISSION_COUNT", |m| match m {
            MavMessage::MISSION_COUNT(c) => Some(c.count),
            _ => None,
        });
        (0..n)
            .map(|seq| {
                self.send(&MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                    seq,
                    target_system: 1,
                    target_component: 1,
                    mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                }));
                self.wait_for("MISSION_ITEM_INT", |m| match m {
                    MavMessage::MISSION_ITEM_INT(i) if i.seq == seq => Some(i.clone()),
                    _ => None,
                })
            })
            .collect()
    }

    /// SIGTERM (what Ctrl-C does), then the exit status and the output.
    fn stop(self) -> Output {
        self.child.stop(DEADLINE)
    }
}

fn waypoints() -> Vec<MISSION_ITEM_INT_DATA> {
    (0..4)
        .map(|i| MISSION_ITEM_INT_DATA {
            param1: 0.0,
            param2: 0.5,
            param3: 0.0,
            param4: f32::NAN,
            x: 473_977_420 + 300 * i,
            y: 85_455_940 - 200 * i,
            z: 3.0 + i as f32,
            seq: i as u16,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            current: 0,
            autocontinue: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        })
        .collect()
}

fn fields(items: &[MISSION_ITEM_INT_DATA]) -> Vec<(u16, i32, i32, u32, u32)> {
    items
        .iter()
        .map(|i| {
            (
                i.command as u16,
                i.x,
                i.y,
                i.z.to_bits(),
                i.param2.to_bits(),
            )
        })
        .collect()
}

#[test]
fn parameters_and_the_mission_survive_a_restart() {
    let dir = temp_dir("restart");
    let mut sitl = Sitl::start(&dir);
    let default_kp = sitl.param_read("SMH_KP_X");
    sitl.param_set("SMH_KP_X", 2.75);
    sitl.upload_mission(&waypoints());
    // Saved within about a second while running (a kill -9 later would keep it).
    let params = dir.join("params.bin");
    let end = Instant::now() + Duration::from_secs(10);
    while !(params.exists() && dir.join("plans.bin").exists()) {
        assert!(Instant::now() < end, "records not saved while running");
        std::thread::sleep(Duration::from_millis(50));
    }
    // Changed just before the stop: saved at exit.
    sitl.param_set("MIS_TAKEOFF_ALT", 4.5);
    let out = sitl.stop();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    let mut again = Sitl::start(&dir);
    assert_eq!(again.param_read("SMH_KP_X"), 2.75);
    assert_eq!(again.param_read("MIS_TAKEOFF_ALT"), 4.5);
    assert_ne!(default_kp, 2.75);
    assert_eq!(fields(&again.download_mission()), fields(&waypoints()));
    let out = again.stop();
    assert!(out.status.success());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_corrupt_file_boots_on_defaults_and_says_so() {
    let dir = temp_dir("corrupt");
    let mut sitl = Sitl::start(&dir);
    let default_kp = sitl.param_read("SMH_KP_X");
    sitl.param_set("SMH_KP_X", 2.75);
    assert!(sitl.stop().status.success());
    let path = dir.join("params.bin");
    let mut bytes = std::fs::read(&path).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x04;
    std::fs::write(&path, &bytes).unwrap();

    let mut sitl = Sitl::start(&dir);
    // Our HEARTBEAT was the first datagram: the STATUSTEXT is sent (again) to us.
    let text = sitl.wait_for("STATUSTEXT", |m| match m {
        MavMessage::STATUSTEXT(t) => {
            let end = t.text.iter().position(|&b| b == 0).unwrap_or(t.text.len());
            let s = String::from_utf8_lossy(&t.text[..end]).into_owned();
            s.starts_with("Stored params").then_some((t.severity, s))
        }
        _ => None,
    });
    assert_eq!(
        text,
        (
            MavSeverity::MAV_SEVERITY_ERROR,
            "Stored params bad (bad checksum): defaults".to_string()
        )
    );
    assert_eq!(sitl.param_read("SMH_KP_X"), default_kp);
    let out = sitl.stop();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("params.bin")
            && err.contains("bad checksum")
            && err.contains("default parameters"),
        "{err}"
    );
    // Nothing changed: the corrupt file is kept for a look.
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_unusable_directory_and_hil_are_usage_errors() {
    let dir = temp_dir("unusable");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sim-bridge"))
        .args([
            "sitl",
            "--quiet",
            "--no-web",
            "--duration",
            "0.1",
            "--data-dir",
        ])
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--data-dir") && err.contains(file.to_str().unwrap()),
        "{err}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_sim-bridge"))
        .args(["hil", "--serial", "/dev/null", "--data-dir"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--data-dir") && err.contains("board"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// COMMAND_LONG PREFLIGHT_REBOOT_SHUTDOWN (p1 = 1, what MAVSDK's `action.reboot()` sends) and
/// its COMMAND_ACK result.
fn reboot(sitl: &mut Sitl) -> MavResult {
    sitl.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        command: MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    }));
    sitl.wait_for("COMMAND_ACK of the reboot", |m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN => {
            Some(a.result)
        }
        _ => None,
    })
}

#[test]
fn a_reboot_keeps_the_data_dir_and_forgets_what_was_only_in_ram() {
    let dir = temp_dir("reboot");
    let mut sitl = Sitl::start(&dir);
    // Stored: a parameter. In RAM only: a stream turned on by SET_MESSAGE_INTERVAL.
    sitl.param_set("MIS_TAKEOFF_ALT", 4.5);
    sitl.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 141.0, // ALTITUDE
        param2: 100_000.0,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    }));
    sitl.wait_for("ALTITUDE", |m| {
        matches!(m, MavMessage::ALTITUDE(_)).then_some(())
    });
    assert_eq!(reboot(&mut sitl), MavResult::MAV_RESULT_ACCEPTED);
    // The new node: no ALTITUDE any more (heartbeats go on), the parameter loaded again.
    let quiet_from = Instant::now() + Duration::from_millis(500);
    let mut altitudes_after = 0;
    let mut heartbeats = 0;
    while Instant::now() < quiet_from + Duration::from_secs(2) {
        let late = Instant::now() > quiet_from;
        sitl.wait_for("any message", |m| {
            if late {
                match m {
                    MavMessage::ALTITUDE(_) => altitudes_after += 1,
                    MavMessage::HEARTBEAT(_) => heartbeats += 1,
                    _ => {}
                }
            }
            Some(())
        });
    }
    assert_eq!(
        altitudes_after, 0,
        "the RAM-only stream survived the reboot"
    );
    assert!(heartbeats >= 1, "no HEARTBEAT after the reboot");
    assert_eq!(sitl.param_read("MIS_TAKEOFF_ALT"), 4.5);
    let out = sitl.stop();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::remove_dir_all(&dir).ok();
}
