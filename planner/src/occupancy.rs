//! The occupancy matrix T of paper §4 (Figs. 6–7): one cell per grid cell of a [`GridGeometry`]
//! (1 cm in the paper's 2 m × 2 m area), blocked where the robot centre cannot be.
//!
//! Each cell is in one of the classes of Fig. 7 — [`CellClass::Obstacle`] (a map point fell in
//! it), [`CellClass::Safety`] (within the inflation radius, robot radius plus margin, of an
//! obstacle; exact Euclidean distance between cell centres) or [`CellClass::Free`] — plus
//! [`CellClass::Unknown`] for never-observed cells when they are treated as blocked (the paper
//! treats them as free, §7, which is the default).
//!
//! Updates are incremental (the paper notes occluded objects appear later, §7): new obstacle
//! points stamp an exact disc around their cell only; cells that become observed recompute a
//! window around them only. The matrix also keeps a bitset of blocked cells for the edge checks
//! and, lazily, the connected free regions (see [`crate::components`]).
//!
//! It knows nothing of how obstacles were found (SLAM map, PGM file, test): it takes points in
//! world metres or a grid of blocked cells.

use crate::components::Components;
use crate::dilate::{self, disc_dilation};
use crate::error::PlanError;
use crate::params::PlannerParams;
use crate::supercover::{self, Along};
use odoless_robot::nalgebra::Point2;
use odoless_robot::{Cell, GridGeometry};
use serde::{Deserialize, Serialize};
use std::sync::OnceLock;

/// What a cell of the occupancy matrix is (paper Fig. 7).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum CellClass {
    /// The robot centre may be here (white in Fig. 7).
    Free = 0,
    /// Within the inflation radius of an obstacle: the robot would touch it (gray in Fig. 7).
    Safety = 1,
    /// An obstacle: a map point lies in this cell (black in Fig. 7).
    Obstacle = 2,
    /// Never observed, and unknown cells are treated as blocked.
    Unknown = 3,
}

impl CellClass {
    /// Whether the robot centre may not be in a cell of this class.
    pub fn is_blocked(self) -> bool {
        self != CellClass::Free
    }
}

/// What was observed of a cell: the input from which its class follows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
enum Seen {
    Never,
    Free,
    Obstacle,
}

/// What an incremental update changed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Update {
    /// Cells whose class changed.
    pub changed_cells: usize,
    /// Cells that were free and are now blocked.
    pub newly_blocked: usize,
    /// Cells that were blocked and are now free.
    pub newly_free: usize,
}

impl Update {
    /// Whether nothing changed.
    pub fn is_empty(&self) -> bool {
        self.changed_cells == 0
    }

    /// Adds what `other` changed.
    fn absorb(&mut self, other: Update) {
        self.changed_cells += other.changed_cells;
        self.newly_blocked += other.newly_blocked;
        self.newly_free += other.newly_free;
    }

    fn record(&mut self, before: CellClass, after: CellClass) {
        if before != after {
            self.changed_cells += 1;
            match (before.is_blocked(), after.is_blocked()) {
                (false, true) => self.newly_blocked += 1,
                (true, false) => self.newly_free += 1,
                _ => {}
            }
        }
    }
}

/// The occupancy matrix with its safety zone. See the module docs.
#[derive(Debug)]
pub struct Occupancy {
    geometry: GridGeometry,
    inflation_m: f64,
    unknown_blocked: bool,
    seen: Vec<Seen>,
    class: Vec<CellClass>,
    /// Blocked bits, row-major (`r · width + c`).
    blocked: Vec<u64>,
    /// Blocked bits, column-major (`c · height + r`), so column runs are tested word-wise too.
    blocked_t: Vec<u64>,
    /// Squared inflation radius, cells².
    radius2_cells: f64,
    /// The cells within the inflation radius of a cell, row by row: `(dr, half)` for the
    /// cells `(−half..=half, dr)` (a disc is one run of cells in each row).
    disc_rows: Vec<(i32, i32)>,
    components: OnceLock<Components>,
}

