//! The closed loop: one iteration per scan, the same on the simulator and on the real robot.
//!
//! Per scan (design.md, "The closed loop"): scan → SLAM update (filter, match, insert; paper
//! Fig. 3) → occupancy update (paper §4) → plan when there is no path or newly seen obstacles
//! block it (paper §5) → follow → command the wheels. The loop is generic over
//! `robot::Laser + robot::Drive` and knows nothing of the backend behind them: time comes with
//! the scans, and every error path stops the wheels.

pub mod movers;
pub mod safety;

use crate::nav::movers::{
    Background, Beams, Conflict, Escape, EscapeMove, Mover, YOUNG_TRACK_S, conflict, escape_point,
    heading_for, moving_returns, swept_points, without_movers,
};
use crate::nav::safety::{Footprint, Twist, mover_seen_from};
use odoless_planner::follower::{Follower, FollowerParams, SkidSteerLimits};
use odoless_planner::movers::{Tracker, clusters};
use odoless_planner::{Occupancy, PlanError, PlannerParams, plan};
use odoless_robot::nalgebra::Point2;
use odoless_robot::{Cell, DeviceError, Drive, GridGeometry, Laser, Pose2, WheelCmd};
use odoless_slam::{Estimate, Slam, SlamParams};
use serde::{Deserialize, Serialize};

/// Parameters of the loop itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NavParams {
    /// How close the robot centre must come to a goal, metres. Default 0.05.
    pub goal_tolerance_m: f64,
    /// Scans taken standing still before the first plan (the map of the start pose). Default 4.
    pub settle_scans: u32,
    /// Consecutive uncertain SLAM estimates after which the run is `lost`, scans. Default 80
    /// (2 s): the robot stands still meanwhile while the SLAM re-acquires.
    pub max_uncertain_scans: u32,
    /// Consecutive scans on which the planner proves the goal unreachable before the run ends
    /// `unreachable` (guards against one noisy map update). Default 8.
    pub unreachable_confirm_scans: u32,
    /// Failed planning attempts (iteration limit, blocked start) per goal before `unreachable`.
    /// Default 40.
    pub max_plan_failures: u32,
    /// The area the robot may move in, `[min_x, min_y, max_x, max_y]` metres: the extent of the
    /// occupancy matrix (the paper's 2 m × 2 m square). Default: the scenario's arena.
    pub area_m: Option<[f64; 4]>,
    /// Radius around the robot searched for the nearest mapped obstacle, metres (the follower
    /// slows down near obstacles; beyond its `slow_clearance_m` the distance no longer matters).
    /// Default 0.22.
    pub clearance_search_m: f64,
    /// Extra safety zone used when planning (not when checking the path), metres: paths keep
    /// this much more room than the check needs, so one new noisy map point at the edge of the
    /// zone does not force a replan. Falls back to the nominal zone when a passage is too
    /// narrow for it. Default 0.03.
    pub plan_extra_margin_m: f64,
    /// Reactive safety layer ([`crate::nav::safety`]): the footprint (plus 1 cm) is swept along the
    /// commanded motion until its fastest point (the centre, or a corner in a turn) has moved
    /// this far; when that brings it into a return the map does not hold (the median of 5
    /// neighbouring returns) or into a tracked mover where the mover will be by then, or a
    /// return lies this far ahead of the front, only the turning part of the command is kept,
    /// or, when that too is blocked, the robot stands. Metres; 0 turns it off. Default 0.04.
    pub stop_distance_m: f64,
    /// Scans the reactive stop may hold the robot before the path counts as blocked and is
    /// replanned. Default 20 (0.5 s).
    pub stop_replan_scans: u32,
    /// A turn in place needs this much room beyond the footprint's circumscribed radius to the
    /// nearest mapped obstacle; with less, the robot backs out straight first. Metres.
    /// Default 0.01.
    pub turn_clearance_m: f64,
    /// Speed of backing out, m/s. Default 0.05.
    pub back_out_speed_mps: f64,
    /// When the reactive stop has held the robot for `stop_replan_scans`, the returns of the
    /// scan within this range go into the occupancy matrix directly before the replan, metres;
    /// 0 turns it off. Default 0.3.
    pub live_obstacle_range_m: f64,
    /// With a log-odds map, the smallest log-odds a map cell needs to count as an obstacle in the
    /// occupancy matrix (one hit adds `slam.log_odds_hit`). Default: the map's own occupied
    /// threshold. A noisy sensor wants more evidence before a cell blocks a path.
    pub obstacle_min_log_odds: Option<f32>,
    /// With a map whose cells can become free again (log-odds), rebuild the occupancy matrices
    /// from the whole map every this many map insertions, so that moved objects fade from them
    /// too. Default 20.
    pub rebuild_every_inserts: u32,
    /// How far ahead the path is checked against the tracked movers' predicted motion, s.
    /// Default 2.
    pub mover_horizon_s: f64,
    /// Room kept between the robot's safety zone and a tracked mover's body, m. Default 0.1.
    pub mover_clearance_m: f64,
    /// How long the robot waits for a mover that blocks its path (or its goal) before it
    /// plans around it, s. Default 5.
    pub mover_wait_s: f64,
    /// With no way round the movers, how long the robot waits in all before it ends the run
    /// `unreachable` ("blocked by a mover"), s: a person standing in the only doorway for a
    /// few seconds is waited for. Default 15.
    pub mover_give_up_s: f64,
    /// A mover predicted to reach the robot where it stands within this many seconds (one
    /// walking towards it along its way) is not waited for: the robot steps out of its way
    /// first (the nearest point no mover comes near over this time, within
    /// `mover_evade_max_m`, reached in a straight line through free space), then plans on.
    /// 0 only waits. Default 5.
    pub mover_evade_horizon_s: f64,
    /// How far the robot looks for a place out of a mover's way, m. Default 0.8.
    pub mover_evade_max_m: f64,
}

impl NavParams {
    /// Rejects mover settings that cannot be meant; the error names the key. (A horizon is
    /// checked every 0.1 s: a year of it would never finish.)
    pub fn validate(&self) -> Result<(), String> {
        if !(self.goal_tolerance_m.is_finite() && self.goal_tolerance_m > 0.0) {
            return Err(format!(
                "nav.goal_tolerance_m must be positive, got {}",
                self.goal_tolerance_m
            ));
        }
        for (key, v, max) in [
            ("nav.mover_horizon_s", self.mover_horizon_s, 60.0),
            (
                "nav.mover_evade_horizon_s",
                self.mover_evade_horizon_s,
                60.0,
            ),
            ("nav.mover_clearance_m", self.mover_clearance_m, 10.0),
            ("nav.mover_evade_max_m", self.mover_evade_max_m, 10.0),
            ("nav.mover_wait_s", self.mover_wait_s, 3600.0),
            ("nav.mover_give_up_s", self.mover_give_up_s, 3600.0),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(format!("{key} must lie in 0..={max}, got {v}"));
            }
        }
        Ok(())
    }
}

impl Default for NavParams {
    fn default() -> Self {
        Self {
            goal_tolerance_m: 0.05,
            settle_scans: 4,
            max_uncertain_scans: 80,
            unreachable_confirm_scans: 8,
            max_plan_failures: 40,
            area_m: None,
            clearance_search_m: 0.22,
            plan_extra_margin_m: 0.03,
            stop_distance_m: 0.04,
            stop_replan_scans: 20,
            turn_clearance_m: 0.01,
            back_out_speed_mps: 0.05,
            live_obstacle_range_m: 0.3,
            obstacle_min_log_odds: None,
            rebuild_every_inserts: 20,
            mover_horizon_s: 2.0,
            mover_clearance_m: 0.1,
            mover_wait_s: 5.0,
            mover_give_up_s: 15.0,
            mover_evade_horizon_s: 5.0,
            mover_evade_max_m: 0.8,
        }
    }
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Every goal reached.
    Reached,
    /// The planner proved a goal unreachable.
    Unreachable,
    /// The time limit passed.
    Timeout,
    /// The robot touched an obstacle (known only to a backend with ground truth).
    Collision,
    /// The SLAM could not re-acquire the pose.
    Lost,
    /// A device or configuration error.
    Error,
    /// Ctrl-C ended the run (on the robot).
    Interrupted,
}

impl Outcome {
    /// The name used in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Reached => "reached",
            Outcome::Unreachable => "unreachable",
            Outcome::Timeout => "timeout",
            Outcome::Collision => "collision",
            Outcome::Lost => "lost",
            Outcome::Error => "error",
            Outcome::Interrupted => "interrupted",
        }
    }
}

