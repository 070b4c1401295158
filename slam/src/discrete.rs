//! The scan rotated once per window angle and cut into map cells, shared by every matcher so
//! that all of them score exactly the same set of cells.
//!
//! For rotation δφ = k·step the points are moved into the world by paper eq. 1 with the
//! candidate heading and the guess's translation, and their cells taken as
//! [`GridGeometry::cell_of`] does. A translation by (dx, dy) whole cells then moves every cell
//! by (dx, dy): the paper's 1 cm translation steps equal the map resolution (Fig. 5), so the
//! candidate (dx, dy, k) scores the cells `cell_k(p) + (dx, dy)`.

use crate::SearchWindow;
use odoless_robot::nalgebra::Point2;
use odoless_robot::{Cell, GridGeometry, Pose2};

/// `floor(x)` for the matchers' hot loop (the baseline x86-64 target has no floor
/// instruction). Exact for |x| < 2³¹; saturates beyond, which is far outside any grid.
#[inline]
fn floor_i32(x: f64) -> i32 {
    let t = x as i32;
    t - i32::from(x < f64::from(t))
}

/// The points of a scan in cell units, ready to be rotated: what every matcher starts from.
/// Non-finite points are dropped.
#[derive(Clone, Debug)]
pub struct ScaledPoints {
    xs: Vec<f64>,
    ys: Vec<f64>,
}

impl ScaledPoints {
    /// `points` (sensor frame, metres) divided by the resolution of `geometry`.
    pub fn new(points: &[Point2<f64>], geometry: &GridGeometry) -> Self {
        let inv = 1.0 / geometry.resolution_m;
        let (xs, ys) = points
            .iter()
            .filter(|p| p.x.is_finite() && p.y.is_finite())
            .map(|p| (p.x * inv, p.y * inv))
            .unzip();
        Self { xs, ys }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.xs.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.xs.is_empty()
    }

    /// Calls `visit(ix, iy)` with the cell of every point for the window rotation `da` around
    /// `guess`, in point order.
    ///
    /// This is [`GridGeometry::cell_of`] of eq. 1 written out in cell units,
    /// `floor((R p + t − origin) / resolution)`, with the division by the resolution applied
    /// once per point instead of once per point and angle. It can differ from `cell_of` only
    /// for a point within rounding error (~1e-12 cell) of a cell boundary; every matcher uses
    /// this one function, so they all score the same cells.
    #[inline]
    pub fn for_each_cell(
        &self,
        guess: &Pose2,
        window: &SearchWindow,
        da: i32,
        geometry: &GridGeometry,
        mut visit: impl FnMut(i32, i32),
    ) {
        let inv = 1.0 / geometry.resolution_m;
        let (s, c) = (guess.theta() + window.angle_of(da)).sin_cos();
        let tu = (guess.x() - geometry.origin_m[0]) * inv;
        let tv = (guess.y() - geometry.origin_m[1]) * inv;
        for (x, y) in self.xs.iter().zip(&self.ys) {
            let u = c * x - s * y + tu;
            let v = s * x + c * y + tv;
            visit(floor_i32(u), floor_i32(v));
        }
    }

    /// The cells for rotation `da` into `xs`, `ys` (each as long as the points).
    pub fn cells_into(
        &self,
        guess: &Pose2,
        window: &SearchWindow,
        da: i32,
        geometry: &GridGeometry,
        xs: &mut [i32],
        ys: &mut [i32],
    ) {
        let inv = 1.0 / geometry.resolution_m;
        let (s, c) = (guess.theta() + window.angle_of(da)).sin_cos();
        let tu = (guess.x() - geometry.origin_m[0]) * inv;
        let tv = (guess.y() - geometry.origin_m[1]) * inv;
        let n = self.len().min(xs.len()).min(ys.len());
        let (px, py) = (&self.xs[..n], &self.ys[..n]);
        let (xs, ys) = (&mut xs[..n], &mut ys[..n]);
        for i in 0..n {
            xs[i] = floor_i32(c * px[i] - s * py[i] + tu);
            ys[i] = floor_i32(s * px[i] + c * py[i] + tv);
        }
    }

    /// The cells for rotation `da` as a vector.
    pub fn cells(
        &self,
        guess: &Pose2,
        window: &SearchWindow,
        da: i32,
        geometry: &GridGeometry,
    ) -> Vec<Cell> {
        let mut out = Vec::with_capacity(self.len());
        self.for_each_cell(guess, window, da, geometry, |x, y| {
            out.push(Cell::new(x, y))
        });
        out
    }
}

/// One entry of a [`RotatedScans`] rotation that needs no bounds checks.
#[derive(Clone, Copy, Debug)]
pub struct InnerEntry {
    /// Row-major index of the cell.
    pub index: u32,
    /// Number of consecutive points in that cell.
    pub weight: u32,
}

