//! The SMH message ids and the MAV_CMD_SMH_FLY_TRAJECTORY id must collide with nothing in
//! common.xml (and what it includes) nor in ardupilotmega.xml (and the vendor files it
//! includes). The XML files are scanned as plain text at test time.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn attr<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=\"");
    let start = tag.find(&key)? + key.len();
    let len = tag[start..].find('"')?;
    Some(&tag[start..start + len])
}

/// Opening tags `<tag ...>` of the given element name, in document order.
fn tags<'a>(xml: &'a str, element: &str) -> Vec<&'a str> {
    let open = format!("<{element} ");
    let mut out = Vec::new();
    let mut rest = xml;
    while let Some(i) = rest.find(&open) {
        let tail = &rest[i..];
        let end = tail.find('>').expect("unterminated tag");
        out.push(&tail[..end]);
        rest = &tail[end..];
    }
    out
}

/// Everything between `<enum name="NAME"...>` and the next `</enum>`, for every such enum.
fn enum_bodies<'a>(xml: &'a str, name: &str) -> Vec<&'a str> {
    let mut out = Vec::new();
    let mut rest = xml;
    while let Some(i) = rest.find("<enum ") {
        let tail = &rest[i..];
        let tag_end = tail.find('>').unwrap();
        let body_end = tail.find("</enum>").unwrap();
        if attr(&tail[..tag_end], "name") == Some(name) {
            out.push(&tail[tag_end..body_end]);
        }
        rest = &tail[body_end..];
    }
    out
}

fn parse_num(s: &str) -> u32 {
    s.strip_prefix("0x")
        .map(|h| u32::from_str_radix(h, 16).unwrap())
        .unwrap_or_else(|| s.parse().unwrap())
}

struct Ids {
    messages: BTreeMap<u32, String>,
    commands: BTreeMap<u32, String>,
}

/// Message and MAV_CMD ids of `file` and, recursively, of the files it includes.
fn collect(file: &Path, ids: &mut Ids, seen: &mut Vec<PathBuf>) {
    if seen.iter().any(|p| p == file) {
        return;
    }
    seen.push(file.to_path_buf());
    let xml = fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let label = file.file_name().unwrap().to_string_lossy().to_string();
    for tag in tags(&xml, "message") {
        let id = parse_num(attr(tag, "id").unwrap());
        let name = attr(tag, "name").unwrap();
        ids.messages.insert(id, format!("{name} ({label})"));
    }
    for body in enum_bodies(&xml, "MAV_CMD") {
        for tag in tags(body, "entry") {
            let id = parse_num(attr(tag, "value").unwrap());
            let name = attr(tag, "name").unwrap();
            ids.commands.insert(id, format!("{name} ({label})"));
        }
    }
    let mut rest = xml.as_str();
    while let Some(i) = rest.find("<include>") {
        let tail = &rest[i + "<include>".len()..];
        let end = tail.find("</include>").unwrap();
        let name = tail[..end].trim();
        // Beside the including file first; tests/data has ardupilotmega and its vendor files
        // but not common.xml, which is taken from message_definitions.
        let inc = [
            file.parent().unwrap().to_path_buf(),
            manifest_dir().join("message_definitions"),
        ]
        .iter()
        .map(|dir| dir.join(name))
        .find(|p| p.exists())
        .unwrap_or_else(|| panic!("{label} includes {name}, which is missing"));
        collect(&inc, ids, seen);
        rest = &tail[end..];
    }
}

fn ids_of(file: &Path) -> Ids {
    let mut ids = Ids {
        messages: BTreeMap::new(),
        commands: BTreeMap::new(),
    };
    collect(file, &mut ids, &mut Vec::new());
    ids
}

/// Ids defined by smh.xml itself (not its includes).
fn smh_own_ids() -> Ids {
    let path = manifest_dir().join("message_definitions/smh.xml");
    let xml = fs::read_to_string(&path).unwrap();
    let mut ids = Ids {
        messages: BTreeMap::new(),
        commands: BTreeMap::new(),
    };
    for tag in tags(&xml, "message") {
        ids.messages.insert(
            parse_num(attr(tag, "id").unwrap()),
            attr(tag, "name").unwrap().into(),
        );
    }
    for body in enum_bodies(&xml, "MAV_CMD") {
        for tag in tags(body, "entry") {
            ids.commands.insert(
                parse_num(attr(tag, "value").unwrap()),
                attr(tag, "name").unwrap().into(),
            );
        }
    }
    ids
}

#[test]
fn smh_defines_the_expected_ids() {
    let own = smh_own_ids();
    let msgs: Vec<_> = own.messages.iter().map(|(k, v)| (*k, v.as_str())).collect();
    assert_eq!(
        msgs,
        [
            (52800, "SMH_ACTUATORS"),
            (52801, "SMH_CONTROLLER"),
            (52802, "SMH_HIL_STATE"),
            (52803, "SMH_HIL_SENSORS")
        ]
    );
    let cmds: Vec<_> = own.commands.iter().map(|(k, v)| (*k, v.as_str())).collect();
    assert_eq!(cmds, [(31100, "MAV_CMD_SMH_FLY_TRAJECTORY")]);
    assert_eq!(smh_dialect::SMH_ACTUATORS_ID, 52800);
    assert_eq!(smh_dialect::SMH_CONTROLLER_ID, 52801);
    assert_eq!(smh_dialect::SMH_HIL_STATE_ID, 52802);
    assert_eq!(smh_dialect::SMH_HIL_SENSORS_ID, 52803);
    assert_eq!(smh_dialect::MAV_CMD_SMH_FLY_TRAJECTORY_ID, 31100);
}

fn assert_no_collision(other: &Ids, what: &str) {
    let own = smh_own_ids();
    assert!(
        other.messages.len() > 100,
        "scan of {what} found too few messages"
    );
    assert!(
        other.commands.len() > 100,
        "scan of {what} found too few commands"
    );
    for (id, name) in &own.messages {
        assert!(
            !other.messages.contains_key(id),
            "message {name} id {id} collides with {}",
            other.messages[id]
        );
        assert!(
            !other
                .messages
                .values()
                .any(|n| n.starts_with(&format!("{name} "))),
            "message name {name} already used in {what}"
        );
    }
    for (id, name) in &own.commands {
        assert!(
            !other.commands.contains_key(id),
            "command {name} id {id} collides with {}",
            other.commands[id]
        );
    }
}

#[test]
fn no_collision_with_common() {
    let common = ids_of(&manifest_dir().join("message_definitions/common.xml"));
    assert!(common.messages.contains_key(&0) && common.commands.contains_key(&400));
    assert_no_collision(&common, "common.xml");
}

#[test]
fn no_collision_with_ardupilotmega() {
    let apm = ids_of(&manifest_dir().join("tests/data/ardupilotmega.xml"));
    assert_no_collision(&apm, "ardupilotmega.xml");
    // csAirLink (included by ardupilotmega) uses 52000/52001: the reason for 528xx.
    assert!(apm.messages.contains_key(&52000));
}
