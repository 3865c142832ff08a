//! Which part of the node handles each message the link parser accepts
//! ([`crate::link::MESSAGES`]), and the replies too small for a file of their own (PING,
//! TIMESYNC). A test keeps this table and the parser's in step.

// PING and SET_MODE are deprecated in common.xml but clients still send them.
#![allow(deprecated)]

use super::outbox::Outbox;
use crate::link::Frame;
use smh_dialect::smh::*;
use smh_dialect::MessageData;

/// The handler of a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Route {
    /// SETUP_SIGNING ([`super::signing`]).
    Signing,
    /// The parameter protocol ([`super::params`]).
    Params,
    /// The mission protocol ([`super::mission`]).
    Missions,
    /// Sensor samples, external vision and the HIL truth state ([`super::sensors`]).
    Sensors,
    /// COMMAND_LONG / COMMAND_INT ([`super::commands`]).
    Commands,
    /// SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT ([`super::setpoint`]).
    Setpoint,
    /// SET_ATTITUDE_TARGET, offboard attitude ([`super::setpoint`]).
    AttitudeSetpoint,
    /// MANUAL_CONTROL, the sticks of POSCTL ([`super::setpoint`]).
    Sticks,
    /// FOLLOW_TARGET, the follow-me target ([`super::goto`]).
    FollowTarget,
    /// LOG_REQUEST_LIST / _DATA / _END, LOG_ERASE: log download ([`super::log_transfer`]).
    Logs,
    /// FILE_TRANSFER_PROTOCOL (MAVLink FTP).
    Ftp,
    SetMode,
    Ping,
    Timesync,
    /// A ground station's heartbeat feeds the link-loss failsafe.
    Heartbeat,
    /// Accepted (so counted as received, and signed frames checked) but not acted on, as PX4.
    Ignored,
}

/// The handler of `msg_id`; `None` for an id the parser does not accept.
pub(super) fn route(msg_id: u32) -> Option<Route> {
    Some(match msg_id {
        SETUP_SIGNING_DATA::ID => Route::Signing,
        PARAM_REQUEST_LIST_DATA::ID | PARAM_REQUEST_READ_DATA::ID | PARAM_SET_DATA::ID => {
            Route::Params
        }
        MISSION_COUNT_DATA::ID
        | MISSION_ITEM_INT_DATA::ID
        | MISSION_ITEM_DATA::ID
        | MISSION_REQUEST_INT_DATA::ID
        | MISSION_REQUEST_DATA::ID
        | MISSION_REQUEST_LIST_DATA::ID
        | MISSION_ACK_DATA::ID
        | MISSION_CLEAR_ALL_DATA::ID
        | MISSION_SET_CURRENT_DATA::ID => Route::Missions,
        HIL_SENSOR_DATA::ID
        | ATT_POS_MOCAP_DATA::ID
        | HIL_GPS_DATA::ID
        | VISION_POSITION_ESTIMATE_DATA::ID
        | ODOMETRY_DATA::ID
        | SMH_HIL_STATE_DATA::ID
        | SMH_HIL_SENSORS_DATA::ID => Route::Sensors,
        COMMAND_LONG_DATA::ID | COMMAND_INT_DATA::ID => Route::Commands,
        LOG_REQUEST_LIST_DATA::ID
        | LOG_REQUEST_DATA_DATA::ID
        | LOG_ERASE_DATA::ID
        | LOG_REQUEST_END_DATA::ID => Route::Logs,
        FILE_TRANSFER_PROTOCOL_DATA::ID => Route::Ftp,
        SET_POSITION_TARGET_LOCAL_NED_DATA::ID | SET_POSITION_TARGET_GLOBAL_INT_DATA::ID => {
            Route::Setpoint
        }
        SET_ATTITUDE_TARGET_DATA::ID => Route::AttitudeSetpoint,
        MANUAL_CONTROL_DATA::ID => Route::Sticks,
        FOLLOW_TARGET_DATA::ID => Route::FollowTarget,
        SET_MODE_DATA::ID => Route::SetMode,
        PING_DATA::ID => Route::Ping,
        TIMESYNC_DATA::ID => Route::Timesync,
        HEARTBEAT_DATA::ID => Route::Heartbeat,
        SYSTEM_TIME_DATA::ID
        | REQUEST_DATA_STREAM_DATA::ID
        | HIL_STATE_QUATERNION_DATA::ID
        | SMH_ACTUATORS_DATA::ID
        | RADIO_STATUS_DATA::ID => Route::Ignored,
        _ => return None,
    })
}

/// PING addressed to all: echoed back to its sender.
pub(super) fn reply_ping(f: &Frame, out: &mut Outbox) {
    if let Some(m) = f.decode::<PING_DATA>() {
        if m.target_system == 0 {
            out.push(&PING_DATA {
                time_usec: m.time_usec,
                seq: m.seq,
                target_system: f.sysid,
                target_component: f.compid,
            });
        }
    }
}

/// TIMESYNC request (tc1 = 0): answered with our time [ns].
pub(super) fn reply_timesync(f: &Frame, out: &mut Outbox) {
    if let Some(m) = f.decode::<TIMESYNC_DATA>() {
        if m.tc1 == 0 {
            out.push(&TIMESYNC_DATA {
                tc1: (out.now_us as i64).saturating_mul(1000),
                ts1: m.ts1,
                ..Default::default()
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::route;
    use crate::link::{lookup, MESSAGES};

    #[test]
    fn every_accepted_message_has_a_handler() {
        for m in MESSAGES.iter() {
            assert!(route(m.id).is_some(), "message {} has no route", m.id);
        }
    }

    #[test]
    fn every_routed_message_is_accepted_by_the_parser() {
        for id in 0..=0x00FF_FFFF {
            if route(id).is_some() {
                assert!(
                    lookup(id).is_some(),
                    "message {id} is routed but not parsed"
                );
            }
        }
    }
}
