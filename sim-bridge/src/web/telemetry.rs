//! What the page shows, decoded from the vehicle's own outgoing frames (so SITL and HIL show
//! the same, and every value is the one a ground station reads on the wire).

use smh_dialect::smh::*;
use smh_dialect::{MavlinkReader, MavlinkVersion, MessageData};
use std::collections::{BTreeSet, VecDeque};

/// The last STATUSTEXTs kept for the page.
const TEXTS: usize = 8;

/// What came in on one of the vehicle's UDP links: when, and from which systems.
struct Heard {
    name: String,
    last_us: Option<u64>,
    systems: BTreeSet<u8>,
}

pub struct PageState {
    links: Vec<Heard>,
    est: Option<ESTIMATOR_STATUS_DATA>,
    home: Option<HOME_POSITION_DATA>,
    /// MISSION_CURRENT's opaque ids of the mission, fence and rally plans: the page downloads
    /// the plans again when they change (as QGroundControl does).
    plan_ids: Option<[u32; 3]>,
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
    /// A page for a vehicle with these UDP links (their names, in the session's order).
    pub fn new(link_names: impl IntoIterator<Item = String>) -> PageState {
        PageState {
            links: link_names
                .into_iter()
                .map(|name| Heard {
                    name,
                    last_us: None,
                    systems: BTreeSet::new(),
                })
                .collect(),
            est: None,
            home: None,
            plan_ids: None,
            mode: 0,
            armed: false,
            signed: false,
            pos: None,
            att: None,
            target: None,
            act: None,
            battery: None,
            texts: VecDeque::new(),
        }
    }

    /// One datagram that came in on `link` at `now_us`: the link is alive, and the system id
    /// of its first frame (MAVLink 2 or 1) says who talks on it.
    pub fn heard(&mut self, link: usize, datagram: &[u8], now_us: u64) {
        let Some(h) = self.links.get_mut(link) else {
            return;
        };
        h.last_us = Some(now_us);
        let sysid = match datagram.first() {
            Some(0xFD) => datagram.get(5),
            Some(0xFE) => datagram.get(3),
            _ => None,
        };
        if let Some(&s) = sysid {
            h.systems.insert(s);
        }
    }

    /// The vehicle's last HOME_POSITION.
    pub fn home(&self) -> Option<&HOME_POSITION_DATA> {
        self.home.as_ref()
    }

    /// One datagram the vehicle sent.
    pub fn see(&mut self, datagram: &[u8]) {
        // A MAVLink 2 frame with the signed flag (incompat_flags bit 0).
        if datagram.len() > 2 && datagram[0] == 0xFD {
            self.signed = datagram[2] & 1 != 0;
        }
        for (id, payload) in v2_frames(datagram) {
            if id == MISSION_CURRENT_DATA::ID {
                self.plan_ids = Some(mission_current_ids(payload));
            }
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
                MavMessage::ESTIMATOR_STATUS(m) => self.est = Some(m),
                MavMessage::HOME_POSITION(m) => self.home = Some(m),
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
        let now_us = (t_s * 1e6) as u64;
        let links: Vec<_> = self
            .links
            .iter()
            .map(|h| {
                json!({"name": h.name,
                    "age": h.last_us.map(|t| now_us.saturating_sub(t) as f64 * 1e-6),
                    "systems": h.systems})
            })
            .collect();
        // PX4's ESTIMATOR_STATUS flags by name, without the prefix: "attitude", "pos_horiz_abs".
        let estimator = self.est.as_ref().map(|e| {
            let flags: Vec<String> = e
                .flags
                .iter_names()
                .map(|(n, _)| n.trim_start_matches("ESTIMATOR_").to_ascii_lowercase())
                .collect();
            json!({"flags": flags, "pos_horiz_ratio": e.pos_horiz_ratio,
                "pos_vert_ratio": e.pos_vert_ratio, "vel_ratio": e.vel_ratio})
        });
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
            "estimator": estimator,
            "plan_ids": self.plan_ids,
            "links": links,
            "texts": self.texts,
        })
        .to_string()
    }
}

/// The (message id, payload) of each MAVLink 2 frame of a datagram the vehicle sent, the
/// payload as on the wire (trailing zeros cut); split as the tlog tools split datagrams.
fn v2_frames(d: &[u8]) -> impl Iterator<Item = (u32, &[u8])> {
    crate::sitl::tlog::split_frames(d).filter_map(|c| match c {
        crate::sitl::tlog::Chunk::Frame(f) if f[0] == crate::sitl::tlog::MAGIC_V2 => {
            let len = f[1] as usize;
            Some((u32::from_le_bytes([f[7], f[8], f[9], 0]), &f[10..10 + len]))
        }
        _ => None,
    })
}

/// MISSION_CURRENT's mission_id, fence_id and rally_points_id (bytes 6..18; the crate's
/// struct predates these extension fields).
fn mission_current_ids(payload: &[u8]) -> [u32; 3] {
    let mut p = [0u8; 18];
    let n = payload.len().min(18);
    p[..n].copy_from_slice(&payload[..n]);
    let id = |k: usize| u32::from_le_bytes([p[k], p[k + 1], p[k + 2], p[k + 3]]);
    [id(6), id(10), id(14)]
}
