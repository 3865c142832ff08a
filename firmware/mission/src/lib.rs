//! The mission service: plans (mission, geofence, rally points) held in fixed-capacity stores,
//! the MAVLink mission protocol that uploads and downloads them ([`protocol`]), and the pieces
//! the flight manager uses to fly them: smooth paths through waypoints ([`path`]) and fence checks
//! ([`fence`]); the sequencer that flies a mission is `smh_firmware::flight::mission`, and the
//! core re-exports this crate as `smh_firmware::mission`.
//!
//! What the clients send and expect: `docs/missions.md`. Items are stored as
//! the wire carried them (so a download returns exactly what was uploaded) and validated once,
//! when they arrive ([`check_item`]); a plan is checked whole before it replaces the old one
//! ([`check_plan`]).
#![no_std]
#![forbid(unsafe_code)]

pub mod fence;
pub mod path;
pub mod protocol;

use heapless::Vec;

/// Items a mission can hold (MISSION_COUNT above it: NO_SPACE).
pub const MISSION_CAPACITY: usize = 100;
/// Items a geofence can hold (PX4: 64).
pub const FENCE_CAPACITY: usize = 64;
/// Rally points (PX4: 8-32).
pub const RALLY_CAPACITY: usize = 16;
/// The largest of the three: the size of the one upload buffer.
pub const MAX_CAPACITY: usize = MISSION_CAPACITY;

/// `MAV_MISSION_TYPE`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MissionType {
    Mission = 0,
    Fence = 1,
    Rally = 2,
}

impl MissionType {
    pub const ALL: [MissionType; 3] =
        [MissionType::Mission, MissionType::Fence, MissionType::Rally];

    pub fn from_wire(v: u8) -> Option<MissionType> {
        match v {
            0 => Some(MissionType::Mission),
            1 => Some(MissionType::Fence),
            2 => Some(MissionType::Rally),
            _ => None,
        }
    }

    pub fn capacity(self) -> usize {
        match self {
            MissionType::Mission => MISSION_CAPACITY,
            MissionType::Fence => FENCE_CAPACITY,
            MissionType::Rally => RALLY_CAPACITY,
        }
    }

    pub fn index(self) -> usize {
        self as usize
    }
}

/// `MAV_MISSION_RESULT` values the service answers with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MissionResult {
    Accepted = 0,
    Error = 1,
    UnsupportedFrame = 2,
    Unsupported = 3,
    NoSpace = 4,
    Invalid = 5,
    InvalidParam1 = 6,
    InvalidParam2 = 7,
    InvalidParam3 = 8,
    InvalidParam4 = 9,
    InvalidParam5X = 10,
    InvalidParam6Y = 11,
    InvalidParam7 = 12,
    InvalidSequence = 13,
    Denied = 14,
    OperationCancelled = 15,
}

/// `MAV_FRAME` values items may use.
pub mod frame {
    pub const GLOBAL: u8 = 0;
    pub const MISSION: u8 = 2;
    pub const GLOBAL_RELATIVE_ALT: u8 = 3;
    pub const GLOBAL_INT: u8 = 5;
    pub const GLOBAL_RELATIVE_ALT_INT: u8 = 6;

    /// Frames whose x/y are latitude/longitude.
    pub fn is_global(f: u8) -> bool {
        matches!(
            f,
            GLOBAL | GLOBAL_RELATIVE_ALT | GLOBAL_INT | GLOBAL_RELATIVE_ALT_INT
        )
    }

    /// Frames whose z is relative to home.
    pub fn is_relative(f: u8) -> bool {
        matches!(f, GLOBAL_RELATIVE_ALT | GLOBAL_RELATIVE_ALT_INT)
    }
}

