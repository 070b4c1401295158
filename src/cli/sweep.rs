//! `odoless sweep`: tuning without hardware. Runs the grid of parameter values × scenarios ×
//! seeds in parallel, writes one JSON line per run plus a CSV, and ranks the parameter sets;
//! `odoless sweep merge` reads the `runs.jsonl` of shards back into one CSV and one ranking.

use crate::nav::Outcome;
use crate::scenario::report::RunReport;
use crate::scenario::run::{load_with_overrides, run_scenario};
use crate::scenario::scenario_files;
use anyhow::Context;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

/// `odoless sweep`: the grid, or one of its subcommands.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepCli {
    /// `merge`, or none to run a grid.
    #[command(subcommand)]
    pub action: Option<SweepAction>,
    /// The grid to run.
    #[command(flatten)]
    pub grid: SweepArgs,
}

/// The subcommands of `odoless sweep`.
#[derive(clap::Subcommand, Debug)]
pub enum SweepAction {
    /// Merge the runs.jsonl of shards (`--shard K/N` runs) into one table: one CSV with one
    /// header, and the parameter sets ranked over all of them as a sweep ranks its own.
    Merge(MergeArgs),
}

/// Arguments of `odoless sweep merge`.
#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// The shards: their runs.jsonl files, or the folders holding them (each shard's --out).
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// Write the merged runs.jsonl and runs.csv into this folder; without it only the
    /// ranking is printed.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Arguments of `odoless sweep`.
#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    /// Scenario files or folders of them.
    #[arg(required = true)]
    pub scenarios: Vec<PathBuf>,
    /// A parameter and its values, `key=v1,v2,…` (dotted path as in `odoless run --set`).
    /// Repeat for a grid.
    #[arg(long = "param", value_name = "KEY=V1,V2,…")]
    pub params: Vec<String>,
    /// Seeds per scenario and parameter set: the scenario's seed (or a `--param seed=…` value),
    /// +1, +2, …
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// Run only the K-th of N deterministic slices of the grid (1-based), e.g. `2/4`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Parallel runs; default: all cores.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output folder for runs.jsonl and runs.csv.
    #[arg(long, default_value = "out/sweep")]
    pub out: PathBuf,
}

/// One cell of the grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepRun {
    /// Position in the full grid (stable across shards).
    pub index: usize,
    /// The scenario file.
    pub file: PathBuf,
    /// The parameter assignments, `key=value`.
    pub params: Vec<String>,
    /// The seed.
    pub seed: u64,
}

/// One result line of `runs.jsonl`.
#[derive(Clone, Debug, Serialize)]
pub struct SweepResult {
    /// The run.
    #[serde(flatten)]
    pub run: SweepRun,
    /// Its report, or the error that prevented it.
    pub report: Option<RunReport>,
    /// Why the run could not happen.
    pub error: Option<String>,
}

/// Parses `K/N` (1 ≤ K ≤ N).
pub fn parse_shard(s: &str) -> anyhow::Result<(usize, usize)> {
    let (k, n) = s
        .split_once('/')
        .ok_or_else(|| anyhow::anyhow!("--shard {s:?}: expected K/N, e.g. 1/4"))?;
    let (k, n): (usize, usize) = (
        k.trim()
            .parse()
            .with_context(|| format!("--shard {s:?}: K is not a number"))?,
        n.trim()
            .parse()
            .with_context(|| format!("--shard {s:?}: N is not a number"))?,
    );
    if n == 0 || k == 0 || k > n {
        anyhow::bail!("--shard {s:?}: need 1 ≤ K ≤ N");
    }
    Ok((k, n))
}

/// The most runs a sweep's grid may hold (before sharding): a million.
pub const MAX_GRID: usize = 1_000_000;

