//! RRT* (Karaman & Frazzoli 2011), beyond the paper: the paper's RRT step (§5), but each new
//! node picks the cheapest free parent among the nodes within a shrinking radius
//! r = min(step, γ·√(ln n / n)), γ = rewire_factor · 2·√(1.5·free_area/π), and then rewires
//! those nodes through itself when that shortens their path from the start. It keeps going for
//! `star_refine_iterations` after the first solution (within `max_iterations`) and returns the
//! cheapest path to the goal found.

use crate::error::PlanError;
use crate::nearest::NearestIndex;
use crate::search::{Found, Setup};
use crate::tree::{ROOT, Tree};
use odoless_robot::nalgebra::Point2;
use rand_chacha::ChaCha8Rng;

/// Grows the optimising tree (see the module docs).
pub(crate) fn grow(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Found, PlanError> {
    let occ = s.occ;
    let p = s.params;
    let res = occ.geometry().resolution_m;
    let free_area = occ.components().free_cells() as f64 * res * res;
    let gamma = p.rewire_factor * 2.0 * (1.5 * free_area / std::f64::consts::PI).sqrt();
    let mut tree = Tree::new(s.start);
    let mut cost = vec![0.0f64];
    let mut children: Vec<Vec<u32>> = vec![Vec::new()];
    let (lo, hi) = s.region_corners();
    let mut nn = NearestIndex::new(lo, hi);
    nn.insert(s.start);
    let tol2 = p.goal_tolerance_m * p.goal_tolerance_m;
    let reaches_goal = |q: &Point2<f64>| {
        (p.connect_goal || (s.goal - q).norm_squared() <= tol2) && s.segment_free(*q, s.goal)
    };
    let mut goal_parents: Vec<usize> = Vec::new();
    if reaches_goal(&s.start) {
        goal_parents.push(0);
    }
    let mut first_found: Option<u32> = goal_parents.first().map(|_| 0);
    let mut near_set: Vec<usize> = Vec::new();
    let mut candidates: Vec<(f64, usize)> = Vec::new();
    let mut stack: Vec<u32> = Vec::new();
    let mut iterations = 0;
    for it in 1..=p.max_iterations {
        if let Some(f) = first_found
            && it > f.saturating_add(p.star_refine_iterations)
        {
            break;
        }
        // Out of budget: the best path so far, if any (the refinement is what is cut).
        if s.out_of_budget() {
            break;
        }
        iterations = it;
        let q_rand = s.biased_sample(rng);
        let Some((near, q_new)) = s.extend(&nn, &tree.nodes, q_rand) else {
            continue;
        };
        let q_near = tree.nodes[near];
        let n = (tree.len() + 1) as f64;
        let radius = s.step_m.min(gamma * (n.ln() / n).sqrt());
        nn.within(q_new, radius, &mut near_set);
        // Choose the parent: cheapest first, so the first free edge is the best one.
        candidates.clear();
        candidates.push((cost[near] + (q_new - q_near).norm(), near));
        for &j in &near_set {
            if j != near {
                candidates.push((cost[j] + (q_new - tree.nodes[j]).norm(), j));
            }
        }
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let Some(&(c_new, parent)) = candidates
            .iter()
            .find(|(_, j)| *j == near || s.segment_free(q_new, tree.nodes[*j]))
        else {
            continue;
        };
        let i = tree.add(q_new, parent);
        nn.insert(q_new);
        cost.push(c_new);
        children.push(Vec::new());
        children[parent].push(i as u32);
        // Rewire the neighbours through q_new.
        for &j in &near_set {
            if j == parent || tree.parents[j] == ROOT {
                continue;
            }
            let via = c_new + (tree.nodes[j] - q_new).norm();
            if via + 1e-12 < cost[j] && s.segment_free(q_new, tree.nodes[j]) {
                let old = tree.parents[j] as usize;
                if let Some(k) = children[old].iter().position(|&c| c as usize == j) {
                    children[old].swap_remove(k);
                }
                tree.parents[j] = i as u32;
                children[i].push(j as u32);
                let delta = via - cost[j];
                stack.clear();
                stack.push(j as u32);
                while let Some(k) = stack.pop() {
                    cost[k as usize] += delta;
                    stack.extend_from_slice(&children[k as usize]);
                }
            }
        }
        if q_new == s.goal || reaches_goal(&q_new) {
            goal_parents.push(i);
            first_found.get_or_insert(it);
        }
    }
    let best = goal_parents
        .iter()
        .map(|&i| (cost[i] + (s.goal - tree.nodes[i]).norm(), i))
        .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let Some((_, i)) = best else {
        return Err(s.exhausted(iterations));
    };
    let mut path = tree.path_from_root(i);
    if tree.nodes[i] != s.goal {
        path.push(s.goal);
    }
    Ok(Found {
        path,
        trees: vec![tree],
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use crate::occupancy::Occupancy;
    use crate::params::{Planner, PlannerParams};
    use crate::search::search;
    use crate::smooth::path_length;
    use crate::test_maps::wall_map;
    use odoless_robot::nalgebra::Point2;

    fn occ() -> Occupancy {
        wall_map(120, 0.605, 0..90, 0.04)
    }

    /// The same seed with a longer refinement continues the same run, and rewiring only ever
    /// lowers costs: the path never gets longer.
    #[test]
    fn more_refinement_never_lengthens_the_path() {
        let occ = occ();
        for seed in 0..6 {
            let mut last = f64::INFINITY;
            for refine in [0, 200, 800, 2000] {
                let params = PlannerParams {
                    planner: Planner::RrtStar,
                    step_m: Some(0.15),
                    connect_goal: false,
                    goal_tolerance_m: 0.15,
                    star_refine_iterations: refine,
                    max_iterations: 100_000,
                    seed,
                    ..Default::default()
                };
                let r =
                    search(&occ, Point2::new(0.2, 0.2), Point2::new(1.0, 0.2), &params).unwrap();
                assert!(occ.path_is_free(&r.path));
                let len = path_length(&r.path);
                assert!(
                    len <= last + 1e-9,
                    "seed {seed} refine {refine}: {len} > {last}"
                );
                last = len;
            }
        }
    }

    /// After rewiring, every tree edge is still free.
    #[test]
    fn rewired_tree_edges_are_free() {
        let occ = occ();
        let params = PlannerParams {
            planner: Planner::RrtStar,
            step_m: Some(0.1),
            star_refine_iterations: 1500,
            max_iterations: 100_000,
            ..Default::default()
        };
        let r = search(&occ, Point2::new(0.2, 0.2), Point2::new(1.0, 0.2), &params).unwrap();
        assert!(r.trees[0].len() > 100);
        for (a, b) in r.trees[0].edges() {
            assert!(occ.segment_free(a, b));
        }
    }
}
