//! What a run writes: `report.json`, `config.toml`, `map.png`, `map.pgm` + `map.yaml`,
//! `trajectory.tum` + `truth.tum`, and the JUnit XML of a suite.

use crate::eval::{StampedPose, write_tum_file};
use crate::nav::{Navigator, Outcome};
use crate::output::{self, OutputError};
use crate::picture::{Bounds, Canvas, Figure, Swatch, colour};
use crate::scenario::Scenario;
use crate::scenario::run::RunArtifacts;
use odoless_planner::CellClass;
use odoless_robot::nalgebra::Point2;
use odoless_robot::{Cell, Pose2};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// Mean wall-clock milliseconds per scan of each stage of the loop.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct StageTimes {
    /// Scan (simulation: physics and ray casts).
    pub scan: f64,
    /// SLAM update.
    pub slam: f64,
    /// Occupancy update.
    pub occupancy: f64,
    /// Moving obstacles: detection, tracking and keeping them out of the SLAM's scan.
    pub movers: f64,
    /// Planning and path checks.
    pub plan: f64,
    /// Following and commanding.
    pub follow: f64,
}

impl StageTimes {
    /// The stages in the loop's order: scan, SLAM, occupancy, movers, plan, follow.
    pub fn values(&self) -> [f64; 6] {
        [
            self.scan,
            self.slam,
            self.occupancy,
            self.movers,
            self.plan,
            self.follow,
        ]
    }

    /// The inverse of [`Self::values`].
    pub fn from_values([scan, slam, occupancy, movers, plan, follow]: [f64; 6]) -> Self {
        Self {
            scan,
            slam,
            occupancy,
            movers,
            plan,
            follow,
        }
    }
}

/// One expectation and whether it held.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Check {
    /// What was checked.
    pub name: String,
    /// Whether it held.
    pub ok: bool,
    /// The measured value against the expectation.
    pub detail: String,
}

impl Check {
    /// A check result.
    pub fn new(name: &str, ok: bool, detail: String) -> Self {
        Self {
            name: name.to_string(),
            ok,
            detail,
        }
    }
}

/// The report of one run (`report.json`).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RunReport {
    /// Scenario name.
    pub scenario: String,
    /// Scenario file.
    pub file: String,
    /// Seed.
    pub seed: u64,
    /// How the run ended.
    pub outcome: Outcome,
    /// Why, for people.
    pub message: String,
    /// Goals reached.
    pub goals_reached: usize,
    /// Goals in the scenario.
    pub goals_total: usize,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall time, s.
    pub wall_time_s: f64,
    /// Simulated seconds per wall second.
    pub realtime_factor: f64,
    /// Contacts that began while the robot moved (it drove into something).
    pub collisions: u64,
    /// Contacts that began while the robot stood still (a mover struck it).
    pub struck_while_still: u64,
    /// Plans made because the path became blocked.
    pub replans: u64,
    /// Loop-closure optimisations the robot moved into (0 without loop closure).
    pub map_corrections: u64,
    /// Movers the loop tracked (confirmed tracks).
    pub movers_tracked: u64,
    /// Their tracks as the loop saw them: `[stamp_s, x_m, y_m]` every 0.25 s, map frame.
    pub mover_tracks: Vec<crate::nav::MoverTrack>,
    /// Scans on which the robot waited for a mover to pass.
    pub yields: u64,
    /// Plans made around movers' predicted motion.
    pub mover_replans: u64,
    /// Times the robot stepped out of the way of a mover coming towards it.
    pub evasions: u64,
    /// Plans made in all.
    pub plans: u64,
    /// Distance the robot actually drove, m.
    pub path_length_m: f64,
    /// Smallest true distance between the footprint and an obstacle, m.
    pub min_clearance_m: f64,
    /// SLAM absolute trajectory error against the truth, RMSE, m.
    pub ate_rmse_m: f64,
    /// SLAM absolute trajectory error, max, m.
    pub ate_max_m: f64,
    /// With loop closure (`slam.loop_closure.enabled`): the ATE RMSE of the trajectory the
    /// optimised pose graph gives, m (`ate_rmse_m` is the local SLAM's, which drove the robot).
    pub optimised_ate_rmse_m: Option<f64>,
    /// With loop closure: keyframes, submaps, searches tried, closures accepted and those the
    /// robust loss rejected.
    pub loop_closure: Option<odoless_slam::loop_closure::LoopClosureStats>,
    /// Heading error, RMSE, degrees.
    pub heading_rmse_deg: f64,
    /// Scans processed.
    pub scans: u64,
    /// Scans the SLAM flagged uncertain.
    pub uncertain_scans: u64,
    /// Scans the SLAM placed by its small first window alone (`slam.first_window_*`): the
    /// rest took the normal window's search as well.
    pub first_window_scans: u64,
    /// Scans the SLAM placed by refining its prediction alone, before any window
    /// (`slam.tracking_max_interval_s`); counted apart from `first_window_scans`.
    pub tracked_scans: u64,
    /// Mean time per scan of each stage, ms.
    pub stage_ms_per_scan: StageTimes,
    /// The expectations and whether they held.
    pub checks: Vec<Check>,
    /// Whether every expectation held.
    pub passed: bool,
    /// Set when the scenario is a known failure.
    pub known_failure: Option<String>,
    /// The scale and size `map.png` was drawn at (set when it is written).
    pub map_png: Option<crate::output::PictureSize>,
}