/// `MAV_CMD` ids of the items the service knows.
pub mod cmd {
    pub const NAV_WAYPOINT: u16 = 16;
    pub const NAV_LOITER_UNLIM: u16 = 17;
    pub const NAV_LOITER_TIME: u16 = 19;
    pub const NAV_RETURN_TO_LAUNCH: u16 = 20;
    pub const NAV_LAND: u16 = 21;
    pub const NAV_TAKEOFF: u16 = 22;
    pub const NAV_DELAY: u16 = 93;
    pub const DO_JUMP: u16 = 177;
    pub const DO_CHANGE_SPEED: u16 = 178;
    pub const NAV_FENCE_POLYGON_VERTEX_INCLUSION: u16 = 5001;
    pub const NAV_FENCE_POLYGON_VERTEX_EXCLUSION: u16 = 5002;
    pub const NAV_FENCE_CIRCLE_INCLUSION: u16 = 5003;
    pub const NAV_FENCE_CIRCLE_EXCLUSION: u16 = 5004;
    pub const NAV_RALLY_POINT: u16 = 5100;
    /// The SMH's built-in trajectories as a mission item (p1 = 1 helix, 2 rest-to-rest to the
    /// item's position over p2 seconds).
    pub const SMH_FLY_TRAJECTORY: u16 = smh_dialect::MAV_CMD_SMH_FLY_TRAJECTORY_ID;

    pub fn is_fence(c: u16) -> bool {
        (NAV_FENCE_POLYGON_VERTEX_INCLUSION..=NAV_FENCE_CIRCLE_EXCLUSION).contains(&c)
    }
}

/// One plan item as the wire carried it (MISSION_ITEM_INT semantics: `x`/`y` are degrees
/// * 1e7 in global frames, plain integers in the MISSION frame; `z` is an altitude [m]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Item {
    pub command: u16,
    pub frame: u8,
    pub autocontinue: u8,
    /// param1..param4.
    pub params: [f32; 4],
    pub x: i32,
    pub y: i32,
    pub z: f32,
}

impl Item {
    /// The bytes the plan's opaque id is computed over (PX4: frame, command, autocontinue and
    /// param1-7 of every item).
    fn crc_update(&self, crc: u32) -> u32 {
        let mut c = crc32_update(crc, &[self.frame]);
        c = crc32_update(c, &self.command.to_le_bytes());
        c = crc32_update(c, &[self.autocontinue]);
        for p in self.params {
            c = crc32_update(c, &p.to_bits().to_le_bytes());
        }
        c = crc32_update(c, &self.x.to_le_bytes());
        c = crc32_update(c, &self.y.to_le_bytes());
        crc32_update(c, &self.z.to_bits().to_le_bytes())
    }

    /// Latitude and longitude in degrees * 1e7, when the item is in a global frame.
    pub fn lat_lon_e7(&self) -> Option<(i32, i32)> {
        frame::is_global(self.frame).then_some((self.x, self.y))
    }
}

/// The plan of one type: at most `N` items.
#[derive(Clone, Debug, Default)]
pub struct Plan<const N: usize> {
    pub items: Vec<Item, N>,
    /// CRC32 of the items (0 = empty plan), reported as `opaque_id` and in MISSION_CURRENT.
    pub opaque_id: u32,
}

impl<const N: usize> Plan<N> {
    pub const fn new() -> Self {
        Plan {
            items: Vec::new(),
            opaque_id: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    pub fn clear(&mut self) {
        self.items.clear();
        self.opaque_id = 0;
    }

    /// Replaces the items with `items` (at most `N`) and recomputes the opaque id.
    pub fn set(&mut self, items: &[Item]) -> bool {
        self.items.clear();
        if self.items.extend_from_slice(items).is_err() {
            self.items.clear();
            self.opaque_id = 0;
            return false;
        }
        self.opaque_id = opaque_id(items);
        true
    }
}

/// The three plans in force.
#[derive(Clone, Debug, Default)]
pub struct Plans {
    pub mission: Plan<MISSION_CAPACITY>,
    pub fence: Plan<FENCE_CAPACITY>,
    pub rally: Plan<RALLY_CAPACITY>,
}

impl Plans {
    pub const fn new() -> Self {
        Plans {
            mission: Plan::new(),
            fence: Plan::new(),
            rally: Plan::new(),
        }
    }

    pub fn items(&self, t: MissionType) -> &[Item] {
        match t {
            MissionType::Mission => &self.mission.items,
            MissionType::Fence => &self.fence.items,
            MissionType::Rally => &self.rally.items,
        }
    }

    pub fn opaque_id(&self, t: MissionType) -> u32 {
        match t {
            MissionType::Mission => self.mission.opaque_id,
            MissionType::Fence => self.fence.opaque_id,
            MissionType::Rally => self.rally.opaque_id,
        }
    }

    /// Replaces one plan (the items were checked by [`check_plan`]).
    pub fn replace(&mut self, t: MissionType, items: &[Item]) -> bool {
        match t {
            MissionType::Mission => self.mission.set(items),
            MissionType::Fence => self.fence.set(items),
            MissionType::Rally => self.rally.set(items),
        }
    }

    pub fn clear(&mut self, t: MissionType) {
        match t {
            MissionType::Mission => self.mission.clear(),
            MissionType::Fence => self.fence.clear(),
            MissionType::Rally => self.rally.clear(),
        }
    }
}

/// The opaque id of a plan: CRC32 (IEEE) over every item, never 0 for a non-empty plan.
pub fn opaque_id(items: &[Item]) -> u32 {
    if items.is_empty() {
        return 0;
    }
    let crc = !items.iter().fold(!0u32, |c, it| it.crc_update(c));
    if crc == 0 {
        1
    } else {
        crc
    }
}

/// Bitwise CRC32 (IEEE 802.3, reflected, polynomial 0xEDB88320) without its final inversion;
/// no table (1 KB of flash saved for a few hundred items per upload).
fn crc32_update(mut crc: u32, bytes: &[u8]) -> u32 {
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xEDB8_8320 & mask);
        }
    }
    crc
}

