//! Exact segment–cell traversal (the "supercover" of a segment), used for every edge check of
//! paper §5: an RRT edge is free only if **every** cell it touches is free, never judged from
//! samples along it.
//!
//! Coordinates here are in *cell units*: `u = (x − origin_x) / resolution`, so cell `(c, r)` is the
//! closed square `[c, c+1] × [r, r+1]`. The walk visits every cell whose closed square meets the
//! segment widened by [`EPS_CELLS`]; a segment through a cell corner, or along a cell edge,
//! therefore visits all the cells that meet there (the check is conservative at corners, so a
//! path can never squeeze diagonally between two blocked cells).

/// Widening of the segment, in cells, that absorbs floating-point rounding: any cell within this
/// distance of the segment (measured along one axis) is visited.
pub const EPS_CELLS: f64 = 1e-9;

/// `floor` as an integer, without a libm call (exact for |x| < 2³¹; saturates beyond, which
/// only ever lands outside any grid).
#[inline(always)]
fn ifloor(x: f64) -> i32 {
    let i = x as i32;
    if f64::from(i) > x { i - 1 } else { i }
}

/// Calls `visit(c, r)` for every cell `(column, row)` whose closed square meets the segment from
/// `a` to `b` (cell units), in order of travel from `a` to `b`. Stops as soon as `visit` returns
/// false, and then returns false; returns true when every call returned true. Built on
/// [`walk_runs`], so both visit the same cells.
#[inline]
pub fn walk(a: [f64; 2], b: [f64; 2], mut visit: impl FnMut(i32, i32) -> bool) -> bool {
    let forward_x = b[0] >= a[0];
    let forward_y = b[1] >= a[1];
    walk_runs(a, b, |run| {
        let (lo, hi) = (run.lo, run.hi);
        match (run.along, forward_x, forward_y) {
            (Along::Row, true, _) => (lo..=hi).all(|c| visit(c, run.line)),
            (Along::Row, false, _) => (lo..=hi).rev().all(|c| visit(c, run.line)),
            (Along::Column, _, true) => (lo..=hi).all(|r| visit(run.line, r)),
            (Along::Column, _, false) => (lo..=hi).rev().all(|r| visit(run.line, r)),
        }
    })
}

/// Which way a [`Run`] of cells goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Along {
    /// Cells `(lo..=hi, line)`: part of one row.
    Row,
    /// Cells `(line, lo..=hi)`: part of one column.
    Column,
}

/// A run of consecutive cells in one row or one column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Run {
    /// Row or column.
    pub along: Along,
    /// The row (for [`Along::Row`]) or column index.
    pub line: i32,
    /// First cell of the run along the line.
    pub lo: i32,
    /// Last cell of the run along the line (inclusive).
    pub hi: i32,
}

/// Calls `visit` for the cells the segment `a`–`b` (cell units) meets, grouped in runs: for a
/// segment flatter than 45° one run per row it crosses (rows in order of travel), otherwise one
/// run per column. In each row the segment's x-range is exact (the segment is linear), widened
/// by [`EPS_CELLS`], so the runs are exactly the cells whose closed squares meet the segment, plus
/// cells within rounding distance of it. Stops when `visit` returns false.
#[inline]
pub fn walk_runs(a: [f64; 2], b: [f64; 2], mut visit: impl FnMut(Run) -> bool) -> bool {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    if dx.abs() >= dy.abs() {
        runs_across(a[0], a[1], b[0], b[1], |line, lo, hi| {
            visit(Run {
                along: Along::Row,
                line,
                lo,
                hi,
            })
        })
    } else {
        runs_across(a[1], a[0], b[1], b[0], |line, lo, hi| {
            visit(Run {
                along: Along::Column,
                line,
                lo,
                hi,
            })
        })
    }
}

