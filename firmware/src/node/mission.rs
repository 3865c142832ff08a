//! The node's side of the mission service: decodes the mission messages from their raw
//! payloads (so an unknown command, frame or mission type reaches the service and gets its
//! MAV_MISSION_RESULT instead of failing to decode), encodes the service's replies, and
//! publishes the execution feedback (MISSION_CURRENT, MISSION_ITEM_REACHED).

// MISSION_ITEM, MISSION_REQUEST and MISSION_SET_CURRENT are deprecated, and clients send them.
#![allow(deprecated)]

use super::constants::COMP_ID;
use super::outbox::Outbox;
use super::payload::{f32_at, i32_at};
use super::Node;
use crate::flight::MissionInput;
use crate::frames::GeoOrigin;
use crate::link::{Frame, Priority};
use crate::mission::fence::{self, Fence, ZoneKind};
use crate::mission::protocol::MissionService;
use crate::mission::protocol::{Out, Partner, Replies};
use crate::mission::{cmd, frame, Item, MissionType};
use nalgebra::{Vector2, Vector3};
use smh_dialect::smh::{
    MavSeverity, MISSION_ACK_DATA, MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA,
    MISSION_CURRENT_DATA, MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA, MISSION_ITEM_REACHED_DATA,
    MISSION_REQUEST_DATA, MISSION_REQUEST_INT_DATA, MISSION_REQUEST_LIST_DATA,
    MISSION_SET_CURRENT_DATA,
};
use smh_dialect::MessageData;

/// MAV_COMP_ID_MISSIONPLANNER: some ground stations address mission messages to it.
const COMP_ID_MISSIONPLANNER: u8 = 190;

fn u16_at(p: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([p[i], p[i + 1]])
}

/// What a legacy MISSION_ITEM's NaN x or y is stored as: outside every valid latitude and
/// longitude, so a position item without a position is refused (MAV_MISSION_INVALID_PARAM5_X
/// / 6_Y, as on the MISSION_ITEM_INT path), and an item that has no position keeps it as
/// "unset" (sent back as NaN on the legacy path, 0 on the integer one).
const NO_POSITION: i32 = i32::MIN;

/// An item from a MISSION_ITEM_INT (`int`) or MISSION_ITEM payload (both 38 bytes, same
/// layout but x/y). Legacy float x/y become MISSION_ITEM_INT's integers: degrees * 1e7 in
/// global frames, rounded plain values otherwise.
fn item_from_payload(p: &[u8], int: bool) -> Item {
    let frame = p[34];
    let (x, y) = if int {
        (i32_at(p, 16), i32_at(p, 20))
    } else {
        let scale = if frame::is_global(frame) { 1e7 } else { 1.0 };
        let to_int = |v: f32| {
            let v = v as f64 * scale;
            if v.is_finite() {
                // Round half away from zero; `as` saturates at the i32 range.
                (if v >= 0.0 { v + 0.5 } else { v - 0.5 }) as i32
            } else if v.is_nan() {
                NO_POSITION
            } else {
                // An infinity: out of every valid range, so the item check refuses it.
                i32::MAX
            }
        };
        (to_int(f32_at(p, 16)), to_int(f32_at(p, 20)))
    };
    Item {
        command: u16_at(p, 30),
        frame,
        autocontinue: p[36],
        params: [f32_at(p, 0), f32_at(p, 4), f32_at(p, 8), f32_at(p, 12)],
        x,
        y,
        z: f32_at(p, 24),
    }
}

impl<const Q: usize> Node<Q> {
    /// A mission message addressed to us: our system (or broadcast) and our autopilot, all
    /// components, or the mission planner id.
    fn mission_for_us(&mut self, target_system: u8, target_component: u8) -> bool {
        let ok = (target_system == self.out.sysid() || target_system == 0)
            && matches!(target_component, 0 | COMP_ID | COMP_ID_MISSIONPLANNER);
        if !ok {
            self.outbox().count_not_for_us();
        }
        ok
    }

