//! MAVLink FTP through the node: requests for this vehicle are answered to their sender once
//! the host serves them, others are ignored, and a burst read streams only as far as the send
//! queue has room (the telemetry keeps flowing).

mod common;

use common::{Gcs, GCS_COMP, GCS_SYS};
use smh_dialect::smh::*;
use smh_firmware::ftp::{op, EntryKind, FileStore, FsError, FtpPath, Nak, NoFiles};

/// One read-only file, `big.bin`, in the root.
struct OneFile(Vec<u8>);

impl FileStore for OneFile {
    fn list(
        &mut self,
        _: &FtpPath,
        first: u32,
        emit: &mut dyn FnMut(&str, EntryKind) -> bool,
    ) -> Result<(), FsError> {
        if first == 0 {
            emit(
                "big.bin",
                EntryKind::File {
                    size: self.0.len() as u32,
                },
            );
        }
        Ok(())
    }
    fn file_size(&mut self, p: &FtpPath) -> Result<u32, FsError> {
        (p.as_str() == "big.bin")
            .then_some(self.0.len() as u32)
            .ok_or(FsError::NotFound)
    }
    fn read(&mut self, _: &FtpPath, offset: u32, buf: &mut [u8]) -> Result<usize, FsError> {
        let rest = self.0.get(offset as usize..).unwrap_or(&[]);
        let n = rest.len().min(buf.len());
        buf[..n].copy_from_slice(&rest[..n]);
        Ok(n)
    }
    fn create(&mut self, _: &FtpPath, _: bool) -> Result<(), FsError> {
        Err(FsError::Protected)
    }
    fn write(&mut self, _: &FtpPath, _: u32, _: &[u8]) -> Result<(), FsError> {
        Err(FsError::Protected)
    }
    fn truncate(&mut self, _: &FtpPath, _: u32) -> Result<(), FsError> {
        Err(FsError::Protected)
    }
    fn remove_file(&mut self, _: &FtpPath) -> Result<(), FsError> {
        Err(FsError::Protected)
    }
    fn create_dir(&mut self, _: &FtpPath) -> Result<(), FsError> {
        Err(FsError::Protected)
    }
    fn remove_dir(&mut self, _: &FtpPath) -> Result<(), FsError> {
        Err(FsError::Protected)
    }
    fn rename(&mut self, _: &FtpPath, _: &FtpPath) -> Result<(), FsError> {
        Err(FsError::Protected)
    }
}

fn ftp(target_system: u8, seq: u16, opcode: u8, data: &[u8]) -> MavMessage {
    let mut payload = [0u8; 251];
    payload[0..2].copy_from_slice(&seq.to_le_bytes());
    payload[3] = opcode;
    payload[4] = data.len() as u8;
    payload[12..12 + data.len()].copy_from_slice(data);
    MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system,
        target_component: 1,
        payload,
    })
}

fn replies(g: &Gcs) -> Vec<FILE_TRANSFER_PROTOCOL_DATA> {
    g.messages(|m| match m {
        MavMessage::FILE_TRANSFER_PROTOCOL(f) => Some(f.clone()),
        _ => None,
    })
}

#[test]
fn requests_for_us_are_answered_to_their_sender_after_the_host_serves_them() {
    let mut g = Gcs::new();
    g.send(&ftp(1, 4, op::LIST_DIRECTORY, b"/"));
    g.send(&ftp(9, 6, op::LIST_DIRECTORY, b"/"));
    assert!(replies(&g).is_empty(), "nothing before the host serves");
    g.node.serve_ftp(&mut NoFiles);
    g.collect();
    let r = replies(&g);
    assert_eq!(r.len(), 1, "the other vehicle's request is not ours");
    assert_eq!(
        (r[0].target_system, r[0].target_component),
        (GCS_SYS, GCS_COMP)
    );
    let p = &r[0].payload;
    assert_eq!(u16::from_le_bytes([p[0], p[1]]), 5);
    assert_eq!(
        (p[3], p[5], p[4], p[12]),
        (op::NAK, op::LIST_DIRECTORY, 1, Nak::Eof as u8)
    );
    g.send(&ftp(1, 8, op::OPEN_FILE_RO, b"../etc/passwd"));
    g.node.serve_ftp(&mut NoFiles);
    g.collect();
    assert_eq!(replies(&g)[1].payload[12], Nak::FileProtected as u8);
    assert_eq!(g.node.stats().ftp_paths_refused, 1);
}

#[test]
fn a_burst_read_leaves_room_for_the_telemetry() {
    let data: Vec<u8> = (0..20_000u32).map(|i| (i % 253) as u8).collect();
    let mut files = OneFile(data.clone());
    let mut g = Gcs::new();
    g.send(&ftp(1, 0, op::OPEN_FILE_RO, b"big.bin"));
    g.send(&ftp(1, 2, op::BURST_READ_FILE, b""));
    let mut got = Vec::new();
    let mut ticks = 0;
    let mut most_in_a_tick = 0;
    loop {
        let before = replies(&g).len();
        g.node.serve_ftp(&mut files);
        g.tick();
        let now = replies(&g);
        most_in_a_tick = most_in_a_tick.max(now.len() - before);
        ticks += 1;
        if now.last().is_some_and(|r| r.payload[3] == op::NAK) || ticks > 200 {
            break;
        }
    }
    for r in replies(&g).iter().skip(1) {
        let p = &r.payload;
        if p[3] == op::ACK && p[5] == op::BURST_READ_FILE {
            let ofs = u32::from_le_bytes([p[8], p[9], p[10], p[11]]) as usize;
            assert_eq!(ofs, got.len(), "in order, nothing lost inside the node");
            got.extend_from_slice(&p[12..12 + p[4] as usize]);
        }
    }
    assert_eq!(got, data);
    assert_eq!(replies(&g).last().unwrap().payload[12], Nak::Eof as u8);
    assert!(ticks > 1, "a 20 kB burst takes more than one tick's room");
    assert!(most_in_a_tick < 32, "{most_in_a_tick} frames in a tick");
    let heartbeats = g.messages(|m| matches!(m, MavMessage::HEARTBEAT(_)).then_some(()));
    assert!(!heartbeats.is_empty());
    assert_eq!(g.node.stats().tx_dropped, 0, "the burst made no frame drop");
}