/// The named stages of one iteration, for profiling.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stage {
    /// Waiting for the scan (in simulation: physics and ray casts).
    Scan,
    /// SLAM update.
    Slam,
    /// Occupancy matrix update.
    Occupancy,
    /// Moving obstacles: detection and tracking.
    Movers,
    /// Planning and path checks.
    Plan,
    /// Path following and the wheel command.
    Follow,
}

impl Stage {
    /// All stages, in loop order.
    pub const ALL: [Stage; 6] = [
        Stage::Scan,
        Stage::Slam,
        Stage::Occupancy,
        Stage::Movers,
        Stage::Plan,
        Stage::Follow,
    ];

    /// The name used in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Scan => "scan",
            Stage::Slam => "slam",
            Stage::Occupancy => "occupancy",
            Stage::Movers => "movers",
            Stage::Plan => "plan",
            Stage::Follow => "follow",
        }
    }
}

/// Receives stage boundaries. The loop never reads a clock; a caller that wants per-stage
/// timings passes a profiler that does.
pub trait Profiler {
    /// Stage `stage` begins.
    fn begin(&mut self, stage: Stage);
    /// Stage `stage` ends.
    fn end(&mut self, stage: Stage);
}

/// A profiler that records nothing.
pub struct NoProfiler;

impl Profiler for NoProfiler {
    fn begin(&mut self, _: Stage) {}
    fn end(&mut self, _: Stage) {}
}

/// Everything the loop needs besides the robot.
#[derive(Clone, Debug)]
pub struct NavConfig {
    /// The loop's own parameters.
    pub nav: NavParams,
    /// SLAM parameters.
    pub slam: SlamParams,
    /// Occupancy and planner parameters.
    pub planner: PlannerParams,
    /// Path follower parameters.
    pub follower: FollowerParams,
    /// The robot's kinematics.
    pub limits: SkidSteerLimits,
    /// The robot's footprint `[length along heading, width]`, metres (the safety layer, the
    /// escape from movers): the scenario's or the drive configuration's `robot.footprint_m`.
    pub footprint_m: [f64; 2],
    /// Sensor time after which the run is a `timeout`, seconds: the scenario's or the drive
    /// configuration's top-level `time_limit_s`.
    pub time_limit_s: f64,
    /// The robot's start pose: the map frame's origin pose for the first scan.
    pub start: Pose2,
    /// The goals, visited in order, each with its tolerance in metres.
    pub goals: Vec<(Point2<f64>, f64)>,
}

/// What one iteration did.
#[derive(Clone, Debug)]
pub struct StepInfo {
    /// The SLAM's estimate for this scan.
    pub estimate: Estimate,
    /// The wheel command sent.
    pub cmd: WheelCmd,
    /// A new path was planned on this scan.
    pub planned: bool,
    /// The new plan replaced a path that newly seen obstacles blocked.
    pub replanned: bool,
    /// The run ended on this scan.
    pub finished: Option<Outcome>,
    /// Why it ended, for people.
    pub message: Option<String>,
}

/// Counters of a run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct NavStats {
    /// Scans processed.
    pub scans: u64,
    /// Paths planned (first plans and replans).
    pub plans: u64,
    /// Plans made because the current path became blocked.
    pub replans: u64,
    /// Goals reached.
    pub goals_reached: usize,
    /// Scans on which the SLAM flagged its estimate uncertain.
    pub uncertain_scans: u64,
    /// Scans the SLAM placed by its small first window alone.
    pub first_window_scans: u64,
    /// Scans the SLAM placed by refining its prediction alone, before any window.
    pub tracked_scans: u64,
    /// Failed planning attempts.
    pub plan_failures: u64,
    /// Scans on which the reactive stop held the robot.
    pub safety_stops: u64,
    /// Scans on which the robot backed out instead of turning next to an obstacle.
    pub back_outs: u64,
    /// Loop-closure optimisations the robot moved into (its pose, map and occupancy matrix
    /// corrected; each one drops the current path and plans again in the corrected frame).
    pub map_corrections: u64,
    /// Scans on which the robot waited for a tracked mover to pass its path.
    pub yields: u64,
    /// Plans made around tracked movers (their predicted motion blocked the path or the
    /// robot's place).
    pub mover_replans: u64,
    /// Movers tracked (confirmed tracks started).
    pub movers_tracked: u64,
    /// Times the robot stepped out of the way of a mover coming towards it.
    pub evasions: u64,
}

/// How often a confirmed track's position is logged for pictures and reports, s.
const TRACK_LOG_PERIOD_S: f64 = 0.25;

/// A tracked mover's positions as the loop saw them (see [`Navigator::mover_tracks`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MoverTrack {
    /// The track's id (in order of creation; tentative tracks take ids too).
    pub id: u32,
    /// `[stamp_s, x_m, y_m]` every 0.25 s while it was confirmed, navigation frame.
    pub points: Vec<[f64; 3]>,
}

/// Room the reactive safety layer keeps around the footprint, m (as the front box before it).
const SAFETY_MARGIN_M: f64 = 0.01;

/// What the reactive safety layer sees on one scan (see [`crate::nav::safety`]).
struct Guard {
    footprint: Footprint,
    stop_m: f64,
    limits: SkidSteerLimits,
    /// A return of the scan (at its median range) lies in the box ahead of the front (see
    /// [`FrontBox`]).
    ahead: bool,
    /// The scan's returns within reach of the sweep that the map does not explain.
    unmapped: Vec<Point2<f64>>,
    movers: Vec<Mover>,
}

impl Guard {
    /// Whether driving `cmd` would bring the footprint into something before it could stop:
    /// forward into a return in the box ahead of the front, or, along any motion, into what
    /// the map does not hold or a mover.
    fn blocks(&self, cmd: WheelCmd) -> bool {
        (cmd.left_mps + cmd.right_mps > 0.0 && self.ahead) || self.blocks_turn(cmd)
    }

    /// Whether `cmd` sweeps the footprint into what the map does not hold or into a mover:
    /// all that counts for a turn in place, which the map's clearance checks against what the
    /// map holds (with the map's obstacles too, the noisy walls of narrow passages stopped
    /// turns there, and 4 of 50 `noisy-sensor` runs failed, against 1 before).
    fn blocks_turn(&self, cmd: WheelCmd) -> bool {
        self.blocks_among(cmd, &self.unmapped)
    }

    /// Whether `cmd` sweeps the footprint into one of `points` or a mover.
    fn blocks_among(&self, cmd: WheelCmd, points: &[Point2<f64>]) -> bool {
        if self.stop_m <= 0.0 {
            return false;
        }
        let twist = Twist {
            v_mps: 0.5 * (cmd.left_mps + cmd.right_mps),
            omega_radps: (cmd.right_mps - cmd.left_mps) / (self.limits.slip * self.limits.track_m),
        };
        safety::blocked(&self.footprint, twist, self.stop_m, points, &self.movers)
    }
}

/// Room between the robot's circumscribed circle and a mover's body below which a way out of
/// its path counts as touching it, m.
const CONTACT_MARGIN_M: f64 = 0.02;

/// The navigator: the SLAM, the occupancy matrix, the current path and the follower.
pub struct Navigator {
    cfg: NavConfig,
    slam: Slam,
    /// The moving obstacles seen so far (SLAM local frame).
    tracker: Tracker,
    /// The laser's beam directions.
    beams: Beams,
    /// Consecutive scans spent waiting for a mover.
    yield_run: u32,
    /// Stamp until which the path planned round the movers is followed without waiting.
    around_movers_until_s: f64,
    /// Where the robot is stepping to out of a mover's way, and until when it may try.
    evading: Option<(EscapeMove, f64)>,
    /// The confirmed tracks as the loop saw them (navigation frame), for pictures and reports.
    track_log: Vec<MoverTrack>,
    /// The matrix paths are checked against (safety zone = robot radius + margin).
    occupancy: Occupancy,
    /// The same obstacles with the extra planning margin.
    plan_occupancy: Occupancy,
    inserts: u32,
    follower: Follower,
    /// The path being followed (smoothed), if any.
    path: Option<Vec<Point2<f64>>>,
    /// The last plan's raw path and tree, for pictures.
    last_plan: Option<odoless_planner::Plan>,
    /// The smoothed paths of the plans before the last one, in order.
    earlier_paths: Vec<Vec<Point2<f64>>>,
    goal: usize,
    stats: NavStats,
    uncertain_run: u32,
    /// Consecutive scans held by the reactive stop.
    stop_run: u32,
    unreachable_run: u32,
    failures_this_goal: u32,
    finished: Option<Outcome>,
    first_stamp_s: Option<f64>,
    last_stamp_s: Option<f64>,
}

