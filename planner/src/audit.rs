//! An independent, brute-force path validator: for every cell in an edge's bounding box it clips
//! the edge against the cell's closed square (Liang–Barsky). It shares no code with
//! [`crate::supercover`], so tests and benchmarks can check the planner's own edge checks.
//! It is slow (area of the bounding box per edge) and meant for audits, not planning.

use crate::occupancy::Occupancy;
use odoless_robot::nalgebra::Point2;

/// Whether the closed segment `a`–`b` meets the closed square `[c, c+1] × [r, r+1]` grown by
/// `grow` on every side (all in cell units).
pub fn segment_meets_square(a: [f64; 2], b: [f64; 2], c: i32, r: i32, grow: f64) -> bool {
    let lo = [f64::from(c) - grow, f64::from(r) - grow];
    let hi = [f64::from(c) + 1.0 + grow, f64::from(r) + 1.0 + grow];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..2 {
        let d = b[k] - a[k];
        if d == 0.0 {
            if a[k] < lo[k] || a[k] > hi[k] {
                return false;
            }
        } else {
            let (mut e0, mut e1) = ((lo[k] - a[k]) / d, (hi[k] - a[k]) / d);
            if e0 > e1 {
                std::mem::swap(&mut e0, &mut e1);
            }
            t0 = t0.max(e0);
            t1 = t1.min(e1);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Whether the world segment `a`–`b` meets a blocked cell (or leaves the matrix), by brute force.
pub fn segment_touches_blocked(occ: &Occupancy, a: Point2<f64>, b: Point2<f64>) -> bool {
    let g = occ.geometry();
    let to_cells = |p: Point2<f64>| {
        [
            (p.x - g.origin_m[0]) / g.resolution_m,
            (p.y - g.origin_m[1]) / g.resolution_m,
        ]
    };
    let (ua, ub) = (to_cells(a), to_cells(b));
    let c0 = ua[0].min(ub[0]).floor() as i64 - 1;
    let c1 = ua[0].max(ub[0]).floor() as i64 + 1;
    let r0 = ua[1].min(ub[1]).floor() as i64 - 1;
    let r1 = ua[1].max(ub[1]).floor() as i64 + 1;
    for r in r0..=r1 {
        for c in c0..=c1 {
            let (ci, ri) = (c as i32, r as i32);
            if segment_meets_square(ua, ub, ci, ri, 0.0) && occ.is_blocked_cell(ci, ri) {
                return true;
            }
        }
    }
    false
}

/// Whether every edge of `path` clears the matrix, by brute force. An empty path is not valid;
/// a single point is checked as a zero-length edge.
pub fn path_is_exactly_free(occ: &Occupancy, path: &[Point2<f64>]) -> bool {
    match path {
        [] => false,
        [p] => !segment_touches_blocked(occ, *p, *p),
        _ => path
            .windows(2)
            .all(|w| !segment_touches_blocked(occ, w[0], w[1])),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_sees_corner_touches_and_misses() {
        assert!(segment_meets_square([0.0, 0.0], [1.0, 1.0], 1, 1, 0.0));
        assert!(segment_meets_square([0.0, 2.0], [2.0, 0.0], 0, 0, 0.0));
        assert!(!segment_meets_square([0.0, 2.1], [2.1, 0.0], 0, 0, 0.0));
        assert!(segment_meets_square([0.5, 0.5], [0.5, 0.5], 0, 0, 0.0));
        assert!(!segment_meets_square([0.5, 0.5], [0.5, 0.9], 0, 1, 0.0));
    }
}
