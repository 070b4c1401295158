//! `odoless bench buildings LOG…`: every building log replayed with its format's defaults and
//! scored against the poses it carries (gmapping's in a CARMEN corrected log), one row a log:
//! what `odoless replay` then `odoless eval --match order` give, for a set of logs in one
//! command. Logs nobody tuned on are how the defaults are judged (README, "Logs nobody here
//! tuned on").

use crate::cli::eval::{RANK_TOLERANCE_S, by_rank};
use crate::eval::{aligned_absolute_error, catastrophic_steps, relation_error, relations_k_apart};
use crate::logs::replay::{estimated, logged_poses, replay_log};
use anyhow::Context;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Arguments of `odoless bench buildings`.
#[derive(clap::Args, Debug)]
pub struct BuildingsBenchArgs {
    /// Logs (CARMEN `.log`, `.log.gz`, `.clf`), or directories of them (read in name order).
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// Overrides for every log, as `odoless replay --set` takes them (`slam.lookahead_scans=0`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// A step is catastrophic past these (the bound: half a metre or ten degrees).
const CATASTROPHIC_M: f64 = 0.5;
const CATASTROPHIC_DEG: f64 = 10.0;

/// One log's figures.
#[derive(Debug, Serialize)]
pub struct BuildingScore {
    /// The log.
    pub file: PathBuf,
    /// Scans replayed.
    pub scans: usize,
    /// Steps (consecutive scans) off the reference's by more than 0.5 m or 10°.
    pub catastrophic_steps: usize,
    /// The first of them (step i: from pose i to i + 1).
    pub first_catastrophic: Vec<usize>,
    /// Aligned ATE (best rigid 2D transform), RMS, m.
    pub ate_aligned_m: f64,
    /// Mean translational error of the relations 1 and 10 scans apart, m.
    pub k1_m: f64,
    /// See `k1_m`.
    pub k10_m: f64,
    /// Median SLAM time per scan, ms.
    pub median_ms: f64,
    /// Loop closures accepted.
    pub closures: usize,
}

/// The logs named: files as given, directories' logs in name order.
fn logs_of(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let is_log = |p: &Path| {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        [".log", ".log.gz", ".clf", ".clf.gz"]
            .iter()
            .any(|ext| name.ends_with(ext))
    };
    let mut logs = Vec::new();
    for path in paths {
        if path.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(path)
                .with_context(|| format!("{}: cannot list the directory", path.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file() && is_log(p))
                .collect();
            found.sort();
            if found.is_empty() {
                anyhow::bail!(
                    "{}: no logs (.log, .log.gz, .clf) in this directory",
                    path.display()
                );
            }
            logs.extend(found);
        } else {
            logs.push(path.clone());
        }
    }
    Ok(logs)
}

/// Replays `path` and scores it against the poses it carries.
fn score(path: &Path, sets: &[String]) -> anyhow::Result<BuildingScore> {
    let (replay, _) = replay_log(path, sets, false, |_, _| {})?;
    let reference = logged_poses(&replay.log);
    let traj = estimated(&replay);
    if reference.len() != traj.len() || reference.len() < 11 {
        anyhow::bail!(
            "{}: the log carries {} poses for its {} scans; nothing to score against (a \
             corrected log gives one a scan)",
            path.display(),
            reference.len(),
            traj.len()
        );
    }
    // Paired by rank, as `odoless eval --match order` pairs them (CARMEN stamps repeat).
    let (t, r) = (by_rank(&traj), by_rank(&reference));
    let steps = catastrophic_steps(&t, &r, RANK_TOLERANCE_S, CATASTROPHIC_M, CATASTROPHIC_DEG);
    let k = |k: usize| {
        relation_error(&t, &relations_k_apart(&r, k), RANK_TOLERANCE_S)
            .translation_m
            .mean
    };
    Ok(BuildingScore {
        file: path.to_path_buf(),
        scans: traj.len(),
        catastrophic_steps: steps.steps.len(),
        first_catastrophic: steps.steps.iter().take(8).map(|s| s.step).collect(),
        ate_aligned_m: aligned_absolute_error(&t, &r, RANK_TOLERANCE_S)
            .translation_m
            .rms,
        k1_m: k(1),
        k10_m: k(10),
        median_ms: replay.report.time_per_scan_ms.median,
        closures: replay
            .report
            .loop_closure
            .as_ref()
            .map_or(0, |l| l.accepted),
    })
}

/// Runs the benchmark.
pub fn run(args: &BuildingsBenchArgs) -> anyhow::Result<()> {
    let logs = logs_of(&args.logs)?;
    let mut scores = Vec::new();
    for (i, path) in logs.iter().enumerate() {
        if !args.json {
            eprintln!("[{}/{}] {}", i + 1, logs.len(), path.display());
        }
        scores.push(score(path, &args.sets)?);
    }
    let held = scores.iter().filter(|s| s.ate_aligned_m <= 0.25).count();
    let catastrophic: usize = scores.iter().map(|s| s.catastrophic_steps).sum();
    if args.json {
        let out = serde_json::json!({
            "logs": scores,
            "catastrophic_steps": catastrophic,
            "logs_within_0_25_m": held,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "{:<34} {:>6} {:>12} {:>10} {:>8} {:>8} {:>9} {:>8}  first catastrophic steps",
        "log", "scans", "catastrophic", "ATE (m)", "k1 (m)", "k10 (m)", "ms/scan", "closures"
    );
    for s in &scores {
        let name = s
            .file
            .file_name()
            .map_or(s.file.display().to_string(), |n| {
                n.to_string_lossy().into_owned()
            });
        println!(
            "{:<34} {:>6} {:>12} {:>10.3} {:>8.3} {:>8.3} {:>9.2} {:>8}  {:?}",
            name,
            s.scans,
            s.catastrophic_steps,
            s.ate_aligned_m,
            s.k1_m,
            s.k10_m,
            s.median_ms,
            s.closures,
            s.first_catastrophic
        );
    }
    println!(
        "{} logs: {catastrophic} catastrophic steps (over 0.5 m or 10° against the log's poses); \
         {held} with an aligned ATE of 0.25 m or less",
        scores.len()
    );
    Ok(())
}
