//! The SMH flight controller's MAVLink dialect: `common.xml` plus the SMH messages
//! (`SMH_ACTUATORS`, `SMH_CONTROLLER`) and the command `MAV_CMD_SMH_FLY_TRAJECTORY`,
//! generated from `message_definitions/smh.xml` by `mavlink-bindgen` at build time.
//!
//! Built on `mavlink-core` (not the `mavlink` crate, which refuses `std` and `embedded`
//! together). Features: `std` for the host, `embedded` for `no_std` targets; one of them is
//! required (`std` is the default), both together work (std wins). From a no_std crate:
//! `smh-dialect = { path = "../mav-dialect", default-features = false, features = ["embedded"] }`.
//!
//! The generated code refers to `crate::...` items of `mavlink-core`, so everything of
//! `mavlink_core` is re-exported here: `smh_dialect::MavHeader`, `smh_dialect::MAVLinkV2MessageRaw`,
//! `smh_dialect::Message`, ... and the dialect is `smh_dialect::smh`
//! (`smh_dialect::smh::MavMessage`, `smh_dialect::smh::SMH_ACTUATORS_DATA`, ...).
#![cfg_attr(not(feature = "std"), no_std)]

#[cfg(not(any(feature = "std", feature = "embedded")))]
compile_error!("smh-dialect needs the `std` (host) or the `embedded` (no_std) feature");

pub use mavlink_core::*;

include!(concat!(env!("OUT_DIR"), "/smh_mod.rs"));

/// Message id of `SMH_ACTUATORS`.
pub const SMH_ACTUATORS_ID: u32 = 52800;
/// Message id of `SMH_CONTROLLER`.
pub const SMH_CONTROLLER_ID: u32 = 52801;
/// Command id of `MAV_CMD_SMH_FLY_TRAJECTORY` (in `COMMAND_LONG`/`COMMAND_INT`).
pub const MAV_CMD_SMH_FLY_TRAJECTORY_ID: u16 = 31100;