/// The full grid, in a fixed order: scenarios × parameter sets × seeds (at most [`MAX_GRID`]).
pub fn grid(args: &SweepArgs) -> anyhow::Result<Vec<SweepRun>> {
    let files = scenario_files(&args.scenarios)?;
    let mut axes: Vec<(String, Vec<String>)> = Vec::new();
    for p in &args.params {
        let (key, values) = p
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("--param {p:?}: expected key=v1,v2,…"))?;
        let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
        if values.iter().any(String::is_empty) {
            anyhow::bail!("--param {p:?}: empty value");
        }
        axes.push((key.trim().to_string(), values));
    }
    let set_count = axes
        .iter()
        .fold(1u128, |n, (_, v)| n.saturating_mul(v.len() as u128));
    let total = set_count
        .saturating_mul(files.len() as u128)
        .saturating_mul(u128::from(args.seeds.max(1)));
    if total > MAX_GRID as u128 {
        anyhow::bail!(
            "the grid has {total} runs ({} scenario files × {set_count} parameter sets × {} seeds); at most {MAX_GRID}",
            files.len(),
            args.seeds.max(1)
        );
    }
    let mut sets: Vec<Vec<String>> = vec![Vec::new()];
    for (key, values) in &axes {
        sets = sets
            .iter()
            .flat_map(|s| {
                values.iter().map(move |v| {
                    let mut s = s.clone();
                    s.push(format!("{key}={v}"));
                    s
                })
            })
            .collect();
    }
    let mut runs = Vec::new();
    for file in &files {
        for set in &sets {
            // The seeds count from the scenario's seed, or from the set's `seed=` if it has one.
            let base = load_with_overrides(file, set)?.seed;
            for k in 0..args.seeds.max(1) {
                runs.push(SweepRun {
                    index: runs.len(),
                    file: file.clone(),
                    params: set.clone(),
                    seed: base.wrapping_add(k),
                });
            }
        }
    }
    Ok(runs)
}

impl SweepResult {
    /// PASS, FAIL, … as in the suite table, or ERROR when the run could not happen.
    pub fn verdict(&self) -> &'static str {
        self.report.as_ref().map_or("ERROR", RunReport::verdict)
    }
}

/// The figures of one run that the CSV and the ranking show: the part of a `runs.jsonl` line
/// that `sweep merge` reads back (the rest of the report is kept as it was written).
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct RunFigures {
    /// Scenario name.
    pub scenario: String,
    /// How the run ended.
    pub outcome: Outcome,
    /// Whether every expectation held.
    pub passed: bool,
    /// Goals reached.
    pub goals_reached: usize,
    /// ATE RMSE, m (JSON writes a non-finite number as null: read back as NaN).
    #[serde(deserialize_with = "number_or_null")]
    pub ate_rmse_m: f64,
    /// Heading RMSE, degrees.
    #[serde(deserialize_with = "number_or_null")]
    pub heading_rmse_deg: f64,
    /// Contacts that began while the robot moved.
    pub collisions: u64,
    /// Replans.
    pub replans: u64,
    /// Simulated time, s.
    #[serde(deserialize_with = "number_or_null")]
    pub sim_time_s: f64,
    /// Wall time, s.
    #[serde(deserialize_with = "number_or_null")]
    pub wall_time_s: f64,
}

/// A number, or NaN for the null serde_json writes in place of a non-finite one.
fn number_or_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl From<&RunReport> for RunFigures {
    fn from(r: &RunReport) -> Self {
        Self {
            scenario: r.scenario.clone(),
            outcome: r.outcome,
            passed: r.passed,
            goals_reached: r.goals_reached,
            ate_rmse_m: r.ate_rmse_m,
            heading_rmse_deg: r.heading_rmse_deg,
            collisions: r.collisions,
            replans: r.replans,
            sim_time_s: r.sim_time_s,
            wall_time_s: r.wall_time_s,
        }
    }
}

/// One row of the sweep's table: a run and its figures, from this sweep or read back from a
/// shard's `runs.jsonl`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct SweepRow {
    /// The run.
    #[serde(flatten)]
    pub run: SweepRun,
    /// Its figures, or none when it could not happen.
    pub report: Option<RunFigures>,
    /// Why the run could not happen.
    pub error: Option<String>,
}