/// The nearest surface nearer than `min_range_m` in `ranges` (consecutive returns, m): the
/// smallest median of [`NEAR_RUN`] consecutive returns, so that a wall is seen through the
/// range noise and a lone noisy or mixed return is not (with 25 mm of noise, a wall 17 cm
/// away returns under 15 cm on one beam in five); infinity when there is none.
fn near_surface_m(ranges: &[f64], min_range_m: f64) -> f64 {
    if ranges.len() < NEAR_RUN {
        return f64::INFINITY;
    }
    // The count of near returns in each run, slid along the scan a return at a time.
    let near = |r: f64| usize::from(r < min_range_m);
    let mut count: usize = ranges[..NEAR_RUN].iter().map(|&r| near(r)).sum();
    let mut best = f64::INFINITY;
    for (start, run) in ranges.windows(NEAR_RUN).enumerate() {
        if start > 0 {
            count = count + near(run[NEAR_RUN - 1]) - near(ranges[start - 1]);
        }
        if count > NEAR_RUN / 2 {
            best = best.min(median_of::<NEAR_RUN>(run.iter().copied()));
        }
    }
    best
}

/// The median of the `N` (odd) values of `run`.
fn median_of<const N: usize>(run: impl Iterator<Item = f64>) -> f64 {
    let mut window = [0.0; N];
    for (w, v) in window.iter_mut().zip(run) {
        *w = v;
    }
    window.sort_by(f64::total_cmp);
    window[N / 2]
}

/// The returns (`((sin, cos) of the angle, range)`, laser frame) within `radius_m`, each at
/// the median range of the [`GUARD_RUN`] returns around it.
fn denoised_points(returns: &[((f64, f64), f64)], radius_m: f64) -> Vec<Point2<f64>> {
    returns
        .windows(GUARD_RUN)
        .filter_map(|run| {
            let ((s, c), r) = run[GUARD_RUN / 2];
            if r > radius_m + 0.05 {
                return None;
            }
            let r = median_of::<GUARD_RUN>(run.iter().map(|&(_, r)| r));
            (r <= radius_m).then(|| Point2::new(r * c, r * s))
        })
        .collect()
}

/// The centres of `map`'s occupied cells but the specks: those below `speck_log_odds` with
/// no occupied neighbour.
fn without_specks(map: &odoless_slam::Map, speck_log_odds: f32) -> Vec<Point2<f64>> {
    map.occupied_cells()
        .filter(|&c| not_a_speck(map, c, speck_log_odds))
        .map(|c| map.geometry().center_of(c))
        .collect()
}

/// Which occupied cells of the navigation map the occupancy matrices take as obstacles.
#[derive(Clone, Copy, Debug)]
enum ObstacleRule {
    /// Every one (a hits map).
    Occupied,
    /// Those whose log-odds are at least this (`nav.obstacle_min_log_odds`).
    AtLeast(f32),
    /// All but specks below this many log-odds (see [`without_specks`]).
    NoSpecks(f32),
}

/// Whether occupied `cell` is hit often enough or has an occupied neighbour (see
/// [`without_specks`]).
fn not_a_speck(map: &odoless_slam::Map, cell: Cell, speck_log_odds: f32) -> bool {
    map.value(cell) >= speck_log_odds || occupied_neighbour(map, cell)
}

/// Whether one of the 8 cells around `cell` is occupied.
fn occupied_neighbour(map: &odoless_slam::Map, cell: Cell) -> bool {
    (-1..=1).any(|dy| {
        (-1..=1)
            .any(|dx| (dx, dy) != (0, 0) && map.is_occupied(Cell::new(cell.ix + dx, cell.iy + dy)))
    })
}

/// Consecutive returns whose median makes a near surface.
const NEAR_RUN: usize = 9;

/// Consecutive returns whose median the safety layer takes for the middle one's range.
const GUARD_RUN: usize = 5;

/// The box ahead of the front that the reactive stop watches, in the laser's frame: a point
/// in it counts only inside the safety zone (a planned path keeps mapped obstacles outside
/// it, so this catches what the map does not hold yet, a moving object or an object first
/// seen up close, and never deadlocks the robot on a valid path).
#[derive(Clone, Copy, Debug)]
struct FrontBox {
    front_m: f64,
    depth_m: f64,
    half_width_m: f64,
    zone_m: f64,
}

impl FrontBox {
    fn holds(&self, p: &Point2<f64>) -> bool {
        p.coords.norm() < self.zone_m
            && p.x > self.front_m
            && p.x <= self.front_m + self.depth_m
            && p.y.abs() <= self.half_width_m
    }

    /// The farthest a point in the box can be.
    fn radius_m(&self) -> f64 {
        (self.front_m + self.depth_m)
            .hypot(self.half_width_m)
            .min(self.zone_m)
    }
}

/// The most cells the occupancy matrices may have: 100 m × 100 m at 1 cm (each matrix takes
/// some bytes a cell, and the loop keeps two).
pub const MAX_AREA_CELLS: f64 = 1e8;

/// Rejects an area the loop cannot hold: empty, or more than [`MAX_AREA_CELLS`] cells of
/// `resolution_m`.
pub fn check_area(area: [f64; 4], resolution_m: f64) -> Result<(), String> {
    let [x0, y0, x1, y1] = area;
    if !(area.iter().all(|v| v.is_finite()) && x1 > x0 && y1 > y0) {
        return Err(format!(
            "nav.area_m [{x0}, {y0}, {x1}, {y1}] must be [min_x, min_y, max_x, max_y], not empty"
        ));
    }
    let cells = ((x1 - x0) / resolution_m).ceil() * ((y1 - y0) / resolution_m).ceil();
    if cells > MAX_AREA_CELLS {
        return Err(format!(
            "nav.area_m (default: the arena) of {:.1} m × {:.1} m at slam.resolution_m {resolution_m} m \
             would take {cells:.0} cells; at most {MAX_AREA_CELLS:.0} (100 m × 100 m at 1 cm)",
            x1 - x0,
            y1 - y0
        ));
    }
    Ok(())
}

/// Why a navigator could not be built.
#[derive(Debug, thiserror::Error)]
pub enum NavError {
    /// A parameter set is invalid.
    #[error("{0}")]
    Config(String),
}

impl Navigator {
    /// A navigator at `cfg.start` with an empty map; `spec` is the laser's.
    pub fn new(cfg: NavConfig, spec: odoless_robot::LaserSpec) -> Result<Self, NavError> {
        cfg.follower.validate().map_err(NavError::Config)?;
        let beams = Beams::new(&spec);
        let mut slam = Slam::new(cfg.slam.clone(), spec, cfg.start)
            .map_err(|e| NavError::Config(format!("slam: {e}")))?;
        // With loop closure on, the robot navigates in the corrected map (issue 14).
        slam.track_corrections();
        let area = cfg.nav.area_m.ok_or_else(|| {
            NavError::Config("nav.area_m: the area the robot may move in is not set".into())
        })?;
        check_area(area, cfg.slam.resolution_m).map_err(NavError::Config)?;
        let geometry = GridGeometry::covering(
            Point2::new(area[0], area[1]),
            Point2::new(area[2], area[3]),
            cfg.slam.resolution_m,
        );
        let occupancy = Occupancy::with_params(geometry, &cfg.planner)
            .map_err(|e| NavError::Config(format!("planner: {e}")))?;
        let plan_occupancy = Occupancy::new(
            geometry,
            occupancy.inflation_m() + cfg.nav.plan_extra_margin_m.max(0.0),
            cfg.planner.unknown_blocked,
        )
        .map_err(|e| NavError::Config(format!("planner: {e}")))?;
        let follower = Follower::new(cfg.follower.clone(), cfg.limits);
        let tracker = Tracker::new(cfg.planner.movers.clone());
        Ok(Self {
            cfg,
            slam,
            tracker,
            beams,
            yield_run: 0,
            around_movers_until_s: f64::NEG_INFINITY,
            evading: None,
            track_log: Vec::new(),
            occupancy,
            plan_occupancy,
            inserts: 0,
            follower,
            path: None,
            last_plan: None,
            earlier_paths: Vec::new(),
            goal: 0,
            stats: NavStats::default(),
            uncertain_run: 0,
            stop_run: 0,
            unreachable_run: 0,
            failures_this_goal: 0,
            finished: None,
            first_stamp_s: None,
            last_stamp_s: None,
        })
    }