impl Clone for Occupancy {
    fn clone(&self) -> Self {
        Self {
            geometry: self.geometry,
            inflation_m: self.inflation_m,
            unknown_blocked: self.unknown_blocked,
            seen: self.seen.clone(),
            class: self.class.clone(),
            blocked: self.blocked.clone(),
            blocked_t: self.blocked_t.clone(),
            radius2_cells: self.radius2_cells,
            disc_rows: self.disc_rows.clone(),
            components: self
                .components
                .get()
                .cloned()
                .map(OnceLock::from)
                .unwrap_or_default(),
        }
    }
}

/// Whether any bit `i0..=i1` is set.
#[inline(always)]
fn any_set(bits: &[u64], i0: usize, i1: usize) -> bool {
    let (w0, w1) = (i0 >> 6, i1 >> 6);
    let m0 = !0u64 << (i0 & 63);
    let m1 = !0u64 >> (63 - (i1 & 63));
    if w0 == w1 {
        bits[w0] & m0 & m1 != 0
    } else {
        bits[w0] & m0 != 0 || bits[w0 + 1..w1].iter().any(|w| *w != 0) || bits[w1] & m1 != 0
    }
}

/// Largest matrix accepted (2²⁷ cells, e.g. 115 m × 115 m at 1 cm), so a bad geometry is an
/// error instead of an allocation failure.
const MAX_CELLS: usize = 1 << 27;

/// The side of the blocks [`Occupancy::set_obstacles`] recomputes a window for, cells.
const SET_BLOCK: usize = 64;

impl Occupancy {
    /// An empty matrix: every cell never observed, hence free (or [`CellClass::Unknown`] when
    /// `unknown_blocked`). `inflation_m` is the safety-zone radius, metres.
    pub fn new(
        geometry: GridGeometry,
        inflation_m: f64,
        unknown_blocked: bool,
    ) -> Result<Self, PlanError> {
        let mut occ = Self::unclassified(geometry, inflation_m, unknown_blocked)?;
        occ.rebuild();
        Ok(occ)
    }

    /// [`Self::new`] before its classes are computed (every cell free): what the
    /// constructors fill in before the one distance transform they need.
    fn unclassified(
        geometry: GridGeometry,
        inflation_m: f64,
        unknown_blocked: bool,
    ) -> Result<Self, PlanError> {
        if !(geometry.resolution_m.is_finite() && geometry.resolution_m > 0.0) {
            return Err(PlanError::InvalidGrid(format!(
                "resolution_m must be finite and > 0, got {}",
                geometry.resolution_m
            )));
        }
        if geometry.is_empty() || geometry.len() > MAX_CELLS {
            return Err(PlanError::InvalidGrid(format!(
                "grid must have between 1 and {MAX_CELLS} cells, got {} × {}",
                geometry.width, geometry.height
            )));
        }
        if !geometry.origin_m.iter().all(|v| v.is_finite()) {
            return Err(PlanError::InvalidGrid("origin_m must be finite".into()));
        }
        if !(inflation_m.is_finite() && inflation_m >= 0.0) {
            return Err(PlanError::InvalidGrid(format!(
                "inflation_m must be finite and ≥ 0, got {inflation_m}"
            )));
        }
        let radius_cells = inflation_m / geometry.resolution_m;
        if radius_cells > 1000.0 {
            return Err(PlanError::InvalidGrid(format!(
                "inflation of {inflation_m} m is over 1000 cells"
            )));
        }
        let radius2_cells = radius_cells * radius_cells;
        let disc_rows = dilate::disc_rows(radius2_cells);
        let n = geometry.len();
        Ok(Self {
            geometry,
            inflation_m,
            unknown_blocked,
            seen: vec![Seen::Never; n],
            class: vec![CellClass::Free; n],
            blocked: vec![0; n.div_ceil(64)],
            blocked_t: vec![0; n.div_ceil(64)],
            radius2_cells,
            disc_rows,
            components: OnceLock::new(),
        })
    }

    /// An empty matrix using the params' inflation (robot radius + margin) and unknown-cell policy.
    pub fn with_params(geometry: GridGeometry, params: &PlannerParams) -> Result<Self, PlanError> {
        params.validate()?;
        Self::new(geometry, params.inflation_m(), params.unknown_blocked)
    }

