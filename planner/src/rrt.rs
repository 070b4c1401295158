//! The paper's RRT (§5, Fig. 8). Each iteration draws q_rand (the goal with probability
//! `goal_bias`, otherwise uniform in the sampling region), finds the nearest node q_near, puts
//! q_new on the segment q_near→q_rand at the step length (or takes q_rand when it is closer),
//! and adds q_new and the edge when the edge is free. The tree reaches the goal when a new node
//! within `goal_tolerance_m` of it — or any new node, with `connect_goal` — has a free edge to
//! it; the goal is then added, so the path ends exactly there.

use crate::error::PlanError;
use crate::nearest::NearestIndex;
use crate::search::{Found, Setup};
use crate::tree::Tree;
use odoless_robot::nalgebra::Point2;
use rand_chacha::ChaCha8Rng;

/// Grows one tree from the start (see the module docs).
pub(crate) fn grow(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Found, PlanError> {
    let p = s.params;
    let mut tree = Tree::new(s.start);
    let (lo, hi) = s.region_corners();
    let mut nn = NearestIndex::new(lo, hi);
    nn.insert(s.start);
    let tol2 = p.goal_tolerance_m * p.goal_tolerance_m;
    let reaches_goal = |q: &Point2<f64>, connect: bool| {
        (connect || (s.goal - q).norm_squared() <= tol2) && s.segment_free(*q, s.goal)
    };
    if reaches_goal(&s.start, p.connect_goal) {
        let g = tree.add(s.goal, 0);
        return Ok(done(tree, g, 0));
    }
    for it in 1..=p.max_iterations {
        if s.out_of_budget() {
            return Err(s.exhausted(it - 1));
        }
        let q_rand = s.biased_sample(rng);
        let Some((near, q_new)) = s.extend(&nn, &tree.nodes, q_rand) else {
            continue;
        };
        let i = tree.add(q_new, near);
        nn.insert(q_new);
        if q_new == s.goal {
            return Ok(done(tree, i, it));
        }
        if reaches_goal(&q_new, p.connect_goal) {
            let g = tree.add(s.goal, i);
            return Ok(done(tree, g, it));
        }
    }
    Err(s.exhausted(p.max_iterations))
}

fn done(tree: Tree, goal_node: usize, iterations: u32) -> Found {
    Found {
        path: tree.path_from_root(goal_node),
        trees: vec![tree],
        iterations,
    }
}

#[cfg(test)]
mod tests {
    use crate::occupancy::Occupancy;
    use crate::params::{Planner, PlannerParams};
    use crate::search::search;
    use crate::test_maps::wall_map;
    use odoless_robot::nalgebra::Point2;

    fn walled() -> Occupancy {
        wall_map(120, 0.605, 0..90, 0.04)
    }

    /// Paper §5: every edge is at most one step long (q_new is q_rand when that is closer), and
    /// every edge is free; only the final edge to the goal may be longer (`connect_goal`).
    #[test]
    fn edges_are_free_and_at_most_one_step() {
        let occ = walled();
        for seed in 0..20 {
            let params = PlannerParams {
                planner: Planner::Rrt,
                step_m: Some(0.08),
                seed,
                max_iterations: 20_000,
                ..Default::default()
            };
            let r = search(&occ, Point2::new(0.2, 0.2), Point2::new(1.0, 0.2), &params).unwrap();
            let tree = &r.trees[0];
            let goal_node = tree.len() - 1;
            for (i, (a, b)) in tree.edges().enumerate() {
                assert!(occ.segment_free(a, b));
                if i + 1 != goal_node {
                    assert!((b - a).norm() <= 0.08 + 1e-12, "seed {seed}: edge {i}");
                }
            }
            assert_eq!(r.path, tree.path_from_root(goal_node));
        }
    }

    /// Without `connect_goal` the tree only connects from within the goal tolerance, or by
    /// stepping onto the goal itself (goal bias).
    #[test]
    fn without_connect_goal_the_last_edge_is_short() {
        let occ = walled();
        let params = PlannerParams {
            planner: Planner::Rrt,
            step_m: Some(0.1),
            connect_goal: false,
            goal_tolerance_m: 0.05,
            max_iterations: 50_000,
            ..Default::default()
        };
        let r = search(&occ, Point2::new(0.2, 0.2), Point2::new(1.0, 0.2), &params).unwrap();
        let n = r.path.len();
        assert!((r.path[n - 1] - r.path[n - 2]).norm() <= 0.1 + 1e-12);
    }

    /// The sampling region bounds the tree (paper §7 limits it from below by the sensor).
    #[test]
    fn nodes_stay_in_the_sampling_region() {
        let occ = walled();
        let region = [0.0, 0.1, 1.2, 1.2];
        let params = PlannerParams {
            planner: Planner::Rrt,
            step_m: Some(0.1),
            sampling_region_m: Some(region),
            max_iterations: 20_000,
            ..Default::default()
        };
        let r = search(&occ, Point2::new(0.2, 0.2), Point2::new(1.0, 0.2), &params).unwrap();
        for p in &r.trees[0].nodes {
            assert!(p.x >= region[0] && p.x <= region[2] && p.y >= region[1] && p.y <= region[3]);
        }
    }
}
