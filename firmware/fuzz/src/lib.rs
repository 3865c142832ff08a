//! Fuzz harnesses for smh-firmware. Each target is a plain function of the input bytes, so
//! libFuzzer (`fuzz_targets/*.rs`, one line each) and `cargo test` (`tests/regressions.rs`,
//! replaying `regressions/<target>/*` and `seeds/<target>/*`) run the very same body.
//!
//! Adding a target: a function here, its entry in [`TARGETS`], a one-line
//! `fuzz_targets/<name>.rs` and its `[[bin]]` in Cargo.toml. tools/fuzz.sh and the regression
//! test pick it up from there.
//!
//! Targets:
//! - [`parser()`]: bytes through the link parser, against its documented accounting and a
//!   reference model;
//! - [`node()`]: raw bytes on every link of a node, with ticks of every kind and transmits;
//! - [`node_frames()`]: valid frames (CRC fixed up) of every accepted message, payloads shaped
//!   to reach the handlers, with commands, ticks, sensors and hardware in the loop;
//! - [`mission()`]: the mission / fence / rally protocol from two partners, and flying it;
//! - [`params()`]: the parameter protocol, with the settings' invariants after every step;
//! - [`signing()`]: a keyed node fed frames with CRC and signature fixed up, tampered,
//!   replayed, wrongly keyed, stale or unsigned, and key changes; outgoing signatures checked;
//! - [`ftp()`]: MAVLink FTP requests with hostile paths against a model store; no path the
//!   store sees can leave the root, every reply is well-formed.

pub mod ftp;
pub mod gen;
pub mod input;
pub mod mission;
pub mod node;
pub mod params;
mod parser;
pub mod signing;
pub mod sim;
pub mod wire;

pub use ftp::ftp;
pub use mission::mission;
pub use node::{node, node_frames};
pub use params::params;
pub use parser::parser;
pub use signing::signing;

/// A harness body: any bytes in, a panic on a failure.
pub type Body = fn(&[u8]);

/// Every target by name (the name of its `fuzz_targets/` file and `[[bin]]`).
pub const TARGETS: &[(&str, Body)] = &[
    ("parser", parser),
    ("node", node),
    ("node_frames", node_frames),
    ("mission", mission),
    ("params", params),
    ("signing", signing),
    ("ftp", ftp),
];

/// The target called `name`.
pub fn target(name: &str) -> Option<Body> {
    TARGETS.iter().find(|(n, _)| *n == name).map(|&(_, f)| f)
}