    /// The SLAM (map, trajectory).
    pub fn slam(&self) -> &Slam {
        &self.slam
    }

    /// The SLAM, to finish its loop closure at the end of a run.
    pub fn slam_mut(&mut self) -> &mut Slam {
        &mut self.slam
    }

    /// The occupancy matrix.
    pub fn occupancy(&self) -> &Occupancy {
        &self.occupancy
    }

    /// The path being followed.
    pub fn path(&self) -> Option<&[Point2<f64>]> {
        self.path.as_deref()
    }

    /// The last plan (raw path, smoothed path, trees).
    pub fn last_plan(&self) -> Option<&odoless_planner::Plan> {
        self.last_plan.as_ref()
    }

    /// The smoothed paths of the plans before [`Navigator::last_plan`], oldest first: what
    /// `map.png` draws under the last one.
    pub fn earlier_paths(&self) -> &[Vec<Point2<f64>>] {
        &self.earlier_paths
    }

    /// Follows a new plan: its smoothed path becomes the path, and the last plan's joins the
    /// earlier ones.
    fn adopt_plan(&mut self, plan: odoless_planner::Plan) {
        self.path = Some(plan.smoothed.clone());
        if let Some(old) = self.last_plan.replace(plan) {
            self.earlier_paths.push(old.smoothed);
        }
    }

    /// The goals with their tolerances, m, in the order they are visited.
    pub fn goals(&self) -> &[(Point2<f64>, f64)] {
        &self.cfg.goals
    }

    /// The index of the goal being driven to (the number of goals reached).
    pub fn goal_index(&self) -> usize {
        self.goal
    }

    /// The robot's footprint `[length along heading, width]`, m.
    pub fn footprint_m(&self) -> [f64; 2] {
        self.cfg.footprint_m
    }

    /// The movers the loop tracks (confirmed tracks), in the frame it navigates in, predicted
    /// to `stamp_s`: for the live view.
    pub fn movers_at(&self, stamp_s: f64) -> Vec<Mover> {
        self.movers_now(stamp_s)
    }

    /// Counters so far.
    pub fn stats(&self) -> &NavStats {
        &self.stats
    }

    /// How the run ended, once it has.
    pub fn finished(&self) -> Option<Outcome> {
        self.finished
    }

    /// Runs the loop until it finishes; returns the outcome and a message.
    pub fn run<R: Laser + Drive>(
        &mut self,
        robot: &mut R,
        profiler: &mut dyn Profiler,
    ) -> (Outcome, String) {
        loop {
            let info = self.step(robot, profiler);
            if let Some(outcome) = info.finished {
                return (outcome, info.message.unwrap_or_default());
            }
        }
    }

