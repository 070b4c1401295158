//! The exit codes, the same for every command (README, "Command line"), and the Ctrl-C flag
//! of the commands that serve devices until interrupted.

use anyhow::Context;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

/// The command did what it was asked, every expectation held.
pub const SUCCESS: u8 = 0;
/// It ran, but an expectation or the outcome was not met: a scenario failed its
/// expectations, `drive` did not reach its goals.
pub const NOT_MET: u8 = 1;
/// The command line or an input was wrong: an unknown option, a missing, malformed or
/// impossible scenario, configuration, log or trajectory.
pub const INPUT: u8 = 2;
/// An output could not be written, or a device (laser, motors, pty) failed or was lost.
pub const IO: u8 = 3;
/// Ctrl-C.
pub const INTERRUPTED: u8 = 130;

/// The exit codes as `--help` lists them.
pub const EXIT_CODES_HELP: &str = "Exit codes: 0 success; 1 an expectation or the outcome not \
met (a scenario's expectations, drive's goals); 2 usage or input error (command line, scenario, \
configuration, log, trajectory); 3 I/O or device error (an output not written, the laser or the \
motors failed); 130 interrupted (Ctrl-C).";

/// The exit code of an error: the outermost cause of a known kind decides (a recording that
/// cannot be read is an input error even though a file read failed beneath it); an error of
/// no known kind is the command line's (a value out of range, a file with nothing to use).
pub fn exit_code_of(e: &anyhow::Error) -> u8 {
    use crate::scenario::run::RunError;
    for cause in e.chain() {
        if let Some(c) = cause.downcast_ref::<crate::eval::consistency::ConsistencyError>() {
            use crate::eval::consistency::ConsistencyError as C;
            return match c {
                C::Write { .. } | C::Picture { .. } => IO,
                C::Replay(_) | C::Slam(_) | C::Invalid(_) => INPUT,
            };
        }
        if let Some(r) = cause.downcast_ref::<RunError>() {
            return match r {
                RunError::Output { .. } => IO,
                _ => INPUT,
            };
        }
        if cause.is::<crate::scenario::ScenarioError>()
            || cause.is::<crate::logs::LogError>()
            || cause.is::<crate::logs::replay::ReplayError>()
            || cause.is::<crate::eval::EvalError>()
            || cause.is::<crate::cli::sweep::MergeError>()
            || cause.is::<crate::nav::NavError>()
            || cause.is::<odoless_sim::SimError>()
            || cause.is::<odoless_planner::MapError>()
        {
            return INPUT;
        }
        if cause.is::<crate::output::OutputError>()
            || cause.is::<crate::logs::record::RecordError>()
            || cause.is::<odoless_robot::DeviceError>()
            || cause.is::<odoless_hw::ServeError>()
            || cause.is::<std::io::Error>()
        {
            return IO;
        }
    }
    INPUT
}

static CTRL_C: AtomicBool = AtomicBool::new(false);

/// A flag that Ctrl-C sets, so that a server stops, drops its pty (removing the link it made)
/// and exits 130; a second Ctrl-C exits at once.
pub fn stop_on_ctrl_c() -> anyhow::Result<&'static AtomicBool> {
    ctrlc::set_handler(|| {
        if CTRL_C.swap(true, Ordering::SeqCst) {
            std::process::exit(i32::from(INTERRUPTED));
        }
    })
    .context("cannot install the Ctrl-C handler")?;
    Ok(&CTRL_C)
}

/// The exit code of a server that ended: 130 when Ctrl-C ended it.
pub fn served_exit_code(stop: &AtomicBool) -> ExitCode {
    ExitCode::from(if stop.load(Ordering::SeqCst) {
        INTERRUPTED
    } else {
        SUCCESS
    })
}