impl RunReport {
    /// The report without its wall-clock figures (for determinism comparisons).
    pub fn without_wall_time(&self) -> RunReport {
        RunReport {
            wall_time_s: 0.0,
            realtime_factor: 0.0,
            stage_ms_per_scan: StageTimes::default(),
            ..self.clone()
        }
    }

    /// A one-line verdict: PASS, FAIL, KNOWN FAILURE or FIXED (a known failure that passed).
    pub fn verdict(&self) -> &'static str {
        match (self.passed, self.known_failure.is_some()) {
            (true, false) => "PASS",
            (false, false) => "FAIL",
            (false, true) => "KNOWN FAILURE",
            (true, true) => "FIXED",
        }
    }

    /// Whether this run should fail a suite: an expectation failed and it is not a known failure.
    pub fn fails_suite(&self) -> bool {
        !self.passed && self.known_failure.is_none()
    }

    /// A short summary for people.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "{}: {} — {} ({}/{} goals) in {:.1} s simulated, {:.2} s wall ({}× real time)\n",
            self.scenario,
            self.verdict(),
            self.outcome.as_str(),
            self.goals_reached,
            self.goals_total,
            self.sim_time_s,
            self.wall_time_s,
            factor(self.realtime_factor)
        );
        let _ = writeln!(
            s,
            "  SLAM ATE RMSE {:.2} cm (max {:.2} cm), heading RMSE {:.3}°; collisions {}; replans {}; min clearance {:.3} m; driven {:.2} m",
            self.ate_rmse_m * 100.0,
            self.ate_max_m * 100.0,
            self.heading_rmse_deg,
            self.collisions,
            self.replans,
            self.min_clearance_m,
            self.path_length_m
        );
        if self.movers_tracked > 0 {
            let _ = writeln!(
                s,
                "  movers tracked {}; waited for them {} scan(s), planned round them {} time(s), stepped out of their way {} time(s) (tracks in map.png, report.json)",
                self.movers_tracked, self.yields, self.mover_replans, self.evasions
            );
        }
        if self.struck_while_still > 0 {
            let _ = writeln!(
                s,
                "  struck while standing still {} time(s) (not counted as collisions)",
                self.struck_while_still
            );
        }
        if !self.message.is_empty() {
            let _ = writeln!(s, "  {}", self.message);
        }
        for c in self.checks.iter().filter(|c| !c.ok) {
            let _ = writeln!(s, "  expectation failed: {}: {}", c.name, c.detail);
        }
        if let Some(k) = &self.known_failure {
            let _ = writeln!(s, "  known failure: {k}");
        }
        s
    }
}

/// The files [`write_run`] writes (and [`crate::output::prepare_dir`] clears before a run).
pub const RUN_FILES: [&str; 8] = [
    "report.json",
    "run.gif",
    "config.toml",
    "map.png",
    "map.pgm",
    "map.yaml",
    "trajectory.tum",
    "truth.tum",
];

