//! The mapper: one [`Slam::update`] per scan, as the paper's Fig. 3 flowchart.

use crate::corrected::{CorrectedFrame, Follower};
use crate::filter::{BeamDirections, ScanPoint, filter_scan_with};
use crate::gate::{Uncertainty, constraint_ratio};
use crate::last_scan::LastScan;
use crate::lookahead::Pending;
use crate::loop_closure::{Closure, LoopCloser, LoopClosureStats};
use crate::loop_closure_worker::{Closer, KeyframeData};
use crate::matcher::{MatchResult, match_in_window, match_step, second_place, track};
use crate::motion::Velocity;
use crate::ridge::ridge_score;
use crate::surface::{SurfaceJoin, surface_samples};
use crate::{Map, ScoreGrid, SearchWindow, SlamError, SlamParams};
use odoless_robot::nalgebra::Point2;
use odoless_robot::{LaserSpec, Pose2, Scan, floor_as_i64};

/// How many trusted matches the first window's fit is compared with.
const RECENT_FITS: usize = 5;

/// Half-width of the heading range of the first window's check (see
/// [`SlamParams::first_window_check_ratio`]), rad: 2°, the few steps a refined heading moves.
const CHECK_HEADING_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;

/// The best place for `points` on `grid` over the normal window's translations round
/// `guess`, at `heading_rad` (±2°), with the prior: what the first window's check and
/// verification and the last scan's second opinion search (the failures they catch are a step
/// long, not turned).
pub(crate) fn match_along(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    from: Option<&Pose2>,
    guess: &Pose2,
    heading_rad: f64,
    params: &SlamParams,
) -> MatchResult {
    let centre = Pose2::new(guess.x(), guess.y(), heading_rad);
    match_step(
        grid,
        points,
        from,
        centre,
        &along_window(params),
        params,
        1.0,
        None,
    )
}

/// The normal window's translations at one heading (±2°): see [`match_along`].
fn along_window(params: &SlamParams) -> SearchWindow {
    SearchWindow::new(
        params.window_linear_m,
        CHECK_HEADING_RAD,
        params.angular_step_rad,
        params.resolution_m,
    )
}
/// How far the first window's verification moves the normal window's answer to tell whether
/// the scan pins it, m (as the loop closure's `ambiguity_shift_m`).
const VERIFY_SHIFT_M: f64 = 0.3;

/// What one update concluded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// The scan's stamp (its first step), s.
    pub stamp_s: f64,
    /// The sensor pose at the scan's first step.
    pub pose: Pose2,
    /// The motion prior's prediction the search started from (the last pose without one).
    pub prediction: Pose2,
    /// Data_fit of the match (eq. 3), in units of g (0 when nothing was matched).
    pub score: u32,
    /// 1 − f(z) of the match (eq. 2).
    pub fit: f64,
    /// Whether the pose is not to be trusted; `reason` says why.
    pub uncertain: bool,
    /// Why the estimate is uncertain.
    pub reason: Option<Uncertainty>,
    /// Whether the scan was written into the map.
    pub inserted: bool,
    /// Searches of the normal window re-centred on an optimum on its border (see
    /// [`SlamParams::border_searches`]).
    pub border_searches: u32,
    /// Whether the first (small) window's answer stood (see
    /// [`SlamParams::first_window_linear_m`]).
    pub first_window: bool,
    /// The first window's answer and its fit, whether it stood or not (`None` when it was not
    /// searched).
    pub first_window_answer: Option<(Pose2, f64)>,
    /// Whether the first window's answer fitted as well as the recent matches but gave way
    /// to the normal window's (see [`SlamParams::first_window_verify_ridge_ratio`]).
    pub first_window_overruled: bool,
    /// Whether the last inserted scan pointed at the place taken (see
    /// [`SlamParams::last_scan_check_margin`]).
    pub moved_by_last_scan: bool,
    /// Whether the refined prediction stood, without a window (see [`SlamParams::tracking_max_interval_s`]).
    pub tracked: bool,
    /// Whether the wide window was needed.
    pub relocalised: bool,
    /// The full-turn search's answer and its fit, when the match fitted poorly enough to
    /// search every heading (see [`SlamParams::full_turn_fit_ratio`]); `None` when it was
    /// not searched.
    pub full_turn_answer: Option<(Pose2, f64)>,
    /// Whether the full-turn search's answer was taken.
    pub full_turn: bool,
    /// The second place the SLAM followed from this scan on, and its fit (see
    /// [`SlamParams::lookahead_scans`]); `None` when it followed the match alone.
    pub second_place: Option<(Pose2, f64)>,
    /// Whether this scan ended a lookahead that kept the second place: the poses since the
    /// fork changed ([`Slam::revised`] holds their new estimates).
    pub switched: bool,
    /// Data_valid: valid points in the scan (all of them, before taking every N-th).
    pub valid_points: usize,
    /// Grid lookups of the matches made.
    pub lookups: u64,
}

impl Estimate {
    /// An uncertain estimate at `pose` that matched and inserted nothing (the state before a
    /// match, or what a caller reports when it has no scan).
    pub fn uncertain(stamp_s: f64, pose: Pose2, reason: Option<Uncertainty>) -> Self {
        Self {
            stamp_s,
            pose,
            prediction: pose,
            score: 0,
            fit: 0.0,
            uncertain: true,
            reason,
            inserted: false,
            border_searches: 0,
            first_window: false,
            first_window_answer: None,
            first_window_overruled: false,
            moved_by_last_scan: false,
            tracked: false,
            relocalised: false,
            full_turn_answer: None,
            full_turn: false,
            second_place: None,
            switched: false,
            valid_points: 0,
            lookups: 0,
        }
    }
}

/// One entry of the trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectoryPoint {
    /// Scan stamp, s.
    pub stamp_s: f64,
    /// Estimated sensor pose at that time.
    pub pose: Pose2,
    /// Whether it was flagged uncertain.
    pub uncertain: bool,
}

/// A map and its score grid.
#[derive(Clone, Debug)]
struct Submap {
    map: Map,
    grid: ScoreGrid,
}

impl Submap {
    fn new(params: &SlamParams) -> Self {
        let map = Map::new(params);
        let grid = ScoreGrid::build(&map, params);
        Self { map, grid }
    }

    fn insert(&mut self, pose: &Pose2, points: &[Point2<f64>], surface: &[Point2<f64>]) {
        self.insert_map_only(pose, points, surface);
        self.update_grid();
    }

    /// Writes a scan into the map only: the score grid catches up (over the union of the
    /// changed cells) when [`Self::update_grid`] is called.
    fn insert_map_only(&mut self, pose: &Pose2, points: &[Point2<f64>], surface: &[Point2<f64>]) {
        self.map.insert_scan(pose, points, surface);
    }

    fn update_grid(&mut self) {
        self.grid.update(&mut self.map);
    }
}

/// The two local submaps of `SlamParams::submap_scans` = K: scans are matched against
/// `matching`, which holds the last K to 2K inserted scans; `filling` holds those after the
/// K-th of `matching` and replaces it when `matching` is full.
#[derive(Clone, Debug)]
struct Submaps {
    matching: Submap,
    filling: Submap,
}

