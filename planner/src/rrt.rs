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
    let occ = s.occ;
    let p = s.params;
    let mut tree = Tree::new(s.start);
    let (lo, hi) = s.region_corners();
    let mut nn = NearestIndex::new(lo, hi);
    nn.insert(s.start);
    let tol2 = p.goal_tolerance_m * p.goal_tolerance_m;
    let reaches_goal = |q: &Point2<f64>, connect: bool| {
        (connect || (s.goal - q).norm_squared() <= tol2) && occ.segment_free(*q, s.goal)
    };
    if reaches_goal(&s.start, p.connect_goal) {
        let g = tree.add(s.goal, 0);
        return Ok(done(tree, g, 0));
    }
    for it in 1..=p.max_iterations {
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
    Err(PlanError::IterationLimit {
        iterations: p.max_iterations,
    })
}

fn done(tree: Tree, goal_node: usize, iterations: u32) -> Found {
    Found {
        path: tree.path_from_root(goal_node),
        trees: vec![tree],
        iterations,
    }
}