    /// Handles a mission-protocol frame ([`super::route::Route::Missions`]).
    pub(super) fn handle_mission_frame(&mut self, f: &Frame) {
        let p = &f.payload;
        let from = Partner {
            sysid: f.sysid,
            compid: f.compid,
        };
        let now = self.link_now();
        let replies = match f.msg_id {
            MISSION_COUNT_DATA::ID => {
                if !self.mission_for_us(p[2], p[3]) {
                    return;
                }
                self.missions.on_count(now, from, p[4], u16_at(p, 0))
            }
            MISSION_ITEM_INT_DATA::ID | MISSION_ITEM_DATA::ID => {
                if !self.mission_for_us(p[32], p[33]) {
                    return;
                }
                let item = item_from_payload(p, f.msg_id == MISSION_ITEM_INT_DATA::ID);
                self.missions.on_item(now, from, p[37], u16_at(p, 28), item)
            }
            MISSION_REQUEST_INT_DATA::ID | MISSION_REQUEST_DATA::ID => {
                if !self.mission_for_us(p[2], p[3]) {
                    return;
                }
                let legacy = f.msg_id == MISSION_REQUEST_DATA::ID;
                self.missions.on_request(from, p[4], u16_at(p, 0), legacy)
            }
            MISSION_REQUEST_LIST_DATA::ID => {
                if !self.mission_for_us(p[0], p[1]) {
                    return;
                }
                self.missions.on_request_list(from, p[2])
            }
            MISSION_ACK_DATA::ID => {
                if self.mission_for_us(p[0], p[1]) {
                    self.missions.on_ack(from, p[3]);
                }
                return;
            }
            MISSION_CLEAR_ALL_DATA::ID => {
                if !self.mission_for_us(p[0], p[1]) {
                    return;
                }
                self.missions.on_clear_all(from, p[2])
            }
            MISSION_SET_CURRENT_DATA::ID => {
                if self.mission_for_us(p[2], p[3]) {
                    // No ack for the message: the next MISSION_CURRENT tells (MAVSDK waits for
                    // it); an out-of-range seq is refused with a STATUSTEXT.
                    self.sync_mission();
                    if !self.flight.set_mission_current(u16_at(p, 0), false) {
                        self.status_text(
                            MavSeverity::MAV_SEVERITY_WARNING,
                            "Mission item out of range",
                        );
                    }
                    self.send_mission_current();
                }
                return;
            }
            _ => return,
        };
        self.send_mission_replies(replies);
        self.apply_plan_changes();
    }

    /// Once per tick: transfer timers.
    pub(super) fn mission_tick(&mut self) {
        let replies = self.missions.poll(self.link_now());
        self.send_mission_replies(replies);
        self.apply_plan_changes();
    }

    /// A replaced or cleared fence or rally plan takes effect at once (before the next command).
    fn apply_plan_changes(&mut self) {
        let changed = self.missions.take_changed();
        if changed[MissionType::Fence.index()] {
            self.rebuild_fence();
        }
        if changed[MissionType::Rally.index()] {
            self.rebuild_rally();
        }
    }

