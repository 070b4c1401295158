//! The scan rotated once per window angle and cut into map cells, shared by every matcher so
//! that all of them score exactly the same set of cells.
//!
//! For rotation δφ = k·step the points are moved into the world by paper eq. 1 with the
//! candidate heading and the guess's translation, and their cells taken as
//! [`GridGeometry::cell_of`] does. A translation by (dx, dy) whole cells then moves every cell
//! by (dx, dy): the paper's 1 cm translation steps equal the map resolution (Fig. 5), so the
//! candidate (dx, dy, k) scores the cells `cell_k(p) + (dx, dy)`.

use crate::score::{Lattice, Plane, TILE_CELLS, Tile, ZERO_LEVEL, ZERO_QUADS};
use crate::{ScoreGrid, SearchWindow};
use odoless_robot::nalgebra::Point2;
use odoless_robot::{Cell, GridGeometry, Pose2};

/// Where [`floor_i32`] saturates, in cells: far outside any grid (see `SlamParams::validate`).
const FLOOR_LIMIT: f64 = (1u32 << 30) as f64;

/// 1.5·2⁵²: adding it to |x| < 2⁵¹ rounds x to an integer held in the low mantissa bits.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// Where a tiled grid's cell is packed: `y << PACK_BITS | x` in the tile index's frame. Adding
/// a packed offset `dy << PACK_BITS + dx` moves both at once, as long as x + dx stays in
/// `0 .. 2^PACK_BITS` (which the inner entries guarantee: they stay inside the grid).
const PACK_BITS: u32 = 32;

/// The packed form of the offset (`dx`, `dy`) (see [`PACK_BITS`]), to be added wrapping.
#[inline]
fn pack_offset(dx: i32, dy: i32) -> u64 {
    ((i64::from(dy) << PACK_BITS) + i64::from(dx)) as u64
}

/// The value of a tiled plane at the packed index-frame cell `p` (inside the grid): one tile
/// slot and one cell load, unallocated tiles read from `zero`, so there is no branch.
#[inline]
fn tiled_at<T: Copy>(
    tiles: &[Option<Tile<T>>],
    zero: &[T; TILE_CELLS],
    stride_bits: u32,
    p: u64,
) -> T {
    let (x, y) = (p as u32 as usize, (p >> PACK_BITS) as usize);
    let (tx, ty) = (x >> crate::map::TILE_BITS, y >> crate::map::TILE_BITS);
    let tile = tiles[(ty << stride_bits) | tx].as_deref().unwrap_or(zero);
    tile[Lattice::local(x, y)]
}

/// `floor(x)` for the matchers' hot loop: exact for |x| < 2³⁰, saturating at ±2³⁰ beyond, and
/// NaN gives −2³⁰ (a cell outside every grid). The baseline x86-64 target has no floor
/// instruction and a saturating `as i32` does not vectorise, so x is rounded with the
/// 1.5·2⁵² trick (exact in round-to-nearest for |x| < 2⁵¹), the integer read from the low
/// mantissa bits, and the rounding corrected down by one where it went up.
#[inline]
#[allow(clippy::manual_clamp)] // `max` turns a NaN into the limit, `clamp` would keep it.
fn floor_i32(x: f64) -> i32 {
    let x = x.max(-FLOOR_LIMIT).min(FLOOR_LIMIT);
    let shifted = x + ROUND_MAGIC;
    let rounded = shifted - ROUND_MAGIC;
    (shifted.to_bits() as i32) - i32::from(rounded > x)
}

