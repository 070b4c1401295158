//! `odoless bench matcher`: the paper's brute-force scan matcher beside the fast exact one and
//! their variants, on one recorded set of simulated scans and one map.
//!
//! The scans come from the simulator driving the survey route through the paper arena
//! ([`record_survey`], also used by the SLAM acceptance tests); the map is the one the default
//! SLAM built from them. Every matcher then matches every scan against that map around the
//! previous scan's estimate (the paper's search centre). Brute force and fast exact see the
//! same points, guess and grid, so their optima must agree on every scan.

use crate::cli::bench::median_p90;
use crate::scenario::{load_sim, load_sim_or_default, scenario_name};
use anyhow::Context;
use odoless_robot::nalgebra::Point2;
use odoless_robot::{Drive, Laser, LaserSpec, Pose2, Scan, WheelCmd};
use odoless_sim::{ScanTruth, Sim};
use odoless_slam::Penalty;
use odoless_slam::brute_force::{WindowOptimum, brute_force_match};
use odoless_slam::fast::fast_match;
use odoless_slam::{ScoreGrid, ScoreKind, SearchWindow, Slam, SlamParams, filter_scan};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `odoless bench matcher`.
#[derive(clap::Args, Debug)]
pub struct MatcherBenchArgs {
    /// Scenario file (the arena the survey route is laid out for). Default: the paper arena
    /// (`scenarios/paper-arena.toml`), built in.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Number of scans to match (taken evenly from the recorded survey).
    #[arg(long, default_value_t = 200)]
    pub scans: usize,
    /// Scans on which the wide-window fast result is also checked against the wide brute force
    /// (about 5 s each).
    #[arg(long, default_value_t = 2)]
    pub wide_checks: usize,
    /// Seed of the simulation (default: the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// The survey route through the paper arena: waypoints (m) and the straight-run speed (m/s) of
/// the leg that ends there. It runs round the arena between the objects with at least 10 cm
/// of clearance, and ends with a full turn in place.
pub const SURVEY: [([f64; 2], f64); 11] = [
    ([1.0, 0.35], 0.3),
    ([0.2, 0.35], 0.5),
    ([0.18, 1.1], 0.4),
    ([0.62, 1.22], 0.3),
    ([0.8, 1.55], 0.3),
    ([1.35, 1.8], 0.4),
    ([1.85, 1.75], 0.5),
    ([1.85, 0.95], 0.5),
    ([1.85, 0.2], 0.3),
    ([1.0, 0.22], 0.5),
    ([1.0, 0.6], 0.4),
];

/// Skid-steer slip factor χ and track of the default robot, for turning in place.
const CHI_TRACK_M: f64 = 1.5 * 0.14;

/// A drive through the simulator: every scan with its truth.
pub struct Recording {
    /// The laser's parameters.
    pub spec: LaserSpec,
    /// The scans, in order.
    pub scans: Vec<Scan>,
    /// The simulator's truth for each scan.
    pub truth: Vec<ScanTruth>,
}

impl Recording {
    /// The true sensor pose at the start of scan `i`.
    pub fn true_pose(&self, i: usize) -> Pose2 {
        self.truth[i].pose_at_start()
    }
}

/// The wheel command that drives towards `target` from `pose` (the true pose: this is the test
/// harness, not the navigation): turn in place at up to 1 rad/s until facing it, then drive
/// straight at `speed_mps` with a gentle heading correction. `None` when it has arrived.
fn steer(pose: &Pose2, target: [f64; 2], speed_mps: f64, turning: &mut bool) -> Option<WheelCmd> {
    let (dx, dy) = (target[0] - pose.x(), target[1] - pose.y());
    let dist = dx.hypot(dy);
    if dist < 0.02 {
        return None;
    }
    let err = Pose2::new(0.0, 0.0, dy.atan2(dx) - pose.theta()).theta();
    if err.abs() > 0.3 {
        *turning = true;
    }
    if *turning && err.abs() < 0.02 {
        *turning = false;
    }
    let (v, w) = if *turning {
        (0.0, (3.0 * err).clamp(-1.0, 1.0))
    } else {
        (
            speed_mps.min(2.0 * dist + 0.05),
            (2.0 * err).clamp(-0.5, 0.5),
        )
    };
    let half = 0.5 * CHI_TRACK_M * w;
    Some(WheelCmd::new(v - half, v + half))
}

/// Drives the simulator along [`SURVEY`] and records up to `max_scans` scans (all of them when
/// `None`): straight runs at 0.3–0.5 m/s, turns in place at up to 1 rad/s, a final full turn.
pub fn record_survey(sim: &mut Sim, max_scans: Option<usize>) -> anyhow::Result<Recording> {
    let spec = sim.spec().clone();
    let mut rec = Recording {
        spec,
        scans: Vec::new(),
        truth: Vec::new(),
    };
    let limit = max_scans.unwrap_or(usize::MAX);
    let mut leg = 0;
    let mut turning = true;
    let mut spun_rad = 0.0;
    let spin_radps = 1.0;
    while rec.scans.len() < limit {
        let pose = sim.true_pose();
        let cmd = loop {
            if leg >= SURVEY.len() {
                break None;
            }
            let (target, speed) = SURVEY[leg];
            match steer(&pose, target, speed, &mut turning) {
                Some(c) => break Some(c),
                None => {
                    leg += 1;
                    turning = true;
                }
            }
        };
        let cmd = match cmd {
            Some(c) => c,
            None if spun_rad < std::f64::consts::TAU => {
                spun_rad += spin_radps * rec.spec.period_s();
                let half = 0.5 * CHI_TRACK_M * spin_radps;
                WheelCmd::new(-half, half)
            }
            None => break,
        };
        sim.command(cmd)?;
        let scan = sim.next_scan()?;
        rec.truth.push(sim.last_truth().clone());
        rec.scans.push(scan);
        if rec.scans.len() > 20_000 {
            anyhow::bail!("the survey route did not finish in 20000 scans (blocked?)");
        }
    }
    sim.stop()?;
    Ok(rec)
}

/// One matcher variant of the table.
struct Variant {
    name: &'static str,
    brute: bool,
    score: ScoreKind,
    stride: usize,
    wide: bool,
    /// The variant whose optimum this one must reproduce.
    reference: Option<usize>,
}

#[derive(Default)]
struct Figures {
    ms: Vec<f64>,
    lookups: Vec<f64>,
    results: Vec<WindowOptimum>,
    same: usize,
    compared: usize,
}

/// Runs the benchmark.
pub fn run(args: &MatcherBenchArgs) -> anyhow::Result<()> {
    let (_, mut sim) = load_sim_or_default(args.scenario.as_deref(), args.seed)?;
    let rec = record_survey(&mut sim, None).with_context(|| {
        format!(
            "{}: recording the survey",
            scenario_name(args.scenario.as_deref())
        )
    })?;

    // The map: what the default SLAM built along the whole survey; the guesses: its estimates.
    let params = SlamParams::default();
    let mut slam = Slam::new(params.clone(), rec.spec.clone(), rec.true_pose(0))?;
    let mut estimates = Vec::with_capacity(rec.scans.len());
    for s in &rec.scans {
        estimates.push(slam.update(s).pose);
    }
    let grid_for = |score| {
        ScoreGrid::build(
            slam.map(),
            &SlamParams {
                score,
                ..params.clone()
            },
        )
    };
    let binary = grid_for(ScoreKind::Binary);
    let likelihood = grid_for(ScoreKind::Likelihood);

    let variants = [
        Variant {
            name: "brute force, binary (paper), all points",
            brute: true,
            score: ScoreKind::Binary,
            stride: 1,
            wide: false,
            reference: None,
        },
        Variant {
            name: "brute force, binary (paper), every 20th",
            brute: true,
            score: ScoreKind::Binary,
            stride: 20,
            wide: false,
            reference: None,
        },
        Variant {
            name: "fast exact, binary, all points",
            brute: false,
            score: ScoreKind::Binary,
            stride: 1,
            wide: false,
            reference: Some(0),
        },
        Variant {
            name: "fast exact, binary, every 20th",
            brute: false,
            score: ScoreKind::Binary,
            stride: 20,
            wide: false,
            reference: Some(1),
        },
        Variant {
            name: "brute force, likelihood, all points",
            brute: true,
            score: ScoreKind::Likelihood,
            stride: 1,
            wide: false,
            reference: None,
        },
        Variant {
            name: "fast exact, likelihood, all points",
            brute: false,
            score: ScoreKind::Likelihood,
            stride: 1,
            wide: false,
            reference: Some(4),
        },
        Variant {
            name: "fast exact, likelihood, ±0.5 m/±20°",
            brute: false,
            score: ScoreKind::Likelihood,
            stride: 1,
            wide: true,
            reference: None,
        },
        Variant {
            name: "fast exact, binary, ±0.5 m/±20°",
            brute: false,
            score: ScoreKind::Binary,
            stride: 1,
            wide: true,
            reference: None,
        },
    ];
    let narrow = SearchWindow::from_params(&params);
    let wide = SearchWindow::wide_from_params(&params);

    // Scans evenly spread over the survey (not the first: it made the map's origin).
    let n = args.scans.clamp(1, rec.scans.len() - 1);
    let picks: Vec<usize> = (0..n).map(|k| 1 + k * (rec.scans.len() - 1) / n).collect();
    let mut figures: Vec<Figures> = variants.iter().map(|_| Figures::default()).collect();
    let mut points_per_scan = Vec::new();
    let mut wide_guesses = Vec::new();
    // The scans and guesses first; then each matcher in a pass of its own over all of them, as
    // it runs in the loop (interleaving the variants per scan let the brute force and the wide
    // window evict the fast matcher's working set between its calls, timing it cold).
    let mut scans_in = Vec::with_capacity(picks.len());
    for (k, &i) in picks.iter().enumerate() {
        let all: Vec<Point2<f64>> = filter_scan(&rec.scans[i], &rec.spec, &params)
            .points
            .iter()
            .map(|p| p.local)
            .collect();
        points_per_scan.push(all.len() as f64);
        let guess = estimates[i - 1];
        // Relocalisation: a guess up to 0.3 m and 15° off (deterministic spread).
        let (a, b) = (
            (k as f64 * 0.618_034).fract(),
            (k as f64 * 0.414_214).fract(),
        );
        let off = Pose2::new(
            0.3 * (2.0 * a - 1.0),
            0.3 * (2.0 * b - 1.0),
            (15f64 * (2.0 * b - 1.0)).to_radians(),
        );
        let wide_guess = Pose2::new(
            guess.x() + off.x(),
            guess.y() + off.y(),
            guess.theta() + off.theta(),
        );
        wide_guesses.push((all.clone(), wide_guess));
        scans_in.push((all, guess, wide_guess));
    }
    let per_variant = scans_in.len() as u64;
    let mut progress = crate::progress::Progress::new(
        "bench matcher",
        variants.len() as u64 * per_variant,
        "{prefix} [{bar:40}] {pos}/{len} matches {elapsed_precise} {msg}",
    );
    for (k, (v, f)) in variants.iter().zip(figures.iter_mut()).enumerate() {
        for (j, (all, guess, wide_guess)) in scans_in.iter().enumerate() {
            progress.set(k as u64 * per_variant + j as u64 + 1, || v.name.to_string());
            let pts: Vec<Point2<f64>> = all.iter().step_by(v.stride).copied().collect();
            let grid = if v.score == ScoreKind::Binary {
                &binary
            } else {
                &likelihood
            };
            let (window, centre) = if v.wide {
                (&wide, *wide_guess)
            } else {
                (&narrow, *guess)
            };
            let t = Instant::now();
            let r = if v.brute {
                brute_force_match(grid, &pts, &centre, window, &Penalty::default())
            } else {
                fast_match(grid, &pts, &centre, window, &Penalty::default(), None, None)
            };
            f.ms.push(t.elapsed().as_secs_f64() * 1e3);
            f.lookups.push(r.lookups as f64);
            f.results.push(r);
        }
    }
    progress.finish("done".to_string());
    for k in 0..scans_in.len() {
        for j in 0..variants.len() {
            if let Some(r) = variants[j].reference {
                let (a, b) = (figures[j].results[k], figures[r].results[k]);
                figures[j].compared += 1;
                figures[j].same += usize::from((a.score, a.z) == (b.score, b.z));
            }
        }
    }

    // A few wide-window results against the wide brute force.
    let (mut wide_same, mut wide_compared) = (0usize, 0usize);
    let wide_idx = variants.iter().position(|v| v.wide).unwrap_or(0);
    for (k, (pts, g)) in wide_guesses.iter().enumerate().take(args.wide_checks) {
        let b = brute_force_match(&likelihood, pts, g, &wide, &Penalty::default());
        let f = figures[wide_idx].results[k];
        wide_compared += 1;
        wide_same += usize::from((b.score, b.z) == (f.score, f.z));
    }

    let stats: Vec<(f64, f64, f64)> = figures
        .iter_mut()
        .map(|f| {
            let (med, p90) = median_p90(&mut f.ms);
            let lookups = f.lookups.iter().sum::<f64>() / f.lookups.len().max(1) as f64;
            (med, p90, lookups)
        })
        .collect();
    let (points_median, _) = median_p90(&mut points_per_scan);
    let brute_ms = stats[4].0;
    let fast_ms = stats[5].0;
    let fraction = |j: usize| figures[j].same as f64 / figures[j].compared.max(1) as f64;
    let same_all = [2usize, 3, 5]
        .iter()
        .map(|&j| figures[j].same)
        .sum::<usize>() as f64
        / [2usize, 3, 5]
            .iter()
            .map(|&j| figures[j].compared)
            .sum::<usize>()
            .max(1) as f64;

    if args.json {
        let rows: Vec<serde_json::Value> = variants
            .iter()
            .zip(&stats)
            .enumerate()
            .map(|(j, (v, s))| {
                serde_json::json!({
                    "name": v.name, "ms_median": s.0, "ms_p90": s.1, "lookups_per_scan": s.2,
                    "same_optimum_fraction": v.reference.map(|_| fraction(j)),
                })
            })
            .collect();
        let out = serde_json::json!({
            "scans": n,
            "recorded_scans": rec.scans.len(),
            "points_per_scan_median": points_median,
            "window_poses": narrow.len(),
            "score": "likelihood",
            "brute_force_ms_median": brute_ms,
            "fast_ms_median": fast_ms,
            "speedup": brute_ms / fast_ms.max(1e-12),
            "same_optimum_fraction": same_all,
            "brute_force_binary_ms_median": stats[0].0,
            "fast_binary_ms_median": stats[2].0,
            "speedup_binary": stats[0].0 / stats[2].0.max(1e-12),
            "wide_window_ms_median": stats[6].0,
            "wide_window_ms_p90": stats[6].1,
            "wide_window_binary_ms_median": stats[7].0,
            "wide_same_optimum": { "same": wide_same, "checked": wide_compared },
            "variants": rows,
        });
        outln!("{out}")?;
        return Ok(());
    }
    outln!(
        "{} scans of {} recorded on the survey of {}; median {} valid points per scan; window {} poses (wide {})",
        n,
        rec.scans.len(),
        scenario_name(args.scenario.as_deref()),
        points_median,
        narrow.len(),
        wide.len()
    )?;
    outln!(
        "{:<42} {:>10} {:>10} {:>14} {:>10}",
        "matcher",
        "median ms",
        "p90 ms",
        "lookups/scan",
        "same opt."
    )?;
    for (j, (v, s)) in variants.iter().zip(&stats).enumerate() {
        let same = v
            .reference
            .map_or("-".to_string(), |_| format!("{:.1} %", 100.0 * fraction(j)));
        outln!(
            "{:<42} {:>10.3} {:>10.3} {:>14.0} {:>10}",
            v.name,
            s.0,
            s.1,
            s.2,
            same
        )?;
    }
    outln!(
        "speedup fast/brute (likelihood, all points): {:.1}×; binary: {:.1}×; wide window checked against brute force: {}/{} same",
        brute_ms / fast_ms.max(1e-12),
        stats[0].0 / stats[2].0.max(1e-12),
        wide_same,
        wide_compared
    )?;
    Ok(())
}

/// Loads the scenario and records the full survey (for tests).
pub fn record_scenario_survey(path: &Path, seed: Option<u64>) -> anyhow::Result<Recording> {
    let (_, mut sim) = load_sim(path, seed)?;
    record_survey(&mut sim, None)
}