    /// The geofence zones from the fence plan (local frame). The plan was checked whole on
    /// upload, so a zone the geometry still refuses (a self-intersecting polygon) is reported
    /// and left out.
    fn rebuild_fence(&mut self) {
        let mut fence = Fence::empty();
        let items = &self.missions.plans().fence.items;
        let mut ok = true;
        let mut i = 0;
        while i < items.len() {
            let it = items[i];
            let xy = |it: &Item| {
                let (x, y) = self.origin.paper_xy_from_global(it.x, it.y);
                Vector2::new(x, y)
            };
            match it.command {
                cmd::NAV_FENCE_POLYGON_VERTEX_INCLUSION
                | cmd::NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
                    let n = (it.params[0] as usize).min(items.len() - i);
                    let mut v: heapless::Vec<Vector2<f32>, { fence::MAX_VERTICES }> =
                        heapless::Vec::new();
                    for vi in &items[i..i + n] {
                        let _ = v.push(xy(vi));
                    }
                    let kind = if it.command == cmd::NAV_FENCE_POLYGON_VERTEX_INCLUSION {
                        ZoneKind::Inclusion
                    } else {
                        ZoneKind::Exclusion
                    };
                    ok &= fence.add_polygon(kind, &v).is_ok();
                    i += n.max(1);
                }
                _ if crate::mission::is_placeholder_circle(&it) => i += 1,
                cmd::NAV_FENCE_CIRCLE_INCLUSION | cmd::NAV_FENCE_CIRCLE_EXCLUSION => {
                    let kind = if it.command == cmd::NAV_FENCE_CIRCLE_INCLUSION {
                        ZoneKind::Inclusion
                    } else {
                        ZoneKind::Exclusion
                    };
                    ok &= fence.add_circle(kind, xy(&it), it.params[0]).is_ok();
                    i += 1;
                }
                _ => i += 1,
            }
        }
        if !ok {
            self.status_text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Geofence: a zone is invalid, left out",
            );
        }
        self.flight.set_fence(fence);
    }

    /// Rally points (local frame) from the rally plan.
    fn rebuild_rally(&mut self) {
        let home = self.flight.home();
        let mut points: heapless::Vec<Vector3<f32>, { crate::mission::RALLY_CAPACITY }> =
            heapless::Vec::new();
        for it in self.missions.plans().rally.items.iter() {
            let (x, y) = self.origin.paper_xy_from_global(it.x, it.y);
            let z = if frame::is_relative(it.frame) {
                home.z + it.z
            } else {
                self.origin.paper_z_from_amsl(it.z)
            };
            let _ = points.push(Vector3::new(x, y, z));
        }
        self.flight.set_rally_points(&points);
    }

    /// The mission in force as the flight manager takes it. A free function of the two fields
    /// (not a method) so the caller can lend it while it borrows the flight manager mutably.
    pub(super) fn mission_input<'a>(
        missions: &'a MissionService,
        origin: GeoOrigin,
    ) -> MissionInput<'a> {
        let plan = &missions.plans().mission;
        MissionInput {
            items: &plan.items,
            opaque_id: plan.opaque_id,
            origin,
        }
    }

    /// After the flight manager's tick: MISSION_ITEM_REACHED for each reached item,
    /// MISSION_CURRENT on every change (and at 1 Hz from the scheduler).
    pub(super) fn mission_feedback(&mut self) {
        let run = self.flight.mission_mut();
        let reached = run.take_reached();
        let changed = run.take_changed();
        for seq in reached {
            let mut payload = [0u8; 2];
            payload.copy_from_slice(&seq.to_le_bytes());
            self.push_raw(
                Priority::High,
                MISSION_ITEM_REACHED_DATA::ID,
                MISSION_ITEM_REACHED_DATA::EXTRA_CRC,
                &payload,
            );
        }
        if changed {
            self.send_mission_current();
        }
    }

    /// MISSION_CURRENT: seq, total (UINT16_MAX without a mission), mission_state, mission_mode
    /// (1 in AUTO.MISSION, 2 otherwise), and the three plans' opaque ids.
    pub(super) fn send_mission_current(&mut self) {
        let plans = self.missions.plans();
        let run = self.flight.mission();
        let total = if plans.mission.is_empty() {
            u16::MAX
        } else {
            plans.mission.len() as u16
        };
        let mode = if self.flight.mode() == crate::flight::FlightMode::Mission {
            1
        } else {
            2
        };
        let mut p = [0u8; 18];
        p[0..2].copy_from_slice(&run.current().to_le_bytes());
        p[2..4].copy_from_slice(&total.to_le_bytes());
        p[4] = run.state() as u8;
        p[5] = mode;
        p[6..10].copy_from_slice(&plans.mission.opaque_id.to_le_bytes());
        p[10..14].copy_from_slice(&plans.fence.opaque_id.to_le_bytes());
        p[14..18].copy_from_slice(&plans.rally.opaque_id.to_le_bytes());
        self.push_raw(
            Priority::High,
            MISSION_CURRENT_DATA::ID,
            MISSION_CURRENT_DATA::EXTRA_CRC,
            &p,
        );
    }

    fn send_mission_replies(&mut self, replies: Replies) {
        let current = self.flight.mission().current();
        let mut out = self.outbox();
        for r in replies {
            send_reply(&mut out, r, current);
        }
    }
}