/// A scan waiting to be written into the whole map: pose, returns, surface samples.
type HeldInsert = (Pose2, Vec<Point2<f64>>, Vec<Point2<f64>>);

/// Odometry-free SLAM: keeps the map and the pose history.
#[derive(Debug)]
pub struct Slam {
    params: SlamParams,
    spec: LaserSpec,
    /// The laser's step directions, worked out once.
    directions: BeamDirections,
    start: Pose2,
    map: Map,
    /// The whole map's score grid, when the scans are matched against the whole map.
    grid: ScoreGrid,
    /// The local submaps, when they are matched against those instead.
    submaps: Option<Submaps>,
    trajectory: Vec<TrajectoryPoint>,
    velocity: Velocity,
    last_inserted: Option<Pose2>,
    /// The fits of the last few trusted matches, newest last: what the first window's fit is
    /// compared with.
    recent_fits: std::collections::VecDeque<f64>,
    /// The pose graph over the inserted scans, when loop closure is on.
    closer: Option<Closer>,
    /// The last inserted scan's own score grid, when its second opinion is asked for
    /// (`last_scan_check_margin`).
    last_scan: Option<LastScan>,
    /// The corrected frame, when a closed loop follows the loop closure.
    follower: Option<Follower>,
    /// A second place followed beside the match (`lookahead_scans`).
    pending: Option<Box<Pending<Slam>>>,
    /// The keyframes inserted while a lookahead is pending, for the loop closure once it is
    /// decided (only the side kept hands its own over).
    held: Option<Vec<KeyframeData>>,
    /// The scans to write into the whole map once a pending lookahead is decided (with
    /// submaps the whole map is not matched against, so it can wait; a fork has none of its
    /// own, only these).
    held_inserts: Option<Vec<HeldInsert>>,
    /// The estimates the last update replaced, when it kept the second place.
    revised: Vec<Estimate>,
    /// Whether this SLAM may follow a second place (not itself a fork).
    may_fork: bool,
}

impl Slam {
    /// A SLAM whose map frame puts the sensor at `start` for the first scan.
    pub fn new(params: SlamParams, spec: LaserSpec, start: Pose2) -> Result<Self, SlamError> {
        params.validate()?;
        spec.validate().map_err(|reason| SlamError::InvalidParam {
            field: "laser",
            reason,
        })?;
        let map = Map::new(&params);
        let grid = ScoreGrid::build(&map, &params);
        let submaps = (params.submap_scans > 0).then(|| Submaps {
            matching: Submap::new(&params),
            filling: Submap::new(&params),
        });
        let closer = params.loop_closure.enabled.then(|| Closer::new(&params));
        Ok(Self {
            params,
            directions: BeamDirections::new(&spec),
            spec,
            start,
            map,
            grid,
            submaps,
            trajectory: Vec::new(),
            velocity: Velocity::default(),
            last_inserted: None,
            recent_fits: std::collections::VecDeque::new(),
            closer,
            last_scan: None,
            follower: None,
            pending: None,
            held: None,
            held_inserts: None,
            revised: Vec::new(),
            may_fork: true,
        })
    }

    /// The effective parameters.
    pub fn params(&self) -> &SlamParams {
        &self.params
    }

    /// The map (obstacle cells in world metres via [`Map::obstacle_points_m`]).
    pub fn map(&self) -> &Map {
        &self.map
    }

    /// The score grid the matcher uses (g of eq. 3 and its pyramid): the whole map's, or the
    /// local submap's when `submap_scans` > 0.
    pub fn score_grid(&self) -> &ScoreGrid {
        self.submaps
            .as_ref()
            .map_or(&self.grid, |s| &s.matching.grid)
    }

    /// Bytes held by the map, its score grid and, with `submap_scans` > 0, both local submaps'
    /// maps and score grids (and a pending lookahead's fork's): what the SLAM's memory grows
    /// with, beside its trajectory.
    pub fn memory_bytes(&self) -> usize {
        let submaps = self.submaps.as_ref().map_or(0, |s| {
            [&s.matching, &s.filling]
                .iter()
                .map(|m| m.map.memory_bytes() + m.grid.memory_bytes())
                .sum()
        });
        let closer = self
            .closer
            .as_ref()
            .map_or(0, |c| c.read(LoopCloser::memory_bytes));
        let fork = self.pending.as_ref().map_or(0, |p| p.fork.memory_bytes());
        self.map.memory_bytes() + self.grid.memory_bytes() + submaps + closer + fork
    }

    /// Every estimate so far, in order.
    pub fn trajectory(&self) -> &[TrajectoryPoint] {
        &self.trajectory
    }

    /// The latest pose (the start pose before the first scan).
    pub fn pose(&self) -> Pose2 {
        self.trajectory.last().map_or(self.start, |t| t.pose)
    }

    /// The current velocity estimate.
    pub fn velocity(&self) -> Velocity {
        self.velocity
    }

    /// Processes one scan (paper Fig. 3). With `lookahead_scans`, a fork following a second
    /// place processes it too, and the scan that ends the lookahead may return the fork's
    /// estimate ([`Estimate::switched`]; the ones before it in [`Slam::revised`]).
    pub fn update(&mut self, scan: &Scan) -> Estimate {
        self.revised.clear();
        let was_pending = self.pending.is_some();
        let e = self.update_one(scan);
        let Some(p) = self.pending.as_mut().filter(|_| was_pending) else {
            return e;
        };
        let f = p.fork.update_one(scan);
        if p.tally(&e, f) {
            self.decide().unwrap_or(e)
        } else {
            e
        }
    }

    /// The estimates of the scans before this one that the last update replaced (it ended a
    /// lookahead that kept the second place), oldest first; empty otherwise.
    pub fn revised(&self) -> &[Estimate] {
        &self.revised
    }

    /// Decides a pending lookahead now (at the end of a log), on the scans seen so far.
    /// Returns whether the second place was kept ([`Slam::revised`] then holds the new
    /// estimates, the last scan's included).
    pub fn finish_lookahead(&mut self) -> bool {
        self.revised.clear();
        match self.decide() {
            Some(last) => {
                self.revised.push(last);
                true
            }
            None => false,
        }
    }

    /// Ends the pending lookahead: the side that scores better (see `lookahead.rs`) becomes
    /// the SLAM, and its held writes and keyframes go into the whole map and the loop closure.
    /// Returns the fork's estimate of the latest scan when the fork won (the earlier ones in
    /// `revised`).
    fn decide(&mut self) -> Option<Estimate> {
        let p = *self.pending.take()?;
        let wins = p.fork_wins(self.params.lookahead_step_change_weight);
        let mut last = None;
        if wins {
            let mut fork = p.fork;
            fork.closer = self.closer.take();
            fork.follower = self.follower.take();
            fork.may_fork = true;
            if fork.held_inserts.is_some() {
                fork.map = std::mem::replace(&mut self.map, Map::new(&self.params));
            }
            *self = fork;
            let mut estimates = p.fork_estimates;
            last = estimates.pop().map(|e| Estimate {
                switched: true,
                ..e
            });
            self.revised = estimates;
        }
        for (pose, points, surface) in self.held_inserts.take().unwrap_or_default() {
            self.map.insert_scan(&pose, &points, &surface);
        }
        for kf in self.held.take().unwrap_or_default() {
            self.send_keyframe(kf);
        }
        last
    }