    /// A matrix from obstacle points (world metres, e.g. the SLAM map's points); points outside
    /// the grid are ignored. Cells without a point are never-observed.
    pub fn from_points(
        geometry: GridGeometry,
        points: &[Point2<f64>],
        inflation_m: f64,
        unknown_blocked: bool,
    ) -> Result<Self, PlanError> {
        let mut occ = Self::unclassified(geometry, inflation_m, unknown_blocked)?;
        for p in points {
            if let Some(i) = occ.index_of_point(*p) {
                occ.seen[i] = Seen::Obstacle;
            }
        }
        occ.rebuild();
        Ok(occ)
    }

    /// A fully observed matrix from a row-major grid of blocked cells (e.g. a PGM map); blocked
    /// cells become obstacles and are inflated by `inflation_m`.
    pub fn from_blocked_cells(
        geometry: GridGeometry,
        blocked: &[bool],
        inflation_m: f64,
    ) -> Result<Self, PlanError> {
        if blocked.len() != geometry.len() {
            return Err(PlanError::InvalidGrid(format!(
                "{} cells given for a {} × {} grid",
                blocked.len(),
                geometry.width,
                geometry.height
            )));
        }
        let mut occ = Self::unclassified(geometry, inflation_m, false)?;
        for (s, b) in occ.seen.iter_mut().zip(blocked) {
            *s = if *b { Seen::Obstacle } else { Seen::Free };
        }
        occ.rebuild();
        Ok(occ)
    }

    /// The grid this matrix covers.
    pub fn geometry(&self) -> &GridGeometry {
        &self.geometry
    }

    /// The safety-zone radius, metres.
    pub fn inflation_m(&self) -> f64 {
        self.inflation_m
    }

    /// Whether never-observed cells are blocked.
    pub fn unknown_blocked(&self) -> bool {
        self.unknown_blocked
    }

    /// The class of every cell, row-major (`GridGeometry::index_of`).
    pub fn classes(&self) -> &[CellClass] {
        &self.class
    }

    /// The class of `cell`, or `None` outside the grid.
    pub fn class(&self, cell: Cell) -> Option<CellClass> {
        self.geometry.index_of(cell).map(|i| self.class[i])
    }

    /// Whether cell `(c, r)` is blocked; cells outside the grid are blocked.
    #[inline]
    pub fn is_blocked_cell(&self, c: i32, r: i32) -> bool {
        let (w, h) = (self.geometry.width, self.geometry.height);
        if c < 0 || r < 0 || c as u32 >= w || r as u32 >= h {
            return true;
        }
        self.bit(r as usize * w as usize + c as usize)
    }

    #[inline]
    fn bit(&self, i: usize) -> bool {
        (self.blocked[i >> 6] >> (i & 63)) & 1 == 1
    }

    fn set_class(&mut self, i: usize, class: CellClass) {
        self.class[i] = class;
        let (w, h) = (self.geometry.width as usize, self.geometry.height as usize);
        let t = (i % w) * h + i / w;
        let (mask, mask_t) = (1u64 << (i & 63), 1u64 << (t & 63));
        if class.is_blocked() {
            self.blocked[i >> 6] |= mask;
            self.blocked_t[t >> 6] |= mask_t;
        } else {
            self.blocked[i >> 6] &= !mask;
            self.blocked_t[t >> 6] &= !mask_t;
        }
    }

    /// Number of blocked cells.
    pub fn blocked_count(&self) -> usize {
        self.blocked.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// World point → cell units (`(x − origin) / resolution` on each axis).
    #[inline]
    pub fn to_cells(&self, p: Point2<f64>) -> [f64; 2] {
        let g = &self.geometry;
        [
            (p.x - g.origin_m[0]) / g.resolution_m,
            (p.y - g.origin_m[1]) / g.resolution_m,
        ]
    }

    fn index_of_point(&self, p: Point2<f64>) -> Option<usize> {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return None;
        }
        self.geometry.index_of(self.geometry.cell_of(p))
    }

