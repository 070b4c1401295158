//! Planning entry points: check the query, escape a start caught in the safety zone, answer
//! "unreachable" at once from the free regions, then run the chosen tree planner (paper §5) and,
//! in [`plan`], smooth its path (Fig. 16).

use crate::error::PlanError;
use crate::escape::escape_start;
use crate::nearest::NearestIndex;
use crate::occupancy::{CellClass, Occupancy};
use crate::params::{Planner, PlannerParams};
use crate::smooth::smooth;
use crate::tree::Tree;
use crate::{rrt, rrt_connect, rrt_star};
use odoless_robot::nalgebra::Point2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a tree planner found: the raw path and the trees that led to it.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchResult {
    /// The raw path, from the start to the goal (both included). When the start was escaped,
    /// `path[0]` is the original start and `path[1]` the escape point.
    pub path: Vec<Point2<f64>>,
    /// The trees grown: the start tree first (RRT-Connect also returns its goal tree).
    pub trees: Vec<Tree>,
    /// Iterations (samples) used.
    pub iterations: u32,
    /// The planning budget used, ms (the collision checks' cells at [`CELLS_PER_MS`]).
    pub budget_used_ms: f64,
    /// Where the start was moved to when it lay in the safety zone.
    pub escaped_to: Option<Point2<f64>>,
}

/// A raw and a smoothed path (paper Figs. 15–16).
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The tree planner's path.
    pub raw: Vec<Point2<f64>>,
    /// The shortcut and smoothed path: never longer than `raw`, same endpoints.
    pub smoothed: Vec<Point2<f64>>,
    /// The trees grown.
    pub trees: Vec<Tree>,
    /// Iterations used.
    pub iterations: u32,
    /// The search's planning budget used, ms (see [`PlannerParams::budget_ms`]).
    pub budget_used_ms: f64,
    /// Where the start was moved to when it lay in the safety zone.
    pub escaped_to: Option<Point2<f64>>,
}

impl Plan {
    /// A search's result with its smoothed path (see [`smooth_result`]).
    pub fn from_search(result: SearchResult, smoothed: Vec<Point2<f64>>) -> Self {
        Self {
            raw: result.path,
            smoothed,
            trees: result.trees,
            iterations: result.iterations,
            budget_used_ms: result.budget_used_ms,
            escaped_to: result.escaped_to,
        }
    }
}

/// The query as the planners see it: free start (after any escape), goal, step and sampling
/// region clipped to the matrix.
pub(crate) struct Setup<'a> {
    pub occ: &'a Occupancy,
    pub params: &'a PlannerParams,
    pub start: Point2<f64>,
    pub goal: Point2<f64>,
    pub step_m: f64,
    /// `[min_x, min_y, max_x, max_y]`, metres.
    pub region: [f64; 4],
    /// Cells the collision checks have visited so far (see [`PlannerParams::budget_ms`]).
    pub work_cells: std::cell::Cell<u64>,
    /// The most they may visit.
    pub budget_cells: u64,
}

/// Collision-check cells per millisecond of the planning budget: what this project's release
/// build's search visits per ms on the 2-core machine it was measured on (RRT-Connect on the
/// 20 m office benchmark map, `odoless plan`, seeds 0–7: 0.3 M cells in 3.1–3.5 ms beyond the
/// query's fixed 3.5 ms of set-up). The budget is counted in cells, not read from a clock, so
/// that the same query plans the same on every machine and under any load.
pub const CELLS_PER_MS: f64 = 90_000.0;

impl Setup<'_> {
    /// [`Occupancy::segment_free`], counted against the budget (the cells a walk from `a` to
    /// `b` visits at most).
    pub fn segment_free(&self, a: Point2<f64>, b: Point2<f64>) -> bool {
        let cells = ((b - a).norm() / self.occ.geometry().resolution_m).ceil() as u64 + 1;
        self.work_cells.set(self.work_cells.get() + cells);
        self.occ.segment_free(a, b)
    }

    /// Whether the collision checks have used up the budget.
    pub fn out_of_budget(&self) -> bool {
        self.work_cells.get() >= self.budget_cells
    }

    /// The error for a search that ran out of budget or iterations after `iterations`.
    pub fn exhausted(&self, iterations: u32) -> PlanError {
        if self.out_of_budget() {
            PlanError::BudgetSpent {
                iterations,
                budget_ms: self.params.budget_ms.unwrap_or(f64::INFINITY),
            }
        } else {
            PlanError::IterationLimit { iterations }
        }
    }

    /// A uniform sample of the sampling region.
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> Point2<f64> {
        let [x0, y0, x1, y1] = self.region;
        Point2::new(
            x0 + rng.random::<f64>() * (x1 - x0),
            y0 + rng.random::<f64>() * (y1 - y0),
        )
    }

    /// q_rand with the goal bias: the goal with probability `goal_bias`, else a sample.
    pub fn biased_sample(&self, rng: &mut ChaCha8Rng) -> Point2<f64> {
        if rng.random::<f64>() < self.params.goal_bias {
            self.goal
        } else {
            self.sample(rng)
        }
    }

    /// The paper's step (§5): the node of `nodes` (indexed by `nn`) nearest to `q_rand`, and
    /// q_new at the step length from it towards `q_rand` (or `q_rand` itself when closer) —
    /// when the edge between them is free and q_new is a new point.
    pub fn extend(
        &self,
        nn: &NearestIndex,
        nodes: &[Point2<f64>],
        q_rand: Point2<f64>,
    ) -> Option<(usize, Point2<f64>)> {
        let (near, d2) = nn.nearest(q_rand)?;
        if d2 == 0.0 {
            return None;
        }
        let q_near = nodes[near];
        let q_new = steer(q_near, q_rand, self.step_m);
        // Walk from q_new: a blocked cell is likelier far from the tree, so this exits earlier.
        self.segment_free(q_new, q_near).then_some((near, q_new))
    }

    /// The region's lower-left and upper-right corners.
    pub fn region_corners(&self) -> (Point2<f64>, Point2<f64>) {
        let [x0, y0, x1, y1] = self.region;
        (Point2::new(x0, y0), Point2::new(x1, y1))
    }
}

