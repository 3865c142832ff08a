//! How the command line reports a usage error.

use std::process::ExitCode;

/// Prints `error: MSG` and gives exit code 2 (as clap does for bad arguments).
pub fn usage_error(msg: &str) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(2)
}
