//! `run_scenario()`: one scenario in the simulator, closed loop, measured against the truth.
//! The CLI (`odoless run`), the test suite and the parameter sweeps all call it.

use crate::animation::{Animation, Moment};
use crate::nav::{NavConfig, Navigator, Outcome, Profiler, Stage};
use crate::scenario::report::{Check, RunReport, StageTimes};
use crate::scenario::{Scenario, ScenarioError};
use odoless_planner::follower::SkidSteerLimits;
use odoless_robot::nalgebra::Point2;
use odoless_robot::{Laser, Pose2};
use odoless_sim::Sim;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Why a scenario could not be run at all (as opposed to a run that failed its expectations).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario file or an override is bad.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The simulator refused the world.
    #[error("{path}: {source}")]
    Sim {
        /// The scenario file.
        path: PathBuf,
        /// What the simulator said.
        #[source]
        source: odoless_sim::SimError,
    },
    /// The loop refused its parameters.
    #[error("{path}: {message}")]
    Nav {
        /// The scenario file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An output file could not be written.
    #[error("cannot write {path}: {message}")]
    Output {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Loads a scenario and applies `key=value` overrides by dotted path (`slam.window_linear_m`).
/// A value is read as TOML (numbers, booleans, arrays, quoted strings) or else as a bare string.
pub fn load_with_overrides(path: &Path, sets: &[String]) -> Result<Scenario, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    with_overrides(&text, path, sets)
}

/// [`load_with_overrides`] on a scenario's text (`path` names it in errors): what a built-in
/// scenario takes its overrides by.
pub fn with_overrides(text: &str, path: &Path, sets: &[String]) -> Result<Scenario, ScenarioError> {
    if sets.is_empty() {
        return Scenario::from_toml(text, path);
    }
    // Check the file itself first, so its errors carry its own line numbers.
    Scenario::from_toml(text, path)?;
    let mut doc: toml::Table = toml::from_str(text).map_err(|e| ScenarioError::Invalid {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    // Apply one override at a time, so an error names the override that caused it.
    let mut scenario = None;
    for set in sets {
        apply_override(&mut doc, set).map_err(|message| ScenarioError::Invalid {
            path: path.to_path_buf(),
            message,
        })?;
        let merged = toml::to_string(&doc).map_err(|e| ScenarioError::Invalid {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let parsed = Scenario::from_toml(&merged, path).map_err(|e| {
            let message = match e {
                ScenarioError::Parse { message, .. } | ScenarioError::Invalid { message, .. } => {
                    message
                }
                other => other.to_string(),
            };
            ScenarioError::Invalid {
                path: path.to_path_buf(),
                message: format!("--set {set}: {message}"),
            }
        })?;
        scenario = Some(parsed);
    }
    scenario.ok_or_else(|| ScenarioError::Invalid {
        path: path.to_path_buf(),
        message: "no overrides".into(),
    })
}

/// Applies one `a.b.c=value` to a TOML table.
pub fn apply_override(doc: &mut toml::Table, set: &str) -> Result<(), String> {
    let (key, value) = set
        .split_once('=')
        .ok_or_else(|| format!("--set {set:?}: expected key=value"))?;
    let key = key.trim();
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(format!("--set {set:?}: empty key part"));
    }
    let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {}", value.trim()))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.trim().to_string()));
    let mut table = doc;
    for p in &parts[..parts.len() - 1] {
        table = table
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| format!("--set {key}: `{p}` is not a table"))?;
    }
    table.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

/// Per-stage wall-clock accumulator.
#[derive(Default)]
struct WallProfiler {
    started: BTreeMap<Stage, Instant>,
    total_s: BTreeMap<Stage, f64>,
}

impl Profiler for WallProfiler {
    fn begin(&mut self, stage: Stage) {
        self.started.insert(stage, Instant::now());
    }
    fn end(&mut self, stage: Stage) {
        if let Some(t) = self.started.remove(&stage) {
            *self.total_s.entry(stage).or_default() += t.elapsed().as_secs_f64();
        }
    }
}

/// Everything a run leaves behind besides the report: for pictures and recordings.
pub struct RunArtifacts {
    /// The snapshots of `run.gif`, when asked for.
    pub animation: Option<Animation>,
    /// The navigator at the end (map, occupancy, last plan).
    pub navigator: Navigator,
    /// The simulator at the end.
    pub sim: Sim,
    /// True pose at each scan's first step.
    pub truth: Vec<(f64, Pose2)>,
    /// Estimated pose of each scan.
    pub estimate: Vec<(f64, Pose2)>,
    /// The goals.
    pub goals: Vec<Point2<f64>>,
}

/// Builds the loop's configuration from a scenario.
pub fn nav_config(s: &Scenario) -> NavConfig {
    let mut nav = s.nav.clone();
    if nav.area_m.is_none() {
        nav.area_m = Some([0.0, 0.0, s.world.arena.width_m, s.world.arena.height_m]);
    }
    let mut planner = s.planner.clone();
    planner.seed = planner.seed.wrapping_add(s.seed);
    NavConfig {
        nav,
        slam: s.slam.clone(),
        planner,
        follower: s.follower.clone(),
        limits: SkidSteerLimits {
            track_m: s.robot.track_m,
            slip: s.robot.slip,
            max_wheel_speed_mps: s.robot.max_wheel_speed_mps,
            max_wheel_accel_mps2: s.robot.max_wheel_accel_mps2,
        },
        footprint_m: s.robot.footprint_m,
        time_limit_s: s.time_limit_s,
        start: Pose2::new(
            s.robot.start[0],
            s.robot.start[1],
            s.robot.start[2].to_radians(),
        ),
        goals: s
            .goals
            .iter()
            .map(|g| {
                let tol = g.tolerance_m.unwrap_or(s.nav.goal_tolerance_m);
                (Point2::new(g.position_m[0], g.position_m[1]), tol)
            })
            .collect(),
    }
}

/// Runs one scenario closed loop in the simulator and measures it against the truth.
/// `progress` is called once per scan with the simulated time.
pub fn run_scenario(
    scenario: &Scenario,
    path: &Path,
    progress: &mut dyn FnMut(f64),
) -> Result<(RunReport, RunArtifacts), RunError> {
    run_scenario_recorded(scenario, path, progress, None)
}

/// [`run_scenario`], handing the scans, wheel commands, estimated and true poses, the map (when
/// the sink finds it due, and at the end) and the loop's state after each scan to `recorder`
/// when one is given: a [`crate::logs::record::Recorder`], the live view, or both
/// ([`crate::logs::sink::Sinks`]).
pub fn run_scenario_recorded(
    scenario: &Scenario,
    path: &Path,
    progress: &mut dyn FnMut(f64),
    recorder: Option<&mut dyn crate::logs::sink::RunSink>,
) -> Result<(RunReport, RunArtifacts), RunError> {
    run_scenario_with(scenario, path, progress, recorder, false)
}

/// [`run_scenario_recorded`], and with `animate` a snapshot every few scans for `run.gif`
/// ([`crate::animation`]) in the artifacts.
pub fn run_scenario_with(
    scenario: &Scenario,
    path: &Path,
    progress: &mut dyn FnMut(f64),
    mut recorder: Option<&mut dyn crate::logs::sink::RunSink>,
    animate: bool,
) -> Result<(RunReport, RunArtifacts), RunError> {
    let wall = Instant::now();
    let mut sim =
        Sim::new(&scenario.sim_config(), scenario.seed).map_err(|source| RunError::Sim {
            path: path.to_path_buf(),
            source,
        })?;
    let mut nav =
        Navigator::new(nav_config(scenario), sim.spec().clone()).map_err(|e| RunError::Nav {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    if let Some(rec) = recorder.as_deref_mut() {
        rec.setup(&crate::logs::record::Setup {
            start: scenario.robot.start,
            slam: scenario.slam.clone(),
        })
        .map_err(|e| RunError::Output {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    }
    let mut profiler = WallProfiler::default();
    let mut animation =
        animate.then(|| Animation::new(sim.spec().period_s(), scenario.robot.footprint_m));
    let mut truth = Vec::new();
    let mut estimate = Vec::new();
    let mut min_clearance = f64::INFINITY;
    let mut driven_m = 0.0;
    let mut last_true: Option<Pose2> = None;
    let (outcome, message) = loop {
        let info = match recorder.as_deref_mut() {
            Some(rec) => nav.step(
                &mut crate::logs::record::Recording::new(&mut sim, rec),
                &mut profiler,
            ),
            None => nav.step(&mut sim, &mut profiler),
        };
        let t = sim.last_truth();
        if let Some(rec) = recorder.as_deref_mut() {
            let recorded = rec
                .estimate(info.estimate.stamp_s, &info.estimate.pose)
                .and_then(|()| rec.truth(t.stamp_s, &t.pose_at_start()))
                .and_then(|()| rec.map_if_due(info.estimate.stamp_s, nav.slam().map()))
                .and_then(|()| rec.navigation(info.estimate.stamp_s, &nav));
            if let Err(e) = recorded {
                return Err(RunError::Output {
                    path: path.to_path_buf(),
                    message: e.to_string(),
                });
            }
        }
        truth.push((t.stamp_s, t.pose_at_start()));
        estimate.push((info.estimate.stamp_s, info.estimate.pose));
        if let Some(a) = animation.as_mut()
            && a.due()
        {
            a.snapshot(Moment {
                stamp_s: t.stamp_s,
                trail_len: truth.len(),
                truth: t.pose_at_start(),
                map: nav.slam().map(),
                scan_m: &true_scan_points(&sim),
                path: nav.path(),
                movers: movers_present(&sim),
            });
        }
        let now = sim.true_pose();
        if let Some(p) = last_true {
            driven_m += p.distance_m(&now);
        }
        last_true = Some(now);
        min_clearance = min_clearance.min(sim.clearance_m());
        progress(sim.time_s());
        if let Some(o) = info.finished {
            break (o, info.message.unwrap_or_default());
        }
        // The robot moving into something ends the run; a mover striking the robot while it
        // stands still does not (no planner can prevent it): it is counted apart.
        let c = sim.contacts();
        if c.events > c.events_while_still {
            use odoless_robot::Drive;
            let _ = sim.stop();
            break (Outcome::Collision, format!("touched an obstacle at {now}"));
        }
    };
    // The map as the run left it, stamped with its last scan.
    if let (Some(rec), Some(last)) = (recorder, nav.slam().trajectory().last()) {
        rec.final_map(last.stamp_s, nav.slam().map())
            .map_err(|e| RunError::Output {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
    }
    nav.slam_mut().finish_loop_closure();
    let wall_s = wall.elapsed().as_secs_f64();
    let errors = trajectory_errors(&truth, &estimate);
    // With loop closure: the optimised trajectory's error beside the local SLAM's.
    let global = nav.slam().global_trajectory();
    let optimised = (nav.slam().loop_closure_stats().is_some() && global.len() == estimate.len())
        .then(|| {
            let g: Vec<(f64, Pose2)> = global.iter().map(|t| (t.stamp_s, t.pose)).collect();
            trajectory_errors(&truth, &g)
        });
    let stats = nav.stats().clone();
    let scans = stats.scans.max(1) as f64;
    // The simulator's clock sums physics steps: to the nanosecond, 14.075 rather than
    // 14.0750000000008.
    let sim_time_s = (sim.time_s() * 1e9).round() / 1e9;
    let stage = |s: Stage| profiler.total_s.get(&s).copied().unwrap_or(0.0) * 1e3 / scans;
    let mut report = RunReport {
        scenario: scenario.name.clone(),
        file: path.display().to_string(),
        seed: scenario.seed,
        outcome,
        message,
        goals_reached: stats.goals_reached,
        goals_total: scenario.goals.len(),
        sim_time_s,
        wall_time_s: wall_s,
        realtime_factor: sim_time_s / wall_s.max(1e-9),
        collisions: sim.contacts().events - sim.contacts().events_while_still,
        struck_while_still: sim.contacts().events_while_still,
        replans: stats.replans,
        map_corrections: stats.map_corrections,
        movers_tracked: stats.movers_tracked,
        mover_tracks: nav.mover_tracks().to_vec(),
        yields: stats.yields,
        mover_replans: stats.mover_replans,
        evasions: stats.evasions,
        plans: stats.plans,
        path_length_m: driven_m,
        min_clearance_m: if min_clearance.is_finite() {
            min_clearance
        } else {
            0.0
        },
        ate_rmse_m: errors.ate_rmse_m,
        ate_max_m: errors.ate_max_m,
        optimised_ate_rmse_m: optimised.map(|e| e.ate_rmse_m),
        loop_closure: nav.slam().loop_closure_stats(),
        heading_rmse_deg: errors.heading_rmse_rad.to_degrees(),
        scans: stats.scans,
        uncertain_scans: stats.uncertain_scans,
        first_window_scans: stats.first_window_scans,
        tracked_scans: stats.tracked_scans,
        stage_ms_per_scan: StageTimes {
            scan: stage(Stage::Scan),
            slam: stage(Stage::Slam),
            occupancy: stage(Stage::Occupancy),
            movers: stage(Stage::Movers),
            plan: stage(Stage::Plan),
            follow: stage(Stage::Follow),
        },
        checks: Vec::new(),
        passed: false,
        known_failure: scenario.expect.known_failure.clone(),
        map_png: None,
    };
    report.checks = check_expectations(scenario, &report);
    report.passed = report.checks.iter().all(|c| c.ok);
    Ok((
        report,
        RunArtifacts {
            navigator: nav,
            sim,
            animation,
            truth,
            estimate,
            goals: scenario
                .goals
                .iter()
                .map(|g| Point2::new(g.position_m[0], g.position_m[1]))
                .collect(),
        },
    ))
}

/// How far an estimated trajectory is from the truth, compared pose by pose (same frame, no
/// alignment: in simulation the map frame is the world frame).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrajectoryErrors {
    /// Absolute trajectory error, RMSE, m.
    pub ate_rmse_m: f64,
    /// Absolute trajectory error, max, m.
    pub ate_max_m: f64,
    /// Heading error, RMSE, rad.
    pub heading_rmse_rad: f64,
    /// Heading error, max, rad.
    pub heading_max_rad: f64,
}

/// The errors of `estimate` against `truth`, pose `i` against pose `i`.
pub fn trajectory_errors(truth: &[(f64, Pose2)], estimate: &[(f64, Pose2)]) -> TrajectoryErrors {
    let n = truth.len().min(estimate.len());
    if n == 0 {
        return TrajectoryErrors::default();
    }
    let mut e = TrajectoryErrors::default();
    let (mut se, mut sh) = (0.0, 0.0);
    for (t, p) in truth.iter().zip(estimate).take(n) {
        let d = t.1.distance_m(&p.1);
        let h = t.1.heading_error_rad(&p.1);
        se += d * d;
        sh += h * h;
        e.ate_max_m = e.ate_max_m.max(d);
        e.heading_max_rad = e.heading_max_rad.max(h);
    }
    e.ate_rmse_m = (se / n as f64).sqrt();
    e.heading_rmse_rad = (sh / n as f64).sqrt();
    e
}

/// Compares a run with its scenario's expectations.
pub fn check_expectations(s: &Scenario, r: &RunReport) -> Vec<Check> {
    let e = &s.expect;
    let mut checks = vec![Check::new(
        "outcome",
        r.outcome == e.outcome,
        format!("{} (expected {})", r.outcome.as_str(), e.outcome.as_str()),
    )];
    let goals = e.goals_reached.unwrap_or(if e.outcome == Outcome::Reached {
        s.goals.len()
    } else {
        0
    });
    checks.push(Check::new(
        "goals_reached",
        r.goals_reached >= goals,
        format!(
            "{} of {} (expected ≥ {goals})",
            r.goals_reached, r.goals_total
        ),
    ));
    checks.push(Check::new(
        "collisions",
        r.collisions <= e.max_collisions,
        format!("{} (allowed {})", r.collisions, e.max_collisions),
    ));
    if let Some(b) = e.max_ate_rmse_m {
        checks.push(Check::new(
            "ate_rmse_m",
            r.ate_rmse_m <= b,
            format!("{:.4} m (bound {b} m)", r.ate_rmse_m),
        ));
    }
    if let Some(b) = e.max_heading_rmse_deg {
        checks.push(Check::new(
            "heading_rmse_deg",
            r.heading_rmse_deg <= b,
            format!("{:.3}° (bound {b}°)", r.heading_rmse_deg),
        ));
    }
    if let Some(b) = e.min_clearance_m {
        checks.push(Check::new(
            "min_clearance_m",
            r.min_clearance_m >= b,
            format!("{:.4} m (at least {b} m)", r.min_clearance_m),
        ));
    }
    if e.min_replans > 0 {
        checks.push(Check::new(
            "replans",
            r.replans >= e.min_replans,
            format!("{} (at least {})", r.replans, e.min_replans),
        ));
    }
    if let Some(b) = e.max_sim_time_s {
        checks.push(Check::new(
            "sim_time_s",
            r.sim_time_s <= b,
            format!("{:.2} s (at most {b} s)", r.sim_time_s),
        ));
    }
    checks
}

/// The last scan's true ranges as points in the world (for the animation: what the laser saw).
fn true_scan_points(sim: &Sim) -> Vec<Point2<f64>> {
    let spec = sim.spec();
    let truth = sim.last_truth();
    let pose = truth.pose_at_start();
    truth
        .true_ranges_mm
        .iter()
        .enumerate()
        .filter(|(_, r)| **r >= spec.dmin_mm && **r < spec.dmax_mm)
        .map(|(i, r)| {
            let a = spec.angle_rad(spec.amin + i as u32);
            let r_m = f64::from(*r) / 1000.0;
            pose.transform_point(&Point2::new(r_m * a.cos(), r_m * a.sin()))
        })
        .collect()
}

/// Centre and radius of each mover in the world now, m.
fn movers_present(sim: &Sim) -> Vec<[f64; 3]> {
    sim.mover_positions()
        .iter()
        .zip(&sim.config().world.movers)
        .filter_map(|(p, m)| p.map(|p| [p[0], p[1], m.radius_m]))
        .collect()
}
