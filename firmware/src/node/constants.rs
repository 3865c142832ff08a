//! The node's fixed numbers: links, ids, the version it reports, the controller tick.

/// Links the node keeps separate parsers for (e.g. GCS UDP, API UDP, UART, spare).
pub const MAX_LINKS: usize = 4;
/// Our component id: MAV_COMP_ID_AUTOPILOT1 (MAVSDK looks for it).
pub const COMP_ID: u8 = 1;
/// PX4's magic for a forced arm/disarm.
pub const FORCE_MAGIC: f32 = 21196.0;
/// The crate version as AUTOPILOT_VERSION carries it: `major << 24 | minor << 16 | patch << 8
/// | type`, type FIRMWARE_VERSION_TYPE_DEV (0) while the major version is 0.
pub const FLIGHT_SW_VERSION: u32 = {
    const fn num(s: &str) -> u32 {
        let b = s.as_bytes();
        let mut v = 0u32;
        let mut i = 0;
        while i < b.len() {
            v = v * 10 + (b[i] - b'0') as u32;
            i += 1;
        }
        v
    }
    (num(env!("CARGO_PKG_VERSION_MAJOR")) << 24)
        | (num(env!("CARGO_PKG_VERSION_MINOR")) << 16)
        | (num(env!("CARGO_PKG_VERSION_PATCH")) << 8)
};
/// The controller tick [us] (100 Hz): HIL_SENSOR samples stamped on a multiple of it end a
/// lockstep tick.
pub const TICK_US: u64 = 10_000;