    /// Whether the straight edge `a`–`b` (world metres) touches only free cells: every cell the
    /// segment meets is walked (see [`crate::supercover`]), stopping at the first blocked one.
    /// Leaving the matrix counts as blocked; non-finite points are never free.
    #[inline]
    pub fn segment_free(&self, a: Point2<f64>, b: Point2<f64>) -> bool {
        if !(a.x.is_finite() && a.y.is_finite() && b.x.is_finite() && b.y.is_finite()) {
            return false;
        }
        let w = self.geometry.width as i32;
        let h = self.geometry.height as i32;
        supercover::walk_runs(self.to_cells(a), self.to_cells(b), |run| {
            // A row run lies in the row-major bitset, a column run in the column-major one.
            let (bits, lines, len) = match run.along {
                Along::Row => (&self.blocked, h, w),
                Along::Column => (&self.blocked_t, w, h),
            };
            run.line >= 0
                && run.line < lines
                && run.lo >= 0
                && run.hi < len
                && !any_set(
                    bits,
                    (run.line * len + run.lo) as usize,
                    (run.line * len + run.hi) as usize,
                )
        })
    }

    /// Whether the robot centre may be at `p`: every cell it touches (several on a cell
    /// boundary) is free.
    pub fn point_free(&self, p: Point2<f64>) -> bool {
        self.segment_free(p, p)
    }

    /// The first blocked cell the segment `a`–`b` meets, walking from `a`, if any (cells may lie
    /// outside the grid).
    pub fn first_blocked_on(&self, a: Point2<f64>, b: Point2<f64>) -> Option<Cell> {
        let mut hit = None;
        supercover::walk(self.to_cells(a), self.to_cells(b), |c, r| {
            if self.is_blocked_cell(c, r) {
                hit = Some(Cell::new(c, r));
                false
            } else {
                true
            }
        });
        hit
    }

    /// The replanning check: whether every edge of `path` is still free (a single point is
    /// checked as a point; an empty path is not free).
    pub fn path_is_free(&self, path: &[Point2<f64>]) -> bool {
        match path {
            [] => false,
            [p] => self.point_free(*p),
            _ => self.first_blocked_edge(path).is_none(),
        }
    }

    /// Index `i` of the first edge `path[i]`–`path[i+1]` that is no longer free, if any.
    pub fn first_blocked_edge(&self, path: &[Point2<f64>]) -> Option<usize> {
        path.windows(2).position(|w| !self.segment_free(w[0], w[1]))
    }

    /// The connected free regions (computed on first use after a change).
    pub fn components(&self) -> &Components {
        self.components.get_or_init(|| {
            Components::label(
                self.geometry.width as usize,
                self.geometry.height as usize,
                |i| self.bit(i),
            )
        })
    }

    /// The free-region label of the cell containing `p` (0 if blocked or outside).
    pub fn region_of(&self, p: Point2<f64>) -> u32 {
        self.index_of_point(p)
            .map_or(0, |i| self.components().label_of(i))
    }

    fn is_source(&self, s: Seen) -> bool {
        s == Seen::Obstacle || (s == Seen::Never && self.unknown_blocked)
    }

    /// The class of a cell observed as `s`, `within` the inflation radius of a source or not.
    fn class_for(&self, s: Seen, within: bool) -> CellClass {
        match s {
            Seen::Obstacle => CellClass::Obstacle,
            Seen::Never if self.unknown_blocked => CellClass::Unknown,
            _ if within => CellClass::Safety,
            _ => CellClass::Free,
        }
    }

    /// Recomputes every class from what was observed (the sources dilated by the disc, as an
    /// exact distance transform within the radius would have it).
    fn rebuild(&mut self) -> Update {
        let (w, h) = (self.geometry.width as usize, self.geometry.height as usize);
        let within = disc_dilation(w, h, &self.disc_rows, |i| self.is_source(self.seen[i]));
        let mut update = Update::default();
        for r in 0..h {
            for c in 0..w {
                let i = r * w + c;
                let class = self.class_for(self.seen[i], dilate::is_set(&within, w, c, r));
                // A class that stays keeps its blocked bits: only the changes are written.
                if class != self.class[i] {
                    update.record(self.class[i], class);
                    self.set_class(i, class);
                }
            }
        }
        self.components = OnceLock::new();
        update
    }

