//! `odoless bench loop`: the closed loop's real-time factor (map, localise, plan, follow: all
//! of a run) beside the open-loop simulator's with the laser scanning in the same world, each
//! the median of several runs measured one after the other, so that their ratio, the share of
//! the limit the loop reaches, is one number from one run of the benchmark (issue 19).

use crate::cli::bench::median_p90;
use crate::cli::bench::sim::open_loop_with_laser;
use crate::scenario::report::StageTimes;
use crate::scenario::run::{load_with_overrides, run_scenario, with_overrides};
use crate::scenario::{PAPER_ARENA_NAME, PAPER_ARENA_TOML, ROOM_8M_NAME, ROOM_8M_TOML, Scenario};
use anyhow::Context;
use std::path::{Path, PathBuf};

/// Arguments of `odoless bench loop`.
#[derive(clap::Args, Debug)]
pub struct LoopBenchArgs {
    /// Scenario files. Default: the paper arena and an 8 m × 8 m furnished room
    /// (`scenarios/paper-arena.toml`, `scenarios/bench/room-8m.toml`), built in.
    pub scenarios: Vec<PathBuf>,
    /// Runs of each scenario (and as many open-loop drives); the figures are their medians.
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Simulated seconds of each open-loop drive.
    #[arg(long, default_value_t = 20.0)]
    pub drive_seconds: f64,
    /// Override a scenario key by its dotted path, as `run --set` does, in every scenario.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Print one JSON object per scenario instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// The figures of one scenario.
#[derive(Debug, serde::Serialize)]
struct LoopFigures {
    scenario: String,
    runs: usize,
    /// Median real-time factor of the closed-loop runs.
    closed_loop_realtime_factor: f64,
    /// Median real-time factor of open-loop driving with the laser in the same world.
    open_loop_realtime_factor: f64,
    /// closed / open: the share of the simulator's limit the loop reaches.
    ratio: f64,
    /// Median ms per scan of each stage over the runs.
    stage_ms_per_scan: StageTimes,
    /// Whether every run met its scenario's expectations.
    passed: bool,
    /// Scans per run.
    scans: u64,
}

/// Runs the benchmark.
pub fn run(args: &LoopBenchArgs) -> anyhow::Result<()> {
    let scenarios: Vec<(Scenario, PathBuf)> = if args.scenarios.is_empty() {
        [
            (PAPER_ARENA_TOML, PAPER_ARENA_NAME),
            (ROOM_8M_TOML, ROOM_8M_NAME),
        ]
        .into_iter()
        .map(|(text, name)| {
            Ok((
                with_overrides(text, Path::new(name), &args.sets)?,
                name.into(),
            ))
        })
        .collect::<anyhow::Result<_>>()?
    } else {
        args.scenarios
            .iter()
            .map(|p| Ok((load_with_overrides(p, &args.sets)?, p.clone())))
            .collect::<anyhow::Result<_>>()?
    };
    let runs = args.runs.max(1);
    if !args.json {
        outln!("odoless bench loop — {runs} runs each, medians (release build)")?;
        outln!(
            "{:<14} {:>10} {:>10} {:>7}   ms per scan: {:>6} {:>6} {:>6} {:>6} {:>6} {:>6}",
            "scenario",
            "closed ×",
            "open ×",
            "ratio",
            "scan",
            "slam",
            "occup",
            "movers",
            "plan",
            "follow"
        )?;
    }
    for (scenario, path) in &scenarios {
        let f = measure(scenario, path, runs, args.drive_seconds)?;
        if args.json {
            outln!("{}", serde_json::to_string(&f)?)?;
        } else {
            let stages: String = f
                .stage_ms_per_scan
                .values()
                .iter()
                .map(|v| format!(" {v:>6.3}"))
                .collect();
            outln!(
                "{:<14} {:>10.1} {:>10.1} {:>7.2}               {}{}",
                f.scenario,
                f.closed_loop_realtime_factor,
                f.open_loop_realtime_factor,
                f.ratio,
                stages,
                if f.passed { "" } else { "  (a run FAILED)" }
            )?;
        }
    }
    if !args.json {
        outln!(
            "ratio = closed-loop ÷ open-loop real-time factor with the laser, same world, same run; targets (issue 19): paper-arena ≥ 0.7, the 8 m room ≥ 0.5"
        )?;
    }
    Ok(())
}

/// Alternates open-loop drives and closed-loop runs, so that a change in the machine's load
/// weighs on both sides of the ratio alike.
fn measure(
    scenario: &Scenario,
    path: &Path,
    runs: usize,
    drive_seconds: f64,
) -> anyhow::Result<LoopFigures> {
    let mut closed = Vec::with_capacity(runs);
    let mut open = Vec::with_capacity(runs);
    let mut stages: [Vec<f64>; 6] = Default::default();
    let mut passed = true;
    let mut scans = 0;
    for _ in 0..runs {
        let sim = odoless_sim::Sim::new(&scenario.sim_config(), scenario.seed)
            .with_context(|| format!("{}: the simulation", path.display()))?;
        open.push(open_loop_with_laser(sim, drive_seconds)?);
        let (report, _) = run_scenario(scenario, path, &mut |_| {})?;
        closed.push(report.realtime_factor);
        passed &= report.passed;
        scans = report.scans;
        for (v, x) in stages.iter_mut().zip(report.stage_ms_per_scan.values()) {
            v.push(x);
        }
    }
    let med = |v: &mut Vec<f64>| median_p90(v).0;
    let (closed_rtf, open_rtf) = (med(&mut closed), med(&mut open));
    Ok(LoopFigures {
        scenario: scenario.name.clone(),
        runs,
        closed_loop_realtime_factor: closed_rtf,
        open_loop_realtime_factor: open_rtf,
        ratio: closed_rtf / open_rtf,
        stage_ms_per_scan: StageTimes::from_values(stages.map(|mut v| med(&mut v))),
        passed,
        scans,
    })
}