impl From<&SweepResult> for SweepRow {
    fn from(r: &SweepResult) -> Self {
        Self {
            run: r.run.clone(),
            report: r.report.as_ref().map(RunFigures::from),
            error: r.error.clone(),
        }
    }
}

/// Why shards could not be merged.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// A shard's file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A folder given as a shard holds no runs.jsonl.
    #[error("{0}: no runs.jsonl in this folder (give a sweep's --out folder or its runs.jsonl)")]
    NoRuns(PathBuf),
    /// A line is not a run of `odoless sweep`.
    #[error("{path}:{line}: not a sweep run: {message}")]
    Line {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// The same run is in two shards (a shard given twice would count twice in the ranking).
    #[error("run {index} ({run}) is in {first} and again in {second}")]
    Duplicate {
        /// Its index in the grid.
        index: usize,
        /// The scenario file, parameters and seed.
        run: String,
        /// Where it was first, `FILE:LINE`.
        first: String,
        /// Where it was again, `FILE:LINE`.
        second: String,
    },
}

/// The merged shards: the rows in grid order and their `runs.jsonl` lines as written.
#[derive(Clone, Debug, Default)]
pub struct Merged {
    /// The rows, by index.
    pub rows: Vec<SweepRow>,
    /// The lines, in the rows' order, each with its newline.
    pub jsonl: String,
    /// The files read.
    pub files: Vec<PathBuf>,
}

/// Reads the `runs.jsonl` of each shard (a file, or the folder holding it) and merges them in
/// grid order. The same run (index, scenario file, parameters and seed) in two places is
/// refused; runs of different grids may share an index and are kept side by side.
pub fn merge(shards: &[PathBuf]) -> Result<Merged, MergeError> {
    let mut lines: Vec<(SweepRow, String, String)> = Vec::new();
    let mut files = Vec::new();
    for shard in shards {
        let path = if shard.is_dir() {
            let p = shard.join("runs.jsonl");
            if !p.is_file() {
                return Err(MergeError::NoRuns(shard.clone()));
            }
            p
        } else {
            shard.clone()
        };
        let text = std::fs::read_to_string(&path).map_err(|source| MergeError::Read {
            path: path.clone(),
            source,
        })?;
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let row: SweepRow = serde_json::from_str(line).map_err(|e| MergeError::Line {
                path: path.clone(),
                line: i + 1,
                message: e.to_string(),
            })?;
            lines.push((
                row,
                format!("{}:{}", path.display(), i + 1),
                line.to_string(),
            ));
        }
        files.push(path);
    }
    let key = |r: &SweepRow| {
        (
            r.run.index,
            r.run.file.clone(),
            r.run.params.clone(),
            r.run.seed,
        )
    };
    // Stable: of two equal runs, the first given comes first.
    lines.sort_by_key(|(r, _, _)| key(r));
    for pair in lines.windows(2) {
        let ((a, at, _), (b, again, _)) = (&pair[0], &pair[1]);
        if key(a) == key(b) {
            return Err(MergeError::Duplicate {
                index: b.run.index,
                run: format!(
                    "{} {} seed {}",
                    b.run.file.display(),
                    b.run.params.join(" "),
                    b.run.seed
                ),
                first: at.clone(),
                second: again.clone(),
            });
        }
    }
    let mut merged = Merged {
        files,
        ..Merged::default()
    };
    for (row, _, line) in lines {
        merged.rows.push(row);
        merged.jsonl.push_str(&line);
        merged.jsonl.push('\n');
    }
    Ok(merged)
}

/// Runs `odoless sweep` or its subcommand.
pub fn run_cli(cli: &SweepCli) -> anyhow::Result<()> {
    match &cli.action {
        None => run(&cli.grid),
        Some(SweepAction::Merge(a)) => run_merge(a),
    }
}