/// A parameter that must be a finite number.
fn required(v: f32, e: MissionResult) -> Result<f32, MissionResult> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(e)
    }
}

/// A parameter that may be NaN (unused, as MAVSDK sends), but not infinite.
fn optional(v: f32, e: MissionResult) -> Result<Option<f32>, MissionResult> {
    if v.is_nan() {
        Ok(None)
    } else if v.is_finite() {
        Ok(Some(v))
    } else {
        Err(e)
    }
}

/// A finite value without a fractional part (no_std has no `f32::fract`).
fn whole(v: f32) -> bool {
    v.is_finite() && v.abs() < 9.0e15 && v == (v as i64) as f32
}

/// Checks latitude/longitude [1e-7 deg] and the altitude of a position item.
fn check_position(it: &Item) -> Result<(), MissionResult> {
    if !frame::is_global(it.frame) {
        return Err(MissionResult::UnsupportedFrame);
    }
    if !(-900_000_000..=900_000_000).contains(&it.x) {
        return Err(MissionResult::InvalidParam5X);
    }
    if !(-1_800_000_000..=1_800_000_000).contains(&it.y) {
        return Err(MissionResult::InvalidParam6Y);
    }
    required(it.z, MissionResult::InvalidParam7)?;
    Ok(())
}

/// Frames allowed for items without a position (DO_*, NAV_DELAY, RTL): MISSION, and the global
/// frames some ground stations write for every line of a plan.
fn check_non_position_frame(it: &Item) -> Result<(), MissionResult> {
    if it.frame == frame::MISSION || frame::is_global(it.frame) {
        Ok(())
    } else {
        Err(MissionResult::UnsupportedFrame)
    }
}

/// Validates one item of a plan of type `t` on its own (the multicopter subset PX4 accepts;
/// `docs/missions.md` section 6). NaN in an unused parameter is accepted, a
/// NaN or infinity where a value is required is refused with the parameter's code.
pub fn check_item(t: MissionType, it: &Item) -> Result<(), MissionResult> {
    match t {
        MissionType::Mission => check_mission_item(it),
        MissionType::Fence => check_fence_item(it),
        MissionType::Rally => match it.command {
            cmd::NAV_RALLY_POINT => check_position(it),
            _ => Err(MissionResult::Unsupported),
        },
    }
}