/// [`floor_i32`] as a float: the same integer for |x| < 2³⁰ (NaN stays NaN).
#[inline]
fn floor_f64(x: f64) -> f64 {
    let rounded = (x + ROUND_MAGIC) - ROUND_MAGIC;
    rounded - if rounded > x { 1.0 } else { 0.0 }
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

    /// The row-major indices on a grid `width` cells wide of the cells for rotation `da`, into
    /// `dst` (as long as the points), when every cell lies in `[lo.0, hi.0] × [lo.1, hi.1]`;
    /// returns `false` (and leaves `dst` unspecified) when some cell does not. The same cells
    /// as [`Self::cells_into`] (the same arithmetic, the floor kept in floating point), in one
    /// vectorisable pass with no per-point branch.
    #[allow(clippy::too_many_arguments)]
    pub fn indices_into(
        &self,
        guess: &Pose2,
        window: &SearchWindow,
        da: i32,
        geometry: &GridGeometry,
        lo: (i32, i32),
        hi: (i32, i32),
        dst: &mut [u32],
    ) -> bool {
        let inv = 1.0 / geometry.resolution_m;
        let (s, c) = (guess.theta() + window.angle_of(da)).sin_cos();
        let tu = (guess.x() - geometry.origin_m[0]) * inv;
        let tv = (guess.y() - geometry.origin_m[1]) * inv;
        let width = f64::from(geometry.width);
        let (lo_x, lo_y) = (f64::from(lo.0), f64::from(lo.1));
        let (hi_x, hi_y) = (f64::from(hi.0), f64::from(hi.1));
        let n = self.len().min(dst.len());
        let (px, py, dst) = (&self.xs[..n], &self.ys[..n], &mut dst[..n]);
        let mut all_inside = true;
        for i in 0..n {
            let fx = floor_f64(c * px[i] - s * py[i] + tu);
            let fy = floor_f64(s * px[i] + c * py[i] + tv);
            all_inside &= fx >= lo_x && fx <= hi_x && fy >= lo_y && fy <= hi_y;
            // An integer below 2³² (inside the grid): read from the rounded mantissa.
            dst[i] = (fy * width + fx + ROUND_MAGIC).to_bits() as u32;
        }
        all_inside
    }

    /// [`Self::indices_into`] for a tiled grid: the cells packed (see [`PACK_BITS`]) in the
    /// tile index's frame, the grid's cell (0, 0) at `shift` there. The grid must have fewer
    /// than 2¹⁹ rows in that frame (the packed value is then below 2⁵¹, exact in a float).
    #[allow(clippy::too_many_arguments)]
    pub fn packed_into(
        &self,
        guess: &Pose2,
        window: &SearchWindow,
        da: i32,
        geometry: &GridGeometry,
        lo: (i32, i32),
        hi: (i32, i32),
        shift: (usize, usize),
        dst: &mut [u64],
    ) -> bool {
        let inv = 1.0 / geometry.resolution_m;
        let (s, c) = (guess.theta() + window.angle_of(da)).sin_cos();
        let tu = (guess.x() - geometry.origin_m[0]) * inv;
        let tv = (guess.y() - geometry.origin_m[1]) * inv;
        let (lo_x, lo_y) = (f64::from(lo.0), f64::from(lo.1));
        let (hi_x, hi_y) = (f64::from(hi.0), f64::from(hi.1));
        let (sx, sy) = (shift.0 as f64, shift.1 as f64);
        let row = f64::from(1u32 << 16) * f64::from(1u32 << 16);
        let n = self.len().min(dst.len());
        let (px, py, dst) = (&self.xs[..n], &self.ys[..n], &mut dst[..n]);
        let mut all_inside = true;
        for i in 0..n {
            let fx = floor_f64(c * px[i] - s * py[i] + tu);
            let fy = floor_f64(s * px[i] + c * py[i] + tv);
            all_inside &= fx >= lo_x && fx <= hi_x && fy >= lo_y && fy <= hi_y;
            // An integer below 2⁵¹ (inside the grid): read from the rounded mantissa.
            let packed = (fy + sy) * row + (fx + sx);
            dst[i] = (packed + ROUND_MAGIC).to_bits() & ((1 << 51) - 1);
        }
        all_inside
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

/// Every rotation of the window, laid out for integer-offset lookups on the score grid.
/// Per rotation: the points whose cells can be looked up without bounds checks for every
/// offset in `[−reach_lo, reach_hi]²` (`inner`), the points that need bounds checks (`edge`),
/// and no entry for points that can never touch the grid. On a dense grid the inner entries
/// are row-major indices, so that a lookup is one indexed load; on a tiled grid they are
/// packed cells of the tile index's frame ([`PACK_BITS`]), so that an offset is still one
/// addition and a lookup one tile slot and one load.
#[derive(Clone, Debug, Default)]
pub struct RotatedScans {
    /// Dense grid: the inner entries.
    inner: Vec<u32>,
    /// Tiled grid: the inner entries.
    inner_packed: Vec<u64>,
    inner_start: Vec<usize>,
    edge: Vec<(i32, i32)>,
    edge_start: Vec<usize>,
    width: i32,
    height: i32,
    /// A tiled grid's slots per row of tiles, log 2 (0 when dense).
    stride_bits: u32,
}

impl RotatedScans {
    /// Lays out all rotations of `window` for offsets in `[−reach_lo, reach_hi]`, on `grid`'s
    /// layout.
    pub fn new(
        points: &ScaledPoints,
        guess: &Pose2,
        window: &SearchWindow,
        grid: &ScoreGrid,
        reach_lo: i32,
        reach_hi: i32,
    ) -> Self {
        let geometry = grid.geometry();
        let (w, h) = (geometry.width as i32, geometry.height as i32);
        let n = points.len();
        let angles = window.angular_count();
        let tiled = grid.is_tiled();
        let lattice = grid.lattice();
        let shift = lattice.shift;
        let mut out = RotatedScans {
            inner: Vec::with_capacity(if tiled { 0 } else { n * angles }),
            inner_packed: Vec::with_capacity(if tiled { n * angles } else { 0 }),
            inner_start: Vec::with_capacity(angles + 1),
            edge: Vec::new(),
            edge_start: Vec::with_capacity(angles + 1),
            width: w,
            height: h,
            stride_bits: if tiled { lattice.stride_bits } else { 0 },
        };
        out.inner_start.push(0);
        out.edge_start.push(0);
        // Cells whose whole reach lies inside the grid: x in [lo_in, hi_in_x].
        let (lo_in, hi_in_x, hi_in_y) = (reach_lo, w - 1 - reach_hi, h - 1 - reach_hi);
        let inner_ok = hi_in_x >= lo_in && hi_in_y >= lo_in;
        // The packed floats stay exact below 2¹⁹ rows (any grid of up to 5 km at 1 cm).
        let packed_ok = shift.1 + (h.max(0) as usize) < 1 << 19;
        let (span_x, span_y) = ((hi_in_x - lo_in) as u32, (hi_in_y - lo_in) as u32);
        let (mut xs, mut ys) = (vec![0i32; n], vec![0i32; n]);
        let box_lo = (lo_in, lo_in);
        let box_hi = (hi_in_x, hi_in_y);
        for da in -window.angular_steps..=window.angular_steps {
            // The common case in one branch-free pass: every cell inside the inner box.
            if tiled {
                let start = out.inner_packed.len();
                out.inner_packed.resize(start + n, 0);
                let dst = &mut out.inner_packed[start..];
                if inner_ok
                    && packed_ok
                    && points.packed_into(guess, window, da, geometry, box_lo, box_hi, shift, dst)
                {
                    out.inner_start.push(out.inner_packed.len());
                    out.edge_start.push(out.edge.len());
                    continue;
                }
                out.inner_packed.truncate(start);
            } else {
                let start = out.inner.len();
                out.inner.resize(start + n, 0);
                let dst = &mut out.inner[start..];
                if inner_ok && points.indices_into(guess, window, da, geometry, box_lo, box_hi, dst)
                {
                    out.inner_start.push(out.inner.len());
                    out.edge_start.push(out.edge.len());
                    continue;
                }
                out.inner.truncate(start);
            }
            points.cells_into(guess, window, da, geometry, &mut xs, &mut ys);
            for (&x, &y) in xs.iter().zip(&ys) {
                let inside = inner_ok
                    && (x.wrapping_sub(lo_in) as u32) <= span_x
                    && (y.wrapping_sub(lo_in) as u32) <= span_y;
                if inside {
                    if tiled {
                        let (px, py) = (x as u64 + shift.0 as u64, y as u64 + shift.1 as u64);
                        out.inner_packed.push(py << PACK_BITS | px);
                    } else {
                        out.inner.push((y * w + x) as u32);
                    }
                } else {
                    let outside = x.saturating_add(reach_hi) < 0
                        || y.saturating_add(reach_hi) < 0
                        || x.saturating_sub(reach_lo) >= w
                        || y.saturating_sub(reach_lo) >= h;
                    if !outside {
                        out.edge.push((x, y));
                    }
                }
            }
            out.inner_start
                .push(out.inner.len() + out.inner_packed.len());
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
        self.inner.is_empty() && self.inner_packed.is_empty() && self.edge.is_empty()
    }

    /// For each of the `N` offsets, Σ level[cell + offset] over rotation `angle`'s entries, on
    /// `grid`'s level `level`, whose cells hold the maximum of level 0 over
    /// `cell + [0, 2^level)²`. An entry whose block starts outside the grid but reaches into
    /// it reads the block at the clamped cell, which covers the part inside (an upper bound;
    /// exact for level 0); a block wholly outside reads 0. Inner offsets must lie within the
    /// reach given to `new`, and `grid` must be the one given to it.
    pub fn scores<const N: usize>(
        &self,
        angle: usize,
        grid: &ScoreGrid,
        level: u32,
        offsets: [(i32, i32); N],
    ) -> [u32; N] {
        let (from, to) = (self.inner_start[angle], self.inner_start[angle + 1]);
        let mut s = [0u32; N];
        match grid.level_plane(level) {
            Plane::Dense(values) => {
                let w = self.width as isize;
                let shift: [isize; N] = offsets.map(|(dx, dy)| dy as isize * w + dx as isize);
                for &index in &self.inner[from..to] {
                    for k in 0..N {
                        s[k] += u32::from(values[(index as isize + shift[k]) as usize]);
                    }
                }
            }
            Plane::Tiled(tiles) => {
                let shift: [u64; N] = offsets.map(|(dx, dy)| pack_offset(dx, dy));
                for &p in &self.inner_packed[from..to] {
                    for k in 0..N {
                        let v = tiled_at(
                            tiles,
                            &ZERO_LEVEL,
                            self.stride_bits,
                            p.wrapping_add(shift[k]),
                        );
                        s[k] += u32::from(v);
                    }
                }
            }
        }
        self.add_edge(angle, grid, level, &offsets, &mut s);
        s
    }

    /// [`Self::scores`] for the four offsets `base + {0, half}²` (x first) on level
    /// `level − 1`, with half = 2^(level − 1): the inner entries read from the quads of
    /// `level` ([`crate::ScoreGrid::quad_value`]), one load for all four; level `level − 1`
    /// serves the entries near the grid's edge. `base + (half, half)` must lie within the
    /// reach given to `new`.
    pub fn quad_scores(
        &self,
        angle: usize,
        grid: &ScoreGrid,
        level: u32,
        base: (i32, i32),
    ) -> [u32; 4] {
        let (from, to) = (self.inner_start[angle], self.inner_start[angle + 1]);
        let mut s = [0u32; 4];
        // Bytes 0 and 2, and 1 and 3, summed as 16-bit lanes of two u32s: 256 points of at
        // most 255 cannot carry out of a lane.
        let mut add = |even: u32, odd: u32| {
            s[0] += even & 0xffff;
            s[1] += odd & 0xffff;
            s[2] += even >> 16;
            s[3] += odd >> 16;
        };
        match grid.quad_plane(level) {
            Plane::Dense(quads) => {
                let shift = base.1 as isize * self.width as isize + base.0 as isize;
                for chunk in self.inner[from..to].chunks(256) {
                    let (mut even, mut odd) = (0u32, 0u32);
                    for &index in chunk {
                        let q = quads[(index as isize + shift) as usize];
                        even += q & 0x00ff_00ff;
                        odd += (q >> 8) & 0x00ff_00ff;
                    }
                    add(even, odd);
                }
            }
            Plane::Tiled(tiles) => {
                let shift = pack_offset(base.0, base.1);
                for chunk in self.inner_packed[from..to].chunks(256) {
                    let (mut even, mut odd) = (0u32, 0u32);
                    for &p in chunk {
                        let q =
                            tiled_at(tiles, &ZERO_QUADS, self.stride_bits, p.wrapping_add(shift));
                        even += q & 0x00ff_00ff;
                        odd += (q >> 8) & 0x00ff_00ff;
                    }
                    add(even, odd);
                }
            }
        }
        let half = 1i32 << (level - 1);
        let (x0, y0) = base;
        let offsets = [
            (x0, y0),
            (x0 + half, y0),
            (x0, y0 + half),
            (x0 + half, y0 + half),
        ];
        self.add_edge(angle, grid, level - 1, &offsets, &mut s);
        s
    }

    /// The bounds-checked entries' part of [`Self::scores`], on level `level` of `grid`.
    fn add_edge<const N: usize>(
        &self,
        angle: usize,
        grid: &ScoreGrid,
        level: u32,
        offsets: &[(i32, i32); N],
        s: &mut [u32; N],
    ) {
        // The layout is chosen once, outside the loop: near the grid's edge (the wide window
        // on a small map) these lookups are a good part of the search.
        match grid.level_plane(level) {
            Plane::Dense(values) => {
                let w = self.width as usize;
                self.edge_sums(angle, level, offsets, s, |x, y| values[y * w + x]);
            }
            Plane::Tiled(_) => {
                self.edge_sums(angle, level, offsets, s, |x, y| grid.level_at(level, x, y));
            }
        }
    }

    /// [`Self::add_edge`] with `at(x, y)` reading the level at a grid cell.
    fn edge_sums<const N: usize>(
        &self,
        angle: usize,
        level: u32,
        offsets: &[(i32, i32); N],
        s: &mut [u32; N],
        at: impl Fn(usize, usize) -> u8,
    ) {
        let (w, block) = (self.width, 1i32 << level);
        for &(cx, cy) in &self.edge[self.edge_start[angle]..self.edge_start[angle + 1]] {
            for k in 0..N {
                let (x, y) = (cx + offsets[k].0, cy + offsets[k].1);
                if x + block <= 0 || y + block <= 0 || x >= w || y >= self.height {
                    continue;
                }
                s[k] += u32::from(at(x.max(0) as usize, y.max(0) as usize));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn floor_is_exact_at_the_edges() {
        let cases = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.5,
            -2.5,
            2.999_999_999_999,
            -2.000_000_000_001,
            1e-300,
            -1e-300,
            1e9,
            -1e9,
            123_456.5,
            -123_456.5,
        ];
        for x in cases {
            assert_eq!(floor_i32(x), x.floor() as i32, "{x}");
            assert_eq!(floor_f64(x), x.floor(), "{x}");
        }
        assert_eq!(floor_i32(1e12), 1 << 30);
        assert_eq!(floor_i32(-1e12), -(1 << 30));
        assert_eq!(floor_i32(f64::NAN), -(1 << 30));
    }

    proptest! {
        #[test]
        fn floor_matches_std(x in -1e9..1e9f64) {
            prop_assert_eq!(floor_i32(x), x.floor() as i32);
            prop_assert_eq!(floor_f64(x), x.floor());
        }

        /// The vectorised indices are the cells of `cells_into`, and say so when one is out.
        #[test]
        fn indices_are_the_cells(
            pts in prop::collection::vec((-3.0..3.0f64, -3.0..3.0f64), 1..50),
            gx in -1.0..1.0f64, gy in -1.0..1.0f64, gt in -3.2..3.2f64, da in -5i32..5,
        ) {
            let points: Vec<Point2<f64>> = pts.iter().map(|&(x, y)| Point2::new(x, y)).collect();
            let g = GridGeometry { origin_m: [-2.0, -2.5], resolution_m: 0.01, width: 400, height: 450 };
            let scaled = ScaledPoints::new(&points, &g);
            let window = SearchWindow::paper();
            let guess = Pose2::new(gx, gy, gt);
            let n = scaled.len();
            let (mut xs, mut ys, mut idx) = (vec![0; n], vec![0; n], vec![0u32; n]);
            scaled.cells_into(&guess, &window, da, &g, &mut xs, &mut ys);
            let (lo, hi) = ((7, 7), (380, 430));
            let inside = scaled.indices_into(&guess, &window, da, &g, lo, hi, &mut idx);
            let all = xs.iter().zip(&ys).all(|(&x, &y)| x >= lo.0 && x <= hi.0 && y >= lo.1 && y <= hi.1);
            prop_assert_eq!(inside, all);
            if inside {
                for k in 0..n {
                    prop_assert_eq!(idx[k], (ys[k] * 400 + xs[k]) as u32);
                }
            }
        }
    }
}