    /// Makes the free cells among `i0..=i1` (row-major, one row) safety zone, a word of the
    /// blocked bits at a time: along a wall most of a new cell's disc is already blocked.
    fn free_to_safety(&mut self, i0: usize, i1: usize, update: &mut Update) {
        let mut i = i0;
        while i <= i1 {
            let word = i >> 6;
            let last = i1.min(word << 6 | 63);
            let bits = last - i + 1;
            let mask = if bits == 64 { !0 } else { (1u64 << bits) - 1 } << (i & 63);
            let mut free = !self.blocked[word] & mask;
            while free != 0 {
                let j = word << 6 | free.trailing_zeros() as usize;
                update.record(CellClass::Free, CellClass::Safety);
                self.set_class(j, CellClass::Safety);
                free &= free - 1;
            }
            i = last + 1;
        }
    }

    /// Adds obstacle points (world metres); only the cells within the inflation radius of new
    /// obstacle cells are touched. Points outside the grid are ignored.
    pub fn add_points(&mut self, points: &[Point2<f64>]) -> Update {
        let mut update = Update::default();
        let w = self.geometry.width as i32;
        let h = self.geometry.height as i32;
        for p in points {
            let Some(i) = self.index_of_point(*p) else {
                continue;
            };
            let before = self.seen[i];
            if before == Seen::Obstacle {
                continue;
            }
            let was_source = self.is_source(before);
            self.seen[i] = Seen::Obstacle;
            update.record(self.class[i], CellClass::Obstacle);
            self.set_class(i, CellClass::Obstacle);
            if was_source {
                continue; // its disc is already in the safety zone
            }
            let (c, r) = ((i % w as usize) as i32, (i / w as usize) as i32);
            for k in 0..self.disc_rows.len() {
                let (dr, half) = self.disc_rows[k];
                let rr = r + dr;
                if rr < 0 || rr >= h {
                    continue;
                }
                let (lo, hi) = ((c - half).max(0), (c + half).min(w - 1));
                if lo <= hi {
                    let row = rr as usize * w as usize;
                    self.free_to_safety(row + lo as usize, row + hi as usize, &mut update);
                }
            }
        }
        if !update.is_empty() {
            self.components = OnceLock::new();
        }
        update
    }

    /// Makes `points` (world metres; outside the grid ignored) the only obstacles and every
    /// other cell never observed: the matrix [`Self::from_points`] would build on this one's
    /// geometry, computed only around the cells that change, a window per block of
    /// [`SET_BLOCK`] cells that holds such cells. A map re-read after a few scans has lost or
    /// gained a few cells near the robot, and a distance transform over the whole matrix
    /// (3 million cells on a 30 m floor) is what re-reading cost.
    pub fn set_obstacles(&mut self, points: &[Point2<f64>]) -> Update {
        let n = self.seen.len();
        let mut wanted = vec![0u64; n.div_ceil(64)];
        for p in points {
            if let Some(i) = self.index_of_point(*p) {
                wanted[i >> 6] |= 1 << (i & 63);
            }
        }
        let w = self.geometry.width as usize;
        let mut blocks: std::collections::BTreeMap<(usize, usize), [i32; 4]> =
            std::collections::BTreeMap::new();
        for (i, s) in self.seen.iter_mut().enumerate() {
            let want = if wanted[i >> 6] >> (i & 63) & 1 != 0 {
                Seen::Obstacle
            } else {
                Seen::Never
            };
            if *s == want {
                continue;
            }
            *s = want;
            let (c, r) = ((i % w) as i32, (i / w) as i32);
            let b = blocks
                .entry((i / w / SET_BLOCK, i % w / SET_BLOCK))
                .or_insert([c, r, c, r]);
            *b = [b[0].min(c), b[1].min(r), b[2].max(c), b[3].max(r)];
        }
        // Windows that would cover the matrix more than once over cost more than one
        // transform of it (a small arena, or changes everywhere).
        let side = SET_BLOCK + 4 * self.reach_cells() as usize;
        if blocks.len() * side * side >= n {
            return self.rebuild();
        }
        let mut update = Update::default();
        for b in blocks.into_values() {
            update.absorb(self.recompute_window(b));
        }
        if !update.is_empty() {
            self.components = OnceLock::new();
        }
        update
    }