/// [`check_item`] for a mission item.
fn check_mission_item(it: &Item) -> Result<(), MissionResult> {
    use MissionResult::*;
    let p = it.params;
    match it.command {
        cmd::NAV_WAYPOINT
        | cmd::NAV_LOITER_UNLIM
        | cmd::NAV_LOITER_TIME
        | cmd::NAV_TAKEOFF
        | cmd::NAV_LAND => check_nav_item(it),
        cmd::NAV_RETURN_TO_LAUNCH => check_non_position_frame(it),
        cmd::NAV_DELAY => {
            check_non_position_frame(it)?;
            let d = required(p[0], InvalidParam1)?;
            if !(0.0..=86_400.0).contains(&d) {
                return Err(InvalidParam1);
            }
            Ok(())
        }
        cmd::DO_JUMP => check_do_jump(it),
        cmd::DO_CHANGE_SPEED => check_change_speed(it),
        cmd::SMH_FLY_TRAJECTORY => check_fly_trajectory(it),
        c if cmd::is_fence(c) || c == cmd::NAV_RALLY_POINT => Err(Error),
        _ => Err(Unsupported),
    }
}

/// [`check_item`] for the navigation items with a position: waypoint, loiters, takeoff,
/// land.
fn check_nav_item(it: &Item) -> Result<(), MissionResult> {
    use MissionResult::*;
    let p = it.params;
    match it.command {
        cmd::NAV_WAYPOINT => {
            check_position(it)?;
            if optional(p[0], InvalidParam1)?.is_some_and(|h| h < 0.0) {
                return Err(InvalidParam1);
            }
            optional(p[1], InvalidParam2)?;
            optional(p[2], InvalidParam3)?;
            optional(p[3], InvalidParam4)?;
            Ok(())
        }
        cmd::NAV_LOITER_UNLIM => {
            check_position(it)?;
            optional(p[2], InvalidParam3)?;
            optional(p[3], InvalidParam4)?;
            Ok(())
        }
        cmd::NAV_LOITER_TIME => {
            check_position(it)?;
            if required(p[0], InvalidParam1)? < 0.0 {
                return Err(InvalidParam1);
            }
            optional(p[2], InvalidParam3)?;
            optional(p[3], InvalidParam4)?;
            Ok(())
        }
        cmd::NAV_TAKEOFF => {
            check_position(it)?;
            optional(p[3], InvalidParam4)?;
            Ok(())
        }
        cmd::NAV_LAND => {
            // Latitude/longitude 0/0 lands where the vehicle is (as PX4).
            if !frame::is_global(it.frame) {
                return Err(UnsupportedFrame);
            }
            if !(-900_000_000..=900_000_000).contains(&it.x) {
                return Err(InvalidParam5X);
            }
            if !(-1_800_000_000..=1_800_000_000).contains(&it.y) {
                return Err(InvalidParam6Y);
            }
            optional(p[3], InvalidParam4)?;
            Ok(())
        }
        _ => Err(Unsupported),
    }
}

/// DO_JUMP: a whole target index inside the plan, a whole repeat count.
fn check_do_jump(it: &Item) -> Result<(), MissionResult> {
    use MissionResult::*;
    let p = it.params;
    check_non_position_frame(it)?;
    let target = required(p[0], InvalidParam1)?;
    if !whole(target) || target < 0.0 || target >= MISSION_CAPACITY as f32 {
        return Err(InvalidParam1);
    }
    let repeat = required(p[1], InvalidParam2)?;
    if !whole(repeat) || !(0.0..=65_535.0).contains(&repeat) {
        return Err(InvalidParam2);
    }
    Ok(())
}

/// DO_CHANGE_SPEED: a speed kind 0..3, a speed up to 50 m/s.
fn check_change_speed(it: &Item) -> Result<(), MissionResult> {
    use MissionResult::*;
    let p = it.params;
    check_non_position_frame(it)?;
    if let Some(kind) = optional(p[0], InvalidParam1)? {
        if !whole(kind) || !(0.0..=3.0).contains(&kind) {
            return Err(InvalidParam1);
        }
    }
    let speed = required(p[1], InvalidParam2)?;
    if speed > 50.0 {
        return Err(InvalidParam2);
    }
    optional(p[2], InvalidParam3)?;
    Ok(())
}

/// SMH_FLY_TRAJECTORY: kind 1 (in place) without a position, kind 2 with one and a duration.
fn check_fly_trajectory(it: &Item) -> Result<(), MissionResult> {
    use MissionResult::*;
    let p = it.params;
    let kind = required(p[0], InvalidParam1)?;
    if kind == 1.0 {
        check_non_position_frame(it)
    } else if kind == 2.0 {
        check_position(it)?;
        if let Some(d) = optional(p[1], InvalidParam2)? {
            if d != 0.0 && !(0.5..=3600.0).contains(&d) {
                return Err(InvalidParam2);
            }
        }
        optional(p[3], InvalidParam4)?;
        Ok(())
    } else {
        Err(InvalidParam1)
    }
}