    /// One iteration of the loop (one scan).
    pub fn step<R: Laser + Drive>(
        &mut self,
        robot: &mut R,
        profiler: &mut dyn Profiler,
    ) -> StepInfo {
        // 1. The scan.
        profiler.begin(Stage::Scan);
        let scan = robot.next_scan();
        profiler.end(Stage::Scan);
        let scan = match scan {
            Ok(s) => s,
            Err(e) => return self.fail(robot, Outcome::Error, device_message("laser", &e), None),
        };
        self.stats.scans += 1;
        let t0 = *self.first_stamp_s.get_or_insert(scan.stamp_s);
        // The follower's acceleration limit works over this step: after a gap in the scans (a
        // laser that was away while the motors stood), at most two periods, so that the first
        // command after it is not a jump to full speed.
        let dt_s = self.last_stamp_s.map_or(robot.spec().period_s(), |t| {
            (scan.stamp_s - t).clamp(0.0, 2.0 * robot.spec().period_s())
        });
        self.last_stamp_s = Some(scan.stamp_s);

        // 2. SLAM: filter, match, insert (paper Fig. 3), without the beams that hit a
        // tracked mover where it is predicted to be (movers stay out of the map).
        profiler.begin(Stage::Movers);
        let masked = self.without_movers(&scan, robot.spec());
        profiler.end(Stage::Movers);
        profiler.begin(Stage::Slam);
        let estimate = self.slam.update(masked.as_ref().unwrap_or(&scan));
        profiler.end(Stage::Slam);
        self.stats.first_window_scans += u64::from(estimate.first_window);
        self.stats.tracked_scans += u64::from(estimate.tracked);

        // 3. Occupancy: the map's new obstacle cells, inflated (paper §4). When loop closure
        // has corrected the map, the matrices are rebuilt from the corrected one and the path
        // (in the frame before) is planned again.
        profiler.begin(Stage::Occupancy);
        let applied = self.slam.corrected().map_or(0, |f| u64::from(f.applied));
        if applied != self.stats.map_corrections {
            self.stats.map_corrections = applied;
            self.rebuild_occupancy();
            self.path = None;
        } else if estimate.inserted {
            self.update_occupancy();
        }
        profiler.end(Stage::Occupancy);

        if scan.stamp_s - t0 > self.cfg.time_limit_s {
            let msg = format!("time limit of {} s passed", self.cfg.time_limit_s);
            return self.fail(robot, Outcome::Timeout, msg, Some(estimate));
        }

        // Safety: never drive on an uncertain pose; stand still while the SLAM re-acquires.
        if estimate.uncertain {
            self.stats.uncertain_scans += 1;
            self.uncertain_run += 1;
            if self.uncertain_run > self.cfg.nav.max_uncertain_scans {
                let msg = format!(
                    "SLAM uncertain for {} scans in a row ({})",
                    self.uncertain_run,
                    estimate.reason.map_or("no reason given", |r| r.as_str())
                );
                return self.fail(robot, Outcome::Lost, msg, Some(estimate));
            }
            return self.hold(robot, estimate);
        }
        self.uncertain_run = 0;
        if self.stats.scans <= u64::from(self.cfg.nav.settle_scans) {
            return self.hold(robot, estimate);
        }
        let pose = self.navigation_pose(&estimate.pose);

        // 3b. Movers: the returns where the map knows free space, clustered and tracked.
        profiler.begin(Stage::Movers);
        self.track_movers(&scan, robot.spec(), &estimate.pose);
        profiler.end(Stage::Movers);

        // 4. Plan when there is no path or the path is blocked.
        profiler.begin(Stage::Plan);
        let Some(&(goal, tolerance)) = self.cfg.goals.get(self.goal) else {
            profiler.end(Stage::Plan);
            return self.finish(robot, Outcome::Reached, "no goals".into(), estimate);
        };
        let mut planned = false;
        let mut replanned = false;
        // A path the reactive stop has held for a while counts as blocked: something inside the
        // safety zone stands in the way (the plan then first escapes the zone).
        let held = self.stop_run > self.cfg.nav.stop_replan_scans;
        if held {
            // What the reactive stop sees is not in the map yet: put it in the matrix.
            self.add_live_obstacles(&scan, robot.spec(), &pose);
        }
        let blocked = self
            .path
            .as_ref()
            .map(|p| held || self.path_blocked(p, &pose));
        if held {
            self.stop_run = 0;
        }
        if blocked != Some(false) {
            // A way out of a mover's path that is blocked is given up: plan to the goal.
            self.evading = None;
            match self.plan_to(pose.position(), goal) {
                Ok(p) => {
                    planned = true;
                    replanned = blocked == Some(true);
                    self.stats.plans += 1;
                    if replanned {
                        self.stats.replans += 1;
                    }
                    self.adopt_plan(p);
                    self.follower.reset_path();
                    self.unreachable_run = 0;
                }
                Err(e) => {
                    profiler.end(Stage::Plan);
                    return self.plan_failed(robot, e, estimate);
                }
            }
        }
        // 4b. The path against the movers' predicted motion: wait while one will cross it (or
        // reach the robot); after `nav.mover_wait_s`, plan round them.
        let movers = self.movers_now(scan.stamp_s);
        let reach = self.cfg.planner.inflation_m() + self.cfg.nav.mover_clearance_m;
        let found = self.path.as_deref().and_then(|p| {
            conflict(
                p,
                pose.position(),
                self.cfg.follower.max_speed_mps,
                &movers,
                self.cfg.nav.mover_horizon_s,
                reach,
            )
        });
        // A mover that will reach the robot where it stands: step out of its way (or, with
        // nowhere to go, wait: driving on or round it in its way is worse than letting it pass
        // or strike a robot that stands still, which the report counts apart).
        if let Some((_, until_s)) = self.evading
            && scan.stamp_s > until_s
        {
            self.evading = None;
            self.path = None;
        }
        let evade_s = self.cfg.nav.mover_evade_horizon_s;
        let [length, width] = self.cfg.footprint_m;
        let escape = Escape {
            horizon_s: evade_s,
            reach_m: reach,
            contact_m: 0.5 * length.hypot(width) + CONTACT_MARGIN_M,
            max_m: self.cfg.nav.mover_evade_max_m,
            speed_mps: self.evade_speed_mps(),
            reverse_speed_mps: self.evade_speed_mps(),
            turn_rate_radps: 0.7 * self.cfg.follower.max_turn_rate_radps,
        };
        // Stepped away from: a mover walking straight at the robot (tracked long enough to
        // tell), or one that will reach it where it stands within the path's horizon, which
        // waiting there cannot let pass (a mover seen late, when the robot is already in its
        // lane).
        let here_conflict = matches!(found, Some(Conflict::Here { .. }));
        if self.evading.is_none()
            && evade_s > 0.0
            && (here_conflict
                || heading_for(&movers, pose.position(), evade_s, reach, YOUNG_TRACK_S))
            && let Some(to) = escape_point(pose.position(), pose.theta(), &movers, &escape, |p| {
                self.occupancy.point_free(p)
            })
        {
            self.evading = Some((to, scan.stamp_s + evade_s));
            self.path = Some(vec![pose.position(), to.to]);
            self.follower.reset_path();
            self.stats.evasions += 1;
            self.yield_run = 0;
        }
        let escaping = scan.stamp_s < self.around_movers_until_s || self.evading.is_some();
        let waited_s = f64::from(self.yield_run) * robot.spec().period_s();
        let mut yielding = found.is_some() && !escaping;
        // Waited long enough: a way round the movers (tried every 0.5 s), or, after
        // `mover_give_up_s`, the goal is unreachable.
        let wait_scans = (self.cfg.nav.mover_wait_s / robot.spec().period_s()).ceil() as u32;
        let retry_scans = (0.5 / robot.spec().period_s()).ceil().max(1.0) as u32;
        if yielding
            && self.yield_run >= wait_scans
            && (self.yield_run - wait_scans).is_multiple_of(retry_scans)
        {
            match self.plan_around(pose.position(), goal, &movers) {
                Ok(p) => {
                    planned = true;
                    yielding = false;
                    self.stats.plans += 1;
                    self.stats.mover_replans += 1;
                    self.adopt_plan(p);
                    self.follower.reset_path();
                    self.around_movers_until_s = scan.stamp_s + 0.5;
                    self.yield_run = 0;
                }
                Err(e) if waited_s >= self.cfg.nav.mover_give_up_s => {
                    profiler.end(Stage::Plan);
                    let msg = format!("blocked by a mover for {waited_s:.1} s: {e}");
                    return self.fail(robot, Outcome::Unreachable, msg, Some(estimate));
                }
                // No way round yet: wait on.
                Err(_) => {}
            }
        }
        profiler.end(Stage::Plan);
        if yielding {
            self.yield_run += 1;
            self.stats.yields += 1;
            return self.hold(robot, estimate);
        }
        self.yield_run = 0;

        // 5. Follow and command the wheels.
        profiler.begin(Stage::Follow);
        let path = self.path.as_deref().unwrap_or_default();
        let clearance = self.map_clearance_m(&pose);
        let mut step = self.follower.step(&pose, path, tolerance, clearance, dt_s);
        if let Some((m, _)) = self.evading.filter(|(m, _)| m.reverse) {
            // Backing straight out of a mover's lane: the way the robot came, without the turn
            // the follower would make first.
            let (s, c) = pose.theta().sin_cos();
            let left_m =
                -(m.to - pose.position()).dot(&odoless_robot::nalgebra::Vector2::new(c, s));
            let v = -self.evade_speed_mps();
            step.at_goal = left_m <= tolerance;
            step.turning_in_place = false;
            step.cmd = if step.at_goal {
                WheelCmd::STOP
            } else {
                WheelCmd::new(v, v)
            };
        }
        let mut cmd = step.cmd;
        let sweep_radius = 0.5 * length.hypot(width);
        let turn_room = sweep_radius + self.cfg.nav.turn_clearance_m;
        let turn_clearance = self.turn_clearance_m(clearance, &scan, robot.spec());
        // The reactive safety layer: what this scan shows and the movers, against the
        // footprint swept over the commanded motion (see `crate::nav::safety`).
        let guard = self.guard(&scan, robot.spec(), &pose, &estimate.pose, &movers);
        if step.turning_in_place && (turn_clearance < turn_room || guard.blocks_turn(cmd)) {
            // Turning here would swing the footprint's corners into an obstacle: back out
            // straight along the way the robot came (driven, hence free) first.
            let v = -self.cfg.nav.back_out_speed_mps;
            let back = WheelCmd::new(v, v);
            cmd = if guard.blocks(back) {
                WheelCmd::STOP
            } else {
                back
            };
            self.stats.back_outs += 1;
        } else if guard.blocks(cmd) {
            // Keep only the turning part of the command when that is safe; stand otherwise.
            let turn = 0.5 * (cmd.right_mps - cmd.left_mps);
            let turn_only = WheelCmd::new(-turn, turn);
            cmd = if guard.blocks_turn(turn_only) {
                WheelCmd::STOP
            } else {
                turn_only
            };
            self.stats.safety_stops += 1;
            self.stop_run += 1;
        } else {
            self.stop_run = 0;
        }
        if step.at_goal && self.evading.take().is_some() {
            // Out of the mover's way: stand, and plan to the goal again on the next scan.
            self.path = None;
            cmd = WheelCmd::STOP;
            self.follower.stopped();
        } else if step.at_goal {
            self.stats.goals_reached += 1;
            self.goal += 1;
            self.path = None;
            self.failures_this_goal = 0;
            if self.goal >= self.cfg.goals.len() {
                profiler.end(Stage::Follow);
                let msg = match self.cfg.goals.len() {
                    1 => "reached the goal".to_string(),
                    n => format!("reached all {n} goals"),
                };
                return self.finish(robot, Outcome::Reached, msg, estimate);
            }
            cmd = WheelCmd::STOP;
            self.follower.stopped();
        }
        let sent = robot.command(cmd);
        profiler.end(Stage::Follow);
        self.sent(sent, robot, estimate, cmd, planned, replanned)
    }

    /// The scan without the beams that hit a confirmed mover where it is predicted at this
    /// scan, seen from the SLAM's predicted pose; `None` when none does.
    fn without_movers(
        &self,
        scan: &odoless_robot::Scan,
        spec: &odoless_robot::LaserSpec,
    ) -> Option<odoless_robot::Scan> {
        let last = self.slam.trajectory().last()?;
        let movers: Vec<Mover> = self
            .tracker
            .confirmed()
            .map(|t| Mover::from_track(t, &Pose2::identity(), scan.stamp_s))
            .collect();
        if movers.is_empty() {
            return None;
        }
        let predicted = self
            .slam
            .velocity()
            .predict(&last.pose, scan.stamp_s - last.stamp_s);
        without_movers(
            scan,
            spec,
            &self.beams,
            &predicted,
            &movers,
            self.cfg.nav.mover_clearance_m,
        )
    }

