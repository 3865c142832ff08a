//! The frames the bridge sends as a ground station of its own: the harness's scripted
//! flights ([`crate::runs::harness`]) and the web view's controls ([`crate::web`]).

use smh_dialect::smh::{MavCmd, MavMessage, COMMAND_LONG_DATA};
use smh_dialect::{write_v2_msg, MavHeader};

/// The vehicle every such command is for (the SITL's and the boards' system 1, autopilot 1).
const TARGET: (u8, u8) = (1, 1);

/// COMMAND_LONG of `command` with `p` as param1..param7, to the vehicle.
pub fn command_long(command: MavCmd, p: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: TARGET.0,
        target_component: TARGET.1,
        confirmation: 0,
    })
}

/// `msg` as a MAVLink 2 frame from `(system, component)` with sequence number `seq`.
pub fn encode(msg: &MavMessage, (system, component): (u8, u8), seq: u8) -> Vec<u8> {
    let header = MavHeader {
        system_id: system as _,
        component_id: component as _,
        sequence: seq as _,
    };
    let mut wire = Vec::new();
    // Writing to a Vec cannot fail, and every message of the dialect encodes.
    let _ = write_v2_msg(&mut wire, header, msg);
    wire
}

#[cfg(test)]
mod tests {
    use super::*;
    use smh_dialect::{MavlinkReader, MavlinkVersion};

    #[test]
    fn a_command_reads_back_with_its_params_sender_and_target() {
        let p = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, f32::NAN];
        let wire = encode(&command_long(MavCmd::MAV_CMD_NAV_LAND, p), (250, 190), 7);
        let mut r = MavlinkReader::new(&wire[..]);
        let (h, m) = r.read_message::<MavMessage>(MavlinkVersion::V2).unwrap();
        assert_eq!((h.system_id, h.component_id, h.sequence), (250, 190, 7));
        let MavMessage::COMMAND_LONG(c) = m else {
            panic!("not a COMMAND_LONG: {m:?}");
        };
        assert_eq!(c.command, MavCmd::MAV_CMD_NAV_LAND);
        assert_eq!((c.target_system, c.target_component), (1, 1));
        assert_eq!([c.param1, c.param6], [1.0, 6.0]);
        assert!(c.param7.is_nan());
    }
}
