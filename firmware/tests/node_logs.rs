//! The node's side of MAVLink log download: LOG_* requests for this vehicle are queued for the
//! host, others ignored; LOG_ERASE is refused while armed; the replies are PX4's messages.

mod common;

use common::{texts, Gcs};
use smh_dialect::smh::*;
use smh_firmware::node::{LogEntry, LogRequest};

#[test]
fn log_requests_for_us_are_queued_for_the_host_and_the_replies_go_out() {
    let mut g = Gcs::new();
    g.send(&MavMessage::LOG_REQUEST_LIST(LOG_REQUEST_LIST_DATA {
        start: 0,
        end: 0xFFFF,
        target_system: 1,
        target_component: 1,
    }));
    // Another vehicle's: not ours.
    g.send(&MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
        ofs: 0,
        count: 90,
        id: 0,
        target_system: 7,
        target_component: 1,
    }));
    g.send(&MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
        ofs: 180,
        count: 1000,
        id: 2,
        target_system: 1,
        target_component: 0,
    }));
    g.send(&MavMessage::LOG_REQUEST_END(LOG_REQUEST_END_DATA {
        target_system: 1,
        target_component: 1,
    }));
    assert_eq!(
        g.node.take_log_request(),
        Some(LogRequest::List {
            start: 0,
            end: 0xFFFF
        })
    );
    assert_eq!(
        g.node.take_log_request(),
        Some(LogRequest::Data {
            id: 2,
            ofs: 180,
            count: 1000
        })
    );
    assert_eq!(g.node.take_log_request(), Some(LogRequest::End));
    assert_eq!(g.node.take_log_request(), None);

    let room = g.node.log_room();
    assert!(room > 0 && room <= 24, "{room}");
    g.node.send_log_entry(
        &LogEntry {
            id: 1,
            size: 4321,
            time_utc: 1_798_095_909,
        },
        2,
    );
    g.node.send_log_data(1, 90, &[7u8; 40]);
    g.collect();
    let e = g
        .messages(|m| match m {
            MavMessage::LOG_ENTRY(e) => Some(e.clone()),
            _ => None,
        })
        .pop()
        .unwrap();
    assert_eq!(
        (e.id, e.size, e.time_utc, e.num_logs, e.last_log_num),
        (1, 4321, 1_798_095_909, 2, 1)
    );
    let d = g
        .messages(|m| match m {
            MavMessage::LOG_DATA(d) => Some(d.clone()),
            _ => None,
        })
        .pop()
        .unwrap();
    assert_eq!((d.id, d.ofs, d.count), (1, 90, 40));
    assert!(d.data[..40].iter().all(|&b| b == 7) && d.data[40..].iter().all(|&b| b == 0));
}

#[test]
fn log_erase_is_refused_while_armed() {
    let erase = MavMessage::LOG_ERASE(LOG_ERASE_DATA {
        target_system: 1,
        target_component: 1,
    });
    let mut g = Gcs::airborne();
    g.send(&erase);
    assert_eq!(g.node.take_log_request(), None);
    assert!(texts(&g)
        .iter()
        .any(|t| t == "Log erase refused while armed"));
    let mut g = Gcs::new();
    g.send(&erase);
    assert_eq!(g.node.take_log_request(), Some(LogRequest::Erase));
}
