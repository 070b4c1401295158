//! The command line: one `match` on the mode, each arm calling the command's file in this
//! folder. A command's file holds its clap arguments, its output and its exit code; what
//! another command needs too lives in the library modules.

pub mod bench;
pub mod calibrate;
pub mod drive;
pub mod eval;
pub mod exit;
pub mod live;
pub mod plan;
pub mod replay;
pub mod run;
pub mod scan;
pub mod sim_drive;
pub mod sim_laser;
pub mod sim_robot;
pub mod sim_scan;
pub mod sweep;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use std::process::ExitCode;

/// Adds the exit codes to the help of `cmd` and of each of its subcommands.
fn with_exit_codes(cmd: clap::Command) -> clap::Command {
    cmd.after_help(exit::EXIT_CODES_HELP)
        .mut_subcommands(with_exit_codes)
}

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
    /// Run scenarios closed loop in the simulator: the robot maps, plans and drives itself.
    Run(crate::cli::run::RunArgs),
    /// Tune without hardware: run a grid of parameter values × scenarios × seeds in parallel
    /// and rank the parameter sets; `sweep merge` ranks the runs of shards together.
    Sweep(crate::cli::sweep::SweepCli),
    /// Benchmarks: side-by-side figures from one run (use a release build).
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Plan once on a map (a PGM, or a ROS map.yaml such as `run` writes) with RRT and
    /// smoothing; draw it as the paper's Figs. 15–16.
    Plan(crate::cli::plan::PlanArgs),
    /// The laser over SCIP 2.0 (/dev/ttyACM0 or tcp://HOST:PORT): identity and live statistics.
    Scan(crate::cli::scan::ScanArgs),
    /// The closed loop on the real robot: the UTM-30LX (/dev/ttyACM0 or tcp://HOST:PORT) and
    /// a RoboClaw; Ctrl-C stops the motors.
    Drive(crate::cli::drive::DriveArgs),
    /// Run the SLAM offline on a recorded log (odoless or ROS 2 .mcap, CARMEN .log[.gz],
    /// BreezySLAM .dat): map.png, map.pgm + map.yaml, trajectory.tum (+ trajectory_local.tum
    /// with loop closure), report.json, config.toml, scans.csv (a row a scan: pose,
    /// prediction, the stage that placed it, fit, the first window's answer, the second place
    /// followed and whether it was kept, time), the log's own reference.tum and
    /// odometry.tum when it has them, and truth.tum for a recording of a simulated run.
    Replay(crate::cli::replay::ReplayArgs),
    /// Score a TUM trajectory: the relative-pose metric of Kümmerle et al. 2009 on a relations
    /// file, or against a reference trajectory (plus ATE).
    Eval(crate::cli::eval::EvalArgs),
}

/// `odoless sim …`
#[derive(Subcommand, Debug)]
pub enum SimCommand {
    /// Take one simulated scan from the scenario's start pose; write it as CSV and as a PNG.
    Scan(crate::cli::sim_scan::ScanArgs),
    /// Drive open loop with fixed wheel speeds; print the final true pose and the contacts.
    Drive(crate::cli::sim_drive::DriveArgs),
    /// Serve the simulated laser as a UTM-30LX over a pty (--pty PATH) or TCP (--tcp ADDR).
    Laser(crate::cli::sim_laser::SimLaserArgs),
    /// Serve the whole simulated robot: the laser as a UTM-30LX (--tcp ADDR or --pty PATH) and
    /// the motors as a RoboClaw (--motors-pty PATH), for `odoless drive` without hardware.
    Robot(crate::cli::sim_robot::SimRobotArgs),
    /// Compare the simulated laser's errors (wall spread, mixed pixels, dropouts, intensity)
    /// with the real recordings in ../shared/data, measured the same way on both.
    Calibrate(crate::cli::calibrate::CalibrateArgs),
}

/// `odoless bench …`
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// The simulator: µs per scan, µs per physics step, real-time factor of open-loop driving.
    Sim(crate::cli::bench::sim::SimBenchArgs),
    /// The planners on the benchmark maps, beside OMPL's reference figures.
    Planner(crate::cli::bench::planner::PlannerBenchArgs),
    /// The scan matchers: the paper's brute force beside the fast exact one, on recorded scans.
    Matcher(crate::cli::bench::matcher::MatcherBenchArgs),
    /// The closed loop's real-time factor beside the open-loop simulator's in the same world,
    /// with the closed loop's cost per stage.
    Loop(crate::cli::bench::closed_loop::LoopBenchArgs),
    /// Building logs replayed with their defaults and scored against the poses they carry
    /// (catastrophic steps, aligned ATE, relation errors), one row a log.
    Buildings(crate::cli::bench::buildings::BuildingsBenchArgs),
}

/// Parses the command line, runs it, prints any error with its causes; the exit code follows
/// [`exit`] (clap's own usage errors exit 2).
pub fn main() -> ExitCode {
    let matches = with_exit_codes(Cli::command()).get_matches();
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            errln!("error: {}", error_message(&e));
            ExitCode::from(exit::exit_code_of(&e))
        }
    }
}

/// The error and its causes, `: `-separated, leaving out a cause whose text the message
/// already holds (the library errors name their cause in their own text, e.g.
/// "FILE: No such file or directory").
pub fn error_message(e: &anyhow::Error) -> String {
    let mut message = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !message.contains(&text) {
            message.push_str(": ");
            message.push_str(&text);
        }
    }
    message
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Run(a) => return crate::cli::run::run(&a),
        Command::Drive(a) => return crate::cli::drive::run(&a),
        Command::Scan(a) => return crate::cli::scan::run(&a),
        Command::Sweep(a) => crate::cli::sweep::run_cli(&a)?,
        Command::Sim(SimCommand::Scan(a)) => crate::cli::sim_scan::run(&a)?,
        Command::Sim(SimCommand::Drive(a)) => crate::cli::sim_drive::run(&a)?,
        Command::Sim(SimCommand::Laser(a)) => return crate::cli::sim_laser::run(&a),
        Command::Sim(SimCommand::Robot(a)) => return crate::cli::sim_robot::run(&a),
        Command::Sim(SimCommand::Calibrate(a)) => crate::cli::calibrate::run(&a)?,
        Command::Bench(BenchCommand::Sim(a)) => crate::cli::bench::sim::run(&a)?,
        Command::Bench(BenchCommand::Loop(a)) => crate::cli::bench::closed_loop::run(&a)?,
        Command::Bench(BenchCommand::Buildings(a)) => crate::cli::bench::buildings::run(&a)?,
        Command::Bench(BenchCommand::Planner(a)) => crate::cli::bench::planner::run(&a)?,
        Command::Bench(BenchCommand::Matcher(a)) => crate::cli::bench::matcher::run(&a)?,
        Command::Plan(a) => crate::cli::plan::run(&a)?,
        Command::Replay(a) => crate::cli::replay::run(&a)?,
        Command::Eval(a) => {
            crate::cli::eval::run(&a)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
