//! Prints one `SMH_ACTUATORS` and one `SMH_CONTROLLER` MAVLink 2 frame as hex, one frame per
//! line (`<MESSAGE_NAME> <hex>`), with the fixed values below. The Python test
//! `tests/python/test_dialect_roundtrip.py` decodes them with the pymavlink module generated from
//! the same XML and checks the values: keep both in step.
//!
//! Run: `cargo run -q -p smh-dialect --bin emit_smh_frames`

use smh_dialect::smh::{
    MavMessage, SmhDecouplingMode, SmhLimitFlags, SmhTrajectory, SMH_ACTUATORS_DATA,
    SMH_CONTROLLER_DATA,
};
use smh_dialect::{MAVLinkV2MessageRaw, MavHeader};

/// Header of the emitted frames: system 42, component 1 (autopilot), sequence 7.
const HEADER: MavHeader = MavHeader {
    system_id: 42,
    component_id: 1,
    sequence: 7,
};

fn actuators() -> SMH_ACTUATORS_DATA {
    SMH_ACTUATORS_DATA {
        time_boot_ms: 123_456,
        t1_cmd: 20.5,
        t1: 20.25,
        l_x_cmd: 0.125,
        l_x: 0.0625,
        l_y_cmd: -0.125,
        l_y: -0.09375,
        m_psi_cmd: 0.75,
        m_psi: 0.5,
        limits: SmhLimitFlags::SMH_LIMIT_FLAGS_LX | SmhLimitFlags::SMH_LIMIT_FLAGS_ANTI_WINDUP,
    }
}

fn controller() -> SMH_CONTROLLER_DATA {
    SMH_CONTROLLER_DATA {
        time_boot_ms: 654_321,
        zeta: [0.5, -0.25, 1.5, 0.125, -0.0625, 2.0],
        error: [0.01, -0.02, 0.03, -0.004, 0.005, -0.006],
        phi_ref: 0.05,
        theta_ref: -0.1,
        psi_ref: 1.5,
        robust: 1,
        decoupling: SmhDecouplingMode::SMH_DECOUPLING_MODE_BODY,
        traj_id: SmhTrajectory::SMH_TRAJECTORY_HELIX,
        traj_progress: 0.375,
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn main() {
    for msg in [
        MavMessage::SMH_ACTUATORS(actuators()),
        MavMessage::SMH_CONTROLLER(controller()),
    ] {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(HEADER, &msg);
        println!(
            "{} {}",
            smh_dialect::Message::message_name(&msg),
            hex(raw.raw_bytes())
        );
    }
}
