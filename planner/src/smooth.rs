//! Path smoothing and optimisation (the step between paper Figs. 15 and 16).
//!
//! Rounds of two moves, each checked exactly with the same edge check as the planners:
//! - **shortcut**: from each kept vertex jump to the farthest later vertex it sees directly;
//! - **corner cutting**: replace each corner v between a and b by two points p = v + t(a − v),
//!   q = v + t(b − v) with the largest free chord p–q (bisection on t); by the triangle inequality
//!   this never lengthens the path, and it pulls the path towards the taut string around the
//!   obstacles.
//!
//! Rounds stop when the length no longer improves. Every round's result is re-checked edge by
//! edge, the start and goal are never moved, and a result longer than the input is never
//! returned.

use crate::occupancy::Occupancy;
use odoless_robot::nalgebra::Point2;

/// Bisection steps when cutting a corner (the chord is found to 2⁻¹⁴ of the corner's edges).
const CUT_BISECTIONS: u32 = 14;

/// Total length of a polyline, metres.
pub fn path_length(path: &[Point2<f64>]) -> f64 {
    path.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Shortcuts and smooths a free path (see the module docs), for at most `max_rounds` rounds of
/// corner cutting. A path that is not free edge by edge is returned unchanged.
pub fn smooth(occ: &Occupancy, path: &[Point2<f64>], max_rounds: u32) -> Vec<Point2<f64>> {
    if path.len() <= 2 || occ.first_blocked_edge(path).is_some() {
        return path.to_vec();
    }
    let raw_len = path_length(path);
    let mut best = shortcut(occ, path);
    let mut best_len = path_length(&best);
    for _ in 0..max_rounds {
        let next = shortcut(occ, &cut_corners(occ, &best));
        let len = path_length(&next);
        if len.partial_cmp(&best_len) != Some(std::cmp::Ordering::Less)
            || occ.first_blocked_edge(&next).is_some()
        {
            break;
        }
        let gain = best_len - len;
        best = next;
        best_len = len;
        if gain < 1e-7 * (1.0 + best_len) {
            break;
        }
    }
    if best_len <= raw_len && occ.first_blocked_edge(&best).is_none() {
        best
    } else {
        path.to_vec()
    }
}

/// Greedy shortcut: from each kept vertex, the farthest later vertex with a free straight edge.
pub fn shortcut(occ: &Occupancy, path: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let n = path.len();
    if n <= 2 {
        return path.to_vec();
    }
    let mut out = vec![path[0]];
    let mut i = 0;
    while i + 1 < n {
        let mut j = n - 1;
        while j > i + 1 && !occ.segment_free(path[i], path[j]) {
            j -= 1;
        }
        out.push(path[j]);
        i = j;
    }
    out
}

/// One pass of corner cutting over every interior vertex (see the module docs).
pub fn cut_corners(occ: &Occupancy, path: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let n = path.len();
    if n <= 2 {
        return path.to_vec();
    }
    let mut out = vec![path[0]];
    for k in 1..n - 1 {
        let a = *out.last().unwrap_or(&path[0]);
        let v = path[k];
        let b = path[k + 1];
        if occ.segment_free(a, b) {
            continue; // the corner is not needed at all
        }
        let chord = |t: f64| (v + (a - v) * t, v + (b - v) * t);
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for _ in 0..CUT_BISECTIONS {
            let mid = 0.5 * (lo + hi);
            let (p, q) = chord(mid);
            if occ.segment_free(p, q) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        if lo > 0.0 {
            let (p, q) = chord(lo);
            // The pieces a–p and q–b lie on edges already free; check them anyway, exactly.
            if occ.segment_free(a, p) && occ.segment_free(q, b) {
                out.push(p);
                out.push(q);
                continue;
            }
        }
        out.push(v);
    }
    out.push(path[n - 1]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use odoless_robot::GridGeometry;

    fn block() -> Occupancy {
        let g = GridGeometry {
            origin_m: [0.0, 0.0],
            resolution_m: 0.01,
            width: 100,
            height: 100,
        };
        let blocked: Vec<bool> = (0..g.len())
            .map(|i| {
                let c = g.cell_at(i);
                (40..60).contains(&c.ix) && (20..80).contains(&c.iy)
            })
            .collect();
        Occupancy::from_blocked_cells(g, &blocked, 0.0).unwrap()
    }

    #[test]
    fn a_detour_is_pulled_taut_around_the_block() {
        let occ = block();
        let raw = vec![
            Point2::new(0.1, 0.5),
            Point2::new(0.1, 0.95),
            Point2::new(0.9, 0.95),
            Point2::new(0.9, 0.5),
        ];
        assert!(occ.path_is_free(&raw));
        let s = smooth(&occ, &raw, 40);
        assert_eq!(s.first(), raw.first());
        assert_eq!(s.last(), raw.last());
        assert!(occ.path_is_free(&s));
        // Taut string over the block's top corners (0.4, 0.8) and (0.6, 0.8).
        let taut = 2.0 * (0.3f64.powi(2) + 0.3f64.powi(2)).sqrt() + 0.2;
        let len = path_length(&s);
        assert!(len >= taut - 1e-9 && len < taut + 0.002, "{len} vs {taut}");
    }

    #[test]
    fn short_or_blocked_paths_are_returned_unchanged() {
        let occ = block();
        let two = vec![Point2::new(0.1, 0.1), Point2::new(0.9, 0.1)];
        assert_eq!(smooth(&occ, &two, 10), two);
        let through = vec![
            Point2::new(0.1, 0.5),
            Point2::new(0.5, 0.5),
            Point2::new(0.9, 0.5),
        ];
        assert_eq!(smooth(&occ, &through, 10), through);
    }
}