    /// The SLAM's state as it is, to follow a second place in: no loop closure of its own
    /// (its keyframes are held) and no second place of its own.
    fn fork(&self) -> Slam {
        let (held, held_inserts) = self.holding();
        Slam {
            params: self.params.clone(),
            spec: self.spec.clone(),
            directions: self.directions.clone(),
            start: self.start,
            // With submaps the whole map is only written, and the fork's writes wait for
            // the decision: no copy of it (tens of MiB on a building).
            map: if self.submaps.is_some() {
                Map::new(&self.params)
            } else {
                self.map.clone()
            },
            grid: self.grid.clone(),
            submaps: self.submaps.clone(),
            trajectory: self.trajectory.clone(),
            velocity: self.velocity,
            last_inserted: self.last_inserted,
            recent_fits: self.recent_fits.clone(),
            closer: None,
            last_scan: self.last_scan.clone(),
            follower: None,
            pending: None,
            held,
            held_inserts,
            revised: Vec::new(),
            may_fork: false,
        }
    }

    /// Empty buffers for what waits on a lookahead's decision: the loop closure's keyframes
    /// (with loop closure on) and the whole map's writes (with submaps).
    fn holding(&self) -> (Option<Vec<KeyframeData>>, Option<Vec<HeldInsert>>) {
        (
            self.closer.is_some().then(Vec::new),
            self.submaps.is_some().then(Vec::new),
        )
    }

    fn update_one(&mut self, scan: &Scan) -> Estimate {
        // 1. Data_valid: drop error codes, near and far points, mixed pixels.
        let valid = filter_scan_with(scan, &self.spec, &self.params, &self.directions).points;
        // 2. Predict: constant velocity from the last two poses, or the previous pose.
        let dt = self.trajectory.last().map(|t| scan.stamp_s - t.stamp_s);
        if dt.is_some_and(|dt| !(dt > 0.0 && dt < 1.0)) {
            self.velocity = Velocity::default();
        }
        let guess = match dt {
            Some(dt) if self.params.motion_prior && dt > 0.0 && dt < 1.0 => {
                self.velocity.predict(&self.pose(), dt)
            }
            _ => self.pose(),
        };
        // 3. Deskew with the velocity estimate.
        let points = self.deskewed(&valid);
        let mut estimate = Estimate {
            valid_points: valid.len(),
            ..Estimate::uncertain(scan.stamp_s, guess, None)
        };
        let degenerate = constraint_ratio(&valid) < self.params.min_constraint_ratio;
        // Every N-th point, thinned: what is matched, here and by the loop closure.
        let sparse: Vec<Point2<f64>> = thin(&valid, &points, self.params.localisation_voxel_m)
            .step_by(self.params.localisation_stride)
            .collect();
        let mut fork_at = None;
        if valid.len() < self.params.min_points.max(1) {
            estimate.reason = Some(Uncertainty::TooFewPoints);
        } else if self.last_inserted.is_none() {
            // 4. The first scan is written at the start pose.
            estimate.pose = self.start;
            estimate.fit = 1.0;
            estimate.uncertain = degenerate;
            estimate.reason = degenerate.then_some(Uncertainty::Degenerate);
            let surface = self.insert(&self.start.clone(), &valid, &points);
            estimate.inserted = true;
            self.add_keyframe(self.start, &points, surface, &sparse, 1.0);
        } else {
            // 5. Localise: every N-th point, the window around the prediction (eq. 2, Fig. 5).
            let window = SearchWindow::from_params(&self.params);
            let reference = self.recent_fit();
            // The step starts at the last pose: a wheeled robot's goes along its headings.
            let from = self.trajectory.last().map(|t| t.pose);
            let from = from.as_ref();
            let grid = self.score_grid();
            // 5a. The prediction refined where it lies, when the last scan came just before
            // (40 Hz, not a log that keeps one per 20 cm) and this one is not due to be
            // written into the map: its answer stands when the refinement settled and the fit
            // is as good as the recent matches' were.
            let recent = dt.is_some_and(|dt| dt > 0.0 && dt <= self.params.tracking_max_interval_s);
            let tracked = reference
                .filter(|_| recent && self.params.refine && !self.moved_since_insert(&guess))
                .and_then(|r| {
                    track(grid, &sparse, guess, &self.params).filter(|t| {
                        t.fit >= self.params.min_fit
                            && t.fit >= r * self.params.first_window_fit_ratio
                    })
                });
            if let Some(t) = &tracked {
                estimate.lookups += t.lookups;
            }
            estimate.tracked = tracked.is_some();
            // 5b. The small window next: its answer stands when it lies inside the window
            // and fits as well as the recent matches did.
            let first_match = SearchWindow::first_from_params(&self.params)
                .filter(|_| tracked.is_none())
                .map(|first| {
                    let f = match_step(grid, &sparse, from, guess, &first, &self.params, 1.0, None);
                    estimate.lookups += f.lookups;
                    f
                });
            // The normal window's translations at a first-window answer's heading (±2°), with
            // the prior: what the check and the verification below search (once between them).
            let along = |f: &MatchResult| {
                match_along(
                    grid,
                    &sparse,
                    from,
                    &guess,
                    f.window_pose.theta(),
                    &self.params,
                )
            };
            let mut searched_along: Option<MatchResult> = None;
            let first = first_match.filter(|f| {
                let Some(r) = reference else { return false };
                if f.on_border || f.fit < self.params.min_fit {
                    return false;
                }
                if f.fit >= r * self.params.first_window_fit_ratio {
                    return true;
                }
                if f.fit < r * self.params.first_window_check_ratio {
                    return false;
                }
                // Between the two ratios the answer stands only if no place along the
                // normal window's translations, at about its heading, beats it.
                let c = along(f);
                estimate.lookups += c.lookups;
                let stands = c.window_pose.distance_m(&f.window_pose)
                    <= 1.5 * self.params.resolution_m
                    && c.window_pose.heading_error_rad(&f.window_pose)
                        <= 1.5 * self.params.angular_step_rad;
                searched_along = Some(c);
                stands
            });
            // 5c. A first-window answer that stands is verified along the normal window's
            // translations: another place that pins the scan better wins; one on a ridge (a
            // corridor) does not, and the answer nearer the prediction stands.
            let first = first.filter(|f| {
                let ratio = self.params.first_window_verify_ridge_ratio;
                if ratio <= 0.0 {
                    return true;
                }
                let n = searched_along.take().unwrap_or_else(|| {
                    let n = along(f);
                    estimate.lookups += n.lookups;
                    n
                });
                if n.on_border || n.pose.distance_m(&f.pose) <= 3.0 * self.params.resolution_m {
                    return true;
                }
                let ridge = ridge_score(grid, &sparse, &n.window_pose, VERIFY_SHIFT_M, true);
                let pinned = f64::from(ridge) < ratio * f64::from(n.score);
                estimate.first_window_overruled = pinned;
                !pinned
            });
            estimate.first_window = first.is_some();
            estimate.first_window_answer = first_match.as_ref().map(|f| (f.pose, f.fit));
            let mut m = tracked.or(first).unwrap_or_else(|| {
                // The first window lies inside the normal one, around the same prediction:
                // its optimum is one of the normal window's candidates to start from.
                let start = first_match.as_ref();
                let m = match_step(
                    grid,
                    &sparse,
                    from,
                    guess,
                    &window,
                    &self.params,
                    1.0,
                    start,
                );
                estimate.lookups += m.lookups;
                m
            });
            // 6. A good fit on the border: the motion went on past the window; follow it.
            while estimate.border_searches < self.params.border_searches
                && m.on_border
                && m.fit >= self.params.min_fit
            {
                m = match_in_window(grid, &sparse, m.pose, &window, &self.params);
                estimate.lookups += m.lookups;
                estimate.border_searches += 1;
            }
            // 6b. A poor fit against the recent ones where the robot was not driving on: it
            // may have turned in place further than any window around the prediction holds;
            // search every heading. (A robot driving on does not turn in place, and round its
            // last position a corridor's half-turn flip can fit better than a scan of new
            // ground ahead: infinite-corridor's scan 209, 1.1 m a step.)
            let below_recent =
                |fit: f64| reference.is_some_and(|r| fit < r * self.params.full_turn_fit_ratio);
            let standing = from.filter(|f| f.distance_m(&guess) <= self.params.full_turn_linear_m);
            if let Some(last) = standing
                && below_recent(m.fit)
            {
                let turn = SearchWindow::new(
                    self.params.full_turn_linear_m,
                    std::f64::consts::PI,
                    self.params.angular_step_rad,
                    self.params.resolution_m,
                );
                // Round the last position: a robot turns in place where it stopped.
                let at = Pose2::new(last.x(), last.y(), guess.theta());
                let t = match_step(grid, &sparse, from, at, &turn, &self.params, 1.0, None);
                estimate.lookups += t.lookups;
                estimate.full_turn_answer = Some((t.pose, t.fit));
                // Taken only where it fits as the recent matches did: a scan that sees mostly
                // new ground after a turn fits poorly at every heading, and there the turned
                // round answer is as often a corridor's half-turn flip as the truth.
                if t.fit >= m.fit + self.params.full_turn_min_gain && !below_recent(t.fit) {
                    estimate.full_turn = true;
                    m = t;
                }
            }
            // 7. Gate; when the normal window fails, search the wide one.
            let gated = self.gate(&m, &sparse);
            if self.params.relocalise && gated.is_some() {
                let wide = SearchWindow::wide_from_params(&self.params);
                let w = match_step(grid, &sparse, from, guess, &wide, &self.params, 1.0, None);
                estimate.lookups += w.lookups;
                estimate.relocalised = true;
                // An optimum on the normal window's border with a good fit is kept unless the
                // wide window fits clearly better: along a corridor the wide window holds many
                // near-equal poses, and the best of them by a hair is a jump along it.
                let poor = gated == Some(Uncertainty::PoorFit);
                let gain = w.fit - m.fit;
                if (poor && (self.gate(&w, &sparse).is_none() || gain > 0.0))
                    || (!poor && gain >= self.params.relocalise_min_gain)
                {
                    m = w;
                }
            }
            // 7b. The last inserted scan's second opinion.
            if self.params.last_scan_check_margin > 0.0
                && let Some(last) = &self.last_scan
                && let Some(better) =
                    last.better_place(grid, &sparse, from, &guess, &m, &self.params)
            {
                estimate.lookups += better.lookups;
                estimate.moved_by_last_scan = true;
                m = better;
            }
            // 7c. A second place the scan fits about as well, along the normal window's
            // translations at the match's heading (the places the scan cannot tell apart are a
            // step along a corridor, not turned): follow both.
            let may_fork = self.params.lookahead_scans > 0
                && self.may_fork
                && self.pending.is_none()
                && self.follower.is_none()
                && self.gate(&m, &sparse).is_none();
            let second = if may_fork {
                second_place(
                    grid,
                    &sparse,
                    from,
                    Pose2::new(guess.x(), guess.y(), m.window_pose.theta()),
                    &along_window(&self.params),
                    &self.params,
                    &m,
                    self.params.lookahead_exclusion_m,
                    self.params.lookahead_margin,
                )
            } else {
                None
            };
            if let (Some(b), Some(&last)) = (second, from) {
                estimate.lookups += b.lookups;
                let mut fork = self.fork();
                let mut at_b = Estimate {
                    second_place: Some((m.pose, m.fit)),
                    ..estimate
                };
                fork.commit_match(&mut at_b, &b, degenerate, &valid, &points, &sparse);
                fork.finish_scan(&at_b, dt, scan.stamp_s);
                estimate.second_place = Some((b.pose, b.fit));
                (self.held, self.held_inserts) = self.holding();
                let before = self.trajectory.len().checked_sub(2);
                let before = (before.map(|i| self.trajectory[i].pose), last);
                fork_at = Some((fork, at_b, before));
            }
            self.commit_match(&mut estimate, &m, degenerate, &valid, &points, &sparse);
        }
        // The lookahead starts once the match's own estimate is complete (its fit counts).
        if let Some((fork, at_b, before)) = fork_at {
            self.pending = Some(Box::new(Pending::new(
                fork,
                self.params.lookahead_scans,
                before,
                &estimate,
                at_b,
            )));
        }
        self.finish_scan(&estimate, dt, scan.stamp_s);
        estimate
    }

