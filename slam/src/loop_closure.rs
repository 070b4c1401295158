//! Loop closure over a pose graph (Hess et al. 2016, "Real-time loop closure in 2D LIDAR SLAM",
//! Cartographer): the local SLAM ([`crate::Slam`]'s scan-to-map matching) keeps its own frame,
//! the *local* frame, and is never disturbed; this layer keeps every inserted scan (a keyframe)
//! as a node of a sparse pose graph, cuts the keyframes into finished submaps, searches each
//! new keyframe against the older submaps nearby with the exact branch-and-bound matcher over a
//! large window, and adds the matches above a score threshold as constraints. The graph is
//! optimised with a Cauchy loss, so that a false closure is down-weighted rather than obeyed,
//! and the *global* poses are the optimised nodes. A scan between keyframes is placed by its
//! local motion from the last keyframe before it.
//!
//! Everything here is a function of the scans and their order: no clock, no threads, so the
//! same log gives the same map.

use crate::fast::{Exclusion, Only, Prepared};
use crate::pose_graph::{
    Edge, OptimiseReport, PoseGraph, PoseGraphError, PoseGraphParams, RobustLoss,
};
use crate::refine::refine;
use crate::ridge::ridge_score;
use crate::window::root_levels;
use crate::{Map, Penalty, ScoreGrid, SearchWindow, SlamParams};
use odoless_robot::Pose2;
use odoless_robot::nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// The loop closure's settings (`slam.loop_closure.*`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopClosureParams {
    /// Build the pose graph and close loops. Default false (paper: none).
    pub enabled: bool,
    /// Search and optimise on a worker thread, so that the per-scan update never waits for
    /// them (see [`crate::loop_closure_worker`]); the results, once the run is finished, are
    /// the same as inline. Default true.
    pub worker_thread: bool,
    /// Keyframes per finished submap. Default 10.
    pub submap_keyframes: usize,
    /// Submaps holding any of the last this many keyframes are not searched: the local SLAM
    /// already matched against them. Default 30.
    pub exclude_recent_keyframes: usize,
    /// Submaps whose first keyframe lies within this distance of the keyframe's global pose
    /// are searched, m. Default 15.
    pub search_radius_m: f64,
    /// Half-width of the search window's translation, m. Default 3.
    pub window_linear_m: f64,
    /// Half-width of the search window's rotation, rad. Default 30°.
    pub window_angular_rad: f64,
    /// A match is a closure when its normalised fit (as the local SLAM's `fit`) is at least
    /// this. Default 0.6.
    pub min_fit: f64,
    /// A match is a closure only when its fit is also at least this fraction of the fit the
    /// keyframe had against the local submap: where scans fit well (a simulated laser, about
    /// 0.9) a match at 0.6 is a poor one, and those pulled the optimised trajectory
    /// centimetres off (multi-goal with submaps: ATE 1.2 cm local, 2.7 cm optimised with
    /// `min_fit` alone, 0.4 cm with this). On the CARMEN logs (fits 0.7–0.8) it asks
    /// 0.6–0.68: aligned ATE Intel 0.137 → 0.132 m, seattle 0.058 → 0.045, ACES 0.144 →
    /// 0.155, infinite-corridor 0.73 → 0.93, freiburg-101 unchanged. 0 turns it off.
    /// Default 0.85.
    pub min_fit_ratio: f64,
    /// Search every this many keyframes (1: every keyframe). Default 1.
    pub search_every_keyframes: usize,
    /// σ of a sequential constraint (between consecutive keyframes, from the local SLAM),
    /// translation, m. Default 0.05.
    pub sequential_sigma_m: f64,
    /// σ of a sequential constraint, rotation, rad. Default 0.5°.
    pub sequential_sigma_rad: f64,
    /// σ of a loop-closure constraint, translation, m. Default 0.05.
    pub closure_sigma_m: f64,
    /// σ of a loop-closure constraint, rotation, rad. Default 0.5°.
    pub closure_sigma_rad: f64,
    /// The Cauchy loss's scale on a closure's Mahalanobis residual. Default 3.
    pub cauchy_c: f64,
    /// A closure whose weight after optimisation is below this counts as rejected by the
    /// robust loss. Default 0.1.
    pub rejected_weight: f64,
    /// Gauss–Newton iterations per optimisation. Default 30.
    pub max_iterations: usize,
    /// A match is ambiguous, and no closure, when the scan moved this far along either axis
    /// from the optimum still scores at least `ambiguity_ratio` of it, m: along a corridor the
    /// score is a ridge, and its best point by a hair can be metres from the truth (measured on
    /// `loop-building`: closures 9–30 cm along the south corridor). Default 0.3.
    pub ambiguity_shift_m: f64,
    /// See `ambiguity_shift_m` and `ambiguity_elsewhere_m`; 1 or more turns both tests off.
    /// Default 0.95.
    pub ambiguity_ratio: f64,
    /// A match is ambiguous, too, when a candidate whose translation is more than this from
    /// the optimum's (along either axis, at any angle of the window) scores at least
    /// `ambiguity_ratio` of it: a second place in the window that looks the same, such as the
    /// next stretch of a corridor with its doors. Measured on `loop-building` with submaps:
    /// the four closures the ridge test let through were each 2.3–2.9 m along the south
    /// corridor from the truth, and the optimised trajectory came out 1.5 m off. 0 turns the
    /// test off. Default 0.5.
    pub ambiguity_elsewhere_m: f64,
    /// A match that moves the keyframe more than this many σ of the drift the chain since
    /// the submap can have (`sequential_sigma_m`·√keyframes, per axis) from where the graph
    /// puts it is no closure: in a corridor the place that overlaps the submap most can be
    /// metres along it from the truth, and scores higher than the truth does (on
    /// `loop-building` with submaps, 2.3–2.9 m off after 148 keyframes whose chain allows
    /// 0.6 m per σ). 0 turns the test off. Default 3.
    pub max_correction_sigmas: f64,
    /// Optimise once closures have been added and this many keyframes arrived since the last
    /// optimisation (Cartographer optimises every 90 nodes; each optimisation solves the whole
    /// graph). Default 10.
    pub optimise_every_keyframes: usize,
    /// In the closed loop, an optimisation's poses reach the frame the robot navigates in
    /// (its pose, map and occupancy matrix) this many keyframes after the keyframe that
    /// triggered it: the worker has that long to finish before the update waits for it, and
    /// the robot moves in the same frame whatever the threads' timing was. Replays do not
    /// navigate and ignore it. Default 10.
    pub apply_lag_keyframes: usize,
}

