//! The page's controls: a ground station of its own (system 250, component 190) that sends
//! COMMAND_LONG to the vehicle's GCS link over UDP, as any ground station would, and reads
//! the COMMAND_ACK: every check, ACK and STATUSTEXT of the node applies.

use crate::gcs_frames;
use smh_dialect::smh::*;
use smh_dialect::{MavlinkReader, MavlinkVersion};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// The page's system id (QGroundControl is 255, MAVSDK 245, MAVProxy 255).
pub const SYSID: u8 = 250;
const COMPID: u8 = 190;

pub struct Gcs {
    socket: UdpSocket,
    vehicle: SocketAddr,
    seq: u8,
}

/// COMMAND_LONG of a control: the command and its params (NaN: the vehicle's default).
fn control(name: &str) -> Option<(MavCmd, [f32; 7])> {
    let nan = f32::NAN;
    Some(match name {
        "arm" => (
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        "disarm" => (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7]),
        "takeoff" => (
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [nan, 0.0, 0.0, nan, nan, nan, nan],
        ),
        "land" => (
            MavCmd::MAV_CMD_NAV_LAND,
            [0.0, 0.0, 0.0, nan, nan, nan, nan],
        ),
        "rtl" => (MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7]),
        // Custom mode AUTO (4) LOITER (3): PX4's Hold.
        "hold" => (
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
        ),
        // Trajectory 1: the paper's helix from the hover.
        "helix" => (
            MavCmd::MAV_CMD_SMH_FLY_TRAJECTORY,
            [1.0, 0.0, nan, nan, 0.0, 0.0, 0.0],
        ),
        _ => return None,
    })
}

impl Gcs {
    pub fn new(vehicle: SocketAddr) -> std::io::Result<Gcs> {
        let socket = UdpSocket::bind("127.0.0.1:0")?;
        socket.set_read_timeout(Some(Duration::from_millis(100)))?;
        Ok(Gcs {
            socket,
            vehicle,
            seq: 0,
        })
    }

    /// Sends control `name` (a few times, as a ground station retries) and returns the
    /// COMMAND_ACK's result name.
    pub fn command(&mut self, name: &str) -> Result<String, String> {
        let (command, p) = control(name).ok_or_else(|| format!("unknown control {name:?}"))?;
        let msg = gcs_frames::command_long(command, p);
        self.ask(&msg, "COMMAND_ACK", |m| match m {
            MavMessage::COMMAND_ACK(a) if a.command == command && a.target_system == SYSID => {
                Some(format!("{:?}", a.result))
            }
            _ => None,
        })
    }

    /// Downloads the vehicle's plan of type `t` as any ground station does (count, each item,
    /// the ACK).
    pub fn download(&mut self, t: MavMissionType) -> Result<Vec<MISSION_ITEM_INT_DATA>, String> {
        let list = MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: t,
        });
        let count = self.ask(&list, "MISSION_COUNT", |m| match m {
            MavMessage::MISSION_COUNT(c) if c.mission_type == t && c.target_system == SYSID => {
                Some(c.count)
            }
            _ => None,
        })?;
        let mut items = Vec::with_capacity(count as usize);
        for seq in 0..count {
            let req = MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: 1,
                target_component: 1,
                mission_type: t,
            });
            items.push(self.ask(&req, "MISSION_ITEM_INT", |m| match m {
                MavMessage::MISSION_ITEM_INT(i)
                    if i.mission_type == t && i.seq == seq && i.target_system == SYSID =>
                {
                    Some(i)
                }
                _ => None,
            })?);
        }
        let ack = MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: 1,
            target_component: 1,
            mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
            mission_type: t,
            ..Default::default()
        });
        self.send(&ack)?;
        Ok(items)
    }

    fn send(&mut self, msg: &MavMessage) -> Result<(), String> {
        let wire = gcs_frames::encode(msg, (SYSID, COMPID), self.seq);
        self.seq = self.seq.wrapping_add(1);
        self.socket
            .send_to(&wire, self.vehicle)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }

    /// Sends `msg` until `pick` takes a reply (three tries, 700 ms each), as a ground station
    /// retries on a lossy link; `what` names the reply in the error.
    fn ask<T>(
        &mut self,
        msg: &MavMessage,
        what: &str,
        mut pick: impl FnMut(MavMessage) -> Option<T>,
    ) -> Result<T, String> {
        let mut buf = [0u8; 2048];
        for _attempt in 0..3 {
            self.send(msg)?;
            let deadline = Instant::now() + Duration::from_millis(700);
            while Instant::now() < deadline {
                let Ok(n) = self.socket.recv(&mut buf) else {
                    continue;
                };
                let mut r = MavlinkReader::new(&buf[..n]);
                while let Ok((_, m)) = r.read_message::<MavMessage>(MavlinkVersion::V2) {
                    if let Some(v) = pick(m) {
                        return Ok(v);
                    }
                }
            }
        }
        Err(format!("no {what}"))
    }
}