    /// Marks cells as observed (e.g. swept by a laser beam without a return). Obstacle cells stay
    /// obstacles. When unknown cells are blocked, each newly observed cell stops being blocked
    /// and the safety zone is recomputed in a window around the changed cells only.
    pub fn mark_observed(&mut self, cells: &[Cell]) -> Update {
        let mut bbox: Option<[i32; 4]> = None;
        for cell in cells {
            let Some(i) = self.geometry.index_of(*cell) else {
                continue;
            };
            if self.seen[i] != Seen::Never {
                continue;
            }
            self.seen[i] = Seen::Free;
            if self.unknown_blocked {
                let b = bbox.get_or_insert([cell.ix, cell.iy, cell.ix, cell.iy]);
                b[0] = b[0].min(cell.ix);
                b[1] = b[1].min(cell.iy);
                b[2] = b[2].max(cell.ix);
                b[3] = b[3].max(cell.iy);
            }
        }
        let Some(b) = bbox else {
            return Update::default();
        };
        let update = self.recompute_window(b);
        if !update.is_empty() {
            self.components = OnceLock::new();
        }
        update
    }

    /// Cells from a changed cell beyond which no class can change: the radius, rounded up.
    fn reach_cells(&self) -> i32 {
        self.radius2_cells.sqrt().floor() as i32 + 1
    }