impl Default for LoopClosureParams {
    fn default() -> Self {
        Self {
            enabled: false,
            worker_thread: true,
            submap_keyframes: 10,
            exclude_recent_keyframes: 30,
            search_radius_m: 15.0,
            window_linear_m: 3.0,
            window_angular_rad: 30f64.to_radians(),
            min_fit: 0.6,
            min_fit_ratio: 0.85,
            search_every_keyframes: 1,
            sequential_sigma_m: 0.05,
            sequential_sigma_rad: 0.5f64.to_radians(),
            closure_sigma_m: 0.05,
            closure_sigma_rad: 0.5f64.to_radians(),
            cauchy_c: 3.0,
            rejected_weight: 0.1,
            max_iterations: 30,
            optimise_every_keyframes: 10,
            ambiguity_shift_m: 0.3,
            ambiguity_ratio: 0.95,
            ambiguity_elsewhere_m: 0.5,
            max_correction_sigmas: 3.0,
            apply_lag_keyframes: 10,
        }
    }
}

impl LoopClosureParams {
    /// Rejects nonsense; the error names the field.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (field, v) in [
            ("loop_closure.search_radius_m", self.search_radius_m),
            ("loop_closure.window_linear_m", self.window_linear_m),
            ("loop_closure.window_angular_rad", self.window_angular_rad),
            ("loop_closure.min_fit", self.min_fit),
            ("loop_closure.min_fit_ratio", self.min_fit_ratio),
            ("loop_closure.rejected_weight", self.rejected_weight),
            ("loop_closure.ambiguity_shift_m", self.ambiguity_shift_m),
            ("loop_closure.ambiguity_ratio", self.ambiguity_ratio),
            (
                "loop_closure.ambiguity_elsewhere_m",
                self.ambiguity_elsewhere_m,
            ),
            (
                "loop_closure.max_correction_sigmas",
                self.max_correction_sigmas,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((field, format!("must be finite and ≥ 0, got {v}")));
            }
        }
        for (field, v) in [
            ("loop_closure.sequential_sigma_m", self.sequential_sigma_m),
            (
                "loop_closure.sequential_sigma_rad",
                self.sequential_sigma_rad,
            ),
            ("loop_closure.closure_sigma_m", self.closure_sigma_m),
            ("loop_closure.closure_sigma_rad", self.closure_sigma_rad),
            ("loop_closure.cauchy_c", self.cauchy_c),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err((field, format!("must be finite and positive, got {v}")));
            }
        }
        for (field, v) in [
            ("loop_closure.submap_keyframes", self.submap_keyframes),
            (
                "loop_closure.search_every_keyframes",
                self.search_every_keyframes,
            ),
            ("loop_closure.max_iterations", self.max_iterations),
            (
                "loop_closure.optimise_every_keyframes",
                self.optimise_every_keyframes,
            ),
        ] {
            if v == 0 {
                return Err((field, "must be at least 1".to_string()));
            }
        }
        if self.min_fit_ratio > 1.0 {
            return Err((
                "loop_closure.min_fit_ratio",
                "is a fraction, must be ≤ 1".into(),
            ));
        }
        if self.min_fit > 1.0 {
            return Err(("loop_closure.min_fit", "is a fraction, must be ≤ 1".into()));
        }
        if self.window_angular_rad > std::f64::consts::PI {
            return Err((
                "loop_closure.window_angular_rad",
                "must be at most π".into(),
            ));
        }
        Ok(())
    }
}