    /// Detects and tracks the movers in `scan`, taken at `pose` (SLAM local frame). Only a
    /// map that knows free space (log-odds) can tell them; with hit counts nothing moves.
    fn track_movers(
        &mut self,
        scan: &odoless_robot::Scan,
        spec: &odoless_robot::LaserSpec,
        pose: &Pose2,
    ) {
        let params = self.tracker.params().clone();
        if !params.enabled || self.slam.map().kind() != odoless_slam::MapKind::LogOdds {
            return;
        }
        let background = Background {
            map: self.slam.map(),
            grid: self.slam.score_grid(),
            free_log_odds: 2.0 * self.cfg.slam.log_odds_miss,
            occupancy: &self.occupancy,
            frame: self.navigation_frame(),
        };
        let points = moving_returns(
            scan,
            spec,
            &self.beams,
            pose,
            &background,
            params.max_range_m,
        );
        let before: Vec<u32> = self.tracker.confirmed().map(|t| t.id).collect();
        self.tracker
            .update(scan.stamp_s, &clusters(&points, &params));
        let new = self
            .tracker
            .confirmed()
            .filter(|t| !before.contains(&t.id))
            .count();
        self.stats.movers_tracked += new as u64;
        // Every TRACK_LOG_PERIOD_S, where each confirmed track seen on this scan is.
        let frame = self.navigation_frame();
        for t in self
            .tracker
            .confirmed()
            .filter(|t| t.seen_s == scan.stamp_s)
        {
            let p = frame.transform_point(&t.position());
            let k = match self.track_log.iter().position(|l| l.id == t.id) {
                Some(k) => k,
                None => {
                    self.track_log.push(MoverTrack {
                        id: t.id,
                        points: Vec::new(),
                    });
                    self.track_log.len() - 1
                }
            };
            let log = &mut self.track_log[k];
            if log
                .points
                .last()
                .is_none_or(|l| scan.stamp_s - l[0] >= TRACK_LOG_PERIOD_S)
            {
                log.points.push([scan.stamp_s, p.x, p.y]);
            }
        }
    }

    /// The movers' tracks as the loop saw them, in the navigation frame.
    pub fn mover_tracks(&self) -> &[MoverTrack] {
        &self.track_log
    }

    /// The confirmed movers in the navigation frame, predicted to `stamp_s`.
    fn movers_now(&self, stamp_s: f64) -> Vec<Mover> {
        let frame = self.navigation_frame();
        self.tracker
            .confirmed()
            .map(|t| Mover::from_track(t, &frame, stamp_s))
            .collect()
    }

    /// The movers tracked now (SLAM local frame), for pictures and reports.
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// Plans with the movers' bodies over the next `nav.mover_horizon_s` added to the
    /// matrices (for this plan only: the movers stay out of the static matrices).
    fn plan_around(
        &mut self,
        from: Point2<f64>,
        goal: Point2<f64>,
        movers: &[Mover],
    ) -> Result<odoless_planner::Plan, PlanError> {
        let points = swept_points(movers, self.cfg.nav.mover_horizon_s);
        let (occupancy, plan_occupancy) = (self.occupancy.clone(), self.plan_occupancy.clone());
        self.occupancy.add_points(&points);
        self.plan_occupancy.add_points(&points);
        let result = self.plan_to(from, goal);
        self.occupancy = occupancy;
        self.plan_occupancy = plan_occupancy;
        result
    }

    /// Adds the map's obstacle cells to the occupancy matrices (cells already there cost one
    /// lookup each; only new ones touch their safety-zone disc). A log-odds map is re-read in
    /// full every `rebuild_every_inserts` insertions, so freed cells leave the matrices too.
    fn update_occupancy(&mut self) {
        self.inserts += 1;
        let every = self.cfg.nav.rebuild_every_inserts.max(1);
        if self.navigation_map().kind() == odoless_slam::MapKind::LogOdds
            && self.inserts.is_multiple_of(every)
        {
            // The same matrices as a rebuild, recomputed only where cells came or went.
            let points = self.obstacle_points();
            self.occupancy.set_obstacles(&points);
            self.plan_occupancy.set_obstacles(&points);
        } else {
            let points = self.new_obstacle_points();
            self.occupancy.add_points(&points);
            self.plan_occupancy.add_points(&points);
        }
    }

    /// Builds the occupancy matrices afresh from the map's obstacles.
    fn rebuild_occupancy(&mut self) {
        let points = self.obstacle_points();
        for occ in [&mut self.occupancy, &mut self.plan_occupancy] {
            if let Ok(o) = Occupancy::from_points(
                *occ.geometry(),
                &points,
                occ.inflation_m(),
                occ.unknown_blocked(),
            ) {
                *occ = o;
            }
        }
    }

    /// The centres of the navigation map's obstacle cells (with a log-odds map, those at
    /// least `nav.obstacle_min_log_odds` when that is set).
    fn obstacle_points(&self) -> Vec<Point2<f64>> {
        let map = self.navigation_map();
        match self.obstacle_rule(map) {
            ObstacleRule::AtLeast(min) => map
                .occupied_cells()
                .filter(|c| map.value(*c) >= min)
                .map(|c| map.geometry().center_of(c))
                .collect(),
            ObstacleRule::NoSpecks(speck) => without_specks(map, speck),
            ObstacleRule::Occupied => map.obstacle_points_m(),
        }
    }

    /// Which of `map`'s occupied cells are obstacles for the matrices.
    fn obstacle_rule(&self, map: &odoless_slam::Map) -> ObstacleRule {
        let fading = map.kind() == odoless_slam::MapKind::LogOdds;
        match self.cfg.nav.obstacle_min_log_odds {
            Some(min) if fading => ObstacleRule::AtLeast(min),
            // A speck: one cell hit about once, with no occupied neighbour. A real surface
            // makes a chain of cells at 1 cm or is hit again by the next scan written; a lone
            // return in free space is a mixed pixel the filter let through (hidden-obstacle
            // seed 17: one such cell 4 cm from the goal made it unreachable). The reactive
            // layer still sees what the matrix leaves out.
            None if fading => ObstacleRule::NoSpecks(1.5 * self.cfg.slam.log_odds_hit),
            _ => ObstacleRule::Occupied,
        }
    }

    /// What [`Self::obstacle_points`] holds now that the last insertion may have added: the
    /// obstacles among the cells the scan fell in and their neighbours, the only cells whose
    /// value or whose neighbours' occupancy it raised (a speck that gains a neighbour is one
    /// no more). The matrices only gain cells between rebuilds, so adding these gives what
    /// adding every obstacle of the map would, at the cost of the scan rather than of the map
    /// (building-30m: some 100 000 cells each insertion). The loop closure's corrected map
    /// takes its scans in at other poses: then the whole map is read.
    fn new_obstacle_points(&self) -> Vec<Point2<f64>> {
        if self.slam.corrected().is_some() {
            return self.obstacle_points();
        }
        let map = self.slam.map();
        // Many returns share a cell: each once.
        let mut hit: Vec<Cell> = map.last_scan_cells().to_vec();
        hit.sort_unstable_by_key(|c| (c.iy, c.ix));
        hit.dedup();
        hit.retain(|&c| map.is_occupied(c));
        let rule = self.obstacle_rule(map);
        let mut cells = Vec::with_capacity(hit.len());
        for &c in &hit {
            match rule {
                ObstacleRule::AtLeast(min) => {
                    if map.value(c) >= min {
                        cells.push(c);
                    }
                }
                ObstacleRule::NoSpecks(speck) => {
                    if not_a_speck(map, c, speck) {
                        cells.push(c);
                    }
                    // An occupied neighbour of an occupied cell is no speck.
                    cells.extend(
                        (-1..=1)
                            .flat_map(|dy| (-1..=1).map(move |dx| Cell::new(c.ix + dx, c.iy + dy)))
                            .filter(|&n| n != c && map.is_occupied(n)),
                    );
                }
                ObstacleRule::Occupied => cells.push(c),
            }
        }
        cells
            .into_iter()
            .map(|c| map.geometry().center_of(c))
            .collect()
    }

    /// The map the robot navigates in: the loop closure's corrected map once there is one,
    /// the SLAM's own otherwise.
    fn navigation_map(&self) -> &odoless_slam::Map {
        self.slam.corrected().map_or(self.slam.map(), |f| &f.map)
    }

    /// The frame the robot navigates in, from the SLAM's local one: the loop closure's
    /// correction once there is one, the identity otherwise.
    fn navigation_frame(&self) -> Pose2 {
        self.slam
            .corrected()
            .map_or(Pose2::identity(), |f| f.transform)
    }

    /// A pose of the SLAM's local frame in the frame the robot navigates in.
    fn navigation_pose(&self, local: &Pose2) -> Pose2 {
        self.slam.corrected().map_or(*local, |f| f.place(local))
    }

