//! A ground station for node tests: speaks MAVLink through mavlink-core's own writer and
//! reader (independent of the node's parser and encoder), drives a test clock, and moves the
//! vehicle kinematically onto the reference (state = reference while the motors run).

#![allow(dead_code)]

use nalgebra::Vector3;
use smh_dialect::smh::*;
use smh_dialect::{write_v2_msg, MavHeader, MavlinkReader, MavlinkVersion};
use smh_firmware::node::{ActuatorOutput, GeoOrigin, Node};
use smh_firmware::params::Settings;
use smh_firmware::VehicleState;

pub const GCS_SYS: u8 = 245;
pub const GCS_COMP: u8 = 190;

pub struct Gcs {
    pub node: Node,
    pub now_us: u64,
    pub state: VehicleState,
    seq: u8,
    /// Everything the vehicle sent, oldest first.
    pub inbox: Vec<(MavHeader, MavMessage)>,
}

impl Gcs {
    pub fn new() -> Self {
        Gcs::with(Settings::default())
    }

    pub fn with(settings: Settings) -> Self {
        let mut g = Gcs {
            node: Node::new(1, GeoOrigin::default(), settings),
            now_us: 0,
            state: VehicleState::at_rest(Vector3::zeros(), 0.0),
            seq: 0,
            inbox: Vec::new(),
        };
        g.tick();
        g
    }

    pub fn frame(&mut self, msg: &MavMessage) -> Vec<u8> {
        let mut wire = Vec::new();
        let header = MavHeader {
            system_id: GCS_SYS as _,
            component_id: GCS_COMP as _,
            sequence: self.seq as _,
        };
        self.seq = self.seq.wrapping_add(1);
        write_v2_msg(&mut wire, header, msg).expect("encode");
        wire
    }

    pub fn send(&mut self, msg: &MavMessage) {
        let wire = self.frame(msg);
        self.send_bytes(&wire);
    }

    pub fn send_bytes(&mut self, bytes: &[u8]) {
        self.node.receive_datagram(0, bytes, self.now_us);
        self.collect();
    }

    /// Drains the node's output into the inbox, decoding every frame.
    pub fn collect(&mut self) {
        loop {
            let mut buf = [0u8; 1500];
            let n = self.node.transmit(&mut buf);
            if n == 0 {
                break;
            }
            let mut reader = MavlinkReader::new(&buf[..n]);
            while let Ok((h, m)) = reader.read_message::<MavMessage>(MavlinkVersion::V2) {
                self.inbox.push((h, m));
            }
        }
    }

    /// One 10 ms tick; the vehicle moves onto the reference while the motors run.
    pub fn tick(&mut self) {
        self.tick_output();
    }

    /// [`Gcs::tick`], returning what the node commanded.
    pub fn tick_output(&mut self) -> ActuatorOutput {
        self.now_us += 10_000;
        let out = self.node.tick(self.now_us, &self.state);
        if out.motors_on {
            if let Some(f) = self.node.last_flight_output() {
                let r = f.reference;
                self.state.pos = r.pos;
                self.state.vel = r.vel;
                self.state.eta.z = r.yaw;
                self.state.eta_dot.z = r.yaw_rate;
            }
        }
        // The ground (home at z = 0) stops a descent.
        if self.state.pos.z < 0.0 {
            self.state.pos.z = 0.0;
            self.state.vel.z = self.state.vel.z.max(0.0);
        }
        self.collect();
        out
    }

    /// A ground station whose vehicle is armed and hovering at the takeoff altitude (2.5 m)
    /// over home.
    pub fn airborne() -> Self {
        Gcs::airborne_with(Settings::default())
    }

    /// [`Gcs::airborne`] with `settings`.
    pub fn airborne_with(settings: Settings) -> Self {
        let mut g = Gcs::with(settings);
        g.arm_and_take_off();
        g.ticks(1000);
        assert!(
            (g.state.pos.z - 2.5).abs() < 0.05,
            "took off: {:?}",
            g.state.pos
        );
        g
    }

    /// Arms and commands a take-off (both must be accepted); no tick.
    pub fn arm_and_take_off(&mut self) {
        assert_eq!(
            self.command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            ),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(
            self.command(MavCmd::MAV_CMD_NAV_TAKEOFF, NAN7),
            MavResult::MAV_RESULT_ACCEPTED
        );
    }