/// One inserted scan: its local pose and what the maps are built from.
#[derive(Clone, Debug)]
struct Keyframe {
    /// Index of the scan in the SLAM's trajectory.
    scan: usize,
    /// Pose in the local frame, as the local SLAM estimated it.
    local: Pose2,
    /// Mapping points, sensor frame.
    points: Vec<Point2<f64>>,
    /// Surface samples between returns, sensor frame.
    surface: Vec<Point2<f64>>,
    /// The points matched in a loop search, sensor frame.
    sparse: Vec<Point2<f64>>,
    /// The local SLAM's fit of its match (1 for the first scan).
    fit: f64,
}

/// A finished submap: the map of consecutive keyframes in the local frame.
#[derive(Clone, Debug)]
struct FinishedSubmap {
    /// Its first keyframe (the node the closures are attached to).
    first: usize,
    /// One past its last keyframe.
    end: usize,
    grid: ScoreGrid,
}

/// An accepted loop closure, as drawn in the pictures.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Closure {
    /// The scan (trajectory index) of the submap's first keyframe.
    pub from_scan: usize,
    /// The scan that matched.
    pub to_scan: usize,
    /// The match's normalised fit.
    pub fit: f64,
    /// Its weight after the last optimisation (1 trusted, near 0 rejected by the robust loss).
    pub weight: f64,
}

/// What the loop closure did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LoopClosureStats {
    /// Keyframes (graph nodes).
    pub keyframes: usize,
    /// Finished submaps.
    pub submaps: usize,
    /// Searches of a keyframe against a submap.
    pub searches: usize,
    /// Matches above the threshold left out as ambiguous (a ridge along a corridor, or a
    /// second place elsewhere in the window that scores nearly as well).
    pub ambiguous: usize,
    /// Matches above the threshold left out because they would move the keyframe further
    /// from where the graph puts it than the chain between them can have drifted.
    pub too_far: usize,
    /// Searches that found a match above the threshold (constraints added).
    pub accepted: usize,
    /// Accepted constraints the robust loss turned down (weight below `rejected_weight`).
    pub rejected: usize,
    /// Optimisations run.
    pub optimisations: usize,
    /// Optimisations that failed (the graph kept its previous poses).
    pub failed_optimisations: usize,
}

/// The pose graph, the keyframes and their submaps.
#[derive(Clone, Debug)]
pub struct LoopCloser {
    params: LoopClosureParams,
    slam: SlamParams,
    graph: PoseGraph,
    keyframes: Vec<Keyframe>,
    submaps: Vec<FinishedSubmap>,
    closures: Vec<(usize, Closure)>,
    /// Closures added since the last optimisation.
    pending: usize,
    /// Keyframes when the graph was last optimised.
    optimised_at: usize,
    stats: LoopClosureStats,
    /// Whether each optimisation leaves a [`Snapshot`] for the closed loop.
    snapshots_wanted: bool,
    /// The optimisations' snapshots not yet taken, oldest first.
    snapshots: Vec<Snapshot>,
}

/// The graph as one optimisation left it, for the closed loop to move into: the map of every
/// keyframe so far at its optimised pose, and the last keyframe's local and global poses (the
/// correction of everything after it).
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// Keyframes in the graph when it was optimised.
    pub keyframes: usize,
    /// The last of them in the local frame.
    pub last_local: Pose2,
    /// The last of them in the global frame.
    pub last_global: Pose2,
    /// The map of the keyframes at their global poses.
    pub map: Map,
}