    /// The SLAM writes a scan into its map only at keyframes (after enough motion), so a robot
    /// the reactive stop holds next to something it sees up close would never get it into the
    /// matrix: then the valid points of this scan within `live_obstacle_range_m` are added
    /// directly (paper §4: the matrix must follow what the sensor sees).
    fn add_live_obstacles(
        &mut self,
        scan: &odoless_robot::Scan,
        spec: &odoless_robot::LaserSpec,
        pose: &Pose2,
    ) {
        let range = self.cfg.nav.live_obstacle_range_m;
        if range <= 0.0 {
            return;
        }
        // The returns nearer than the SLAM's minimum range too, which its filter drops for the
        // map (the paper's 15 cm): the box ahead that held the robot reaches nearer than that,
        // and a replan that does not see what held it plans the same path again.
        let min_range = self.cfg.slam.min_range_m.min(range);
        let near = scan
            .returns(spec)
            .filter(|&(_, _, r)| r < min_range)
            .map(|(_, a, r)| Point2::new(r * a.cos(), r * a.sin()));
        let points: Vec<Point2<f64>> = odoless_slam::filter_scan(scan, spec, &self.cfg.slam)
            .points
            .iter()
            .filter(|p| p.range_m <= range)
            .map(|p| p.local)
            .chain(near)
            .map(|p| pose.transform_point(&p))
            .collect();
        self.occupancy.add_points(&points);
        self.plan_occupancy.add_points(&points);
    }

