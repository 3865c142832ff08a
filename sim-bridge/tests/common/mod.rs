//! Helpers shared by sim-bridge's integration tests. Every test file compiles its own copy
//! (`mod common;`), so a helper one file does not call is not a warning.
#![allow(dead_code)]

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use smh_dialect::smh::MavMessage;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

/// Runs the `sim-bridge` binary to its exit (stdin closed).
pub fn sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sim-bridge"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("run sim-bridge")
}

/// A path in the temp dir for this test process (`PREFIX-NAME-PID`), removed, not created.
pub fn scratch_path(prefix: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("{prefix}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// [`scratch_path`], created empty.
pub fn scratch_dir(prefix: &str, name: &str) -> PathBuf {
    let d = scratch_path(prefix, name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// SIGTERM (what Ctrl-C does), then the exit status and the output; panics if the process
/// is still running after `deadline` (and kills it).
pub fn stop_on_sigterm(mut child: Child, deadline: Duration) -> Output {
    kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM).unwrap();
    let end = Instant::now() + deadline;
    while Instant::now() < end {
        if let Ok(Some(_)) = child.try_wait() {
            return child.wait_with_output().unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    panic!("sim-bridge did not stop on SIGTERM");
}

/// A running `sim-bridge` that is killed when dropped, so a test that panics leaves no
/// process behind.
pub struct SimChild(Option<Child>);

impl SimChild {
    /// Spawns `command` (panics if it cannot start).
    pub fn spawn(command: &mut Command) -> SimChild {
        SimChild(Some(command.spawn().expect("sim-bridge starts")))
    }

    /// The exit status if the process has already exited.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.0.as_mut().and_then(|c| c.try_wait().ok().flatten())
    }

    /// [`stop_on_sigterm`].
    pub fn stop(mut self, deadline: Duration) -> Output {
        stop_on_sigterm(self.0.take().unwrap(), deadline)
    }

    /// Waits for the process to exit by itself; its exit status and output.
    pub fn wait(mut self) -> Output {
        self.0.take().unwrap().wait_with_output().unwrap()
    }
}

impl Drop for SimChild {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A PARAM_SET / PARAM_REQUEST_READ id: the name, NUL-padded to 16 bytes.
pub fn param_id(name: &str) -> [u8; 16] {
    let mut id = [0u8; 16];
    id[..name.len()].copy_from_slice(name.as_bytes());
    id
}

/// The value of parameter `name` if `m` is its PARAM_VALUE.
pub fn param_value(m: &MavMessage, name: &str) -> Option<f32> {
    match m {
        MavMessage::PARAM_VALUE(v) if v.param_id[..] == param_id(name)[..] => Some(v.param_value),
        _ => None,
    }
}