/// Paper §5: q_new lies on the segment from q_near to q_rand at the step length, or is q_rand
/// itself when that is closer.
#[inline]
pub(crate) fn steer(from: Point2<f64>, to: Point2<f64>, step_m: f64) -> Point2<f64> {
    let d = (to - from).norm();
    if d <= step_m {
        to
    } else {
        from + (to - from) * (step_m / d)
    }
}

fn check_inside(occ: &Occupancy, which: &'static str, p: Point2<f64>) -> Result<(), PlanError> {
    let g = occ.geometry();
    if p.x.is_finite() && p.y.is_finite() && g.contains(g.cell_of(p)) {
        Ok(())
    } else {
        Err(PlanError::OutsideMatrix {
            which,
            x: p.x,
            y: p.y,
        })
    }
}

/// Runs the planner chosen in `params` from `start` to `goal` (world metres) and returns the raw
/// path and the trees. Errors are immediate for a bad query: goal blocked, start stuck in an
/// obstacle, start and goal in different free regions (no search is run then). The free regions
/// are labelled on the first query after a change to the matrix (one pass over its cells) and
/// reused by later queries.
pub fn search(
    occ: &Occupancy,
    start: Point2<f64>,
    goal: Point2<f64>,
    params: &PlannerParams,
) -> Result<SearchResult, PlanError> {
    params.validate()?;
    check_inside(occ, "start", start)?;
    check_inside(occ, "goal", goal)?;
    if !occ.point_free(goal) {
        let class = occ
            .first_blocked_on(goal, goal)
            .and_then(|c| occ.class(c))
            .unwrap_or(CellClass::Obstacle);
        return Err(PlanError::GoalBlocked {
            x: goal.x,
            y: goal.y,
            class,
        });
    }
    let goal_region = occ.region_of(goal);
    let escaped_to = if occ.point_free(start) {
        None
    } else {
        let e = escape_start(occ, start, goal_region, params.escape_max_m).ok_or(
            PlanError::StartBlocked {
                x: start.x,
                y: start.y,
                escape_max_m: params.escape_max_m,
            },
        )?;
        Some(e)
    };
    let from = escaped_to.unwrap_or(start);
    if occ.region_of(from) != goal_region {
        return Err(PlanError::Unreachable);
    }
    let g = occ.geometry();
    let max = g.max_m();
    let [x0, y0, x1, y1] =
        params
            .sampling_region_m
            .unwrap_or([g.origin_m[0], g.origin_m[1], max.x, max.y]);
    let region = [
        x0.max(g.origin_m[0]),
        y0.max(g.origin_m[1]),
        x1.min(max.x),
        y1.min(max.y),
    ];
    if !(region[2] > region[0] && region[3] > region[1]) {
        return Err(PlanError::EmptySamplingRegion);
    }
    let diagonal = ((region[2] - region[0]).powi(2) + (region[3] - region[1]).powi(2)).sqrt();
    let setup = Setup {
        occ,
        params,
        start: from,
        goal,
        step_m: params.step_m.unwrap_or(0.2 * diagonal),
        region,
        work_cells: std::cell::Cell::new(0),
        budget_cells: params
            .budget_ms
            .map_or(u64::MAX, |ms| (ms * CELLS_PER_MS).ceil() as u64),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let found = match params.planner {
        Planner::Rrt => rrt::grow(&setup, &mut rng),
        Planner::RrtConnect => rrt_connect::grow(&setup, &mut rng),
        Planner::RrtStar => rrt_star::grow(&setup, &mut rng),
    }?;
    let mut path = found.path;
    if escaped_to.is_some() {
        path.insert(0, start);
    }
    Ok(SearchResult {
        path,
        trees: found.trees,
        iterations: found.iterations,
        budget_used_ms: setup.work_cells.get() as f64 / CELLS_PER_MS,
        escaped_to,
    })
}

/// What a tree planner returns on success.
pub(crate) struct Found {
    pub path: Vec<Point2<f64>>,
    pub trees: Vec<Tree>,
    pub iterations: u32,
}

/// Smooths a search result's path, leaving an escape edge (which crosses the safety zone) as
/// it is.
pub fn smooth_result(
    occ: &Occupancy,
    result: &SearchResult,
    params: &PlannerParams,
) -> Vec<Point2<f64>> {
    if !params.smooth {
        return result.path.clone();
    }
    if result.escaped_to.is_some() && result.path.len() >= 2 {
        let mut out = vec![result.path[0]];
        out.extend(smooth(occ, &result.path[1..], params.smooth_rounds));
        out
    } else {
        smooth(occ, &result.path, params.smooth_rounds)
    }
}

/// [`search`] then [`smooth_result`]: the paper's RRT path and its smoothed, optimised version.
pub fn plan(
    occ: &Occupancy,
    start: Point2<f64>,
    goal: Point2<f64>,
    params: &PlannerParams,
) -> Result<Plan, PlanError> {
    let result = search(occ, start, goal, params)?;
    let smoothed = smooth_result(occ, &result, params);
    Ok(Plan::from_search(result, smoothed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_maps::wall_map;

    fn room() -> Occupancy {
        // A wall at x = 0.5 from y = 0 to 0.8.
        wall_map(100, 0.505, 0..80, 0.05)
    }

    #[test]
    fn steer_takes_q_rand_when_closer_than_a_step() {
        let a = Point2::new(0.0, 0.0);
        assert_eq!(steer(a, Point2::new(0.1, 0.0), 0.2), Point2::new(0.1, 0.0));
        assert!((steer(a, Point2::new(3.0, 4.0), 1.0) - Point2::new(0.6, 0.8)).norm() < 1e-12);
    }

    #[test]
    fn every_planner_finds_a_valid_path_around_a_wall() {
        let occ = room();
        for planner in Planner::ALL {
            let params = PlannerParams {
                planner,
                max_iterations: 5000,
                ..Default::default()
            };
            let p = plan(&occ, Point2::new(0.2, 0.2), Point2::new(0.8, 0.2), &params).unwrap();
            assert_eq!(p.raw.first(), Some(&Point2::new(0.2, 0.2)), "{planner}");
            assert_eq!(p.smoothed.last(), Some(&Point2::new(0.8, 0.2)), "{planner}");
            assert!(
                occ.path_is_free(&p.raw) && occ.path_is_free(&p.smoothed),
                "{planner}"
            );
        }
    }

    #[test]
    fn bad_queries_are_typed_errors() {
        let occ = room();
        let params = PlannerParams::default();
        let e = search(&occ, Point2::new(2.0, 0.2), Point2::new(0.8, 0.2), &params);
        assert!(matches!(
            e,
            Err(PlanError::OutsideMatrix { which: "start", .. })
        ));
        let e = search(
            &occ,
            Point2::new(0.2, 0.2),
            Point2::new(0.505, 0.2),
            &params,
        );
        assert!(matches!(
            e,
            Err(PlanError::GoalBlocked {
                class: CellClass::Obstacle,
                ..
            })
        ));
        let e = search(
            &occ,
            Point2::new(0.2, 0.2),
            Point2::new(f64::NAN, 0.2),
            &params,
        );
        assert!(matches!(
            e,
            Err(PlanError::OutsideMatrix { which: "goal", .. })
        ));
        let region = PlannerParams {
            sampling_region_m: Some([5.0, 5.0, 6.0, 6.0]),
            ..Default::default()
        };
        let e = search(&occ, Point2::new(0.2, 0.2), Point2::new(0.8, 0.2), &region);
        assert!(matches!(e, Err(PlanError::EmptySamplingRegion)));
    }

    #[test]
    fn a_start_in_the_safety_zone_escapes_first() {
        let occ = room();
        let start = Point2::new(0.47, 0.3); // 3.5 cm from the wall, inside its 5 cm zone
        assert!(!occ.point_free(start));
        let params = PlannerParams {
            max_iterations: 5000,
            ..Default::default()
        };
        let p = plan(&occ, start, Point2::new(0.2, 0.9), &params).unwrap();
        let e = p.escaped_to.unwrap();
        assert!(occ.point_free(e));
        assert!((e - start).norm() < 0.03);
        assert_eq!(p.raw[0], start);
        assert_eq!(p.raw[1], e);
        assert_eq!(p.smoothed[0], start);
        assert!(occ.path_is_free(&p.smoothed[1..]));
    }
}