    /// Takes `m` as the scan's match: the estimate's pose, fit and gate, and (when trusted and
    /// moved, Fig. 3) the scan written into the map.
    fn commit_match(
        &mut self,
        estimate: &mut Estimate,
        m: &MatchResult,
        degenerate: bool,
        valid: &[ScanPoint],
        points: &[Point2<f64>],
        sparse: &[Point2<f64>],
    ) {
        estimate.pose = m.pose;
        estimate.score = m.score;
        estimate.fit = m.fit;
        estimate.reason = self
            .gate(m, sparse)
            .or(degenerate.then_some(Uncertainty::Degenerate));
        estimate.uncertain = estimate.reason.is_some();
        if !estimate.uncertain {
            if self.recent_fits.len() == RECENT_FITS {
                self.recent_fits.pop_front();
            }
            self.recent_fits.push_back(m.fit);
        }
        // 8. Map update only when the location changed (Fig. 3) and the match is trusted.
        if !estimate.uncertain && self.moved_since_insert(&m.pose) {
            let surface = self.insert(&m.pose, valid, points);
            estimate.inserted = true;
            if self.params.last_scan_check_margin > 0.0 {
                self.last_scan = Some(LastScan::new(&self.params, &m.pose, points, &surface));
            }
            self.add_keyframe(m.pose, points, surface, sparse, m.fit);
        }
    }

    /// The velocity and the trajectory, after the scan's estimate.
    fn finish_scan(&mut self, estimate: &Estimate, dt: Option<f64>, stamp_s: f64) {
        // 9. Velocity (over the last few scans: two poses 25 ms apart differ by little more
        // than their noise) and trajectory.
        let k = self.params.velocity_window_scans.min(self.trajectory.len());
        if dt.is_some() && k > 0 && estimate.reason != Some(Uncertainty::TooFewPoints) {
            let from = &self.trajectory[self.trajectory.len() - k];
            if let Some(v) = Velocity::between(&from.pose, &estimate.pose, stamp_s - from.stamp_s) {
                self.velocity = v;
            }
        }
        self.trajectory.push(TrajectoryPoint {
            stamp_s,
            pose: estimate.pose,
            uncertain: estimate.uncertain,
        });
    }