    pub fn ticks(&mut self, n: usize) {
        for _ in 0..n {
            self.tick();
        }
    }

    pub fn take_inbox(&mut self) -> Vec<(MavHeader, MavMessage)> {
        std::mem::take(&mut self.inbox)
    }

    pub fn command(&mut self, command: MavCmd, p: [f32; 7]) -> MavResult {
        self.command_to(command, p, 1, 1)
    }

    pub fn command_to(&mut self, command: MavCmd, p: [f32; 7], sys: u8, comp: u8) -> MavResult {
        self.inbox.clear();
        self.send(&command_long(command, p, sys, comp));
        let acks: Vec<_> = self
            .inbox
            .iter()
            .filter_map(|(h, m)| match m {
                MavMessage::COMMAND_ACK(a) if a.command == command => Some((*h, a.clone())),
                _ => None,
            })
            .collect();
        assert_eq!(
            acks.len(),
            1,
            "exactly one ack for {command:?}, got {acks:?}"
        );
        let (h, a) = &acks[0];
        assert_eq!((h.system_id, h.component_id), (1, 1));
        assert_eq!((a.target_system, a.target_component), (GCS_SYS, GCS_COMP));
        a.result
    }

    pub fn last_heartbeat(&self) -> Option<HEARTBEAT_DATA> {
        self.inbox.iter().rev().find_map(|(_, m)| match m {
            MavMessage::HEARTBEAT(h) => Some(h.clone()),
            _ => None,
        })
    }

    /// Ticks until a heartbeat arrives and returns it.
    pub fn next_heartbeat(&mut self) -> HEARTBEAT_DATA {
        self.inbox.clear();
        for _ in 0..200 {
            self.tick();
            if let Some(h) = self.last_heartbeat() {
                return h;
            }
        }
        panic!("no heartbeat within 2 s");
    }

    pub fn custom_mode(&mut self) -> u32 {
        self.next_heartbeat().custom_mode
    }

    pub fn armed(&mut self) -> bool {
        self.next_heartbeat()
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    }

    pub fn set_mode(&mut self, main: u32, sub: u32) -> MavResult {
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [
                129.0,
                main as f32,
                sub as f32,
                f32::NAN,
                f32::NAN,
                f32::NAN,
                f32::NAN,
            ],
        )
    }

    /// A position+yaw setpoint (MAVSDK's type_mask 0x09F8) in NED.
    pub fn setpoint_ned(&mut self, x: f32, y: f32, z: f32, yaw: f32) {
        self.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: 0,
                x,
                y,
                z,
                vx: 0.0,
                vy: 0.0,
                vz: 0.0,
                afx: 0.0,
                afy: 0.0,
                afz: 0.0,
                yaw,
                yaw_rate: 0.0,
                type_mask: PositionTargetTypemask::from_bits_truncate(0x09F8),
                target_system: 1,
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            },
        ));
    }

    pub fn messages<T>(&self, f: impl Fn(&MavMessage) -> Option<T>) -> Vec<T> {
        self.inbox.iter().filter_map(|(_, m)| f(m)).collect()
    }
}

pub const NAN7: [f32; 7] = [f32::NAN; 7];

/// The STATUSTEXTs in the inbox, oldest first.
pub fn texts(g: &Gcs) -> Vec<String> {
    g.messages(|m| match m {
        MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_string()),
        _ => None,
    })
}

/// A COMMAND_LONG with parameters `p` for `(sys, comp)`.
pub fn command_long(command: MavCmd, p: [f32; 7], sys: u8, comp: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: sys,
        target_component: comp,
        confirmation: 0,
    })
}
/// A ground station's HEARTBEAT (type GCS): what feeds the data-link-loss failsafe.
pub fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    })
}

pub const HOLD: (u32, u32) = (4, 3);
pub const OFFBOARD: (u32, u32) = (6, 0);
pub const MODE_HOLD: u32 = 0x0304_0000;
pub const MODE_OFFBOARD: u32 = 0x0006_0000;
pub const MODE_TAKEOFF: u32 = 0x0204_0000;
pub const MODE_LAND: u32 = 0x0604_0000;
pub const MODE_RTL: u32 = 0x0504_0000;
