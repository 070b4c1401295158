//! The one place where metres become grid cells and back.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// A grid cell index. Cell `(ix, iy)` covers `[origin + ix·res, origin + (ix+1)·res)` in x and
/// likewise in y: the cell's lower-left corner is at `origin + (ix, iy)·res` and its centre half a
/// cell further. Cells and metres are different types so that half-cell mistakes cannot compile.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell {
    /// Column, increasing with x.
    pub ix: i32,
    /// Row, increasing with y.
    pub iy: i32,
}

impl Cell {
    /// The cell `(ix, iy)`.
    #[inline]
    pub const fn new(ix: i32, iy: i32) -> Self {
        Self { ix, iy }
    }
}

/// A rectangular grid laid over the world plane: its lower-left corner, its cell size and its
/// extent. Every world↔cell conversion in odoless goes through this type.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridGeometry {
    /// World position of the lower-left corner of cell (0, 0), metres.
    pub origin_m: [f64; 2],
    /// Cell side, metres.
    pub resolution_m: f64,
    /// Number of columns (cells along x).
    pub width: u32,
    /// Number of rows (cells along y).
    pub height: u32,
}

impl GridGeometry {
    /// A grid covering `[min_m, max_m]` (both corners included) at `resolution_m`.
    pub fn covering(min_m: Point2<f64>, max_m: Point2<f64>, resolution_m: f64) -> Self {
        let w = ((max_m.x - min_m.x) / resolution_m).ceil().max(1.0) as u32;
        let h = ((max_m.y - min_m.y) / resolution_m).ceil().max(1.0) as u32;
        Self {
            origin_m: [min_m.x, min_m.y],
            resolution_m,
            width: w,
            height: h,
        }
    }

    /// The cell containing the world point (cells are half-open: a point on a boundary belongs
    /// to the cell above/right of it). The cell may lie outside the grid.
    #[inline]
    pub fn cell_of(&self, p: Point2<f64>) -> Cell {
        Cell {
            ix: floor_as_i32((p.x - self.origin_m[0]) / self.resolution_m),
            iy: floor_as_i32((p.y - self.origin_m[1]) / self.resolution_m),
        }
    }

    /// World position of the centre of `cell`, metres.
    #[inline]
    pub fn center_of(&self, cell: Cell) -> Point2<f64> {
        Point2::new(
            self.origin_m[0] + (f64::from(cell.ix) + 0.5) * self.resolution_m,
            self.origin_m[1] + (f64::from(cell.iy) + 0.5) * self.resolution_m,
        )
    }

    /// Whether `cell` lies inside the grid.
    #[inline]
    pub fn contains(&self, cell: Cell) -> bool {
        cell.ix >= 0
            && cell.iy >= 0
            && (cell.ix as u32) < self.width
            && (cell.iy as u32) < self.height
    }

    /// Row-major index of `cell` (`iy · width + ix`), or `None` outside the grid.
    #[inline]
    pub fn index_of(&self, cell: Cell) -> Option<usize> {
        self.contains(cell)
            .then(|| cell.iy as usize * self.width as usize + cell.ix as usize)
    }

    /// The cell of a row-major index.
    #[inline]
    pub fn cell_at(&self, index: usize) -> Cell {
        Cell {
            ix: (index % self.width as usize) as i32,
            iy: (index / self.width as usize) as i32,
        }
    }

    /// Number of cells.
    #[inline]
    pub fn len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Whether the grid has no cells.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// World position of the upper-right corner of the grid, metres.
    #[inline]
    pub fn max_m(&self) -> Point2<f64> {
        Point2::new(
            self.origin_m[0] + f64::from(self.width) * self.resolution_m,
            self.origin_m[1] + f64::from(self.height) * self.resolution_m,
        )
    }
}

/// `v.floor() as i32`, to the bit (saturating, NaN to 0), without the call into libm that
/// `floor` is on the baseline x86-64 target (no rounding instruction before SSE4.1): the
/// saturating truncation, one less where it rounded up. Every world point the SLAM, the
/// occupancy matrices and the mover passes place in a cell goes through it, some 5 000 times a
/// scan in the closed loop.
#[inline]
pub fn floor_as_i32(v: f64) -> i32 {
    let t = v as i32;
    if f64::from(t) > v {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// `v.floor() as i64`, to the bit, as [`floor_as_i32`] does for `i32`.
#[inline]
pub fn floor_as_i64(v: f64) -> i64 {
    let t = v as i64;
    if t as f64 > v { t.saturating_sub(1) } else { t }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn floor_as_i32_is_floor_then_cast() {
        // The edges: signed zeros and tiny negatives, both ends of i32, past them, infinities
        // and NaN (the proptest below covers the values between).
        let cases = [
            -0.0,
            -1e-300,
            -2.000_000_000_001,
            2_147_483_647.0,
            2_147_483_647.5,
            -2_147_483_647.5,
            -2_147_483_648.0,
            -2_147_483_648.5,
            1e12,
            -1e12,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for v in cases {
            assert_eq!(floor_as_i32(v), v.floor() as i32, "{v}");
            assert_eq!(floor_as_i64(v), v.floor() as i64, "{v}");
        }
        for v in [
            9.3e18,
            -9.3e18,
            9_007_199_254_740_993.0,
            -4_503_599_627_370_495.5,
        ] {
            assert_eq!(floor_as_i64(v), v.floor() as i64, "{v}");
        }
    }

    fn grid() -> GridGeometry {
        GridGeometry {
            origin_m: [-1.0, -0.5],
            resolution_m: 0.01,
            width: 300,
            height: 200,
        }
    }

    proptest! {
        #[test]
        fn floor_as_i32_matches_std(v in -3e9..3e9f64) {
            prop_assert_eq!(floor_as_i32(v), v.floor() as i32);
            prop_assert_eq!(floor_as_i64(v), v.floor() as i64);
        }

        #[test]
        fn cell_centre_round_trips(ix in 0i32..300, iy in 0i32..200) {
            let g = grid();
            let c = Cell::new(ix, iy);
            prop_assert_eq!(g.cell_of(g.center_of(c)), c);
            let i = g.index_of(c).unwrap();
            prop_assert_eq!(g.cell_at(i), c);
        }

        #[test]
        fn point_lies_within_its_cell(x in -1.0..2.0f64, y in -0.5..1.5f64) {
            let g = grid();
            let c = g.cell_of(Point2::new(x, y));
            let centre = g.center_of(c);
            prop_assert!((x - centre.x).abs() <= 0.005 + 1e-9);
            prop_assert!((y - centre.y).abs() <= 0.005 + 1e-9);
        }
    }

    #[test]
    fn axes_are_not_swapped() {
        let g = grid();
        let c = g.cell_of(Point2::new(-1.0 + 0.055, -0.5 + 0.021));
        assert_eq!(c, Cell::new(5, 2));
        assert_eq!(g.index_of(c), Some(2 * 300 + 5));
        assert!(!g.contains(Cell::new(300, 0)));
        assert!(!g.contains(Cell::new(-1, 0)));
    }
}