/// A real-time factor with two significant digits below 10 (0.25×, 2.5×), whole above.
pub fn factor(f: f64) -> String {
    if f >= 10.0 {
        format!("{f:.0}")
    } else if f >= 1.0 {
        format!("{f:.1}")
    } else {
        format!("{f:.2}")
    }
}

/// Writes `report.json`, `config.toml`, `map.png`, `map.pgm`, `map.yaml`, `trajectory.tum`
/// (the SLAM's estimate) and `truth.tum` (the simulator's true pose of each scan) into `dir`;
/// and `run.gif` when the run collected its animation.
pub fn write_run(
    dir: &Path,
    scenario: &Scenario,
    report: &RunReport,
    art: &RunArtifacts,
) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(output::at(dir))?;
    let size = output::save_picture(&map_picture(art, report), &dir.join("map.png"))?;
    let report = RunReport {
        map_png: Some(size),
        ..report.clone()
    };
    if let Some(animation) = &art.animation {
        let arena = &scenario.world.arena;
        let edge = arena.wall_thickness_m + 0.05;
        animation.write_gif(
            &dir.join("run.gif"),
            &crate::animation::View {
                bounds: Bounds {
                    min_m: Point2::new(-edge, -edge),
                    max_m: Point2::new(arena.width_m + edge, arena.height_m + edge),
                },
                title: run_title(&report),
                goals: &art.goals,
                truth: &art.truth,
                estimate: &art.estimate,
            },
        )?;
    }
    output::write_json(&dir.join("report.json"), &report)?;
    output::write_toml(&dir.join("config.toml"), scenario)?;
    write_ros_map(dir, art)?;
    // The estimate and the simulator's truth, pose by pose, for `odoless eval` and evo.
    let stamped = |t: &[(f64, Pose2)]| -> Vec<StampedPose> {
        t.iter()
            .map(|&(stamp_s, pose)| StampedPose { stamp_s, pose })
            .collect()
    };
    write_tum_file(&dir.join("trajectory.tum"), &stamped(&art.estimate))?;
    write_tum_file(&dir.join("truth.tum"), &stamped(&art.truth))
}

/// The title of a run's pictures: scenario, verdict, how it ended.
pub fn run_title(report: &RunReport) -> String {
    format!(
        "{} — {} — {} ({}/{} goals)",
        report.scenario,
        report.verdict(),
        report.outcome.as_str(),
        report.goals_reached,
        report.goals_total
    )
}

/// The key figures of a run, one line.
pub fn run_figures(report: &RunReport) -> String {
    format!(
        "ATE {:.1} mm RMSE · {:.1} s simulated · driven {:.2} m · collisions {} · replans {} · min clearance {:.0} mm",
        report.ate_rmse_m * 1000.0,
        report.sim_time_s,
        report.path_length_m,
        report.collisions,
        report.replans,
        report.min_clearance_m * 1000.0
    )
}

/// The paper's Figs. 14–16 in one picture: the safety zone, the mapped walls, the RRT tree,
/// the smoothed path, the true and estimated trajectories, the tracked movers' trails, the
/// start and the goals; titled with the run's verdict and key figures.
pub fn map_picture(art: &RunArtifacts, report: &RunReport) -> Figure {
    let mut f = draw_map(&art.navigator, &art.truth, &art.estimate, &art.goals);
    f.title = run_title(report);
    f.subtitle = run_figures(report);
    f
}

/// What a map picture shows: the known part of the occupancy grid, the trajectories and the
/// goals, with a margin.
pub fn map_bounds(nav: &Navigator, paths: &[&[Point2<f64>]], goals: &[Point2<f64>]) -> Bounds {
    let occ = nav.occupancy();
    let g = *occ.geometry();
    let mut b = Bounds::EMPTY;
    for (i, class) in occ.classes().iter().enumerate() {
        if *class != CellClass::Unknown {
            b.include(g.center_of(g.cell_at(i)));
        }
    }
    for p in paths {
        b.include_all(p.iter().copied());
    }
    b.include_all(goals.iter().copied());
    b.padded(0.1)
}