/// One reply of the mission service on the wire; `current` is the mission item in force.
fn send_reply(out: &mut Outbox, r: Out, current: u16) {
    match r {
        Out::Request { t, seq, to } => {
            let mut p = [0u8; 5];
            p[0..2].copy_from_slice(&seq.to_le_bytes());
            p[2] = to.sysid;
            p[3] = to.compid;
            p[4] = t as u8;
            out.push_raw(
                Priority::High,
                MISSION_REQUEST_INT_DATA::ID,
                MISSION_REQUEST_INT_DATA::EXTRA_CRC,
                &p,
            );
        }
        Out::Ack {
            t_raw,
            result,
            opaque_id,
            to,
        } => {
            let mut p = [0u8; 8];
            p[0] = to.sysid;
            p[1] = to.compid;
            p[2] = result as u8;
            p[3] = t_raw;
            p[4..8].copy_from_slice(&opaque_id.to_le_bytes());
            out.push_raw(
                Priority::Critical,
                MISSION_ACK_DATA::ID,
                MISSION_ACK_DATA::EXTRA_CRC,
                &p,
            );
        }
        Out::Count {
            t,
            count,
            opaque_id,
            to,
        } => {
            let mut p = [0u8; 9];
            p[0..2].copy_from_slice(&count.to_le_bytes());
            p[2] = to.sysid;
            p[3] = to.compid;
            p[4] = t as u8;
            p[5..9].copy_from_slice(&opaque_id.to_le_bytes());
            out.push_raw(
                Priority::High,
                MISSION_COUNT_DATA::ID,
                MISSION_COUNT_DATA::EXTRA_CRC,
                &p,
            );
        }
        Out::Item {
            t,
            seq,
            item,
            legacy,
            to,
        } => {
            let is_current = t == MissionType::Mission && seq == current;
            send_item(out, t, seq, &item, legacy, to, is_current);
        }
        Out::Text(text) => out.status_text(MavSeverity::MAV_SEVERITY_WARNING, text),
    }
}

/// MISSION_ITEM_INT, or MISSION_ITEM (`legacy`: x/y as floats, degrees in global frames).
fn send_item(
    out: &mut Outbox,
    t: MissionType,
    seq: u16,
    item: &Item,
    legacy: bool,
    to: Partner,
    current: bool,
) {
    let mut p = [0u8; 38];
    for (i, v) in item.params.iter().enumerate() {
        p[4 * i..4 * i + 4].copy_from_slice(&v.to_le_bytes());
    }
    if legacy {
        let scale = if frame::is_global(item.frame) {
            1e-7
        } else {
            1.0
        };
        let float = |v: i32| {
            if v == NO_POSITION {
                f32::NAN
            } else {
                (v as f64 * scale) as f32
            }
        };
        p[16..20].copy_from_slice(&float(item.x).to_le_bytes());
        p[20..24].copy_from_slice(&float(item.y).to_le_bytes());
    } else {
        let int = |v: i32| if v == NO_POSITION { 0 } else { v };
        p[16..20].copy_from_slice(&int(item.x).to_le_bytes());
        p[20..24].copy_from_slice(&int(item.y).to_le_bytes());
    }
    p[24..28].copy_from_slice(&item.z.to_le_bytes());
    p[28..30].copy_from_slice(&seq.to_le_bytes());
    p[30..32].copy_from_slice(&item.command.to_le_bytes());
    p[32] = to.sysid;
    p[33] = to.compid;
    p[34] = item.frame;
    p[35] = current as u8;
    p[36] = item.autocontinue;
    p[37] = t as u8;
    let (id, crc) = if legacy {
        (MISSION_ITEM_DATA::ID, MISSION_ITEM_DATA::EXTRA_CRC)
    } else {
        (MISSION_ITEM_INT_DATA::ID, MISSION_ITEM_INT_DATA::EXTRA_CRC)
    };
    out.push_raw(Priority::High, id, crc, &p);
}