/// Runs `odoless sweep merge`.
pub fn run_merge(args: &MergeArgs) -> anyhow::Result<()> {
    // The shards are read first: the output folder may be one of them.
    let merged = merge(&args.shards)?;
    let mut wrote = String::new();
    if let Some(out) = &args.out {
        crate::output::prepare_dir(out, &["runs.jsonl", "runs.csv"])?;
        let (jsonl, csv_path) = (out.join("runs.jsonl"), out.join("runs.csv"));
        crate::output::write(&jsonl, &merged.jsonl)?;
        crate::output::write(&csv_path, csv(&merged.rows))?;
        wrote = format!("; wrote {} and {}", jsonl.display(), csv_path.display());
    }
    outln!(
        "merged {} runs from {} files ({} failed to start){wrote}",
        merged.rows.len(),
        merged.files.len(),
        merged.rows.iter().filter(|r| r.error.is_some()).count(),
    )?;
    out!("{}", ranking(&merged.rows))?;
    Ok(())
}

fn run_one(run: &SweepRun) -> SweepResult {
    let mut sets = run.params.clone();
    sets.push(format!("seed={}", run.seed));
    let result = load_with_overrides(&run.file, &sets)
        .map_err(|e| e.to_string())
        .and_then(|s| {
            run_scenario(&s, &run.file, &mut |_| {})
                .map(|(r, _)| r)
                .map_err(|e| e.to_string())
        });
    let (report, error) = match result {
        Ok(r) => (Some(r), None),
        Err(e) => (None, Some(e)),
    };
    SweepResult {
        run: run.clone(),
        report,
        error,
    }
}

