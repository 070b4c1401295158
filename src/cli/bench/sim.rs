//! `odoless bench sim`: the cost of a simulated scan, of a physics step, and the real-time
//! factor of open-loop driving, on a scenario (default the paper arena).

use crate::cli::bench::median_p90;
use crate::scenario::{load_sim_or_default, scenario_name};
use odoless_robot::{Drive, Laser, WheelCmd};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `odoless bench sim`.
#[derive(clap::Args, Debug)]
pub struct SimBenchArgs {
    /// Scenario file. Default: the paper arena
    /// (`scenarios/paper-arena.toml`), built in.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Number of scans to time.
    #[arg(long, default_value_t = 400)]
    pub scans: usize,
    /// Simulated seconds of open-loop driving to time.
    #[arg(long, default_value_t = 60.0)]
    pub drive_seconds: f64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Runs the benchmark.
pub fn run(args: &SimBenchArgs) -> anyhow::Result<()> {
    // Scans: the robot turns slowly in place so the scans differ; each sample times one full
    // next_scan (physics steps of the period + 1081 beams + noise + mixed pixels) and the
    // physics steps inside it are timed separately and subtracted.
    let (_, mut sim) = load_sim_or_default(args.scenario.as_deref(), None)?;
    sim.command(WheelCmd::new(-0.1, 0.1))?;
    let steps_per_scan = (sim.spec().period_s() / sim.dt_s()).round() as usize;
    let mut scan_us = Vec::with_capacity(args.scans);
    let mut step_us = Vec::with_capacity(args.scans * steps_per_scan);
    for _ in 0..args.scans.max(1) {
        for _ in 0..steps_per_scan {
            let t = Instant::now();
            sim.step_physics();
            step_us.push(t.elapsed().as_secs_f64() * 1e6);
        }
        let t = Instant::now();
        let scan = sim.next_scan()?;
        let total = t.elapsed().as_secs_f64() * 1e6;
        std::hint::black_box(&scan);
        let physics: f64 = step_us[step_us.len() - steps_per_scan..].iter().sum();
        scan_us.push((total - physics).max(0.0));
    }
    let (scan_med, scan_p90) = median_p90(&mut scan_us);
    let (step_med, step_p90) = median_p90(&mut step_us);

    // Open-loop driving: physics only, as `odoless sim drive` does; then with the laser.
    let (_, mut sim) = load_sim_or_default(args.scenario.as_deref(), None)?;
    sim.command(WheelCmd::new(0.2, 0.25))?;
    let t = Instant::now();
    sim.advance(args.drive_seconds);
    let rtf = args.drive_seconds / t.elapsed().as_secs_f64();
    let (_, sim) = load_sim_or_default(args.scenario.as_deref(), None)?;
    let rtf_laser = open_loop_with_laser(sim, args.drive_seconds)?;

    if args.json {
        outln!(
            "{}",
            serde_json::json!({
                "scenario": scenario_name(args.scenario.as_deref()),
                "scans": args.scans,
                "scan_us_median": scan_med,
                "scan_us_p90": scan_p90,
                "step_us_median": step_med,
                "step_us_p90": step_p90,
                "realtime_factor": rtf,
                "realtime_factor_with_laser": rtf_laser,
            })
        )?;
    } else {
        outln!(
            "odoless bench sim — {}",
            scenario_name(args.scenario.as_deref())
        )?;
        outln!("{:<48} {:>10} {:>10}", "", "median", "p90")?;
        outln!(
            "{:<48} {:>10.1} {:>10.1}",
            "scan: 1081 beams + noise + mixed pixels, µs",
            scan_med,
            scan_p90
        )?;
        outln!(
            "{:<48} {:>10.1} {:>10.1}",
            "physics step, µs",
            step_med,
            step_p90
        )?;
        outln!(
            "{:<48} {:>10.0}",
            "open-loop driving, real-time factor (physics)",
            rtf
        )?;
        outln!(
            "{:<48} {:>10.0}",
            "open-loop driving with the laser scanning",
            rtf_laser
        )?;
        outln!("targets: scan ≤ 150 µs, open-loop driving ≥ 150× real time")?;
    }
    Ok(())
}

/// The real-time factor of open-loop driving with the laser scanning: `seconds` of simulated
/// time on a slow arc, every scan cast (physics, 1081 beams, noise, mixed pixels), nothing
/// done with them. What a closed loop in the same world could reach if its SLAM, planning and
/// following cost nothing (issue 19's limit).
pub fn open_loop_with_laser(mut sim: odoless_sim::Sim, seconds: f64) -> anyhow::Result<f64> {
    sim.command(WheelCmd::new(0.2, 0.25))?;
    let n = (seconds / sim.spec().period_s()).round() as usize;
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(sim.next_scan()?);
    }
    Ok(seconds / t.elapsed().as_secs_f64())
}