/// Every rotation of the window, laid out for integer-offset lookups on a row-major grid.
/// Per rotation: the points whose cells can be looked up without bounds checks for every
/// offset in `[−reach_lo, reach_hi]²` (`inner`, as row-major indices), the points that need
/// bounds checks (`edge`), and no entry for points that can never touch the grid. Consecutive
/// points in the same cell are merged into one entry with a weight (the score is a sum).
#[derive(Clone, Debug, Default)]
pub struct RotatedScans {
    inner: Vec<InnerEntry>,
    inner_start: Vec<usize>,
    edge: Vec<(i32, i32, u32)>,
    edge_start: Vec<usize>,
    width: i32,
    height: i32,
}

impl RotatedScans {
    /// Lays out all rotations of `window` for offsets in `[−reach_lo, reach_hi]`.
    pub fn new(
        points: &ScaledPoints,
        guess: &Pose2,
        window: &SearchWindow,
        geometry: &GridGeometry,
        reach_lo: i32,
        reach_hi: i32,
    ) -> Self {
        let (w, h) = (geometry.width as i32, geometry.height as i32);
        let mut out = RotatedScans {
            inner: Vec::with_capacity(points.len() * window.angular_count()),
            inner_start: vec![0],
            edge: Vec::new(),
            edge_start: vec![0],
            width: w,
            height: h,
        };
        // Cells whose whole reach lies inside the grid: x in [lo_in, hi_in_x].
        let (lo_in, hi_in_x, hi_in_y) = (reach_lo, w - 1 - reach_hi, h - 1 - reach_hi);
        let n = points.len();
        let (mut xs, mut ys) = (vec![0i32; n], vec![0i32; n]);
        for da in -window.angular_steps..=window.angular_steps {
            // Pass 1: the cells, a tight arithmetic loop; pass 2: the layout.
            points.cells_into(guess, window, da, geometry, &mut xs, &mut ys);
            for (&x, &y) in xs.iter().zip(&ys) {
                if x >= lo_in && y >= lo_in && x <= hi_in_x && y <= hi_in_y {
                    out.inner.push(InnerEntry {
                        index: (y * w + x) as u32,
                        weight: 1,
                    });
                } else {
                    let outside = x.saturating_add(reach_hi) < 0
                        || y.saturating_add(reach_hi) < 0
                        || x.saturating_sub(reach_lo) >= w
                        || y.saturating_sub(reach_lo) >= h;
                    if !outside {
                        out.edge.push((x, y, 1));
                    }
                }
            }
            out.inner_start.push(out.inner.len());
            out.edge_start.push(out.edge.len());
        }
        out
    }

    /// Entries (lookups per offset) of rotation number `angle` (0 = the window's first).
    pub fn len(&self, angle: usize) -> usize {
        self.inner_start[angle + 1] - self.inner_start[angle] + self.edge_start[angle + 1]
            - self.edge_start[angle]
    }

    /// Whether no rotation has any entry.
    pub fn is_empty(&self) -> bool {
        self.inner.is_empty() && self.edge.is_empty()
    }

    /// For each of the `N` offsets, Σ weight · values[cell + offset] over rotation `angle`'s
    /// entries, on a level whose cells hold the maximum of level 0 over `cell + [0, block)²`.
    /// An entry whose block starts outside the grid but reaches into it reads the block at the
    /// clamped cell, which covers the part inside (an upper bound; exact for `block` = 1); a
    /// block wholly outside reads 0. Inner offsets must lie within the reach given to `new`.
    pub fn scores<const N: usize>(
        &self,
        angle: usize,
        values: &[u8],
        offsets: [(i32, i32); N],
        block: i32,
    ) -> [u32; N] {
        let w = self.width;
        let shift: [isize; N] = offsets.map(|(dx, dy)| (dy as isize) * (w as isize) + dx as isize);
        let mut s = [0u32; N];
        for e in &self.inner[self.inner_start[angle]..self.inner_start[angle + 1]] {
            for k in 0..N {
                s[k] += e.weight * u32::from(values[(e.index as isize + shift[k]) as usize]);
            }
        }
        for &(cx, cy, n) in &self.edge[self.edge_start[angle]..self.edge_start[angle + 1]] {
            for k in 0..N {
                let (x, y) = (cx + offsets[k].0, cy + offsets[k].1);
                if x + block <= 0 || y + block <= 0 || x >= w || y >= self.height {
                    continue;
                }
                let i = y.max(0) as usize * w as usize + x.max(0) as usize;
                s[k] += n * u32::from(values[i]);
            }
        }
        s
    }
}
