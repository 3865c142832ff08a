//! What the page shows, decoded from the vehicle's own outgoing frames (so SITL and HIL show
//! the same, and every value is the one a ground station reads on the wire).

use smh_dialect::smh::*;
use smh_dialect::{MavlinkReader, MavlinkVersion};
use std::collections::VecDeque;

/// The last STATUSTEXTs kept for the page.
const TEXTS: usize = 8;

#[derive(Default)]
pub struct PageState {
    mode: u32,
    armed: bool,
    signed: bool,
    pos: Option<LOCAL_POSITION_NED_DATA>,
    att: Option<ATTITUDE_DATA>,
    target: Option<POSITION_TARGET_LOCAL_NED_DATA>,
    act: Option<SMH_ACTUATORS_DATA>,
    battery: Option<(u16, i8)>,
    texts: VecDeque<String>,
}

impl PageState {
    /// One datagram the vehicle sent.
    pub fn see(&mut self, datagram: &[u8]) {
        // A MAVLink 2 frame with the signed flag (incompat_flags bit 0).
        if datagram.len() > 2 && datagram[0] == 0xFD {
            self.signed = datagram[2] & 1 != 0;
        }
        let mut reader = MavlinkReader::new(datagram);
        while let Ok((_, msg)) = reader.read_message::<MavMessage>(MavlinkVersion::V2) {
            match msg {
                MavMessage::HEARTBEAT(h) => {
                    self.mode = h.custom_mode;
                    self.armed = h
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                }
                MavMessage::LOCAL_POSITION_NED(m) => self.pos = Some(m),
                MavMessage::ATTITUDE(m) => self.att = Some(m),
                MavMessage::POSITION_TARGET_LOCAL_NED(m) => self.target = Some(m),
                MavMessage::SMH_ACTUATORS(m) => self.act = Some(m),
                MavMessage::SYS_STATUS(s) => {
                    self.battery = Some((s.voltage_battery, s.battery_remaining));
                }
                MavMessage::STATUSTEXT(t) => {
                    if self.texts.len() == TEXTS {
                        self.texts.pop_front();
                    }
                    self.texts
                        .push_back(t.text.to_str().unwrap_or("").to_string());
                }
                _ => {}
            }
        }
    }

    /// The page's snapshot as JSON: vehicle `sysid` at simulated time `t_s`, the swash travel
    /// `stroke` (L) [m].
    pub fn snapshot(&self, sysid: &str, t_s: f64, stroke: f32) -> String {
        use serde_json::json;
        let battery = self.battery.and_then(|(mv, pct)| {
            (mv != u16::MAX).then(|| json!({"voltage": mv as f64 * 1e-3, "remaining": pct}))
        });
        json!({
            "sysid": sysid,
            "t": t_s,
            "mode": smh_firmware::node::px4_mode_name(self.mode),
            "armed": self.armed,
            "signed": self.signed,
            "stroke": stroke,
            "pos": self.pos.as_ref().map(|p| json!({
                "x": p.x, "y": p.y, "z": p.z, "vx": p.vx, "vy": p.vy, "vz": p.vz})),
            "att": self.att.as_ref().map(|a| json!({
                "roll": a.roll, "pitch": a.pitch, "yaw": a.yaw})),
            "target": self.target.as_ref().map(|t| json!({"x": t.x, "y": t.y, "z": t.z})),
            "act": self.act.as_ref().map(|a| json!({
                "t1": a.t1, "t1_cmd": a.t1_cmd, "l_x": a.l_x, "l_x_cmd": a.l_x_cmd,
                "l_y": a.l_y, "l_y_cmd": a.l_y_cmd, "m_psi": a.m_psi, "m_psi_cmd": a.m_psi_cmd,
                "limits": a.limits.bits()})),
            "battery": battery,
            "texts": self.texts,
        })
        .to_string()
    }
}