impl LoopCloser {
    /// An empty graph for `slam`'s settings (its `loop_closure` table).
    pub fn new(slam: &SlamParams) -> Self {
        // The submaps' score pyramids need only the levels the search window's roots use
        // (about a quarter of its span): fewer levels, far less memory per submap.
        let levels = root_levels(
            slam.loop_closure.window_linear_m,
            slam.resolution_m,
            slam.pyramid_levels,
        );
        Self {
            params: slam.loop_closure.clone(),
            slam: SlamParams {
                pyramid_levels: levels,
                ..slam.clone()
            },
            graph: PoseGraph::new(),
            keyframes: Vec::new(),
            submaps: Vec::new(),
            closures: Vec::new(),
            pending: 0,
            optimised_at: 0,
            stats: LoopClosureStats::default(),
            snapshots_wanted: false,
            snapshots: Vec::new(),
        }
    }

    /// Makes each later optimisation leave a [`Snapshot`] (the closed loop follows them).
    pub fn want_snapshots(&mut self) {
        self.snapshots_wanted = true;
    }

    /// Keyframes taken in so far.
    pub fn keyframes(&self) -> usize {
        self.keyframes.len()
    }

    /// The newest snapshot of an optimisation with at most `keyframes` keyframes, if one was
    /// left since the last call; older ones are dropped, newer ones kept.
    pub fn take_snapshot(&mut self, keyframes: usize) -> Option<Snapshot> {
        let n = self.snapshots.partition_point(|s| s.keyframes <= keyframes);
        self.snapshots.drain(..n).next_back()
    }

    /// What it did so far.
    pub fn stats(&self) -> LoopClosureStats {
        LoopClosureStats {
            keyframes: self.keyframes.len(),
            submaps: self.submaps.len(),
            ..self.stats
        }
    }

    /// The accepted closures with their current weights.
    pub fn closures(&self) -> Vec<Closure> {
        self.closures.iter().map(|(_, c)| *c).collect()
    }

    /// The keyframe's global pose (the optimised node).
    fn global(&self, k: usize) -> Pose2 {
        self.graph.nodes()[k]
    }

    /// The global pose of a scan at `local` pose, taken after keyframe `k`: the keyframe's
    /// global pose moved by the local motion since.
    fn place(&self, k: usize, local: &Pose2) -> Pose2 {
        self.global(k)
            .compose(&self.keyframes[k].local.between(local))
    }

    /// The global pose of the scan at `scan` with local pose `local`: placed after the last
    /// keyframe at or before it, or the local pose itself before the first keyframe.
    pub fn global_pose(&self, scan: usize, local: &Pose2) -> Pose2 {
        let k = self.keyframes.partition_point(|kf| kf.scan <= scan);
        if k == 0 {
            *local
        } else {
            self.place(k - 1, local)
        }
    }

    /// Adds an inserted scan (trajectory index `scan`, local pose `local`) and closes what
    /// loops it can. Returns whether the graph was optimised.
    pub fn add_keyframe(
        &mut self,
        scan: usize,
        local: Pose2,
        points: Vec<Point2<f64>>,
        surface: Vec<Point2<f64>>,
        sparse: Vec<Point2<f64>>,
        fit: f64,
    ) -> bool {
        let p = &self.params;
        let global = match self.keyframes.last() {
            None => local,
            Some(_) => self.place(self.keyframes.len() - 1, &local),
        };
        let node = self.graph.add_node(global);
        if let Some(prev) = self.keyframes.last() {
            let info = Edge::diagonal_information(
                p.sequential_sigma_m,
                p.sequential_sigma_m,
                p.sequential_sigma_rad,
            );
            let edge = Edge::new(node - 1, node, prev.local.between(&local), info);
            // The nodes exist and the measurement is finite (the local SLAM's poses are).
            let _ = self.graph.add_edge(edge);
        }
        self.keyframes.push(Keyframe {
            scan,
            local,
            points,
            surface,
            sparse,
            fit,
        });
        self.finish_submap();
        if node.is_multiple_of(self.params.search_every_keyframes) {
            self.pending += self.search(node);
        }
        if self.pending == 0
            || self.keyframes.len() < self.optimised_at + self.params.optimise_every_keyframes
        {
            return false;
        }
        let optimised = self.optimise().is_ok();
        if optimised && self.snapshots_wanted {
            let last = self.keyframes.len() - 1;
            self.snapshots.push(Snapshot {
                keyframes: self.keyframes.len(),
                last_local: self.keyframes[last].local,
                last_global: self.global(last),
                map: self.global_map(),
            });
        }
        optimised
    }

