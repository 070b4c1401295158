//! Properties of the whole planner over many seeds and random maps (issue 4): every edge of the
//! raw and smoothed paths clears the matrix (checked by the independent brute-force validator in
//! `audit`), smoothing never lengthens, endpoints are start and goal, the same seed replays the
//! same trees and paths, and unreachable goals fail at once with a typed error.

use odoless_planner::audit::path_is_exactly_free;
use odoless_planner::{
    CellClass, Occupancy, PlanError, Planner, PlannerParams, load_map, path_length, plan,
};
use odoless_robot::nalgebra::Point2;
use odoless_robot::{Cell, GridGeometry};
use proptest::prelude::*;
use std::collections::VecDeque;
use std::path::PathBuf;

/// A random map: `boxes` rectangles of obstacle points (cell units) on a `w × h` grid.
fn random_map(
    w: u32,
    h: u32,
    res: f64,
    boxes: &[(u32, u32, u32, u32)],
    inflate_cells: f64,
) -> Occupancy {
    let g = GridGeometry {
        origin_m: [0.0, 0.0],
        resolution_m: res,
        width: w,
        height: h,
    };
    let mut pts = Vec::new();
    for &(x, y, bw, bh) in boxes {
        for c in x..(x + bw).min(w) {
            for r in y..(y + bh).min(h) {
                pts.push(g.center_of(Cell::new(c as i32, r as i32)));
            }
        }
    }
    Occupancy::from_points(g, &pts, inflate_cells * res, false).unwrap()
}

/// Free cell centres, by an independent scan of the classes.
fn free_centres(occ: &Occupancy) -> Vec<Point2<f64>> {
    let g = occ.geometry();
    (0..g.len())
        .filter(|&i| occ.classes()[i] == CellClass::Free)
        .map(|i| g.center_of(g.cell_at(i)))
        .collect()
}

/// Whether `b` can be reached from `a` through 4-connected free cells (independent BFS).
fn reachable(occ: &Occupancy, a: Point2<f64>, b: Point2<f64>) -> bool {
    let g = occ.geometry();
    let (Some(s), Some(t)) = (g.index_of(g.cell_of(a)), g.index_of(g.cell_of(b))) else {
        return false;
    };
    let free = |i: usize| occ.classes()[i] == CellClass::Free;
    if !free(s) || !free(t) {
        return false;
    }
    let (w, h) = (g.width as usize, g.height as usize);
    let mut seen = vec![false; w * h];
    let mut queue = VecDeque::from([s]);
    seen[s] = true;
    while let Some(i) = queue.pop_front() {
        if i == t {
            return true;
        }
        let (c, r) = (i % w, i / w);
        let mut next = Vec::with_capacity(4);
        if c > 0 {
            next.push(i - 1);
        }
        if c + 1 < w {
            next.push(i + 1);
        }
        if r > 0 {
            next.push(i - w);
        }
        if r + 1 < h {
            next.push(i + w);
        }
        for j in next {
            if !seen[j] && free(j) {
                seen[j] = true;
                queue.push_back(j);
            }
        }
    }
    false
}