    /// Recomputes the classes of the cells within the inflation radius of the cell box `b`
    /// (`[c0, r0, c1, r1]`), from a distance transform over a window twice as wide: any source
    /// within the radius of a recomputed cell lies in that window, so the result is exact.
    fn recompute_window(&mut self, b: [i32; 4]) -> Update {
        let (w, h) = (self.geometry.width as i32, self.geometry.height as i32);
        let reach = self.reach_cells();
        let clip = |b: [i32; 4], m: i32| {
            [
                (b[0] - m).max(0),
                (b[1] - m).max(0),
                (b[2] + m).min(w - 1),
                (b[3] + m).min(h - 1),
            ]
        };
        let inner = clip(b, reach);
        let outer = clip(b, 2 * reach);
        let ow = (outer[2] - outer[0] + 1) as usize;
        let oh = (outer[3] - outer[1] + 1) as usize;
        let global = |k: usize| {
            let (c, r) = (outer[0] as usize + k % ow, outer[1] as usize + k / ow);
            r * w as usize + c
        };
        let within = disc_dilation(ow, oh, &self.disc_rows, |k| {
            self.is_source(self.seen[global(k)])
        });
        let mut update = Update::default();
        for r in inner[1]..=inner[3] {
            for c in inner[0]..=inner[2] {
                let (kc, kr) = ((c - outer[0]) as usize, (r - outer[1]) as usize);
                let i = global(kr * ow + kc);
                let class = self.class_for(self.seen[i], dilate::is_set(&within, ow, kc, kr));
                if class != self.class[i] {
                    update.record(self.class[i], class);
                    self.set_class(i, class);
                }
            }
        }
        update
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn geom(w: u32, h: u32) -> GridGeometry {
        GridGeometry {
            origin_m: [0.0, 0.0],
            resolution_m: 0.01,
            width: w,
            height: h,
        }
    }

    fn brute_class(occ: &Occupancy, obstacles: &[usize], i: usize, r_cells: f64) -> CellClass {
        let w = occ.geometry().width as usize;
        if obstacles.contains(&i) {
            return CellClass::Obstacle;
        }
        let (c, r) = ((i % w) as f64, (i / w) as f64);
        let near = obstacles.iter().any(|&j| {
            let (cj, rj) = ((j % w) as f64, (j / w) as f64);
            ((c - cj).powi(2) + (r - rj).powi(2)).sqrt() <= r_cells + 1e-9
        });
        if near {
            CellClass::Safety
        } else {
            CellClass::Free
        }
    }

    #[test]
    fn a_single_point_inflates_to_an_exact_disc() {
        let g = geom(41, 41);
        let occ =
            Occupancy::from_points(g, &[g.center_of(Cell::new(20, 20))], 0.10, false).unwrap();
        assert_eq!(occ.class(Cell::new(20, 20)), Some(CellClass::Obstacle));
        assert_eq!(occ.class(Cell::new(30, 20)), Some(CellClass::Safety));
        assert_eq!(occ.class(Cell::new(31, 20)), Some(CellClass::Free));
        // (7, 7) is at 9.9 cells: inside; a square kernel would also take (10, 10) at 14.1.
        assert_eq!(occ.class(Cell::new(27, 27)), Some(CellClass::Safety));
        assert_eq!(occ.class(Cell::new(28, 28)), Some(CellClass::Free));
        let disc_cells: i32 = occ.disc_rows.iter().map(|(_, half)| 2 * half + 1).sum();
        assert_eq!(occ.blocked_count(), disc_cells as usize);
    }

    #[test]
    fn unknown_cells_are_free_by_default_and_blocked_on_request() {
        let g = geom(10, 10);
        let free = Occupancy::new(g, 0.02, false).unwrap();
        assert_eq!(free.blocked_count(), 0);
        let mut blocked = Occupancy::new(g, 0.02, true).unwrap();
        assert_eq!(blocked.blocked_count(), 100);
        assert_eq!(blocked.class(Cell::new(3, 3)), Some(CellClass::Unknown));
        let seen: Vec<Cell> = (0..10)
            .flat_map(|c| (0..10).map(move |r| Cell::new(c, r)))
            .collect();
        let u = blocked.mark_observed(&seen);
        assert_eq!(u.newly_free, 100);
        assert_eq!(blocked.blocked_count(), 0);
    }

    #[test]
    fn bad_geometry_is_an_error() {
        let mut g = geom(10, 10);
        g.resolution_m = 0.0;
        assert!(matches!(
            Occupancy::new(g, 0.1, false),
            Err(PlanError::InvalidGrid(_))
        ));
        assert!(matches!(
            Occupancy::new(geom(0, 5), 0.1, false),
            Err(PlanError::InvalidGrid(_))
        ));
        assert!(matches!(
            Occupancy::new(geom(5, 5), -1.0, false),
            Err(PlanError::InvalidGrid(_))
        ));
        assert!(Occupancy::from_blocked_cells(geom(5, 5), &[false; 24], 0.0).is_err());
    }

    #[test]
    fn path_check_sees_a_new_obstacle() {
        let g = geom(100, 100);
        let mut occ = Occupancy::new(g, 0.05, false).unwrap();
        let path = [
            Point2::new(0.1, 0.5),
            Point2::new(0.9, 0.5),
            Point2::new(0.9, 0.9),
        ];
        assert!(occ.path_is_free(&path));
        occ.add_points(&[Point2::new(0.5, 0.53)]);
        assert_eq!(occ.first_blocked_edge(&path), Some(0));
        assert!(!occ.path_is_free(&path));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Inflation is exact: classes equal a brute-force Euclidean check, and inflating only
        /// ever adds blocked cells.
        #[test]
        fn inflation_is_exact_and_only_adds(
            w in 5u32..30, h in 5u32..30,
            // The robot's default, 0.15 + 0.02 m, is a hair below 17 cells.
            r_m in prop_oneof![0.0..0.06f64, Just(0.15 + 0.02)],
            pts in proptest::collection::vec((0.0..0.3f64, 0.0..0.3f64), 0..12),
        ) {
            let g = geom(w, h);
            let pts: Vec<Point2<f64>> = pts.into_iter().map(|(x, y)| Point2::new(x, y)).collect();
            let bare = Occupancy::from_points(g, &pts, 0.0, false).unwrap();
            let occ = Occupancy::from_points(g, &pts, r_m, false).unwrap();
            let obstacles: Vec<usize> = (0..g.len()).filter(|&i| bare.classes()[i] == CellClass::Obstacle).collect();
            for i in 0..g.len() {
                prop_assert_eq!(occ.classes()[i], brute_class(&occ, &obstacles, i, r_m / 0.01));
                prop_assert!(!bare.classes()[i].is_blocked() || occ.classes()[i].is_blocked());
            }
        }

        /// Incremental updates give exactly the matrix a full rebuild gives.
        #[test]
        fn incremental_equals_rebuild(
            w in 5u32..40, h in 5u32..40,
            // The robot's default, 0.15 + 0.02 m, is a hair below 17 cells.
            r_m in prop_oneof![0.0..0.08f64, Just(0.15 + 0.02)],
            unknown_blocked: bool,
            first in proptest::collection::vec((0.0..0.4f64, 0.0..0.4f64), 0..10),
            later in proptest::collection::vec((0.0..0.4f64, 0.0..0.4f64), 0..10),
            observed in proptest::collection::vec((0i32..40, 0i32..40), 0..60),
        ) {
            let g = geom(w, h);
            let to_pts = |v: &[(f64, f64)]| v.iter().map(|&(x, y)| Point2::new(x, y)).collect::<Vec<_>>();
            let (first, later) = (to_pts(&first), to_pts(&later));
            let cells: Vec<Cell> = observed.iter().map(|&(c, r)| Cell::new(c, r)).collect();
            let mut inc = Occupancy::from_points(g, &first, r_m, unknown_blocked).unwrap();
            let before = inc.classes().to_vec();
            let u1 = inc.add_points(&later);
            let u2 = inc.mark_observed(&cells);
            let mut full = Occupancy::new(g, r_m, unknown_blocked).unwrap();
            full.add_points(&first);
            full.add_points(&later);
            full.mark_observed(&cells);
            let mut reference = full.clone();
            reference.rebuild();
            prop_assert_eq!(inc.classes(), reference.classes());
            prop_assert_eq!(full.classes(), reference.classes());
            prop_assert_eq!(&inc.blocked, &reference.blocked);
            prop_assert_eq!(&inc.blocked_t, &reference.blocked_t);
            let changed = before.iter().zip(inc.classes()).filter(|(a, b)| a != b).count();
            prop_assert!(changed <= u1.changed_cells + u2.changed_cells);
        }

        /// Setting the obstacles of a matrix that has been added to and observed gives the
        /// matrix built afresh from them: obstacles that went are gone with their zones,
        /// observations forgotten, new ones in.
        #[test]
        fn set_obstacles_equals_building_afresh(
            w in 5u32..160, h in 5u32..160, r_m in 0.0..0.08f64, unknown_blocked: bool,
            first in proptest::collection::vec((0.0..1.6f64, 0.0..1.6f64), 0..40),
            then in proptest::collection::vec((0.0..1.6f64, 0.0..1.6f64), 0..40),
            observed in proptest::collection::vec((0i32..160, 0i32..160), 0..60),
        ) {
            let g = geom(w, h);
            let to_pts = |v: &[(f64, f64)]| v.iter().map(|&(x, y)| Point2::new(x, y)).collect::<Vec<_>>();
            let (first, then) = (to_pts(&first), to_pts(&then));
            let cells: Vec<Cell> = observed.iter().map(|&(c, r)| Cell::new(c, r)).collect();
            let mut inc = Occupancy::from_points(g, &first, r_m, unknown_blocked).unwrap();
            inc.mark_observed(&cells);
            let before = inc.classes().to_vec();
            let u = inc.set_obstacles(&then);
            let fresh = Occupancy::from_points(g, &then, r_m, unknown_blocked).unwrap();
            prop_assert_eq!(inc.classes(), fresh.classes());
            prop_assert_eq!(&inc.seen, &fresh.seen);
            prop_assert_eq!(&inc.blocked, &fresh.blocked);
            prop_assert_eq!(&inc.blocked_t, &fresh.blocked_t);
            let changed = before.iter().zip(inc.classes()).filter(|(a, b)| a != b).count();
            prop_assert!(changed <= u.changed_cells);
        }
    }
}