/// For a segment whose major axis is `u`: steps over the strips `v ∈ [k, k+1]` of the minor
/// axis in order of travel and reports the `u`-cells the segment covers in each.
#[inline(always)]
fn runs_across(
    ua: f64,
    va: f64,
    ub: f64,
    vb: f64,
    mut visit: impl FnMut(i32, i32, i32) -> bool,
) -> bool {
    let dv = vb - va;
    let (lo_u, hi_u) = if ua <= ub { (ua, ub) } else { (ub, ua) };
    let (lo_v, hi_v) = if va <= vb { (va, vb) } else { (vb, va) };
    let k_lo = ifloor(lo_v - EPS_CELLS);
    let k_hi = ifloor(hi_v + EPS_CELLS);
    // Below this the segment is treated as parallel to u: every strip gets the whole u-range
    // (conservative, and within 1e-12 cells of exact).
    let flat = dv.abs() < 1e-12;
    let du_dv = if flat { 0.0 } else { (ub - ua) / dv };
    let forward = vb >= va;
    let count = k_hi - k_lo;
    for n in 0..=count {
        let k = if forward { k_lo + n } else { k_hi - n };
        let (u0, u1) = if flat {
            (lo_u, hi_u)
        } else {
            let v0 = f64::from(k).clamp(lo_v, hi_v);
            let v1 = f64::from(k + 1).clamp(lo_v, hi_v);
            let x0 = ua + (v0 - va) * du_dv;
            let x1 = ua + (v1 - va) * du_dv;
            if x0 <= x1 { (x0, x1) } else { (x1, x0) }
        };
        if !visit(k, ifloor(u0 - EPS_CELLS), ifloor(u1 + EPS_CELLS)) {
            return false;
        }
    }
    true
}

/// The cells visited by [`walk`], sorted and without duplicates (for tests and pictures).
pub fn cells(a: [f64; 2], b: [f64; 2]) -> Vec<(i32, i32)> {
    let mut out = Vec::new();
    walk(a, b, |c, r| {
        out.push((c, r));
        true
    });
    out.sort_unstable();
    out.dedup();
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audit::segment_meets_square;
    use proptest::prelude::*;

    #[test]
    fn horizontal_segment_inside_a_row_stays_in_that_row() {
        assert_eq!(
            cells([0.5, 2.5], [3.5, 2.5]),
            vec![(0, 2), (1, 2), (2, 2), (3, 2)]
        );
    }

    #[test]
    fn segment_through_a_corner_visits_all_four_cells() {
        let got = cells([0.5, 0.5], [1.5, 1.5]);
        for cell in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            assert!(got.contains(&cell), "{cell:?} missing from {got:?}");
        }
    }

    #[test]
    fn segment_along_a_grid_line_visits_both_sides() {
        let got = cells([0.5, 1.0], [2.5, 1.0]);
        for c in 0..3 {
            assert!(got.contains(&(c, 0)) && got.contains(&(c, 1)), "{got:?}");
        }
    }

    #[test]
    fn integer_floor_matches_floor() {
        for x in [-2.5, -2.0, -1e-12, 0.0, 1e-12, 0.999_999, 1.0, 7.25, -0.0] {
            assert_eq!(f64::from(ifloor(x)), x.floor(), "{x}");
        }
    }

    #[test]
    fn a_point_visits_its_cell() {
        assert_eq!(cells([3.25, 7.75], [3.25, 7.75]), vec![(3, 7)]);
    }

    #[test]
    fn walk_stops_early() {
        let mut n = 0;
        let all = walk([0.5, 0.5], [9.5, 0.5], |c, _| {
            n += 1;
            c < 3
        });
        assert!(!all);
        assert_eq!(n, 4);
    }

    #[test]
    fn walk_goes_from_a_to_b() {
        let mut order = Vec::new();
        walk([5.5, 0.5], [0.5, 0.5], |c, _| {
            order.push(c);
            true
        });
        assert_eq!(order, vec![5, 4, 3, 2, 1, 0]);
    }

    fn coord() -> impl Strategy<Value = f64> {
        // Mix of arbitrary values and values exactly on cell boundaries and corners.
        prop_oneof![
            0.0..12.0f64,
            (0i32..13).prop_map(f64::from),
            (0i32..25).prop_map(|k| f64::from(k) * 0.5)
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// The walk is a superset of the exact closed-square intersection (independent
        /// Liang–Barsky clipping per cell), and not more than a rounding widening of it.
        #[test]
        fn walk_matches_brute_force(ax in coord(), ay in coord(), bx in coord(), by in coord()) {
            let got = cells([ax, ay], [bx, by]);
            for c in -1..14 {
                for r in -1..14 {
                    let exact = segment_meets_square([ax, ay], [bx, by], c, r, 0.0);
                    let loose = segment_meets_square([ax, ay], [bx, by], c, r, 1e-6);
                    let visited = got.binary_search(&(c, r)).is_ok();
                    prop_assert!(!exact || visited, "missed cell ({c},{r})");
                    prop_assert!(!visited || loose, "visited untouched cell ({c},{r})");
                }
            }
        }

        #[test]
        fn walk_is_symmetric(ax in coord(), ay in coord(), bx in coord(), by in coord()) {
            prop_assert_eq!(cells([ax, ay], [bx, by]), cells([bx, by], [ax, ay]));
        }
    }
}