    /// Optimises the graph if closures were added since the last optimisation (at the end of
    /// a log, so that the last closures count). Returns whether it optimised.
    pub fn finish(&mut self) -> bool {
        self.pending > 0 && self.optimise().is_ok()
    }

    /// Finishes a submap once enough keyframes have arrived since the last one.
    fn finish_submap(&mut self) {
        let first = self.submaps.last().map_or(0, |s| s.end);
        let end = self.keyframes.len();
        if end - first < self.params.submap_keyframes {
            return;
        }
        // A keyframe searched against the submap lands its points up to its range, the
        // window and a root block away from the submap's content. A grid that holds all of
        // them needs no bounds check per lookup: on Intel 45 % of the lookups were near or
        // past the border of a grid cut to the content, and took a quarter of the whole
        // replay; with the margin the replay runs a third faster (inline) in less memory (the
        // margin's tiles are never allocated). Points that land outside the content score 0
        // either way; inside, the kernel is no longer cut off at the content's edge.
        let reach_m = self.slam.max_range_m
            + self.params.window_linear_m
            + f64::from(1u32 << self.slam.pyramid_levels) * self.slam.resolution_m;
        let mut map = Map::with_margin(&self.slam, reach_m);
        for kf in &self.keyframes[first..end] {
            map.insert_scan(&kf.local, &kf.points, &kf.surface);
        }
        let grid = ScoreGrid::build(&map, &self.slam);
        self.submaps.push(FinishedSubmap { first, end, grid });
    }