/// Runs the sweep.
pub fn run(args: &SweepArgs) -> anyhow::Result<()> {
    let all = grid(args)?;
    // Before the work: the folder must take the outputs, and holds none of an earlier sweep.
    crate::output::prepare_dir(&args.out, &["runs.jsonl", "runs.csv"])?;
    let total = all.len();
    let runs: Vec<SweepRun> = match &args.shard {
        Some(s) => {
            let (k, n) = parse_shard(s)?;
            all.into_iter().filter(|r| r.index % n == k - 1).collect()
        }
        None => all,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.unwrap_or(0))
        .build()
        .context("cannot start the worker threads")?;
    let bar = if crate::progress::on_terminal() {
        indicatif::ProgressBar::new(runs.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let finished = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<SweepResult> = pool.install(|| {
        runs.par_iter()
            .map(|r| {
                let out = run_one(r);
                bar.inc(1);
                let k = finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                crate::progress::Progress::done(format_args!(
                    "[{k}/{}] run {} ({} {} seed {}): {}",
                    runs.len(),
                    r.index,
                    r.file.display(),
                    r.params.join(" "),
                    r.seed,
                    out.verdict()
                ));
                out
            })
            .collect()
    });
    bar.finish_and_clear();
    let mut jsonl = String::new();
    for r in &results {
        jsonl.push_str(&serde_json::to_string(r)?);
        jsonl.push('\n');
    }
    let jsonl_path = args.out.join("runs.jsonl");
    crate::output::write(&jsonl_path, jsonl)?;
    let csv_path = args.out.join("runs.csv");
    let rows: Vec<SweepRow> = results.iter().map(SweepRow::from).collect();
    crate::output::write(&csv_path, csv(&rows))?;
    outln!(
        "ran {} of {total} runs ({} failed to start); wrote {} and {}",
        results.len(),
        results.iter().filter(|r| r.error.is_some()).count(),
        jsonl_path.display(),
        csv_path.display()
    )?;
    out!("{}", ranking(&rows))?;
    Ok(())
}

/// The runs as CSV, one header line.
pub fn csv(results: &[SweepRow]) -> String {
    let mut s = String::from(
        "index,scenario,params,seed,outcome,passed,goals_reached,ate_rmse_m,heading_rmse_deg,collisions,replans,sim_time_s,wall_time_s,error\n",
    );
    for r in results {
        let params = r.run.params.join(" ");
        match &r.report {
            Some(p) => {
                let _ = writeln!(
                    s,
                    "{},{},\"{}\",{},{},{},{},{:.5},{:.4},{},{},{:.3},{:.3},",
                    r.run.index,
                    p.scenario,
                    params,
                    r.run.seed,
                    p.outcome.as_str(),
                    p.passed,
                    p.goals_reached,
                    p.ate_rmse_m,
                    p.heading_rmse_deg,
                    p.collisions,
                    p.replans,
                    p.sim_time_s,
                    p.wall_time_s
                );
            }
            None => {
                let err = r.error.clone().unwrap_or_default().replace('"', "'");
                let _ = writeln!(
                    s,
                    "{},{},\"{}\",{},error,false,0,,,,,,,\"{err}\"",
                    r.run.index,
                    r.run.file.display(),
                    params,
                    r.run.seed
                );
            }
        }
    }
    s
}

/// `passed` of `runs` with its share, rounded down to 0.1 % so that a failed run never reads as
/// 100 %.
fn passed_cell(passed: usize, runs: usize) -> String {
    let permille = (passed * 1000).checked_div(runs).unwrap_or(0);
    format!("{passed}/{runs} ({}.{} %)", permille / 10, permille % 10)
}

/// Parameter sets ranked by success rate (expectations held), then mean ATE, then mean wall
/// time per run.
pub fn ranking(results: &[SweepRow]) -> String {
    #[derive(Default)]
    struct Agg {
        runs: usize,
        passed: usize,
        ate: f64,
        wall: f64,
    }
    let mut by_set: BTreeMap<String, Agg> = BTreeMap::new();
    for r in results {
        let key = if r.run.params.is_empty() {
            "(scenario defaults)".to_string()
        } else {
            r.run.params.join(" ")
        };
        let a = by_set.entry(key).or_default();
        a.runs += 1;
        if let Some(p) = &r.report {
            a.passed += usize::from(p.passed);
            a.ate += p.ate_rmse_m;
            a.wall += p.wall_time_s;
        } else {
            a.ate += f64::INFINITY;
        }
    }
    let mut rows: Vec<(String, usize, f64, f64, usize)> = by_set
        .into_iter()
        .map(|(k, a)| {
            let n = a.runs.max(1) as f64;
            (k, a.passed, a.ate / n, a.wall / n, a.runs)
        })
        .collect();
    // Success rate first (compared exactly, as passed₁·runs₂ against passed₂·runs₁).
    rows.sort_by(|a, b| {
        (b.1 * a.4)
            .cmp(&(a.1 * b.4))
            .then(a.2.total_cmp(&b.2))
            .then(a.3.total_cmp(&b.3))
    });
    let mut s = format!(
        "{:>4}  {:>16}  {:>9}  {:>8}  parameters\n",
        "rank", "passed", "ATE cm", "wall s"
    );
    for (i, (k, passed, ate, wall, n)) in rows.iter().enumerate() {
        let _ = writeln!(
            s,
            "{:>4}  {:>16}  {:>9.2}  {:>8.2}  {k}",
            i + 1,
            passed_cell(*passed, *n),
            ate * 100.0,
            wall,
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::{SweepArgs, grid, passed_cell};

    #[test]
    fn seeds_count_from_a_swept_seed() {
        let args = |params: &[&str]| SweepArgs {
            scenarios: vec!["scenarios/paper-arena.toml".into()],
            params: params.iter().map(|p| p.to_string()).collect(),
            seeds: 3,
            shard: None,
            jobs: None,
            out: "unused".into(),
        };
        let seeds = |params: &[&str]| -> Vec<u64> {
            grid(&args(params))
                .unwrap()
                .iter()
                .map(|r| r.seed)
                .collect()
        };
        // paper-arena.toml has seed = 1.
        assert_eq!(seeds(&[]), [1, 2, 3]);
        assert_eq!(seeds(&["seed=100,7"]), [100, 101, 102, 7, 8, 9]);
    }

    #[test]
    fn the_passed_column_never_rounds_a_failure_up_to_all() {
        assert_eq!(passed_cell(200, 200), "200/200 (100.0 %)");
        assert_eq!(passed_cell(199, 200), "199/200 (99.5 %)");
        assert_eq!(passed_cell(1999, 2000), "1999/2000 (99.9 %)");
        assert_eq!(passed_cell(2, 3), "2/3 (66.6 %)");
        assert_eq!(passed_cell(0, 0), "0/0 (0.0 %)");
    }
}