    fn deskewed(&self, valid: &[ScanPoint]) -> Vec<Point2<f64>> {
        if self.params.deskew {
            valid
                .iter()
                .map(|p| self.velocity.deskew(&p.local, p.dt_s))
                .collect()
        } else {
            valid.iter().map(|p| p.local).collect()
        }
    }

    /// The median fit of the last [`RECENT_FITS`] trusted matches (`None` before the first).
    fn recent_fit(&self) -> Option<f64> {
        let mut fits: Vec<f64> = self.recent_fits.iter().copied().collect();
        fits.sort_by(f64::total_cmp);
        fits.get(fits.len() / 2).copied()
    }

    /// The quality gate on the match `m` of `points`.
    fn gate(&self, m: &MatchResult, points: &[Point2<f64>]) -> Option<Uncertainty> {
        if m.fit < self.params.min_fit && !self.on_new_ground(m, points) {
            Some(Uncertainty::PoorFit)
        } else if self.params.reject_on_border && m.on_border {
            Some(Uncertainty::OnBorder)
        } else {
            None
        }
    }

    /// Whether a match that fits poorly does so because its scan sees mostly ground the map
    /// has not observed (see [`SlamParams::new_ground_min_known`]): at least that fraction of
    /// its points lie on cells the matched map has observed, free or occupied, and those fit
    /// at least `new_ground_fit_ratio` of the recent matches' median fit. A misplaced scan
    /// puts its points on observed free cells, a scan of new ground on unobserved ones.
    fn on_new_ground(&self, m: &MatchResult, points: &[Point2<f64>]) -> bool {
        let min_known = self.params.new_ground_min_known;
        let Some(reference) = self.recent_fit().filter(|_| min_known > 0.0) else {
            return false;
        };
        let map = self.submaps.as_ref().map_or(&self.map, |s| &s.matching.map);
        let grid = self.score_grid();
        let (mut known, mut score) = (0usize, 0u64);
        for p in points {
            let cell = map.geometry().cell_of(m.pose.transform_point(p));
            if map.value(cell) != 0.0 {
                known += 1;
                score += u64::from(grid.value(cell));
            }
        }
        let fraction = known as f64 / points.len().max(1) as f64;
        let fit = score as f64 / (known.max(1) as f64 * f64::from(grid.max_value().max(1)));
        fraction >= min_known && fit >= reference * self.params.new_ground_fit_ratio
    }

    fn moved_since_insert(&self, pose: &Pose2) -> bool {
        self.last_inserted.is_none_or(|last| {
            let moved = last.distance_m(pose);
            let turned = last.heading_error_rad(pose);
            let (t, r) = (
                self.params.insert_min_translation_m,
                self.params.insert_min_rotation_rad,
            );
            if t == 0.0 && r == 0.0 {
                moved > 0.0 || turned > 0.0
            } else {
                (t > 0.0 && moved >= t) || (r > 0.0 && turned >= r)
            }
        })
    }

    /// Hands an inserted scan to the loop closure (when on) as the keyframe of the scan about
    /// to join the trajectory.
    fn add_keyframe(
        &mut self,
        pose: Pose2,
        points: &[Point2<f64>],
        surface: Vec<Point2<f64>>,
        sparse: &[Point2<f64>],
        fit: f64,
    ) {
        if self.closer.is_none() && self.held.is_none() {
            return;
        }
        let kf = KeyframeData {
            scan: self.trajectory.len(),
            local: pose,
            points: points.to_vec(),
            surface,
            sparse: sparse.to_vec(),
            fit,
        };
        match &mut self.held {
            Some(held) => held.push(kf),
            None => self.send_keyframe(kf),
        }
    }

    /// Hands a keyframe to the loop closure (and the corrected frame, when followed).
    fn send_keyframe(&mut self, kf: KeyframeData) {
        if let Some(closer) = &mut self.closer {
            let upto = self
                .follower
                .as_mut()
                .and_then(|f| f.add_keyframe(kf.local, &kf.points, &kf.surface));
            closer.add_keyframe(kf);
            if let (Some(follower), Some(upto)) = (&mut self.follower, upto) {
                follower.apply(closer.snapshot_at(upto), upto);
            }
        }
    }

    /// Makes the SLAM follow the loop closure's optimisations into a corrected frame (see
    /// [`crate::corrected`]): what a closed loop navigates in. Without loop closure, nothing.
    pub fn track_corrections(&mut self) {
        if let Some(closer) = &mut self.closer {
            closer.want_snapshots();
            self.follower = Some(Follower::new(&self.params));
        }
    }

    /// The corrected frame, once an optimisation has been moved into (see
    /// [`Slam::track_corrections`]).
    pub fn corrected(&self) -> Option<&CorrectedFrame> {
        self.follower.as_ref().and_then(Follower::frame)
    }

    /// The trajectory in the loop closure's global frame: each scan placed by its local motion
    /// from the last keyframe before it, at that keyframe's optimised pose. The local
    /// trajectory itself ([`Slam::trajectory`]) when loop closure is off.
    pub fn global_trajectory(&self) -> Vec<TrajectoryPoint> {
        match &self.closer {
            None => self.trajectory.clone(),
            Some(c) => c.read(|c| {
                self.trajectory
                    .iter()
                    .enumerate()
                    .map(|(i, t)| TrajectoryPoint {
                        pose: c.global_pose(i, &t.pose),
                        ..*t
                    })
                    .collect()
            }),
        }
    }

    /// Runs the loop closure's last optimisation, so that closures found since the last one
    /// count (at the end of a log). Returns whether it optimised.
    pub fn finish_loop_closure(&mut self) -> bool {
        self.closer.as_mut().is_some_and(Closer::finish)
    }

    /// The map rebuilt from the optimised keyframes, when loop closure is on.
    pub fn global_map(&self) -> Option<Map> {
        self.closer.as_ref().map(|c| c.read(LoopCloser::global_map))
    }

    /// What the loop closure did, when it is on.
    pub fn loop_closure_stats(&self) -> Option<LoopClosureStats> {
        self.closer.as_ref().map(|c| c.read(LoopCloser::stats))
    }

    /// The accepted loop closures (empty when loop closure is off).
    pub fn closures(&self) -> Vec<Closure> {
        self.closer
            .as_ref()
            .map_or(Vec::new(), |c| c.read(LoopCloser::closures))
    }

    fn insert(
        &mut self,
        pose: &Pose2,
        valid: &[ScanPoint],
        points: &[Point2<f64>],
    ) -> Vec<Point2<f64>> {
        let join = SurfaceJoin {
            max_gap_m: self.params.surface_max_gap_m,
            max_residual_m: self.params.surface_max_residual_m,
            spacing_m: self.params.resolution_m / 2.0,
        };
        let surface = surface_samples(valid, points, &join);
        match &mut self.held_inserts {
            Some(held) => held.push((*pose, points.to_vec(), surface.clone())),
            None => self.map.insert_scan(pose, points, &surface),
        }
        match &mut self.submaps {
            None => self.grid.update(&mut self.map),
            Some(s) => {
                let k = self.params.submap_scans as u32;
                s.matching.insert(pose, points, &surface);
                // Nothing is matched against the filling submap until it replaces the
                // matching one: its score grid is brought up to date once, then, over all the
                // cells its scans changed, instead of after each of them.
                if s.matching.map.scans_inserted() > k {
                    s.filling.insert_map_only(pose, points, &surface);
                }
                if s.matching.map.scans_inserted() >= 2 * k {
                    s.filling.update_grid();
                    s.matching = std::mem::replace(&mut s.filling, Submap::new(&self.params));
                }
            }
        }
        self.last_inserted = Some(*pose);
        surface
    }
}

