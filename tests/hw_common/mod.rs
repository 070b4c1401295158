//! Shared by the root hw tests: `odoless sim laser` as a child process.

#[allow(dead_code)]
pub mod proxy;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// The scenario the virtual laser serves.
pub const SCENARIO: &str = "scenarios/paper-arena.toml";

/// `odoless sim laser SCENARIO --seed SEED ARGS…`, killed on drop. `at` is where it serves, as
/// its first line says: `listening on 127.0.0.1:PORT: scenario …` or
/// `serving on PATH (/dev/pts/N): scenario …`.
pub struct VirtualLaser {
    child: Child,
    /// The TCP address or the pty path.
    pub at: String,
}

impl VirtualLaser {
    /// Starts it and waits for its first line.
    pub fn start(seed: u64, args: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_odoless"))
            .args(["sim", "laser", SCENARIO, "--seed", &seed.to_string()])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("start odoless sim laser");
        let mut line = String::new();
        BufReader::new(child.stdout.take().expect("stdout"))
            .read_line(&mut line)
            .expect("read the first line");
        let at = line
            .strip_prefix("listening on ")
            .or_else(|| line.strip_prefix("serving on "))
            .and_then(|r| r.split_once(": scenario"))
            .map(|(a, _)| a.split(" (").next().unwrap_or(a).to_string())
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"));
        Self { child, at }
    }
}

impl Drop for VirtualLaser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