    /// Searches keyframe `k` against the older submaps nearby; returns the closures added.
    fn search(&mut self, k: usize) -> usize {
        let p = self.params.clone();
        let window = SearchWindow::new(
            p.window_linear_m,
            p.window_angular_rad,
            self.slam.angular_step_rad,
            self.slam.resolution_m,
        );
        let here = self.global(k);
        let kf = &self.keyframes[k];
        if kf.sparse.is_empty() {
            return 0;
        }
        let mut found = Vec::new();
        for (s, submap) in self.submaps.iter().enumerate() {
            if submap.end + p.exclude_recent_keyframes > k + 1 {
                continue;
            }
            let anchor = self.global(submap.first);
            if anchor.distance_m(&here) > p.search_radius_m {
                continue;
            }
            self.stats.searches += 1;
            // The keyframe's pose in the submap's frame (the local frame as it was when the
            // submap was built), from the graph's current relative pose.
            let first_local = self.keyframes[submap.first].local;
            let guess = first_local.compose(&anchor.between(&here));
            let g_max = u32::from(submap.grid.max_value());
            let min_fit = p.min_fit.max(p.min_fit_ratio * kf.fit.min(1.0));
            let min_score = (min_fit * (kf.sparse.len() as f64) * f64::from(g_max)).ceil();
            let res = submap.grid.geometry().resolution_m;
            let chain = (k - submap.first).max(1) as f64;
            let allowed_m = p.max_correction_sigmas * p.sequential_sigma_m * chain.sqrt();
            // A closure may move the keyframe at most `allowed_m`, so the search for it need
            // only cover that (and two cells beyond, which are too far whatever they score):
            // on a short chain, a fraction of the window. Whether a better place lies in the
            // rest of the window is the test of a second optimum elsewhere, over the whole
            // window, done for the matches that passed the others: the same closures as a
            // search of the whole window, which would have turned such a place away as too far
            // or on the border.
            let elsewhere_test = p.ambiguity_ratio < 1.0 && p.ambiguity_elsewhere_m > 0.0;
            let near = if p.max_correction_sigmas > 0.0 && elsewhere_test {
                let cells = (allowed_m / res).ceil() as i32 + 2;
                SearchWindow {
                    linear_cells: window.linear_cells.min(cells),
                    ..window
                }
            } else {
                window
            };
            let no_prior = Penalty::default();
            let at_least = |prepared: &Prepared, min_score: u32, exclude: Option<Exclusion>| {
                prepared.search(
                    &no_prior,
                    Only {
                        min_score: Some(min_score),
                        exclude,
                        start: None,
                    },
                )
            };
            // The scan rotated and the roots bounded once, for the search and (when the search
            // covered the whole window) for the test of a second optimum elsewhere.
            let prepared = Prepared::new(&submap.grid, &kf.sparse, &guess, &near, None);
            let Some(opt) = at_least(&prepared, min_score as u32, None) else {
                continue;
            };
            // An optimum on the window's border may be the edge of a ridge that goes on
            // outside it (a corridor): not a closure.
            if window.on_border(opt.z) {
                continue;
            }
            let mut pose = window.pose_of(&guess, opt.z, res);
            let (cx, cy) = (f64::from(opt.z.dx) * res, f64::from(opt.z.dy) * res);
            if p.max_correction_sigmas > 0.0 && (cx.abs() > allowed_m || cy.abs() > allowed_m) {
                self.stats.too_far += 1;
                continue;
            }
            if p.ambiguity_ratio < 1.0
                && f64::from(ridge_score(
                    &submap.grid,
                    &kf.sparse,
                    &pose,
                    p.ambiguity_shift_m,
                    false,
                )) >= p.ambiguity_ratio * f64::from(opt.score)
            {
                self.stats.ambiguous += 1;
                continue;
            }
            let r = (p.ambiguity_elsewhere_m / res).round() as i32;
            if elsewhere_test
                && at_least(
                    &if near == window {
                        prepared
                    } else {
                        Prepared::new(&submap.grid, &kf.sparse, &guess, &window, None)
                    },
                    (p.ambiguity_ratio * f64::from(opt.score)).ceil() as u32,
                    Some(Exclusion {
                        dx: opt.z.dx,
                        dy: opt.z.dy,
                        r,
                    }),
                )
                .is_some()
            {
                self.stats.ambiguous += 1;
                continue;
            }
            if self.slam.refine {
                pose = refine(
                    &submap.grid,
                    &kf.sparse,
                    &pose,
                    res,
                    window.angular_step_rad,
                );
            }
            let fit = f64::from(opt.score) / (kf.sparse.len() as f64 * f64::from(g_max));
            found.push((s, first_local.between(&pose), fit));
        }
        let info =
            Edge::diagonal_information(p.closure_sigma_m, p.closure_sigma_m, p.closure_sigma_rad);
        let mut added = 0;
        for (s, measurement, fit) in found {
            let first = self.submaps[s].first;
            let edge = Edge::new(first, k, measurement, info)
                .with_loss(RobustLoss::Cauchy { c: p.cauchy_c });
            if let Ok(e) = self.graph.add_edge(edge) {
                self.stats.accepted += 1;
                added += 1;
                self.closures.push((
                    e,
                    Closure {
                        from_scan: self.keyframes[first].scan,
                        to_scan: self.keyframes[k].scan,
                        fit,
                        weight: 1.0,
                    },
                ));
            }
        }
        added
    }

    /// Optimises the graph; on failure the nodes keep their poses.
    fn optimise(&mut self) -> Result<OptimiseReport, PoseGraphError> {
        self.stats.optimisations += 1;
        self.pending = 0;
        self.optimised_at = self.keyframes.len();
        let before = self.graph.clone();
        let params = PoseGraphParams {
            max_iterations: self.params.max_iterations,
            ..PoseGraphParams::default()
        };
        match self.graph.optimise(&params) {
            Ok(report) => {
                for (e, c) in &mut self.closures {
                    c.weight = report.edge_weights.get(*e).copied().unwrap_or(1.0);
                }
                self.stats.rejected = self
                    .closures
                    .iter()
                    .filter(|(_, c)| c.weight < self.params.rejected_weight)
                    .count();
                Ok(report)
            }
            Err(e) => {
                self.graph = before;
                self.stats.failed_optimisations += 1;
                Err(e)
            }
        }
    }

    /// The map of every keyframe at its global pose (the map the optimised graph makes).
    pub fn global_map(&self) -> Map {
        let mut map = Map::new(&self.slam);
        for (k, kf) in self.keyframes.iter().enumerate() {
            map.insert_scan(&self.global(k), &kf.points, &kf.surface);
        }
        map
    }

    /// Bytes held by the keyframes' points and the submaps' score grids.
    pub fn memory_bytes(&self) -> usize {
        let points: usize = self
            .keyframes
            .iter()
            .map(|k| (k.points.len() + k.surface.len() + k.sparse.len()) * 16)
            .sum();
        points
            + self
                .submaps
                .iter()
                .map(|s| s.grid.memory_bytes())
                .sum::<usize>()
    }
}
