//! `odoless bench planner`: the planners of issue 4 on any maps with their JSON sidecars (the
//! three benchmark maps of `../shared/maps/`, see `../shared/data/README.md`, among others).
//! No OMPL figures are printed beside them: the reference numbers of `../shared/data/README.md`
//! were measured on another machine and do not reproduce here.
//!
//! Per map × planner and over `--seeds` seeds: success rate, median and p90 search time, median
//! smoothing time, median raw and smoothed length, and the fraction of runs whose raw and
//! smoothed paths pass the independent brute-force check (`odoless_planner::audit`). The maps are
//! already inflated, so the matrix is built with no further safety zone; building it (and its
//! free regions) is timed once per map as setup, like OMPL's space setup, and not counted in
//! the planning time. The planner parameters are the library defaults (step 0.2 × the map
//! diagonal, as OMPL's default range) except for the iteration limit.

use crate::cli::bench::median_p90;
use anyhow::bail;
use odoless_planner::audit::path_is_exactly_free;
use odoless_planner::{
    Occupancy, Planner, PlannerParams, load_map, path_length, search, smooth_result,
};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `odoless bench planner`.
#[derive(clap::Args, Debug)]
pub struct PlannerBenchArgs {
    /// Maps: PGM files with their JSON sidecars (start and goal), or folders of them (every
    /// `*.pgm` inside but the uninflated `*.raw.pgm` twins, in name order), e.g.
    /// `../shared/maps`.
    #[arg(required = true)]
    pub maps: Vec<PathBuf>,
    /// Seeds per map and planner.
    #[arg(long, default_value_t = 50)]
    pub seeds: u64,
    /// Iteration limit per plan (the library default is the paper's 500, too few for the 20 m
    /// office map).
    #[arg(long, default_value_t = 100_000)]
    pub max_iterations: u32,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// The PGM files of `paths`: each file as given, each folder's `*.pgm` in name order but the
/// uninflated twins of inflated maps (`NAME.raw.pgm` beside `NAME.pgm`).
fn map_files(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    use crate::inputs::{expand_folders, has_extension};
    let map = |f: &Path| has_extension(f, "pgm") && !f.to_string_lossy().ends_with(".raw.pgm");
    Ok(expand_folders(paths, map, "*.pgm map")?)
}

/// One map × planner row.
#[derive(Debug, Serialize)]
struct Row {
    map: String,
    planner: String,
    seeds: u64,
    success_rate: f64,
    plan_ms_median: f64,
    plan_ms_p90: f64,
    smooth_ms_median: f64,
    total_ms_median: f64,
    iterations_median: f64,
    raw_length_m_median: f64,
    smoothed_length_m_median: f64,
    exact_valid_fraction: f64,
    setup_ms: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    max_iterations: u32,
    results: Vec<Row>,
}

/// Runs the benchmark.
pub fn run(args: &PlannerBenchArgs) -> anyhow::Result<()> {
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let mut results = Vec::new();
    for path in map_files(&args.maps)? {
        let map = load_map(&path)?;
        let name = path
            .file_stem()
            .map_or("map".into(), |s| s.to_string_lossy().to_string());
        let (Some(start), Some(goal)) = (map.start, map.goal) else {
            bail!("{}: the sidecar gives no start and goal", path.display());
        };
        let t = Instant::now();
        let occ = Occupancy::from_blocked_cells(map.geometry, &map.blocked, 0.0)?;
        std::hint::black_box(occ.components());
        let setup_ms = t.elapsed().as_secs_f64() * 1e3;
        for planner in Planner::ALL {
            let base = PlannerParams {
                planner,
                max_iterations: args.max_iterations,
                ..Default::default()
            };
            // One untimed warm-up run (caches, allocator).
            std::hint::black_box(search(&occ, start, goal, &base).ok());
            let mut plan_ms = Vec::new();
            let mut smooth_ms = Vec::new();
            let mut total_ms = Vec::new();
            let mut iterations = Vec::new();
            let mut raw_m = Vec::new();
            let mut smooth_m = Vec::new();
            let mut valid = 0usize;
            for seed in 0..args.seeds {
                let params = PlannerParams {
                    seed,
                    ..base.clone()
                };
                let t = Instant::now();
                let found = search(&occ, start, goal, &params);
                let t_plan = t.elapsed().as_secs_f64() * 1e3;
                let Ok(found) = found else { continue };
                let t = Instant::now();
                let smoothed = smooth_result(&occ, &found, &params);
                let t_smooth = t.elapsed().as_secs_f64() * 1e3;
                plan_ms.push(t_plan);
                smooth_ms.push(t_smooth);
                total_ms.push(t_plan + t_smooth);
                iterations.push(f64::from(found.iterations));
                raw_m.push(path_length(&found.path));
                smooth_m.push(path_length(&smoothed));
                if path_is_exactly_free(&occ, &found.path) && path_is_exactly_free(&occ, &smoothed)
                {
                    valid += 1;
                }
            }
            let successes = plan_ms.len();
            let (plan_med, plan_p90) = median_p90(&mut plan_ms);
            let smoothed_med = median_p90(&mut smooth_m).0;
            results.push(Row {
                map: name.clone(),
                planner: planner.name().to_string(),
                seeds: args.seeds,
                success_rate: successes as f64 / args.seeds as f64,
                plan_ms_median: plan_med,
                plan_ms_p90: plan_p90,
                smooth_ms_median: median_p90(&mut smooth_ms).0,
                total_ms_median: median_p90(&mut total_ms).0,
                iterations_median: median_p90(&mut iterations).0,
                raw_length_m_median: median_p90(&mut raw_m).0,
                smoothed_length_m_median: smoothed_med,
                exact_valid_fraction: if successes == 0 {
                    0.0
                } else {
                    valid as f64 / successes as f64
                },
                setup_ms,
            });
        }
    }
    let report = Report {
        max_iterations: args.max_iterations,
        results,
    };
    if args.json {
        outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        print_table(&report)?;
    }
    Ok(())
}

fn print_table(report: &Report) -> std::io::Result<()> {
    outln!(
        "planner benchmark: {} seeds per row, iteration limit {}, release build on this machine",
        report.results.first().map_or(0, |r| r.seeds),
        report.max_iterations
    )?;
    outln!(
        "{:<11} {:<12} {:>7} {:>9} {:>9} {:>9} {:>8} {:>8} {:>6}",
        "map",
        "planner",
        "success",
        "plan ms",
        "p90 ms",
        "smooth ms",
        "raw m",
        "smooth m",
        "exact"
    )?;
    for r in &report.results {
        outln!(
            "{:<11} {:<12} {:>6.0}% {:>9.4} {:>9.4} {:>9.3} {:>8.3} {:>8.3} {:>5.0}%",
            r.map,
            r.planner,
            100.0 * r.success_rate,
            r.plan_ms_median,
            r.plan_ms_p90,
            r.smooth_ms_median,
            r.raw_length_m_median,
            r.smoothed_length_m_median,
            100.0 * r.exact_valid_fraction
        )?;
    }
    outln!(
        "plan ms: search only (median, p90); smooth ms: shortcut + corner cutting; exact: raw and \
         smoothed paths pass the brute-force cell check. No OMPL reference: figures from another \
         machine do not reproduce here, so none are printed. Setup (matrix + free regions) per \
         map: {}",
        report
            .results
            .iter()
            .step_by(Planner::ALL.len())
            .map(|r| format!("{} {:.2} ms", r.map, r.setup_ms))
            .collect::<Vec<_>>()
            .join(", ")
    )
}