/// The deskewed `points` (paired with their raw `valid` measurements), keeping only the first of
/// consecutive points that fall into the same `voxel_m` square of the sensor frame. Scan order
/// keeps a surface's points consecutive, so comparing with the last kept square suffices.
pub(crate) fn thin<'a>(
    valid: &'a [ScanPoint],
    points: &'a [Point2<f64>],
    voxel_m: f64,
) -> impl Iterator<Item = Point2<f64>> + 'a {
    let mut last: Option<(i64, i64)> = None;
    valid.iter().zip(points).filter_map(move |(v, p)| {
        if voxel_m <= 0.0 {
            return Some(*p);
        }
        let key = (
            floor_as_i64(v.local.x / voxel_m),
            floor_as_i64(v.local.y / voxel_m),
        );
        if last == Some(key) {
            return None;
        }
        last = Some(key);
        Some(*p)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::World;

    fn scan(ranges_mm: Vec<u32>, stamp_s: f64) -> Scan {
        Scan {
            stamp_s,
            first_step: 0,
            ranges_mm,
            intensities: None,
        }
    }

    #[test]
    fn degenerate_scans_are_uncertain_never_a_panic() {
        let spec = LaserSpec::default();
        let wall =
            World::one_wall().scan(&Pose2::identity(), &spec, 0.01, 1, 0.0, Pose2::identity());
        let good = World::arena().scan(
            &Pose2::new(1.0, 0.9, 0.3),
            &spec,
            0.01,
            2,
            0.0,
            Pose2::identity(),
        );
        for params in [SlamParams::default(), SlamParams::paper()] {
            // Before any map exists.
            let mut slam = Slam::new(params.clone(), spec.clone(), Pose2::identity()).unwrap();
            let e = slam.update(&scan(vec![], 0.0));
            assert!(e.uncertain && !e.inserted && e.reason == Some(Uncertainty::TooFewPoints));
            let e = slam.update(&scan(vec![1; 1081], 0.025));
            assert!(e.uncertain && !e.inserted);
            assert!(slam.map().is_empty());
            // After a good first scan.
            let mut slam =
                Slam::new(params.clone(), spec.clone(), Pose2::new(1.0, 0.9, 0.3)).unwrap();
            assert!(!slam.update(&good).uncertain);
            for (i, s) in [
                scan(vec![], 0.025),
                scan(vec![4; 1081], 0.05),
                scan(vec![2; 7], 0.075),
            ]
            .iter()
            .enumerate()
            {
                let e = slam.update(s);
                assert!(e.uncertain && !e.inserted, "case {i}: {e:?}");
                assert!(e.pose.x().is_finite());
            }
            // Odd stamps (repeated, going backwards, NaN) do not break it.
            let mut s = good.clone();
            for stamp in [0.075, 0.0, f64::NAN, 0.1] {
                s.stamp_s = stamp;
                assert!(slam.update(&s).pose.x().is_finite());
            }
        }
        // A scan of nothing but one wall: with the default gate it is uncertain, first or not.
        let mut slam = Slam::new(SlamParams::default(), spec.clone(), Pose2::identity()).unwrap();
        let e = slam.update(&wall);
        assert!(
            e.uncertain && e.reason == Some(Uncertainty::Degenerate),
            "{e:?}"
        );
        let mut w2 = wall.clone();
        w2.stamp_s = 0.025;
        let e = slam.update(&w2);
        assert!(e.uncertain && !e.inserted, "{e:?}");
    }

    /// A step longer than the normal window (8 cm against ±5 cm, from a standing start, so the
    /// prediction is the last pose) is followed past the window's border to the true pose; with
    /// no border searches the same scan needs the wide window. (Within one 1 cm cell.)
    #[test]
    fn a_step_past_the_window_is_followed_not_relocalised() {
        let spec = LaserSpec::default();
        let start = Pose2::new(1.0, 0.9, 0.3);
        let moved = start * Pose2::new(0.08, 0.0, 0.0);
        let world = World::arena();
        let first = world.scan(&start, &spec, 0.0, 1, 0.0, Pose2::identity());
        let mut second = world.scan(&moved, &spec, 0.0, 2, 0.0, Pose2::identity());
        second.stamp_s = 0.025;
        let params = SlamParams {
            motion_prior: false,
            deskew: false,
            ..SlamParams::default()
        };
        assert!(params.window_linear_m < 0.08);
        let run = |border_searches: u32| {
            let p = SlamParams {
                border_searches,
                ..params.clone()
            };
            let mut slam = Slam::new(p, spec.clone(), start).unwrap();
            slam.update(&first);
            slam.update(&second)
        };
        let e = run(2);
        assert!(!e.uncertain && !e.relocalised, "{e:?}");
        assert_eq!(e.border_searches, 1, "{e:?}");
        assert!(
            e.pose.distance_m(&moved) < 0.01,
            "{} against {moved}",
            e.pose
        );
        let e = run(0);
        assert!(e.relocalised && e.border_searches == 0, "{e:?}");
    }

    /// A turn in place further than any window around the prediction holds (a log that
    /// keeps one scan per metre: a robot that stopped and turned 120° back between two scans,
    /// after turning 20° a scan the other way): the normal window's answer fits poorly at a
    /// wrong heading, and the search over every heading finds the turn.
    #[test]
    fn a_turn_in_place_past_the_window_is_found_by_the_full_turn_search() {
        let spec = LaserSpec::default();
        let world = World::arena();
        let start = Pose2::new(1.0, 0.9, 0.3);
        let mut poses: Vec<Pose2> = (0..5)
            .map(|i| start * Pose2::new(0.0, 0.0, f64::from(i) * 20f64.to_radians()))
            .collect();
        let turned = poses[4] * Pose2::new(0.01, 0.0, -120f64.to_radians());
        poses.push(turned);
        let scans: Vec<Scan> = poses
            .iter()
            .enumerate()
            .map(|(i, p)| world.scan(p, &spec, 0.0, i as u64, i as f64 * 0.1, Pose2::identity()))
            .collect();
        let run = |full_turn_fit_ratio: f64| {
            // A window that holds the 20° steps of the turn before (which show the scans
            // the whole arena), not the 120° back.
            let params = SlamParams {
                deskew: false,
                full_turn_fit_ratio,
                window_angular_rad: 30f64.to_radians(),
                ..SlamParams::default()
            };
            assert!(
                params
                    .window_angular_rad
                    .max(params.wide_window_angular_rad)
                    < 1.0
            );
            let mut slam = Slam::new(params, spec.clone(), start).unwrap();
            let estimates: Vec<Estimate> = scans.iter().map(|s| slam.update(s)).collect();
            for (e, p) in estimates.iter().zip(&poses).take(5) {
                assert!(
                    e.pose.distance_m(p) < 0.01 && !e.full_turn,
                    "{e:?} against {p}"
                );
            }
            estimates[5]
        };
        let without = run(0.0);
        assert!(without.full_turn_answer.is_none());
        assert!(
            without.uncertain || without.pose.heading_error_rad(&turned) > 10f64.to_radians(),
            "{without:?}"
        );
        let with = run(0.7);
        assert!(with.full_turn && !with.uncertain, "{with:?}");
        assert!(
            with.pose.distance_m(&turned) < 0.01
                && with.pose.heading_error_rad(&turned) < 0.5f64.to_radians(),
            "{} against {turned}",
            with.pose
        );
    }

    /// A scan of mostly new ground (walls appear round a corner the map has not seen: here a
    /// ring of walls the first scans did not have) fits poorly at its true pose, because most
    /// of its returns lie where the map knows nothing. With the new-ground gate it is trusted
    /// and written, the map grows there and the next scan fits as well as the first ones;
    /// without it the scan is uncertain and the map never learns the new walls.
    #[test]
    fn a_scan_of_new_ground_is_written_when_its_known_points_fit() {
        let spec = LaserSpec::default();
        let mut old = World::default();
        old.add_box(Point2::new(-0.1, 1.0), Point2::new(0.3, 1.3));
        old.add_box(Point2::new(-0.1, -1.3), Point2::new(0.3, -1.0));
        let mut new = old.clone();
        let ring = |k: i32| {
            let a = f64::from(k) * std::f64::consts::TAU / 16.0;
            Point2::new(1.5 + 1.2 * a.cos(), 1.2 * a.sin())
        };
        for i in 0..16 {
            new.segments.push((ring(i), ring(i + 1)));
        }
        let at = |x: f64| Pose2::new(x, 0.0, 0.0);
        let scans = [
            old.scan(&at(0.0), &spec, 0.0, 1, 0.0, Pose2::identity()),
            old.scan(&at(0.01), &spec, 0.0, 2, 0.1, Pose2::identity()),
            new.scan(&at(0.02), &spec, 0.0, 3, 0.2, Pose2::identity()),
            new.scan(&at(0.03), &spec, 0.0, 4, 0.3, Pose2::identity()),
        ];
        let run = |new_ground_min_known: f64| {
            // Every scan written (the walls the gate is about, not the insertion rule).
            let params = SlamParams {
                deskew: false,
                new_ground_min_known,
                insert_min_translation_m: 0.0,
                insert_min_rotation_rad: 0.0,
                min_constraint_ratio: 0.0,
                min_fit: 0.5,
                ..SlamParams::default()
            };
            let mut slam = Slam::new(params, spec.clone(), at(0.0)).unwrap();
            let e: Vec<Estimate> = scans.iter().map(|s| slam.update(s)).collect();
            assert!(!e[1].uncertain && e[1].fit > 0.8, "{:?}", e[1]);
            e
        };
        let min_fit = 0.5;
        let without = run(0.0);
        assert!(without[2].fit < min_fit, "{:?}", without[2]);
        assert_eq!(without[2].reason, Some(Uncertainty::PoorFit));
        assert!(!without[2].inserted);
        assert_eq!(without[3].reason, Some(Uncertainty::PoorFit));
        let with = run(0.1);
        assert!(with[2].fit < min_fit, "{:?}", with[2]);
        assert!(!with[2].uncertain && with[2].inserted, "{:?}", with[2]);
        assert!(
            with[2].pose.distance_m(&at(0.02)) < 0.02,
            "{}",
            with[2].pose
        );
        assert!(!with[3].uncertain && with[3].fit > 0.8, "{:?}", with[3]);
        assert!(
            with[3].pose.distance_m(&at(0.03)) < 0.02,
            "{}",
            with[3].pose
        );
    }

    /// The small first window places the scans the prediction brings within its reach, and
    /// gives way to the normal window when the motion jumps past it: a survey of the arena at
    /// 2 cm per scan, then a jump of 12 cm (past a first window of ±5 cm, inside the normal
    /// ±20 cm). Every scan ends on its true pose, and with the first window the poses are the
    /// normal window's alone wherever its answer stood inside it.
    #[test]
    fn the_first_window_places_small_steps_and_gives_way_to_the_normal_window() {
        let spec = LaserSpec::default();
        let base = SlamParams {
            window_linear_m: 0.2,
            window_angular_rad: 10f64.to_radians(),
            insert_min_translation_m: 0.05,
            first_window_linear_m: 0.0,
            first_window_angular_rad: 0.0,
            ..SlamParams::default()
        };
        let with_first = SlamParams {
            first_window_linear_m: 0.05,
            first_window_angular_rad: 2f64.to_radians(),
            ..base.clone()
        };
        let start = Pose2::new(0.6, 0.9, 0.0);
        let mut xs: Vec<f64> = (0..12).map(|i| 0.6 + 0.02 * f64::from(i)).collect();
        xs.push(xs[11] + 0.12);
        let jumped = xs[12];
        xs.extend((1..6).map(|i| jumped + 0.02 * f64::from(i)));
        let run = |params: SlamParams| {
            let mut slam = Slam::new(params, spec.clone(), start).unwrap();
            let mut out = Vec::new();
            for (i, &x) in xs.iter().enumerate() {
                let truth = Pose2::new(x, 0.9, 0.0);
                let s = World::arena().scan(
                    &truth,
                    &spec,
                    0.005,
                    i as u64,
                    0.1 * i as f64,
                    Pose2::identity(),
                );
                let e = slam.update(&s);
                assert!(!e.uncertain, "scan {i}: {e:?}");
                assert!(
                    e.pose.distance_m(&truth) < 0.02,
                    "scan {i}: {} vs {truth}",
                    e.pose
                );
                out.push(e);
            }
            out
        };
        let plain = run(base);
        let first = run(with_first);
        assert!(plain.iter().all(|e| !e.first_window));
        // The first scan is the map, the second has no recent fit to compare with.
        let placed: Vec<usize> = (0..xs.len()).filter(|&i| first[i].first_window).collect();
        assert!(placed.len() >= 10, "placed by the first window: {placed:?}");
        assert!(!first[12].first_window, "the jump: {:?}", first[12]);
        // Before the jump both ran the same searches on the same maps.
        for i in 0..12 {
            assert!(
                first[i].pose.distance_m(&plain[i].pose) < 1e-9,
                "scan {i}: {} vs {}",
                first[i].pose,
                plain[i].pose
            );
        }
        assert!(
            first.iter().map(|e| e.lookups).sum::<u64>()
                < plain.iter().map(|e| e.lookups).sum::<u64>() / 2
        );
    }

    /// With `submap_scans` = K the matcher sees a submap of the last K to 2K inserted scans
    /// while the whole map keeps every scan; with 0 it sees the whole map.
    #[test]
    fn submaps_hold_the_last_k_to_2k_inserted_scans() {
        let spec = LaserSpec::default();
        let k = 3;
        let params = SlamParams {
            submap_scans: k,
            insert_min_translation_m: 0.05,
            ..SlamParams::default()
        };
        let start = Pose2::new(0.6, 0.9, 0.0);
        let mut whole = Slam::new(
            SlamParams {
                submap_scans: 0,
                ..params.clone()
            },
            spec.clone(),
            start,
        )
        .unwrap();
        let mut slam = Slam::new(params, spec.clone(), start).unwrap();
        let mut counts = Vec::new();
        for i in 0..40 {
            let truth = Pose2::new(0.6 + 0.02 * f64::from(i), 0.9, 0.0);
            let s = World::arena().scan(
                &truth,
                &spec,
                0.005,
                i as u64,
                0.1 * f64::from(i),
                Pose2::identity(),
            );
            let e = slam.update(&s);
            whole.update(&s);
            assert!(!e.uncertain, "scan {i}: {e:?}");
            assert!(
                e.pose.distance_m(&truth) < 0.02,
                "scan {i}: {} vs {truth}",
                e.pose
            );
            let sub = slam.submaps.as_ref().unwrap();
            let held = sub.matching.map.scans_inserted();
            counts.push(held);
            assert!(held <= 2 * k as u32);
            if slam.map().scans_inserted() >= k as u32 {
                assert!(held >= k as u32, "scan {i}: {held}");
            }
            assert_eq!(
                sub.filling.map.scans_inserted(),
                held.saturating_sub(k as u32)
            );
        }
        assert!(slam.map().scans_inserted() > 3 * k as u32);
        // The submap was replaced at least once: its count went down.
        assert!(counts.windows(2).any(|w| w[1] < w[0]), "{counts:?}");
        // The whole map is built alike either way; without submaps it is what is matched.
        assert_eq!(slam.map().scans_inserted(), whole.map().scans_inserted());
        assert!(std::ptr::eq(whole.score_grid(), &whole.grid));
        assert!(!std::ptr::eq(slam.score_grid(), &slam.grid));
    }

    /// Scans of the arena along a short drive, 25 ms apart.
    fn drive(spec: &LaserSpec, n: u32) -> Vec<Scan> {
        (0..n)
            .map(|i| {
                let k = f64::from(i);
                let truth = Pose2::new(0.6 + 0.02 * k, 0.9 + 0.005 * k, 0.01 * k);
                World::arena().scan(
                    &truth,
                    spec,
                    0.005,
                    u64::from(i),
                    0.025 * k,
                    Pose2::identity(),
                )
            })
            .collect()
    }

    /// A fork is the SLAM's whole local state: fed the same scans, it estimates exactly what
    /// the SLAM does. With the lookahead on and no second place in the window (the arena
    /// looks different from everywhere), the SLAM is the same as without it.
    #[test]
    fn a_fork_follows_the_same_scans_to_the_bit() {
        let spec = LaserSpec::default();
        let params = SlamParams {
            submap_scans: 3,
            insert_min_translation_m: 0.03,
            last_scan_check_margin: 0.03,
            ..SlamParams::default()
        };
        let scans = drive(&spec, 40);
        let start = Pose2::new(0.6, 0.9, 0.0);
        let mut slam = Slam::new(params.clone(), spec.clone(), start).unwrap();
        let mut looking = Slam::new(
            SlamParams {
                lookahead_scans: 3,
                ..params
            },
            spec.clone(),
            start,
        )
        .unwrap();
        for s in &scans[..20] {
            let e = slam.update(s);
            assert_eq!(looking.update(s), e);
            assert!(e.second_place.is_none() && !e.switched);
        }
        let mut fork = slam.fork();
        let written = slam.map().scans_inserted();
        for s in &scans[20..] {
            let e = slam.update(s);
            assert_eq!(fork.update(s), e);
            assert_eq!(looking.update(s), e);
        }
        assert_eq!(fork.trajectory(), slam.trajectory());
        // The fork writes nothing into a whole map of its own: it holds the writes.
        assert!(fork.map().is_empty());
        let held = fork.held_inserts.as_ref().map_or(0, Vec::len) as u32;
        assert!(held > 5, "{held}");
        assert_eq!(held, slam.map().scans_inserted() - written);
        assert_eq!(looking.trajectory(), slam.trajectory());
    }

    /// When the fork wins, it becomes the SLAM with the loop closure's graph, and the
    /// keyframes held while both sides were followed reach it once, from the side kept.
    #[test]
    fn the_side_kept_hands_its_keyframes_to_the_loop_closure() {
        let spec = LaserSpec::default();
        let params = SlamParams {
            submap_scans: 3,
            insert_min_translation_m: 0.03,
            lookahead_scans: 3,
            loop_closure: crate::loop_closure::LoopClosureParams {
                enabled: true,
                worker_thread: false,
                ..Default::default()
            },
            ..SlamParams::default()
        };
        let scans = drive(&spec, 40);
        let start = Pose2::new(0.6, 0.9, 0.0);
        let mut plain = Slam::new(params.clone(), spec.clone(), start).unwrap();
        let mut slam = Slam::new(params, spec.clone(), start).unwrap();
        for s in &scans[..20] {
            assert_eq!(slam.update(s), plain.update(s));
        }
        // A fork taking the very place the SLAM takes at scan 20, made to win: the SLAM's own
        // side is tallied with no fit at the forking scan.
        let e = plain.update(&scans[20]);
        let before = (Some(slam.trajectory[18].pose), slam.trajectory[19].pose);
        let mut fork = slam.fork();
        let forked = fork.update(&scans[20]);
        // From the forking scan on, the SLAM holds its keyframes and writes too.
        slam.held = Some(Vec::new());
        slam.held_inserts = Some(Vec::new());
        assert_eq!(slam.update(&scans[20]), e);
        assert_eq!(forked, e);
        slam.pending = Some(Box::new(Pending::new(
            fork,
            3,
            before,
            &Estimate { fit: 0.0, ..e },
            forked,
        )));
        let mut switched = 0;
        for (i, s) in scans[21..].iter().enumerate() {
            let e = slam.update(s);
            let p = plain.update(s);
            if e.switched {
                switched += 1;
                assert_eq!(i, 2, "decided after 3 scans");
                assert_eq!(slam.revised().len(), 3);
                assert_eq!(slam.revised()[0], forked);
            }
            assert_eq!(
                Estimate {
                    switched: false,
                    ..e
                },
                p
            );
        }
        assert_eq!(switched, 1);
        assert!(slam.held.is_none() && slam.pending.is_none() && slam.may_fork);
        assert_eq!(slam.trajectory(), plain.trajectory());
        // The whole map is the SLAM's, with the fork's held writes added.
        assert_eq!(slam.map().scans_inserted(), plain.map().scans_inserted());
        assert_eq!(
            slam.map().obstacle_points_m(),
            plain.map().obstacle_points_m()
        );
        assert!(slam.held_inserts.is_none());
        let (a, b) = (
            slam.loop_closure_stats().unwrap(),
            plain.loop_closure_stats().unwrap(),
        );
        assert_eq!(a.keyframes, b.keyframes);
        assert!(a.keyframes > 5, "{a:?}");
        assert_eq!(slam.global_trajectory(), plain.global_trajectory());
    }

    #[test]
    fn invalid_params_are_an_error() {
        let p = SlamParams {
            angular_step_rad: 0.0,
            ..SlamParams::default()
        };
        let e = Slam::new(p, LaserSpec::default(), Pose2::identity()).unwrap_err();
        assert!(e.to_string().contains("angular_step_rad"));
    }
}