/// [`map_picture`] from its parts, untitled: a run without a simulator (the real robot) has no
/// truth.
pub fn draw_map(
    nav: &Navigator,
    truth: &[(f64, Pose2)],
    estimate: &[(f64, Pose2)],
    goals: &[Point2<f64>],
) -> Figure {
    let occ = nav.occupancy();
    let g = *occ.geometry();
    let truth: Vec<Point2<f64>> = truth.iter().map(|t| t.1.position()).collect();
    let est: Vec<Point2<f64>> = estimate.iter().map(|t| t.1.position()).collect();
    let bounds = map_bounds(nav, &[&truth, &est], goals);
    let mut c = Canvas::filled(
        bounds.min_m,
        bounds.max_m,
        bounds.map_px_per_m(g.resolution_m),
        colour::UNKNOWN,
    );
    let mut legend = vec![
        (Swatch::Fill(colour::WHITE), "free (seen)".to_string()),
        (Swatch::Fill(colour::UNKNOWN), "not seen".to_string()),
        (
            Swatch::Fill(colour::SAFETY),
            "safety zone (robot centre may not enter)".to_string(),
        ),
        (
            Swatch::Fill(colour::WALL),
            "walls and obstacles (mapped)".to_string(),
        ),
    ];
    for (i, class) in occ.classes().iter().enumerate() {
        let colour = match class {
            CellClass::Free => colour::WHITE,
            CellClass::Safety => colour::SAFETY,
            CellClass::Obstacle => colour::WALL,
            CellClass::Unknown => continue,
        };
        c.cell(g.center_of(g.cell_at(i)), g.resolution_m, colour);
    }
    let earlier = nav.earlier_paths();
    for path in earlier {
        c.polyline(path, 0, colour::EARLIER_PATH);
    }
    if !earlier.is_empty() {
        legend.push((
            Swatch::Line(colour::EARLIER_PATH),
            format!("earlier planned paths ({})", earlier.len()),
        ));
    }
    if let Some(plan) = nav.last_plan() {
        for tree in &plan.trees {
            for (a, b) in tree.edges() {
                c.line(a, b, colour::TREE);
            }
        }
        c.polyline(&plan.smoothed, 1, colour::PATH);
        legend.push((Swatch::Line(colour::TREE), "RRT tree (last plan)".into()));
        legend.push((
            Swatch::Line(colour::PATH),
            "planned path (last plan)".into(),
        ));
    }
    let map = nav.slam().map();
    let cell_m = map.geometry().resolution_m;
    for p in map.obstacle_points_m() {
        c.cell(p, cell_m, colour::WALL);
    }
    if !truth.is_empty() {
        c.polyline(&truth, 1, colour::TRUTH);
        legend.push((Swatch::Line(colour::TRUTH), "true trajectory".into()));
    }
    c.polyline(&est, 0, colour::ESTIMATE);
    legend.push((Swatch::Line(colour::ESTIMATE), "SLAM estimate".into()));
    // The movers as the loop tracked them: a trail each, a dot where last seen.
    for track in nav.mover_tracks() {
        let trail: Vec<Point2<f64>> = track
            .points
            .iter()
            .map(|p| Point2::new(p[1], p[2]))
            .collect();
        c.polyline(&trail, 0, colour::MOVER);
        if let Some(last) = trail.last() {
            c.dot(*last, 2, colour::MOVER);
        }
    }
    if !nav.mover_tracks().is_empty() {
        legend.push((
            Swatch::Line(colour::MOVER),
            "tracked movers (dot: last seen)".into(),
        ));
    }
    if let Some(s) = truth.first().or(est.first()) {
        c.marker(*s, 5, colour::START);
        legend.push((Swatch::Marker(colour::START), "start".into()));
    }
    for goal in goals {
        c.marker(*goal, 5, colour::GOAL);
    }
    if !goals.is_empty() {
        legend.push((Swatch::Marker(colour::GOAL), "goal".into()));
    }
    let mut f = Figure::new(c, "map");
    f.legend = legend;
    f
}

/// The SLAM map in ROS map_server form: `map.pgm` (0 occupied, 254 free, 205 unknown) and
/// `map.yaml`.
pub fn write_ros_map(dir: &Path, art: &RunArtifacts) -> Result<(), OutputError> {
    write_ros_map_of(dir, &art.navigator)
}

