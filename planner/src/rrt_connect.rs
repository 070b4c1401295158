//! RRT-Connect (Kuffner & LaValle 2000), beyond the paper: one tree from the start and one from
//! the goal. Each iteration extends one tree a step towards q_rand (as in the paper's RRT, §5)
//! and then greedily grows the other tree towards the new node, step by step, until it reaches
//! it or is blocked. Then the trees swap roles. (A first attempt at one straight edge, as
//! `connect_goal` makes RRT do, measured slower here: the stepwise walk covers the same cells.)

use crate::error::PlanError;
use crate::nearest::NearestIndex;
use crate::search::{Found, Setup, steer};
use crate::tree::Tree;
use odoless_robot::nalgebra::Point2;
use rand_chacha::ChaCha8Rng;

struct Side {
    tree: Tree,
    nn: NearestIndex,
}

impl Side {
    fn new(root: Point2<f64>, s: &Setup<'_>) -> Self {
        let (lo, hi) = s.region_corners();
        let mut nn = NearestIndex::new(lo, hi);
        nn.insert(root);
        Self {
            tree: Tree::new(root),
            nn,
        }
    }

    fn add(&mut self, p: Point2<f64>, parent: usize) -> usize {
        self.nn.insert(p);
        self.tree.add(p, parent)
    }

    /// One RRT step towards `q`; the new node's index, if the edge was free.
    fn extend(&mut self, s: &Setup<'_>, q: Point2<f64>) -> Option<usize> {
        let (near, q_new) = s.extend(&self.nn, &self.tree.nodes, q)?;
        Some(self.add(q_new, near))
    }

    /// Grows towards `q` step by step until it is reached (returns the node at `q`) or blocked.
    fn connect(&mut self, s: &Setup<'_>, q: Point2<f64>) -> Option<usize> {
        let (mut near, _) = self.nn.nearest(q)?;
        loop {
            let q_near = self.tree.nodes[near];
            if q_near == q {
                return Some(near);
            }
            let q_new = steer(q_near, q, s.step_m);
            if !s.segment_free(q_new, q_near) {
                return None;
            }
            near = self.add(q_new, near);
        }
    }
}

/// Grows the two trees until they meet (see the module docs).
pub(crate) fn grow(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Found, PlanError> {
    if s.segment_free(s.start, s.goal) {
        let mut tree = Tree::new(s.start);
        tree.add(s.goal, 0);
        return Ok(Found {
            path: vec![s.start, s.goal],
            trees: vec![tree, Tree::new(s.goal)],
            iterations: 0,
        });
    }
    let mut a = Side::new(s.start, s);
    let mut b = Side::new(s.goal, s);
    let mut a_is_start = true;
    for it in 1..=s.params.max_iterations {
        if s.out_of_budget() {
            return Err(s.exhausted(it - 1));
        }
        let q_rand = s.sample(rng);
        if let Some(i) = a.extend(s, q_rand) {
            let q = a.tree.nodes[i];
            if let Some(j) = b.connect(s, q) {
                let (start_side, i_s, goal_side, i_g) = if a_is_start {
                    (a, i, b, j)
                } else {
                    (b, j, a, i)
                };
                let mut path = start_side.tree.path_from_root(i_s);
                let mut tail = goal_side.tree.path_from_root(i_g);
                tail.reverse();
                path.extend(tail.into_iter().skip(1));
                return Ok(Found {
                    path,
                    trees: vec![start_side.tree, goal_side.tree],
                    iterations: it,
                });
            }
        }
        std::mem::swap(&mut a, &mut b);
        a_is_start = !a_is_start;
    }
    Err(s.exhausted(s.params.max_iterations))
}

#[cfg(test)]
mod tests {
    use crate::occupancy::Occupancy;
    use crate::params::{Planner, PlannerParams};
    use crate::search::search;
    use crate::test_maps::wall_map;
    use odoless_robot::GridGeometry;
    use odoless_robot::nalgebra::Point2;

    #[test]
    fn trees_are_rooted_at_start_and_goal_and_the_path_joins_them() {
        let occ = wall_map(120, 0.605, 20..120, 0.04);
        let (start, goal) = (Point2::new(0.2, 1.0), Point2::new(1.0, 1.0));
        for seed in 0..20 {
            let params = PlannerParams {
                planner: Planner::RrtConnect,
                step_m: Some(0.1),
                seed,
                max_iterations: 20_000,
                ..Default::default()
            };
            let r = search(&occ, start, goal, &params).unwrap();
            assert_eq!(r.trees.len(), 2);
            assert_eq!(r.trees[0].nodes[0], start);
            assert_eq!(r.trees[1].nodes[0], goal);
            for tree in &r.trees {
                for (a, b) in tree.edges() {
                    assert!(occ.segment_free(a, b));
                    assert!((b - a).norm() <= 0.1 + 1e-12);
                }
            }
            assert_eq!(r.path.first(), Some(&start));
            assert_eq!(r.path.last(), Some(&goal));
            assert!(occ.path_is_free(&r.path));
            // Every path point is a node of one of the trees.
            for p in &r.path {
                assert!(r.trees.iter().any(|t| t.nodes.contains(p)));
            }
        }
    }

    #[test]
    fn a_free_straight_line_needs_no_tree() {
        let g = GridGeometry {
            origin_m: [0.0, 0.0],
            resolution_m: 0.01,
            width: 50,
            height: 50,
        };
        let occ = Occupancy::new(g, 0.0, false).unwrap();
        let params = PlannerParams {
            planner: Planner::RrtConnect,
            ..Default::default()
        };
        let r = search(&occ, Point2::new(0.1, 0.1), Point2::new(0.4, 0.3), &params).unwrap();
        assert_eq!(r.path, vec![Point2::new(0.1, 0.1), Point2::new(0.4, 0.3)]);
        assert_eq!(r.iterations, 0);
    }
}