fn boxes() -> impl Strategy<Value = Vec<(u32, u32, u32, u32)>> {
    proptest::collection::vec((0u32..60, 0u32..60, 1u32..25, 1u32..25), 0..8)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Raw and smoothed paths are exactly valid, smoothing never lengthens, the endpoints are
    /// kept, and "unreachable" is returned exactly when no 4-connected free route exists.
    #[test]
    fn paths_are_valid_and_smoothing_only_shortens(
        w in 20u32..70, h in 20u32..70, boxes in boxes(), inflate in 0.0..4.0f64,
        res in prop_oneof![Just(0.01), Just(0.05)],
        pick in (any::<u32>(), any::<u32>()), seed in any::<u64>(),
    ) {
        let occ = random_map(w, h, res, &boxes, inflate);
        let free = free_centres(&occ);
        prop_assume!(free.len() >= 2);
        let start = free[pick.0 as usize % free.len()];
        let goal = free[pick.1 as usize % free.len()];
        for planner in Planner::ALL {
            let params = PlannerParams { planner, seed, max_iterations: 4000, ..Default::default() };
            match plan(&occ, start, goal, &params) {
                Ok(p) => {
                    prop_assert!(reachable(&occ, start, goal));
                    for path in [&p.raw, &p.smoothed] {
                        prop_assert_eq!(path.first(), Some(&start));
                        prop_assert_eq!(path.last(), Some(&goal));
                        prop_assert!(path_is_exactly_free(&occ, path), "{planner}: {path:?}");
                    }
                    prop_assert!(path_length(&p.smoothed) <= path_length(&p.raw));
                    for tree in &p.trees {
                        for (a, b) in tree.edges() {
                            prop_assert!(path_is_exactly_free(&occ, &[a, b]), "{planner} tree edge");
                        }
                    }
                }
                Err(PlanError::Unreachable) => prop_assert!(!reachable(&occ, start, goal)),
                Err(PlanError::IterationLimit { .. }) => prop_assert!(reachable(&occ, start, goal)),
                Err(e) => prop_assert!(false, "{planner}: unexpected {e}"),
            }
        }
    }

    /// The same seed gives the same trees and paths.
    #[test]
    fn same_seed_same_tree_and_path(boxes in boxes(), seed in any::<u64>(), pick in any::<u32>()) {
        let occ = random_map(64, 64, 0.01, &boxes, 2.0);
        let free = free_centres(&occ);
        prop_assume!(free.len() >= 2);
        let start = free[pick as usize % free.len()];
        let goal = free[(pick as usize / 7 + free.len() / 2) % free.len()];
        for planner in Planner::ALL {
            let params = PlannerParams { planner, seed, max_iterations: 3000, ..Default::default() };
            let a = plan(&occ, start, goal, &params);
            let b = plan(&occ, start, goal, &params);
            prop_assert_eq!(a, b);
        }
    }

    /// An enclosed goal, or one inside an obstacle, is refused before any search: with an
    /// unbounded iteration limit a search would never end.
    #[test]
    fn unreachable_goals_fail_at_once(
        cx in 20i32..44, cy in 20i32..44, radius in 4i32..12, inflate in 0.0..2.0f64, seed in any::<u64>(),
    ) {
        let g = GridGeometry { origin_m: [0.0, 0.0], resolution_m: 0.01, width: 64, height: 64 };
        // A closed square ring of obstacle cells around (cx, cy).
        let mut ring = Vec::new();
        for d in -radius..=radius {
            for (c, r) in [(cx + d, cy - radius), (cx + d, cy + radius), (cx - radius, cy + d), (cx + radius, cy + d)] {
                ring.push(g.center_of(Cell::new(c, r)));
            }
        }
        let occ = Occupancy::from_points(g, &ring, inflate * 0.01, false).unwrap();
        let inside = g.center_of(Cell::new(cx, cy));
        let outside = g.center_of(Cell::new(2, 2));
        let wall = g.center_of(Cell::new(cx + radius, cy));
        for planner in Planner::ALL {
            let params = PlannerParams { planner, seed, max_iterations: u32::MAX, ..Default::default() };
            prop_assert_eq!(plan(&occ, outside, inside, &params), Err(PlanError::Unreachable));
let blocked = matches!(
                plan(&occ, outside, wall, &params),
                Err(PlanError::GoalBlocked { class: CellClass::Obstacle, .. })
            );
            prop_assert!(blocked, "goal in the wall not refused");
        }
    }
}

fn shared_maps() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/maps");
    dir.is_dir().then_some(dir)
}

/// The three benchmark maps load with their sidecars, and every planner solves each of them
/// with an exactly valid smoothed path shorter than the raw one.
#[test]
fn benchmark_maps_are_solved_exactly() {
    let Some(dir) = shared_maps() else {
        eprintln!("../shared/maps not found: benchmark-map test skipped");
        return;
    };
    for name in ["arena_2m", "narrow_2m", "office_20m"] {
        let map = load_map(&dir.join(format!("{name}.pgm"))).unwrap();
        let occ = Occupancy::from_blocked_cells(map.geometry, &map.blocked, 0.0).unwrap();
        let (start, goal) = (map.start.unwrap(), map.goal.unwrap());
        for planner in Planner::ALL {
            for seed in 0..3 {
                let params = PlannerParams {
                    planner,
                    seed,
                    max_iterations: 50_000,
                    ..Default::default()
                };
                let p = plan(&occ, start, goal, &params).unwrap();
                assert!(
                    path_is_exactly_free(&occ, &p.raw),
                    "{name} {planner} {seed}"
                );
                assert!(
                    path_is_exactly_free(&occ, &p.smoothed),
                    "{name} {planner} {seed}"
                );
                assert!(path_length(&p.smoothed) <= path_length(&p.raw));
            }
        }
    }
}

/// Re-inflating the raw benchmark maps by the sidecar's 15 cm gives exactly the shipped inflated
/// maps (the safety zone is a true Euclidean disc), away from the image border, which the
/// maps' generator also inflates as if the world ended in a wall there.
#[test]
fn raw_maps_inflate_to_the_shipped_maps() {
    let Some(dir) = shared_maps() else {
        eprintln!("../shared/maps not found: inflation test skipped");
        return;
    };
    for name in ["arena_2m", "narrow_2m", "office_20m"] {
        let raw = load_map(&dir.join(format!("{name}.raw.pgm"))).unwrap();
        let shipped = load_map(&dir.join(format!("{name}.pgm"))).unwrap();
        let inflation = raw.inflation_m.unwrap();
        let g = raw.geometry;
        let occ = Occupancy::from_blocked_cells(g, &raw.blocked, inflation).unwrap();
        let margin = (inflation / g.resolution_m).ceil() as i32;
        let mut compared = 0;
        for i in 0..g.len() {
            let c = g.cell_at(i);
            let edge =
                c.ix.min(c.iy)
                    .min(g.width as i32 - 1 - c.ix)
                    .min(g.height as i32 - 1 - c.iy);
            if edge < margin {
                continue;
            }
            compared += 1;
            assert_eq!(
                occ.classes()[i].is_blocked(),
                shipped.blocked[i],
                "{name} cell {c:?}"
            );
        }
        assert!(compared > g.len() / 2);
    }
}