/// [`write_ros_map`] of a navigator's map.
pub fn write_ros_map_of(dir: &Path, nav: &Navigator) -> Result<(), OutputError> {
    write_slam_map(dir, nav.slam().map())
}

/// [`write_ros_map`] of any SLAM map (also `odoless replay`'s).
pub fn write_slam_map(dir: &Path, map: &odoless_slam::Map) -> Result<(), OutputError> {
    let g = *map.geometry();
    let (w, h) = (g.width as usize, g.height as usize);
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    // PGM row 0 is the top of the map.
    for row in (0..h).rev() {
        for col in 0..w {
            let cell = Cell::new(col as i32, row as i32);
            let v = if map.is_occupied(cell) {
                0
            } else if map.value(cell) < 0.0 {
                254
            } else {
                205
            };
            pgm.push(v);
        }
    }
    output::write(&dir.join("map.pgm"), pgm)?;
    let yaml = format!(
        "image: map.pgm\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        g.resolution_m, g.origin_m[0], g.origin_m[1]
    );
    output::write(&dir.join("map.yaml"), yaml)
}

/// One test case of a suite: a run, or a scenario file that could not be run (unreadable,
/// malformed, impossible values, refused by the simulator).
#[derive(Clone, Debug, PartialEq)]
pub enum SuiteCase {
    /// The scenario ran; its report.
    Ran(Box<RunReport>),
    /// The scenario could not run.
    Errored {
        /// The file's stem (its `name` is unknown when the file cannot be read).
        name: String,
        /// The file.
        file: String,
        /// Why, naming the file, the line and the key.
        message: String,
    },
}

impl SuiteCase {
    /// The run's report, when there was a run.
    pub fn report(&self) -> Option<&RunReport> {
        match self {
            SuiteCase::Ran(r) => Some(r.as_ref()),
            SuiteCase::Errored { .. } => None,
        }
    }
}

/// JUnit XML for a suite: one test case per scenario; known failures are reported as skipped
/// with their reason, failures with the failed expectations, files that could not run as
/// errors with the reason.
pub fn junit_xml(cases: &[SuiteCase]) -> String {
    let esc = |s: &str| {
        s.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
            .replace('"', "&quot;")
    };
    let reports: Vec<&RunReport> = cases.iter().filter_map(SuiteCase::report).collect();
    let failures = reports.iter().filter(|r| r.fails_suite()).count();
    let errors = cases.len() - reports.len();
    let skipped = reports
        .iter()
        .filter(|r| !r.passed && r.known_failure.is_some())
        .count();
    let time: f64 = reports.iter().map(|r| r.wall_time_s).sum();
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        x,
        "<testsuite name=\"odoless scenarios\" tests=\"{}\" failures=\"{failures}\" errors=\"{errors}\" skipped=\"{skipped}\" time=\"{time:.3}\">",
        cases.len()
    );
    for case in cases {
        let r = match case {
            SuiteCase::Ran(r) => r,
            SuiteCase::Errored {
                name,
                file,
                message,
            } => {
                let _ = writeln!(
                    x,
                    "  <testcase classname=\"scenarios\" name=\"{}\" file=\"{}\" time=\"0.000\"><error message=\"{}\"/></testcase>",
                    esc(name),
                    esc(file),
                    esc(message)
                );
                continue;
            }
        };
        let _ = write!(
            x,
            "  <testcase classname=\"scenarios\" name=\"{}\" time=\"{:.3}\">",
            esc(&r.scenario),
            r.wall_time_s
        );
        if r.fails_suite() {
            let failed: Vec<String> = r
                .checks
                .iter()
                .filter(|c| !c.ok)
                .map(|c| format!("{}: {}", c.name, c.detail))
                .collect();
            let _ = write!(
                x,
                "<failure message=\"{}\">{}</failure>",
                esc(&failed.join("; ")),
                esc(&r.summary())
            );
        } else if let (false, Some(k)) = (r.passed, &r.known_failure) {
            let _ = write!(x, "<skipped message=\"known failure: {}\"/>", esc(k));
        }
        let _ = writeln!(
            x,
            "<system-out>{}</system-out></testcase>",
            esc(&r.summary())
        );
    }
    x.push_str("</testsuite>\n");
    x
}
