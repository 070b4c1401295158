//! The command line: one `match` on the mode, each arm calling into the library.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// odoless: a simulator-backed development environment for a skid-steer robot that maps and
/// localises itself without odometry from a scanning laser alone.
#[derive(Parser, Debug)]
#[command(name = "odoless", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The modes.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Use the simulator directly: one scan, or open-loop driving.
    #[command(subcommand)]
    Sim(SimCommand),
    /// Benchmarks: side-by-side figures from one run (use a release build).
    #[command(subcommand)]
    Bench(BenchCommand),
}

/// `odoless sim …`
#[derive(Subcommand, Debug)]
pub enum SimCommand {
    /// Take one simulated scan from the scenario's start pose; write it as CSV and as a PNG.
    Scan(crate::sim_cmd::ScanArgs),
    /// Drive open loop with fixed wheel speeds; print the final true pose and the contacts.
    Drive(crate::sim_cmd::DriveArgs),
}

/// `odoless bench …`
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// The simulator: µs per scan, µs per physics step, real-time factor of open-loop driving.
    Sim(crate::bench::sim::SimBenchArgs),
}

/// Parses the command line, runs it, prints any error with its causes.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Sim(SimCommand::Scan(a)) => crate::sim_cmd::scan(&a)?,
        Command::Sim(SimCommand::Drive(a)) => crate::sim_cmd::drive(&a)?,
        Command::Bench(BenchCommand::Sim(a)) => crate::bench::sim::run(&a)?,
    }
    Ok(ExitCode::SUCCESS)
}