/// A fence circle of radius 0: MAVSDK's `upload_geofence` sends one (centre 0/0) next to the
/// real zones; PX4 accepts the plan and the circle fences nothing, and so does this vehicle.
pub fn is_placeholder_circle(it: &Item) -> bool {
    matches!(
        it.command,
        cmd::NAV_FENCE_CIRCLE_INCLUSION | cmd::NAV_FENCE_CIRCLE_EXCLUSION
    ) && it.params[0] == 0.0
}

/// [`check_item`] for a fence item: polygon vertices and circles, in a global frame.
fn check_fence_item(it: &Item) -> Result<(), MissionResult> {
    use MissionResult::*;
    let p = it.params;
    match it.command {
        cmd::NAV_FENCE_POLYGON_VERTEX_INCLUSION | cmd::NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
            if !frame::is_global(it.frame) {
                return Err(UnsupportedFrame);
            }
            let n = required(p[0], InvalidParam1)?;
            if !whole(n) || n < 3.0 {
                return Err(Error);
            }
            if n > fence::MAX_VERTICES as f32 {
                return Err(NoSpace);
            }
            check_lat_lon(it)
        }
        cmd::NAV_FENCE_CIRCLE_INCLUSION | cmd::NAV_FENCE_CIRCLE_EXCLUSION => {
            if !frame::is_global(it.frame) {
                return Err(UnsupportedFrame);
            }
            let r = required(p[0], InvalidParam1)?;
            // Radius 0: MAVSDK's placeholder circle, taken and ignored as PX4 does.
            if !(0.0..=100_000.0).contains(&r) {
                return Err(InvalidParam1);
            }
            check_lat_lon(it)
        }
        _ => Err(Unsupported),
    }
}

fn check_lat_lon(it: &Item) -> Result<(), MissionResult> {
    if !(-900_000_000..=900_000_000).contains(&it.x) {
        return Err(MissionResult::InvalidParam5X);
    }
    if !(-1_800_000_000..=1_800_000_000).contains(&it.y) {
        return Err(MissionResult::InvalidParam6Y);
    }
    Ok(())
}

/// Checks a whole plan (each item passed [`check_item`]): DO_JUMP targets exist and are not the
/// jump itself; fence polygons are runs of exactly `p1` vertices of one kind, and the fence fits
/// [`fence::MAX_ZONES`] / [`fence::MAX_VERTICES`].
pub fn check_plan(t: MissionType, items: &[Item]) -> Result<(), MissionResult> {
    match t {
        MissionType::Mission => {
            for (i, it) in items.iter().enumerate() {
                if it.command == cmd::DO_JUMP {
                    let target = it.params[0] as usize;
                    if target >= items.len() || target == i {
                        return Err(MissionResult::InvalidParam1);
                    }
                }
            }
            Ok(())
        }
        MissionType::Fence => {
            let mut i = 0;
            let mut zones = 0;
            let mut vertices = 0;
            while i < items.len() {
                let it = &items[i];
                if !is_placeholder_circle(it) {
                    zones += 1;
                }
                if matches!(
                    it.command,
                    cmd::NAV_FENCE_POLYGON_VERTEX_INCLUSION
                        | cmd::NAV_FENCE_POLYGON_VERTEX_EXCLUSION
                ) {
                    let n = it.params[0] as usize;
                    let run = items.get(i..i + n).ok_or(MissionResult::Error)?;
                    if run
                        .iter()
                        .any(|v| v.command != it.command || v.params[0] != it.params[0])
                    {
                        return Err(MissionResult::Error);
                    }
                    vertices += n;
                    i += n;
                } else {
                    i += 1;
                }
            }
            if zones > fence::MAX_ZONES || vertices > fence::MAX_VERTICES {
                return Err(MissionResult::NoSpace);
            }
            Ok(())
        }
        MissionType::Rally => Ok(()),
    }
}