    /// Whether the part of `path` still ahead of the robot crosses a blocked cell.
    fn path_blocked(&self, path: &[Point2<f64>], pose: &Pose2) -> bool {
        let ahead = self.follower.progress().min(path.len().saturating_sub(1));
        let rest = &path[ahead..];
        if rest.len() < 2 {
            return false;
        }
        // The path itself is checked, from the robot's projection onto its current segment on:
        // the follower cuts corners, so a line from the robot to the next vertex may graze the
        // safety zone the path itself keeps clear of. A projection inside the zone (the escape
        // segment of a start caught in it, or a map update around the robot) is skipped.
        let (a, b) = (rest[0], rest[1]);
        let ab = b - a;
        let u = if ab.norm_squared() > 0.0 {
            ((pose.position() - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let projection = a + ab * u;
        let escaping = ahead == 0
            && self
                .last_plan
                .as_ref()
                .is_some_and(|p| p.escaped_to.is_some());
        if !escaping && self.occupancy.point_free(projection) {
            let mut p = vec![projection];
            p.extend_from_slice(&rest[1..]);
            !self.occupancy.path_is_free(&p)
        } else {
            !self.occupancy.path_is_free(&rest[1..])
        }
    }

    /// Plans with the extra margin first, then with the nominal safety zone; the path must be
    /// free in the nominal matrix either way.
    fn plan_to(
        &self,
        from: Point2<f64>,
        goal: Point2<f64>,
    ) -> Result<odoless_planner::Plan, PlanError> {
        let mut params = self.cfg.planner.clone();
        // A new seed per attempt, derived deterministically from the scenario seed.
        params.seed = params
            .seed
            .wrapping_add(self.stats.plans + self.stats.plan_failures);
        // A robot caught in the safety zone (a map update around it, a phantom cell under it)
        // first leaves it straight to the nearest free cell of any region — the cell just
        // outside the zone it is in, not one beyond a gap too narrow for it — and the plan
        // starts there.
        let mut start = from;
        if !self.occupancy.point_free(from) {
            let max_m = self.cfg.planner.escape_max_m;
            start = nearest_free(&self.occupancy, from, max_m).ok_or(PlanError::StartBlocked {
                x: from.x,
                y: from.y,
                escape_max_m: max_m,
            })?;
        }
        let mut p = match plan(&self.plan_occupancy, start, goal, &params) {
            Ok(p)
                if self.cfg.nav.plan_extra_margin_m > 0.0
                    && self.occupancy.path_is_free(&p.smoothed) =>
            {
                p
            }
            _ => match plan(&self.occupancy, start, goal, &params) {
                Ok(p) => p,
                // Cut off from the goal only because the zone the robot stands in closes a
                // passage (a map update around it): not proven. The planner's own escape, to the
                // nearest free cell of the goal's region, is the fallback; if that fails too,
                // the failure counts as an attempt, not as proof.
                Err(PlanError::Unreachable) if start != from => {
                    return plan(&self.occupancy, from, goal, &params).map_err(|_| {
                        PlanError::StartBlocked {
                            x: from.x,
                            y: from.y,
                            escape_max_m: self.cfg.planner.escape_max_m,
                        }
                    });
                }
                Err(e) => return Err(e),
            },
        };
        if start != from {
            p.raw.insert(0, from);
            p.smoothed.insert(0, from);
            p.escaped_to = Some(start);
        }
        Ok(p)
    }

    fn plan_failed<R: Drive>(
        &mut self,
        robot: &mut R,
        e: PlanError,
        estimate: Estimate,
    ) -> StepInfo {
        self.stats.plan_failures += 1;
        self.path = None;
        let proven = matches!(e, PlanError::Unreachable | PlanError::GoalBlocked { .. });
        if proven {
            self.unreachable_run += 1;
            if self.unreachable_run >= self.cfg.nav.unreachable_confirm_scans {
                return self.fail(robot, Outcome::Unreachable, e.to_string(), Some(estimate));
            }
        } else {
            self.failures_this_goal += 1;
            if self.failures_this_goal >= self.cfg.nav.max_plan_failures {
                let msg = format!("{} planning attempts failed: {e}", self.failures_this_goal);
                return self.fail(robot, Outcome::Unreachable, msg, Some(estimate));
            }
        }
        self.hold(robot, estimate)
    }

    /// The speed of a step out of a mover's way, m/s: what the escape's checks assume, and what
    /// backing out drives.
    fn evade_speed_mps(&self) -> f64 {
        0.5 * self.cfg.follower.max_speed_mps
    }

    /// The safety layer's view of this scan: its returns near the robot and the movers, in the
    /// robot's frame (`pose` in the navigation frame, `local_pose` the same in the SLAM's).
    fn guard(
        &self,
        scan: &odoless_robot::Scan,
        spec: &odoless_robot::LaserSpec,
        pose: &Pose2,
        local_pose: &Pose2,
        movers: &[Mover],
    ) -> Guard {
        let [length_m, width_m] = self.cfg.footprint_m;
        let footprint = Footprint {
            length_m,
            width_m,
            margin_m: SAFETY_MARGIN_M,
        };
        let stop_m = self.cfg.nav.stop_distance_m;
        let reach = footprint.radius_m() + stop_m;
        let front_box = self.front_box();
        // Each return at the median range of the GUARD_RUN returns around it: a surface is
        // seen through the range noise, and one noisy return of a wall outside the footprint's
        // reach (25 mm on a noisy laser) does not stop the robot in every narrow passage (nor
        // one 2.5 cm short of a wall at the safety zone's edge in the box ahead: noisy-sensor
        // seed 26 stood there for 22 s).
        let returns: Vec<((f64, f64), f64)> = self.beams.directed_ranges(scan, spec).collect();
        let radius = front_box.map_or(reach, |b| reach.max(b.radius_m()));
        let points = denoised_points(&returns, radius);
        let ahead = front_box.is_some_and(|b| points.iter().any(|p| b.holds(p)));
        // What the map does not explain: no mapped obstacle's score kernel reaches it and it
        // lies outside every mapped obstacle's safety zone (so that the noise of a wall's
        // returns never counts, as for the movers): a mover, an object first seen up close, a
        // wall the robot started against.
        let grid = self.slam.score_grid();
        let unmapped = points
            .into_iter()
            .filter(|p| {
                p.coords.norm() <= reach
                    && grid.value(grid.geometry().cell_of(local_pose.transform_point(p))) == 0
                    && self.occupancy.point_free(pose.transform_point(p))
            })
            .collect();
        let movers = movers
            .iter()
            .map(|m| mover_seen_from(m, pose.position(), pose.theta()))
            .collect();
        Guard {
            footprint,
            stop_m,
            limits: self.cfg.limits,
            ahead,
            unmapped,
            movers,
        }
    }

    /// The box in front of the robot within the stop distance (`None` with no stop
    /// distance).
    fn front_box(&self) -> Option<FrontBox> {
        let d = self.cfg.nav.stop_distance_m;
        if d <= 0.0 {
            return None;
        }
        let [length, width] = self.cfg.footprint_m;
        Some(FrontBox {
            front_m: 0.5 * length,
            depth_m: d,
            half_width_m: 0.5 * width + SAFETY_MARGIN_M,
            zone_m: self.cfg.planner.inflation_m(),
        })
    }

    /// The room a turn in place has: the map's clearance (`map_clearance_m`), or none when
    /// this scan shows a surface nearer than `slam.min_range_m`, which the map never holds (the
    /// paper's 15 cm filter is for the map, not for collisions): a robot that starts with its
    /// front against a wall backs out until the wall is far enough to be mapped, instead of
    /// swinging its corners into it. (Backing out only until the near surface cleared the
    /// corners left 1 cm, and the range noise took it: 1 seed in 50 still hit the wall.)
    fn turn_clearance_m(
        &self,
        map_clearance_m: f64,
        scan: &odoless_robot::Scan,
        spec: &odoless_robot::LaserSpec,
    ) -> f64 {
        let ranges: Vec<f64> = scan.return_ranges_m(spec).collect();
        if near_surface_m(&ranges, self.cfg.slam.min_range_m).is_finite() {
            0.0
        } else {
            map_clearance_m
        }
    }

    /// Distance from the robot to the nearest mapped obstacle within the search radius, behind
    /// the robot too (where the laser is blind): what the follower slows down for and what a
    /// turn in place must clear.
    fn map_clearance_m(&self, pose: &Pose2) -> f64 {
        let map = self.navigation_map();
        let g = map.geometry();
        let r = self.cfg.nav.clearance_search_m;
        let here = pose.position();
        let lo = g.cell_of(here - odoless_robot::nalgebra::Vector2::new(r, r));
        let hi = g.cell_of(here + odoless_robot::nalgebra::Vector2::new(r, r));
        let mut best = r;
        map.occupied_in(lo, hi, |c| best = best.min((g.center_of(c) - here).norm()));
        best
    }

    /// The step's result once the wheels took `cmd` (or failed to: then the run ends).
    fn sent<R: Drive>(
        &mut self,
        sent: Result<(), DeviceError>,
        robot: &mut R,
        estimate: Estimate,
        cmd: WheelCmd,
        planned: bool,
        replanned: bool,
    ) -> StepInfo {
        if let Err(e) = sent {
            let msg = device_message("drive", &e);
            return self.fail(robot, Outcome::Error, msg, Some(estimate));
        }
        StepInfo {
            estimate,
            cmd,
            planned,
            replanned,
            finished: None,
            message: None,
        }
    }

    /// Stops and waits this scan.
    fn hold<R: Drive>(&mut self, robot: &mut R, estimate: Estimate) -> StepInfo {
        self.follower.stopped();
        self.sent(robot.stop(), robot, estimate, WheelCmd::STOP, false, false)
    }

    fn finish<R: Drive>(
        &mut self,
        robot: &mut R,
        outcome: Outcome,
        msg: String,
        estimate: Estimate,
    ) -> StepInfo {
        self.fail(robot, outcome, msg, Some(estimate))
    }

    /// Ends the run: the wheels stop whatever the outcome.
    fn fail<R: Drive>(
        &mut self,
        robot: &mut R,
        outcome: Outcome,
        message: String,
        estimate: Option<Estimate>,
    ) -> StepInfo {
        let _ = robot.stop();
        self.follower.stopped();
        self.finished = Some(outcome);
        let estimate = estimate.unwrap_or_else(|| empty_estimate(self.slam.pose()));
        StepInfo {
            estimate,
            cmd: WheelCmd::STOP,
            planned: false,
            replanned: false,
            finished: Some(outcome),
            message: Some(message),
        }
    }
}

/// The centre of the free cell nearest to `p` within `max_m`, if any.
fn nearest_free(occ: &Occupancy, p: Point2<f64>, max_m: f64) -> Option<Point2<f64>> {
    let g = *occ.geometry();
    let home = g.cell_of(p);
    let reach = (max_m / g.resolution_m).ceil() as i32;
    let mut best: Option<(f64, Point2<f64>)> = None;
    for iy in home.iy - reach..=home.iy + reach {
        for ix in home.ix - reach..=home.ix + reach {
            let c = g.center_of(Cell::new(ix, iy));
            let d = (c - p).norm();
            if d <= max_m && best.is_none_or(|b| d < b.0) && occ.point_free(c) {
                best = Some((d, c));
            }
        }
    }
    best.map(|b| b.1)
}

fn device_message(which: &str, e: &DeviceError) -> String {
    format!("{which}: {e}")
}

fn empty_estimate(pose: Pose2) -> Estimate {
    Estimate::uncertain(0.0, pose, None)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The box ahead reads the returns through their noise: a wall 17 cm ahead, at the safety
    /// zone's edge, whose returns dip 3 cm short on one beam in four, is not in the box
    /// (noisy-sensor seed 26 stood before one for 22 s); a surface 12 cm ahead is.
    #[test]
    fn the_box_ahead_sees_surfaces_not_noise() {
        let front_box = FrontBox {
            front_m: 0.1,
            depth_m: 0.04,
            half_width_m: 0.09,
            zone_m: 0.16,
        };
        let wall = |x: f64| -> Vec<((f64, f64), f64)> {
            (0..200)
                .map(|i| {
                    let a = (f64::from(i) - 100.0).to_radians() * 0.25;
                    let r = x / a.cos() + if i % 4 == 0 { -0.03 } else { 0.005 };
                    (a.sin_cos(), r)
                })
                .collect()
        };
        let far = wall(0.17);
        assert!(far.iter().any(|&((s, c), r)| {
            let p = Point2::new(r * c, r * s);
            front_box.holds(&p)
        }));
        let seen = |returns: &[((f64, f64), f64)]| {
            denoised_points(returns, front_box.radius_m())
                .iter()
                .any(|p| front_box.holds(p))
        };
        assert!(!seen(&far));
        assert!(seen(&wall(0.12)));
    }

    /// A lone cell hit once is a speck and stays out of the matrix; a wall's cells, or the same
    /// cell hit by a second scan, go in.
    #[test]
    fn a_speck_stays_out_of_the_matrix() {
        let params = odoless_slam::SlamParams::default();
        let mut map = odoless_slam::Map::new(&params);
        let wall: Vec<Point2<f64>> = (-20..=20)
            .map(|i| Point2::new(1.005, f64::from(i) * 0.01 + 0.005))
            .collect();
        let speck = Point2::new(0.505, 0.505);
        let mut points = wall.clone();
        points.push(speck);
        map.insert_scan(&Pose2::identity(), &points, &[]);
        let at =
            |cells: &[Point2<f64>], p: Point2<f64>| cells.iter().any(|c| (c - p).norm() < 0.01);
        let threshold = 1.5 * params.log_odds_hit;
        let kept = without_specks(&map, threshold);
        assert!(!at(&kept, speck), "{kept:?}");
        assert!(wall.iter().all(|p| at(&kept, *p)), "{kept:?}");
        assert_eq!(kept.len(), map.occupied_cells().count() - 1);
        map.insert_scan(&Pose2::identity(), &[speck], &[]);
        assert!(at(&without_specks(&map, threshold), speck));
    }

    /// A wall 11 cm away is a near surface through the noise; a wall 17 cm away whose noisy
    /// returns dip under 15 cm on one beam in four is not, nor is a lone mixed return.
    #[test]
    fn near_surfaces_are_runs_of_returns_not_lone_ones() {
        let noisy = |base: f64| -> Vec<f64> {
            (0..200)
                .map(|i| base + if i % 4 == 0 { -0.03 } else { 0.01 })
                .collect()
        };
        let near = near_surface_m(&noisy(0.11), 0.15);
        assert!((near - 0.11).abs() < 0.031, "{near}");
        assert!(near_surface_m(&noisy(0.17), 0.15).is_infinite());
        let mut far = vec![2.0; 100];
        far[50] = 0.05;
        assert!(near_surface_m(&far, 0.15).is_infinite());
        assert!(near_surface_m(&[], 0.15).is_infinite());
    }

    proptest::proptest! {
        /// The sliding count of near returns picks the runs that counting each run afresh
        /// picks: the same nearest median, to the bit.
        #[test]
        fn near_surface_slides_its_count(
            ranges in proptest::collection::vec(0.0..0.4f64, 0..60),
            min_range_m in 0.05..0.3f64,
        ) {
            let counted = ranges
                .windows(NEAR_RUN)
                .filter(|run| run.iter().filter(|r| **r < min_range_m).count() > NEAR_RUN / 2)
                .map(|run| median_of::<NEAR_RUN>(run.iter().copied()))
                .fold(f64::INFINITY, f64::min);
            proptest::prop_assert_eq!(near_surface_m(&ranges, min_range_m).to_bits(), counted.to_bits());
        }
    }
}
