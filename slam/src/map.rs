//! The map the scans are written into (paper §3: "the points at which obstacles in the global
//! coordinate system were detected", Fig. 3's "put the points on the map").
//!
//! Two kinds share one growable grid: the paper's bag of hits, and a log-odds occupancy grid
//! that also records the free space along each beam, so that outliers and moved objects fade.
//! The grid's frame (a [`GridGeometry`], through which all world↔cell conversions go) grows by
//! whole cells to the bounding box of everything written, so the map is not tied to a fixed box.
//! The cells themselves are stored in tiles allocated on their first write, so memory grows
//! with the area observed rather than with that bounding box: a building's L-shaped corridors,
//! or two rooms far apart, cost what they cover, and growing the box moves no cell values.
//! This module knows nothing about matching.

use crate::{MapKind, SlamParams};
use odoless_robot::nalgebra::Point2;
use odoless_robot::{Cell, GridGeometry, Pose2};

/// An inclusive rectangle of cells, `min ..= max` on both axes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellRect {
    /// Lower-left cell.
    pub min: Cell,
    /// Upper-right cell (inclusive).
    pub max: Cell,
}

impl CellRect {
    /// The rectangle of one cell.
    pub fn of(cell: Cell) -> Self {
        Self {
            min: cell,
            max: cell,
        }
    }

    /// The smallest rectangle holding both.
    pub fn union(&self, other: &CellRect) -> CellRect {
        CellRect {
            min: Cell::new(self.min.ix.min(other.min.ix), self.min.iy.min(other.min.iy)),
            max: Cell::new(self.max.ix.max(other.max.ix), self.max.iy.max(other.max.iy)),
        }
    }

    /// Extends the rectangle to hold `cell`.
    pub fn include(&mut self, cell: Cell) {
        *self = self.union(&CellRect::of(cell));
    }

    /// Grown by `lo` cells towards −x/−y and `hi` cells towards +x/+y.
    pub fn expanded(&self, lo: i32, hi: i32) -> CellRect {
        CellRect {
            min: Cell::new(
                self.min.ix.saturating_sub(lo),
                self.min.iy.saturating_sub(lo),
            ),
            max: Cell::new(
                self.max.ix.saturating_add(hi),
                self.max.iy.saturating_add(hi),
            ),
        }
    }

    /// Clipped to the cells of `g`; `None` when nothing remains.
    pub fn clipped(&self, g: &GridGeometry) -> Option<CellRect> {
        if g.is_empty() {
            return None;
        }
        let r = CellRect {
            min: Cell::new(self.min.ix.max(0), self.min.iy.max(0)),
            max: Cell::new(
                self.max.ix.min(g.width as i32 - 1),
                self.max.iy.min(g.height as i32 - 1),
            ),
        };
        (r.min.ix <= r.max.ix && r.min.iy <= r.max.iy).then_some(r)
    }
}

/// Cells per tile side, log 2: a cell's tile and its place in it are then a shift and a mask,
/// which keeps the per-cell reads of the score grid cheap. 64 cells is 0.64 m at 1 cm and
/// 3.2 m at 5 cm: coarse enough that the tile index (one slot per 4096 cells) stays small
/// beside the tiles, fine enough that a room's edge does not pay for much unseen space. The
/// score grid tiles its levels on the same lattice, so that it can read the map a tile row at
/// a time.
pub(crate) const TILE_BITS: u32 = 6;
/// Cells per tile side.
const TILE: i32 = 1 << TILE_BITS;
/// A cell's column (or row) within its tile, from its column (or row) in the tile index.
const TILE_MASK: usize = TILE as usize - 1;
/// Cells per tile.
const TILE_CELLS: usize = 1 << (2 * TILE_BITS);

/// The cells of one tile, row-major, allocated on the tile's first write.
#[derive(Clone, Debug)]
struct Tile {
    cells: Box<TileCells>,
    /// The scan number that last updated each cell (log-odds: one update per cell per scan).
    /// Allocated on the first log-odds write: the bag of hits never needs it.
    stamps: Option<Box<[u32; TILE_CELLS]>>,
}

/// The cells whose occupancy changed since the score grid last read them.
#[derive(Clone, Debug, Default)]
struct Dirty {
    /// Everything (the grid was re-laid).
    all: bool,
    /// The grid's extent before it grew, in the cells of its extent now, when it grew once
    /// with nothing changed before (see [`Map::take_growth`]); the rectangles hold what
    /// changed after.
    grown_from: Option<CellRect>,
    /// Per tile slot, the rectangle of its changed cells.
    rects: Vec<Option<CellRect>>,
    /// The slots with a rectangle, in the order they were first marked.
    slots: Vec<usize>,
}

/// What every tile holds, in one allocation.
#[derive(Clone, Debug)]
struct TileCells {
    /// Hits: number of hits. Log-odds: the log-odds of occupancy.
    values: [f32; TILE_CELLS],
    /// Whether each value is above the map's occupied threshold: bit `x` of word `y` for the
    /// tile's cell (`x`, `y`). The score grid reads occupancy once per cell of every changed
    /// rectangle; these bits are 1/32 the size of the values, so more of those reads hit the
    /// cache (on fr101 its recomputation takes some 8 % less time than on the values), and
    /// [`Map::occupied_cells`] skips a row's empty words at once.
    occupied: [u64; TILE as usize],
}

impl Tile {
    /// An unwritten tile: every value 0, occupied if 0 is above the map's threshold.
    fn new(unknown_occupied: bool) -> Self {
        Self {
            cells: Box::new(TileCells {
                values: [0.0; TILE_CELLS],
                occupied: [if unknown_occupied { u64::MAX } else { 0 }; TILE as usize],
            }),
            stamps: None,
        }
    }

    /// Sets the value of cell `i` and its occupancy bit against threshold `above`; whether
    /// the bit changed.
    #[inline]
    fn set(&mut self, i: usize, value: f32, above: f32) -> bool {
        self.cells.values[i] = value;
        let word = &mut self.cells.occupied[i >> TILE_BITS];
        let bit = 1u64 << (i & TILE_MASK);
        let was = *word & bit != 0;
        if value > above {
            *word |= bit;
        } else {
            *word &= !bit;
        }
        was != (value > above)
    }

    /// Heap bytes held.
    fn bytes(&self) -> usize {
        size_of::<TileCells>()
            + self
                .stamps
                .as_ref()
                .map_or(0, |_| size_of::<[u32; TILE_CELLS]>())
    }
}

/// A tile's stamps, all 0 (no scan), allocated zeroed on the heap directly: no 16 KiB
/// temporary on the stack.
fn zeroed_stamps() -> Box<[u32; TILE_CELLS]> {
    vec![0; TILE_CELLS]
        .into_boxed_slice()
        .try_into()
        .unwrap_or_else(|_| unreachable!("a vector of TILE_CELLS elements"))
}

/// A 2D occupancy map on a growable grid (1 cm cells by default).
#[derive(Clone, Debug)]
pub struct Map {
    kind: MapKind,
    geometry: GridGeometry,
    /// World position of the lower-left corner of the very first grid; every later origin is
    /// this minus a whole number of cells, so cells never shift by a fraction on growth.
    anchor_m: [f64; 2],
    /// Cell (0, 0) of the current grid, counted in cells from the anchor.
    offset: Cell,
    /// The tiles covering the grid, row-major, `None` until written. Tiles lie on a fixed
    /// lattice of `TILE`-cell squares counted from the anchor, so growth only re-lays these
    /// slots and never moves a cell within its tile.
    tiles: Vec<Option<Tile>>,
    /// Lattice position (in tiles from the anchor) of `tiles[0]`.
    tile_min: Cell,
    /// Tile columns of `tiles`.
    tile_cols: usize,
    /// Position of the grid's cell (0, 0) in the cells of the tile index: `offset` modulo
    /// `TILE`, on both axes.
    shift: (usize, usize),
    /// The grid's cells and width, for [`Map::is_occupied_index`]: kept here because the
    /// score grid calls it once per cell, and `GridGeometry::len` is not inlined across crates.
    cells_width: (usize, usize),
    hit: f32,
    miss: f32,
    clamp: f32,
    occupied_above: f32,
    scans: u32,
    dirty: Dirty,
    /// The cells the last scan's returns and surfaces fell in (inside the grid).
    last_scan_cells: Vec<Cell>,
    grow_margin_m: f64,
    free_margin_m: f64,
}

impl Map {
    /// An empty map of `params.map_kind` at `params.resolution_m`.
    pub fn new(params: &SlamParams) -> Self {
        Self {
            kind: params.map_kind,
            geometry: GridGeometry {
                origin_m: [0.0, 0.0],
                resolution_m: params.resolution_m,
                width: 0,
                height: 0,
            },
            anchor_m: [0.0, 0.0],
            offset: Cell::new(0, 0),
            tiles: Vec::new(),
            tile_min: Cell::new(0, 0),
            tile_cols: 0,
            shift: (0, 0),
            cells_width: (0, 0),
            hit: params.log_odds_hit,
            miss: params.log_odds_miss,
            clamp: params.log_odds_clamp,
            occupied_above: match params.map_kind {
                MapKind::Hits => 0.5,
                MapKind::LogOdds => params.log_odds_occupied,
            },
            scans: 0,
            dirty: Dirty::default(),
            last_scan_cells: Vec::new(),
            grow_margin_m: 0.5,
            free_margin_m: params.log_odds_free_margin_m,
        }
    }

    /// An empty map that, when it grows, leaves at least `margin_m` (and the usual 0.5 m)
    /// around what it holds. A score grid over it holds every cell within `margin_m` of the
    /// map's content, so a search whose points land that far from the content reads them on
    /// the matcher's fast path rather than the bounds-checked one; tiled, the empty margin
    /// costs no memory.
    pub fn with_margin(params: &SlamParams, margin_m: f64) -> Self {
        Self {
            grow_margin_m: margin_m.max(0.5),
            ..Self::new(params)
        }
    }

    /// Which kind of map this is.
    pub fn kind(&self) -> MapKind {
        self.kind
    }

    /// The grid's current extent, the bounding box of everything written: the frame of cell
    /// indices. It changes when the map grows; only the observed part of it holds memory.
    pub fn geometry(&self) -> &GridGeometry {
        &self.geometry
    }

    /// Number of scans written so far.
    pub fn scans_inserted(&self) -> u32 {
        self.scans
    }

    /// Whether no scan was written yet.
    pub fn is_empty(&self) -> bool {
        self.scans == 0
    }

    /// Bytes held by the allocated tiles and the tile index: the map's memory, which grows
    /// with the area observed.
    pub fn memory_bytes(&self) -> usize {
        let tiles: usize = self.tiles.iter().flatten().map(Tile::bytes).sum();
        tiles + self.tiles.capacity() * size_of::<Option<Tile>>()
    }

    /// Number of tiles written so far (each `TILE` × `TILE` cells).
    pub fn allocated_tiles(&self) -> usize {
        self.tiles.iter().flatten().count()
    }

    /// The cell's raw value (hits: hit count; log-odds: log-odds), 0 outside the grid and where
    /// nothing was written (unknown).
    pub fn value(&self, cell: Cell) -> f32 {
        if self.geometry.contains(cell) {
            self.stored(cell.ix as usize, cell.iy as usize)
        } else {
            0.0
        }
    }

    /// The value of grid cell (`ix`, `iy`), which must lie inside the grid.
    #[inline]
    fn stored(&self, ix: usize, iy: usize) -> f32 {
        let (x, y) = (ix + self.shift.0, iy + self.shift.1);
        match &self.tiles[(y >> TILE_BITS) * self.tile_cols + (x >> TILE_BITS)] {
            Some(tile) => tile.cells.values[((y & TILE_MASK) << TILE_BITS) | (x & TILE_MASK)],
            None => 0.0,
        }
    }

    /// Whether grid cell (`ix`, `iy`), which must lie inside the grid, is occupied: its bit.
    #[inline]
    fn occupied_at(&self, ix: usize, iy: usize) -> bool {
        let (x, y) = (ix + self.shift.0, iy + self.shift.1);
        match &self.tiles[(y >> TILE_BITS) * self.tile_cols + (x >> TILE_BITS)] {
            Some(tile) => (tile.cells.occupied[y & TILE_MASK] >> (x & TILE_MASK)) & 1 != 0,
            None => 0.0 > self.occupied_above,
        }
    }

    /// The tile holding grid cell `cell`, allocated if it was not yet, and the cell's index in
    /// it; `None` outside the grid.
    fn tile_mut(&mut self, cell: Cell) -> Option<(&mut Tile, usize)> {
        if !self.geometry.contains(cell) {
            return None;
        }
        let (x, y) = (
            cell.ix as usize + self.shift.0,
            cell.iy as usize + self.shift.1,
        );
        let slot = &mut self.tiles[(y >> TILE_BITS) * self.tile_cols + (x >> TILE_BITS)];
        let unknown_occupied = 0.0 > self.occupied_above;
        let tile = slot.get_or_insert_with(|| Tile::new(unknown_occupied));
        Some((tile, ((y & TILE_MASK) << TILE_BITS) | (x & TILE_MASK)))
    }

    /// The grid's cell (0, 0) counted in cells from the anchor: where the grid lies on the
    /// tile lattice. The score grid lays its own tiles on this lattice, so growth moves none of
    /// its cells either.
    pub(crate) fn lattice_offset(&self) -> Cell {
        self.offset
    }

    /// The occupancy of row `y` of the tile index's frame (grid row `y` minus the shift, which
    /// must lie in the grid) over tile column `tx`: bit `i` for the frame's column
    /// `tx · TILE + i`, 0 outside the grid. One word per tile row, so that the score grid skips
    /// empty space a word at a time.
    pub(crate) fn occupied_word(&self, tx: usize, y: usize) -> u64 {
        let (sx, width) = (self.shift.0, self.geometry.width as usize);
        let lo = (tx << TILE_BITS).max(sx);
        let hi = ((tx + 1) << TILE_BITS).min(sx + width);
        if lo >= hi {
            return 0;
        }
        let word = match &self.tiles[(y >> TILE_BITS) * self.tile_cols + tx] {
            Some(tile) => tile.cells.occupied[y & TILE_MASK],
            None if 0.0 > self.occupied_above => u64::MAX,
            None => 0,
        };
        let n = hi - lo;
        let keep = if n == TILE as usize {
            u64::MAX
        } else {
            (1 << n) - 1
        };
        word & (keep << (lo & TILE_MASK))
    }

    /// Whether the cell holds an obstacle (hits: at least one hit; log-odds: above the
    /// occupied threshold).
    pub fn is_occupied(&self, cell: Cell) -> bool {
        if self.geometry.contains(cell) {
            self.occupied_at(cell.ix as usize, cell.iy as usize)
        } else {
            0.0 > self.occupied_above
        }
    }

    /// Calls `visit` on each occupied cell of the rectangle from `lo` to `hi` (both
    /// included), row by row: [`Self::is_occupied`] over the rectangle, read a word of 64 cells
    /// at a time where the map holds them (what a clearance check round the robot costs is the
    /// obstacles near it, not the 1 cm cells).
    pub fn occupied_in(&self, lo: Cell, hi: Cell, mut visit: impl FnMut(Cell)) {
        if 0.0 > self.occupied_above {
            // Unknown cells count as occupied, inside the grid and out: cell by cell.
            for iy in lo.iy..=hi.iy {
                for ix in lo.ix..=hi.ix {
                    let c = Cell::new(ix, iy);
                    if self.is_occupied(c) {
                        visit(c);
                    }
                }
            }
            return;
        }
        let (w, h) = (self.geometry.width as i32, self.geometry.height as i32);
        let (x0, x1) = (lo.ix.max(0), hi.ix.min(w - 1));
        let (y0, y1) = (lo.iy.max(0), hi.iy.min(h - 1));
        if x0 > x1 || y0 > y1 {
            return;
        }
        let (sx, sy) = self.shift;
        let (fx0, fx1) = (x0 as usize + sx, x1 as usize + sx);
        for iy in y0..=y1 {
            let y = iy as usize + sy;
            let row = (y >> TILE_BITS) * self.tile_cols;
            for tx in (fx0 >> TILE_BITS)..=(fx1 >> TILE_BITS) {
                let Some(tile) = &self.tiles[row + tx] else {
                    continue;
                };
                let base = tx << TILE_BITS;
                // The tile's columns inside [fx0, fx1], as bits.
                let (a, b) = (fx0.max(base) - base, fx1.min(base + TILE_MASK) - base);
                let keep = (u64::MAX >> (63 - b)) & (u64::MAX << a);
                let mut bits = tile.cells.occupied[y & TILE_MASK] & keep;
                while bits != 0 {
                    let x = base + bits.trailing_zeros() as usize;
                    visit(Cell::new((x - sx) as i32, iy));
                    bits &= bits - 1;
                }
            }
        }
    }

    /// Whether the cell of row-major index `index` holds an obstacle.
    pub fn is_occupied_index(&self, index: usize) -> bool {
        let (cells, w) = self.cells_width;
        if index >= cells {
            return false;
        }
        self.occupied_at(index % w, index / w)
    }

    /// The occupied cells, in row-major order (by row, then by column).
    pub fn occupied_cells(&self) -> impl Iterator<Item = Cell> + '_ {
        (0..self.geometry.height as usize).flat_map(move |iy| {
            self.row_words(iy).flat_map(move |(ix0, bits)| {
                // The set bits, lowest first.
                std::iter::successors(Some(bits), |b| Some(b & (b - 1)))
                    .take_while(|b| *b != 0)
                    .map(move |b| Cell::new((ix0 + b.trailing_zeros() as usize) as i32, iy as i32))
            })
        })
    }

    /// Row `iy` of the grid's occupancy as words, one per tile, left to right: each the grid
    /// column of its bit 0 and its bits, cut to the grid; words without a set bit are left
    /// out, so that a sparse map is read at the cost of what it holds.
    fn row_words(&self, iy: usize) -> impl Iterator<Item = (usize, u64)> + '_ {
        let (sx, width) = (self.shift.0, self.geometry.width as usize);
        let y = iy + self.shift.1;
        let row = (y >> TILE_BITS) * self.tile_cols;
        let unknown = if 0.0 > self.occupied_above {
            u64::MAX
        } else {
            0
        };
        (0..self.tile_cols).filter_map(move |tx| {
            // Index-frame columns of this tile, clipped to the grid.
            let lo = (tx << TILE_BITS).max(sx);
            let hi = ((tx + 1) << TILE_BITS).min(sx + width);
            let word = match &self.tiles[row + tx] {
                Some(tile) => tile.cells.occupied[y & TILE_MASK],
                None => unknown,
            };
            let n = hi - lo;
            let keep = if n == TILE as usize {
                u64::MAX
            } else {
                (1 << n) - 1
            };
            let bits = (word >> (lo & TILE_MASK)) & keep;
            (bits != 0).then_some((lo - sx, bits))
        })
    }

    /// The centres of the occupied cells in world metres: the obstacle points for the planner.
    pub fn obstacle_points_m(&self) -> Vec<Point2<f64>> {
        self.occupied_cells()
            .map(|c| self.geometry.center_of(c))
            .collect()
    }

    /// Returns and clears the cells whose occupancy changed since the last call, in the
    /// current grid's cells: one rectangle per tile that holds such cells, in tile order, or
    /// the whole grid after growth that [`Self::take_growth`] does not describe; empty when
    /// nothing changed. What the score grid reads
    /// is the occupancy alone, and once the walls are known a scan flips a few cells along
    /// them: a rectangle of every cell a scan touched would be the whole room each time.
    pub fn take_dirty(&mut self) -> Vec<CellRect> {
        let d = &mut self.dirty;
        d.grown_from = None;
        if std::mem::take(&mut d.all) {
            for slot in d.slots.drain(..) {
                d.rects[slot] = None;
            }
            return (!self.geometry.is_empty())
                .then(|| CellRect {
                    min: Cell::new(0, 0),
                    max: Cell::new(
                        self.geometry.width as i32 - 1,
                        self.geometry.height as i32 - 1,
                    ),
                })
                .into_iter()
                .collect();
        }
        d.slots.sort_unstable();
        d.slots
            .drain(..)
            .filter_map(|slot| d.rects[slot].take())
            .collect()
    }

    /// Where the grid lay before it grew, in grid cells of its extent now, when it grew once
    /// since the last [`Self::take_dirty`] and nothing had changed before: then the cells
    /// outside that rectangle hold nothing but what [`Self::take_dirty`] names (unknown
    /// cells are not occupied), and a reader that was up to date over the old extent need
    /// only look at those and at the old extent's border. `None` after any other growth,
    /// which [`Self::take_dirty`] reports as everything. Call before
    /// [`Self::take_dirty`], which clears it.
    pub fn take_growth(&mut self) -> Option<CellRect> {
        self.dirty.grown_from.take()
    }

    /// Whether [`Self::take_growth`] would name the old extent (tests).
    #[cfg(test)]
    pub(crate) fn take_growth_peek(&self) -> bool {
        self.dirty.grown_from.is_some()
    }

    /// The cells the last scan written fell in, its returns' and its surfaces' (grid cells,
    /// in the order written, repeats kept): the only cells whose value that scan raised, so
    /// that a reader of the obstacles can look at them instead of the whole map.
    pub fn last_scan_cells(&self) -> &[Cell] {
        &self.last_scan_cells
    }

    /// Notes that grid cell `c` (inside the grid) changed its occupancy.
    fn mark_dirty(&mut self, c: Cell) {
        let d = &mut self.dirty;
        if d.all {
            return;
        }
        let (x, y) = (c.ix as usize + self.shift.0, c.iy as usize + self.shift.1);
        let slot = (y >> TILE_BITS) * self.tile_cols + (x >> TILE_BITS);
        match &mut d.rects[slot] {
            Some(r) => r.include(c),
            none => {
                *none = Some(CellRect::of(c));
                d.slots.push(slot);
            }
        }
    }

    /// Writes one scan: `points` in the sensor frame, the sensor at `pose` (paper eq. 1).
    /// Hits: each point's cell gains a hit. Log-odds: each point's cell gains `log_odds_hit`
    /// and every cell a beam crossed before it gains `log_odds_miss`, once per scan.
    pub fn insert(&mut self, pose: &Pose2, points: &[Point2<f64>]) {
        self.insert_scan(pose, points, &[]);
    }

    /// [`Map::insert`], and `surface` (sensor frame: the surfaces between neighbouring returns,
    /// see [`crate::surface`]) written as hits too, without free space along beams to them.
    pub fn insert_scan(&mut self, pose: &Pose2, points: &[Point2<f64>], surface: &[Point2<f64>]) {
        let to_world = |pts: &[Point2<f64>]| -> Vec<Point2<f64>> {
            pts.iter()
                .map(|p| pose.transform_point(p))
                .filter(|p| p.x.is_finite() && p.y.is_finite())
                .collect()
        };
        let world = to_world(points);
        let surface = to_world(surface);
        let origin = pose.position();
        if world.is_empty() || !origin.x.is_finite() || !origin.y.is_finite() {
            return;
        }
        // The surface lies between returns, inside their bounding box.
        self.grow_to_include(&world, origin);
        self.scans = self.scans.wrapping_add(1).max(1);
        let stamp = self.scans;
        let g = self.geometry;
        self.last_scan_cells.clear();
        for p in world.iter().chain(&surface) {
            let c = g.cell_of(*p);
            if g.contains(c) {
                self.last_scan_cells.push(c);
            }
        }
        match self.kind {
            MapKind::Hits => {
                let above = self.occupied_above;
                for i in 0..self.last_scan_cells.len() {
                    let c = self.last_scan_cells[i];
                    if let Some((tile, i)) = self.tile_mut(c)
                        && tile.set(i, tile.cells.values[i] + 1.0, above)
                    {
                        self.mark_dirty(c);
                    }
                }
            }
            MapKind::LogOdds => {
                let (hit, miss, clamp) = (self.hit, self.miss, self.clamp);
                for i in 0..self.last_scan_cells.len() {
                    let c = self.last_scan_cells[i];
                    if self.update_once(c, stamp, |v| (v + hit).min(clamp)) {
                        self.mark_dirty(c);
                    }
                }
                let start = g.cell_of(origin);
                for k in 0..world.len() {
                    let Some(free_end) = free_end(&world, k, origin, self.free_margin_m) else {
                        continue;
                    };
                    let end = g.cell_of(free_end);
                    self.mark_free(start, end, stamp, miss, clamp);
                }
            }
        }
    }

    /// Log-odds: the cells of the beam from `start` up to (not including) `end`, as
    /// [`trace_ray`] walks them, each gain `miss` (not below −`clamp`) once per scan `stamp`:
    /// `update_once` and `mark_dirty` for every cell, with the tile looked up only when the
    /// beam enters a new one (a beam crosses tens of cells of each tile; the lookup per cell was
    /// a good part of an insertion's cost). Cells outside the grid are skipped.
    // Kept out of `insert_scan`: inlined, its ray loop's code came out with a tenth more
    // instructions a cell whenever the code round it changed (room-8m, callgrind).
    #[inline(never)]
    fn mark_free(&mut self, start: Cell, end: Cell, stamp: u32, miss: f32, clamp: f32) {
        if !(self.geometry.contains(start) && self.geometry.contains(end)) {
            // Not reached by insert_scan, which grows the grid round the sensor and the
            // returns first; kept exact for any caller.
            trace_ray(start, end, |c| {
                if self.update_once(c, stamp, |v| (v + miss).max(-clamp)) {
                    self.mark_dirty(c);
                }
            });
            return;
        }
        // Both ends inside the grid: so is every cell between (trace_ray's cells stay within
        // the ends' bounding box), and no cell needs a bounds check.
        let (above, unknown_occupied) = (self.occupied_above, 0.0 > self.occupied_above);
        let (shift, cols) = (self.shift, self.tile_cols);
        let Self { tiles, dirty, .. } = self;
        let mut current = usize::MAX;
        trace_ray(start, end, |c| {
            let (x, y) = (c.ix as usize + shift.0, c.iy as usize + shift.1);
            let slot = (y >> TILE_BITS) * cols + (x >> TILE_BITS);
            if slot != current {
                let tile = tiles[slot].get_or_insert_with(|| Tile::new(unknown_occupied));
                tile.stamps.get_or_insert_with(zeroed_stamps);
                current = slot;
            }
            let Some(tile) = tiles[slot].as_mut() else {
                return;
            };
            let Some(stamps) = tile.stamps.as_mut() else {
                return;
            };
            let i = ((y & TILE_MASK) << TILE_BITS) | (x & TILE_MASK);
            if stamps[i] == stamp {
                return;
            }
            stamps[i] = stamp;
            let value = (tile.cells.values[i] + miss).max(-clamp);
            if tile.set(i, value, above) && !dirty.all {
                match &mut dirty.rects[slot] {
                    Some(r) => r.include(c),
                    none => {
                        *none = Some(CellRect::of(c));
                        dirty.slots.push(slot);
                    }
                }
            }
        });
    }

    /// Log-odds: applies `change` to grid cell `c` unless scan `stamp` already changed it, so
    /// that a cell moves at most once per scan however many beams cross it. Whether the cell's
    /// occupancy changed (false outside the grid).
    fn update_once(&mut self, c: Cell, stamp: u32, change: impl Fn(f32) -> f32) -> bool {
        let above = self.occupied_above;
        let Some((tile, i)) = self.tile_mut(c) else {
            return false;
        };
        let stamps = tile.stamps.get_or_insert_with(zeroed_stamps);
        if stamps[i] == stamp {
            return false;
        }
        stamps[i] = stamp;
        tile.set(i, change(tile.cells.values[i]), above)
    }

    /// Grows the grid, by whole cells, so that every point and the sensor lie inside it.
    fn grow_to_include(&mut self, world: &[Point2<f64>], origin: Point2<f64>) {
        let res = self.geometry.resolution_m;
        let (mut lo, mut hi) = (origin, origin);
        for p in world {
            lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        if self.geometry.is_empty() {
            self.anchor_m = [lo.x - self.grow_margin_m, lo.y - self.grow_margin_m];
            self.offset = Cell::new(0, 0);
            let g = GridGeometry {
                origin_m: self.anchor_m,
                resolution_m: res,
                width: 0,
                height: 0,
            };
            let max = g.cell_of(Point2::new(
                hi.x + self.grow_margin_m,
                hi.y + self.grow_margin_m,
            ));
            self.resize(Cell::new(0, 0), Cell::new(max.ix.max(0), max.iy.max(0)));
            return;
        }
        let g = self.geometry;
        let (cl, ch) = (g.cell_of(lo), g.cell_of(hi));
        if g.contains(cl) && g.contains(ch) {
            return;
        }
        let margin = ((self.grow_margin_m / res).ceil() as i32)
            .max(g.width as i32 / 4)
            .max(g.height as i32 / 4);
        let min = Cell::new(
            if cl.ix < 0 { cl.ix - margin } else { 0 },
            if cl.iy < 0 { cl.iy - margin } else { 0 },
        );
        let max = Cell::new(
            if ch.ix >= g.width as i32 {
                ch.ix + margin
            } else {
                g.width as i32 - 1
            },
            if ch.iy >= g.height as i32 {
                ch.iy + margin
            } else {
                g.height as i32 - 1
            },
        );
        self.resize(min, max);
    }

    /// Re-lays the grid to cover the current-grid cells `min ..= max`, keeping every value:
    /// the tiles stay where they are on the lattice, only their slots in the index move.
    fn resize(&mut self, min: Cell, max: Cell) {
        let old = self.geometry;
        let res = self.geometry.resolution_m;
        let offset = Cell::new(self.offset.ix + min.ix, self.offset.iy + min.iy);
        let geometry = GridGeometry {
            origin_m: [
                self.anchor_m[0] + f64::from(offset.ix) * res,
                self.anchor_m[1] + f64::from(offset.iy) * res,
            ],
            resolution_m: res,
            width: (max.ix - min.ix + 1) as u32,
            height: (max.iy - min.iy + 1) as u32,
        };
        let tile_min = Cell::new(offset.ix.div_euclid(TILE), offset.iy.div_euclid(TILE));
        let tile_max = Cell::new(
            (offset.ix + geometry.width as i32 - 1).div_euclid(TILE),
            (offset.iy + geometry.height as i32 - 1).div_euclid(TILE),
        );
        let cols = (tile_max.ix - tile_min.ix + 1) as usize;
        let rows = (tile_max.iy - tile_min.iy + 1) as usize;
        let mut tiles: Vec<Option<Tile>> =
            std::iter::repeat_with(|| None).take(cols * rows).collect();
        // The grid only grows, so every old tile has a slot in the new index.
        for (k, slot) in std::mem::take(&mut self.tiles).into_iter().enumerate() {
            if let Some(tile) = slot {
                let tx = self.tile_min.ix + (k % self.tile_cols) as i32 - tile_min.ix;
                let ty = self.tile_min.iy + (k / self.tile_cols) as i32 - tile_min.iy;
                tiles[ty as usize * cols + tx as usize] = Some(tile);
            }
        }
        self.geometry = geometry;
        self.offset = offset;
        self.tiles = tiles;
        self.tile_min = tile_min;
        self.tile_cols = cols;
        self.shift = (
            offset.ix.rem_euclid(TILE) as usize,
            offset.iy.rem_euclid(TILE) as usize,
        );
        self.cells_width = (geometry.len(), geometry.width as usize);
        // Growth that follows a reader's catching up (nothing dirty) keeps the changes
        // apart from the old extent; any other is everything.
        let clean =
            !self.dirty.all && self.dirty.slots.is_empty() && self.dirty.grown_from.is_none();
        let unknown_is_free = 0.0 <= self.occupied_above;
        let grown_from = (clean && unknown_is_free && !old.is_empty()).then(|| CellRect {
            min: Cell::new(-min.ix, -min.iy),
            max: Cell::new(
                -min.ix + old.width as i32 - 1,
                -min.iy + old.height as i32 - 1,
            ),
        });
        self.dirty = Dirty {
            all: grown_from.is_none(),
            grown_from,
            rects: vec![None; self.tiles.len()],
            slots: Vec::new(),
        };
    }
}

/// Where the free space along the beam to `world[k]` ends: short of the hit by `margin_m`
/// divided by the sine of the angle between the beam and the surface (estimated from the
/// neighbouring points), at most 0.3 m short. A beam that meets a wall at a shallow angle runs
/// within a cell of the wall for a long way before its (noisy) end, and would carve the wall
/// itself away; the holes it leaves make positions along a corridor look different where they
/// are not. `None` when nothing is left of the beam.
fn free_end(
    world: &[Point2<f64>],
    k: usize,
    origin: Point2<f64>,
    margin_m: f64,
) -> Option<Point2<f64>> {
    let p = world[k];
    let beam = p - origin;
    let range = beam.norm();
    let near = |j: Option<usize>| {
        j.and_then(|j| world.get(j))
            .filter(|q| (*q - p).norm() < 0.1)
            .copied()
    };
    let (a, b) = (near(k.checked_sub(1)), near(Some(k + 1)));
    let tangent = match (a, b) {
        (Some(a), Some(b)) => b - a,
        (Some(a), None) => p - a,
        (None, Some(b)) => b - p,
        (None, None) => beam,
    };
    let sine = if tangent.norm() > 0.0 && range > 0.0 {
        (beam.x * tangent.y - beam.y * tangent.x).abs() / (range * tangent.norm())
    } else {
        1.0
    };
    let short = if margin_m > 0.0 {
        (margin_m / sine.max(margin_m / 0.3)).min(0.3)
    } else {
        0.0
    };
    (range > short).then(|| origin + beam * ((range - short) / range))
}

/// Calls `visit` on every cell of the integer line from `from` to `to`, excluding `to`
/// (Bresenham): the cells a beam crossed before it hit.
#[inline]
pub fn trace_ray(from: Cell, to: Cell, mut visit: impl FnMut(Cell)) {
    let (dx, dy) = ((to.ix - from.ix).abs(), -(to.iy - from.iy).abs());
    let (sx, sy) = ((to.ix - from.ix).signum(), (to.iy - from.iy).signum());
    let (mut x, mut y, mut err) = (from.ix, from.iy, dx + dy);
    while (x, y) != (to.ix, to.iy) {
        visit(Cell::new(x, y));
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{inserts_strategy, patch, to_points};
    use proptest::prelude::*;
    use std::collections::{HashMap, HashSet};

    fn params(kind: MapKind) -> SlamParams {
        SlamParams {
            map_kind: kind,
            ..SlamParams::default()
        }
    }

    #[test]
    fn first_scan_is_written_at_the_start_pose() {
        let mut m = Map::new(&params(MapKind::Hits));
        let pose = Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        m.insert(&pose, &[Point2::new(0.5, 0.0)]);
        // Eq. 1: 0.5 m ahead of a sensor facing +y is (1.0, 2.5).
        let c = m.geometry().cell_of(Point2::new(1.0, 2.5));
        assert!(m.is_occupied(c));
        assert_eq!(m.occupied_cells().count(), 1);
        let p = m.obstacle_points_m()[0];
        assert!((p.x - 1.0).abs() <= 0.005 + 1e-9 && (p.y - 2.5).abs() <= 0.005 + 1e-9);
    }

    /// A map with a margin covers that much around its content, in the same cells, and
    /// allocates no more tiles for it.
    #[test]
    fn a_margin_widens_the_grid_but_allocates_nothing() {
        let points = [Point2::new(0.3, 0.0), Point2::new(1.0, 0.4)];
        let mut plain = Map::new(&params(MapKind::Hits));
        let mut wide = Map::with_margin(&params(MapKind::Hits), 5.0);
        plain.insert(&Pose2::identity(), &points);
        wide.insert(&Pose2::identity(), &points);
        let (g, w) = (plain.geometry(), wide.geometry());
        assert!(f64::from(w.width) * w.resolution_m >= 10.0 + 1.0);
        assert!(f64::from(w.height) * w.resolution_m >= 10.0 + 0.4);
        // 5 m on each side instead of the default 0.5 m.
        let grown_m = |a: u32, b: u32| f64::from(a - b) * w.resolution_m;
        assert!(grown_m(w.width, g.width) >= 8.9 && grown_m(w.height, g.height) >= 8.9);
        let (a, b) = (plain.obstacle_points_m(), wide.obstacle_points_m());
        assert_eq!(a.len(), b.len());
        assert!(
            a.iter().zip(&b).all(|(p, q)| (p - q).norm() < 1e-9),
            "{a:?} {b:?}"
        );
        assert_eq!(plain.allocated_tiles(), wide.allocated_tiles());
        // Every cell within 5 m of the content lies inside.
        for p in points {
            for (dx, dy) in [(-5.0, 0.0), (5.0, 0.0), (0.0, -5.0), (0.0, 5.0)] {
                let c = w.cell_of(Point2::new(p.x + dx * 0.99, p.y + dy * 0.99));
                assert!(w.contains(c), "{p} + ({dx}, {dy})");
            }
        }
    }

    #[test]
    fn the_map_grows_and_keeps_its_cells() {
        let mut m = Map::new(&params(MapKind::Hits));
        m.insert(&Pose2::identity(), &[Point2::new(0.3, 0.0)]);
        let before = m.geometry().center_of(m.occupied_cells().next().unwrap());
        m.insert(&Pose2::identity(), &[Point2::new(-9.0, 7.0)]);
        assert!(m.geometry().width > 900);
        let cells: Vec<Point2<f64>> = m.obstacle_points_m();
        assert_eq!(cells.len(), 2);
        assert!(cells.iter().any(|p| (p - before).norm() < 1e-9));
        assert!(
            cells
                .iter()
                .any(|p| (p - Point2::new(-9.0, 7.0)).norm() < 0.0071)
        );
    }

    /// Issue 5 (corridor): beams meeting a wall at a shallow angle run along the wall's own
    /// cells for their last centimetres; between their ends (far apart along the wall at such
    /// an angle) they must not carve the wall away.
    #[test]
    fn beams_grazing_a_wall_do_not_carve_it() {
        let wall: Vec<Point2<f64>> = (0..200)
            .map(|k| Point2::new(3.5 + 0.005 * f64::from(k), 0.405))
            .collect();
        // Seen square on from below, densely...
        let below = Pose2::new(4.0, 0.0, 0.0);
        let square: Vec<Point2<f64>> = wall
            .iter()
            .map(|p| below.inverse_transform_point(p))
            .collect();
        // ...then at about 6° from the origin, one beam every 15 cm along the wall.
        let grazing: Vec<Point2<f64>> = wall.iter().step_by(30).copied().collect();
        let occupied_left = |margin: f64| {
            let mut m = Map::new(&SlamParams {
                log_odds_free_margin_m: margin,
                ..params(MapKind::LogOdds)
            });
            m.insert(&below, &square);
            for _ in 0..6 {
                m.insert(&Pose2::identity(), &grazing);
            }
            wall.iter()
                .filter(|p| m.is_occupied(m.geometry().cell_of(**p)))
                .count()
        };
        assert!(occupied_left(0.02) > 190, "{}", occupied_left(0.02));
        assert!(occupied_left(0.0) < 150, "{}", occupied_left(0.0));
    }

    #[test]
    fn log_odds_clears_what_a_beam_passes_through() {
        let mut m = Map::new(&params(MapKind::LogOdds));
        let ghost = Point2::new(0.5, 0.0);
        m.insert(&Pose2::identity(), &[ghost]);
        let c = m.geometry().cell_of(ghost);
        assert!(m.is_occupied(c));
        // The object moved away: beams now pass through its cell to a wall at 1 m.
        for _ in 0..4 {
            m.insert(&Pose2::identity(), &[Point2::new(1.0, 0.0)]);
        }
        assert!(!m.is_occupied(c));
        assert!(m.is_occupied(m.geometry().cell_of(Point2::new(1.0, 0.0))));
        // The paper's bag of hits keeps the phantom forever.
        let mut h = Map::new(&params(MapKind::Hits));
        h.insert(&Pose2::identity(), &[ghost]);
        for _ in 0..4 {
            h.insert(&Pose2::identity(), &[Point2::new(1.0, 0.0)]);
        }
        assert!(h.is_occupied(h.geometry().cell_of(ghost)));
    }

    #[test]
    fn ray_excludes_its_end_and_is_connected() {
        let mut cells = Vec::new();
        trace_ray(Cell::new(0, 0), Cell::new(5, -3), |c| cells.push(c));
        assert_eq!(cells.first(), Some(&Cell::new(0, 0)));
        assert!(!cells.contains(&Cell::new(5, -3)));
        for w in cells.windows(2) {
            assert!((w[0].ix - w[1].ix).abs() <= 1 && (w[0].iy - w[1].iy).abs() <= 1);
        }
        let mut none = 0;
        trace_ray(Cell::new(2, 2), Cell::new(2, 2), |_| none += 1);
        assert_eq!(none, 0);
    }

    /// Two rooms 200 m apart cost two tiles, not the 60 MiB of the box around them.
    #[test]
    fn memory_grows_with_the_area_observed_not_the_bounding_box() {
        for (kind, tile_bytes) in [(MapKind::Hits, 16_896), (MapKind::LogOdds, 33_280)] {
            let mut m = Map::new(&SlamParams {
                resolution_m: 0.05,
                ..params(kind)
            });
            assert_eq!((m.memory_bytes(), m.allocated_tiles()), (0, 0));
            // The anchor is (−0.5, −0.5): the patch and the sensor lie in cells 10..=30 ×
            // 10..=20 from it, all in tile (0, 0).
            m.insert(&Pose2::identity(), &patch());
            assert_eq!(m.allocated_tiles(), 1);
            // 200 m away (160 m east, 120 m north): cells 3210..=3230 × 2410..=2420, all in
            // tile (50, 37), which spans cells 3200..3264 × 2368..2432.
            let far = Pose2::new(160.0, 120.0, 0.0);
            m.insert(&far, &patch());
            let g = *m.geometry();
            // The box grew to the far patch plus a 10-cell margin: 3241 × 2431 cells.
            assert_eq!((g.width, g.height), (3241, 2431));
            let dense_bytes = g.len() * (size_of::<f32>() + size_of::<u32>());
            assert_eq!(dense_bytes, 63_030_968);
            assert_eq!(m.allocated_tiles(), 2);
            // Two tiles and an index of 51 × 38 tile slots of 16 bytes.
            assert_eq!(m.memory_bytes(), 2 * tile_bytes + 51 * 38 * 16);
            assert!(m.memory_bytes() < 2 * 2 * tile_bytes);
            assert!(m.memory_bytes() * 600 < dense_bytes, "{}", m.memory_bytes());
            let expected = match kind {
                MapKind::Hits => 1.0,
                MapKind::LogOdds => m.hit,
            };
            for pose in [Pose2::identity(), far] {
                for p in patch() {
                    let c = g.cell_of(pose.transform_point(&p));
                    assert_eq!(m.value(c), expected, "{kind:?} {c:?}");
                }
            }
            assert_eq!(m.occupied_cells().count(), 2 * 121);
        }
    }

    /// Growth to the left, down, right and up moves the grid's origin by whole cells and keeps
    /// every cell's value, across tile boundaries and into negative tile columns and rows.
    #[test]
    fn values_survive_growth_in_every_direction() {
        for kind in [MapKind::Hits, MapKind::LogOdds] {
            for resolution_m in [0.01, 0.05] {
                let mut m = Map::new(&SlamParams {
                    resolution_m,
                    ..params(kind)
                });
                // Hits: the patch's cells hold 1, its nearest column 2, one corner 3.
                m.insert(&Pose2::identity(), &patch());
                m.insert(&Pose2::identity(), &patch()[..11]);
                m.insert(&Pose2::identity(), &patch()[..1]);
                let corner = patch()[0];
                let one = patch()[60];
                let expected = |m: &Map, p: Point2<f64>, hits: u32| {
                    let v = m.value(m.geometry().cell_of(p));
                    match kind {
                        MapKind::Hits => assert_eq!(v, hits as f32),
                        MapKind::LogOdds => {
                            let once = |v: f32| (v + m.hit).min(m.clamp);
                            assert_eq!(v, (0..hits).fold(0.0, |v, _| once(v)));
                        }
                    }
                };
                // Each growth scan: the sensor 6 m away and one return 0.3 m ahead of it.
                for (dx, dy) in [(-6.0, 0.0), (0.0, -6.0), (6.0, 0.0), (0.0, 6.0)] {
                    let before = m.clone();
                    let (old, res) = (*before.geometry(), resolution_m);
                    m.take_dirty();
                    m.insert(&Pose2::new(dx, dy, 0.0), &[Point2::new(0.3, 0.0)]);
                    let new = *m.geometry();
                    let shift = [
                        (old.origin_m[0] - new.origin_m[0]) / res,
                        (old.origin_m[1] - new.origin_m[1]) / res,
                    ];
                    assert!(
                        shift.iter().all(|s| (s - s.round()).abs() < 1e-6),
                        "{shift:?}"
                    );
                    let (sx, sy) = (shift[0].round() as i32, shift[1].round() as i32);
                    let grew = [
                        sx > 0,
                        sy > 0,
                        new.width as i32 > old.width as i32 + sx,
                        new.height as i32 > old.height as i32 + sy,
                    ];
                    let direction = match (dx, dy) {
                        (x, _) if x < 0.0 => 0,
                        (_, y) if y < 0.0 => 1,
                        (x, _) if x > 0.0 => 2,
                        _ => 3,
                    };
                    // Only on the side of the new return.
                    let mut only = [false; 4];
                    only[direction] = true;
                    assert_eq!(grew, only, "{kind:?} {res}: {old:?} {new:?}");
                    // Nothing was pending: the growth names the old extent, and what changed
                    // lies outside it (the new return and the free cells to it).
                    let was = CellRect {
                        min: Cell::new(sx, sy),
                        max: Cell::new(sx + old.width as i32 - 1, sy + old.height as i32 - 1),
                    };
                    assert_eq!(m.take_growth(), Some(was));
                    let changed = m.take_dirty();
                    assert!(!changed.is_empty());
                    assert!(changed.iter().all(|r| r.clipped(&new).is_some()));
                    for iy in 0..old.height as i32 {
                        for ix in 0..old.width as i32 {
                            let (a, b) = (
                                before.value(Cell::new(ix, iy)),
                                m.value(Cell::new(ix + sx, iy + sy)),
                            );
                            assert_eq!(a.to_bits(), b.to_bits(), "{kind:?} {res}: ({ix}, {iy})");
                        }
                    }
                    expected(&m, corner, 3);
                    expected(&m, patch()[5], 2);
                    expected(&m, one, 1);
                    expected(&m, Point2::new(dx + 0.3, dy), 1);
                }
                // The patch and the four far returns; the beams to the patch end short of it.
                assert_eq!(
                    m.occupied_cells().count(),
                    121 + 4,
                    "{kind:?} {resolution_m}"
                );
            }
        }
    }

    /// The cell's position from the anchor, the frame in which the reference keys cells.
    fn key(m: &Map, c: Cell) -> (i64, i64) {
        (i64::from(m.offset.ix + c.ix), i64::from(m.offset.iy + c.iy))
    }

    /// The map against a reference: every cell of the grid reads the reference's value (0 where
    /// it has none), the reference has nothing outside the grid, and the occupied cells are
    /// exactly those above the threshold, row by row.
    fn check_against(m: &Map, reference: &HashMap<(i64, i64), f32>) -> Result<(), TestCaseError> {
        let g = *m.geometry();
        let mut occupied = Vec::new();
        for i in 0..g.len() {
            let c = g.cell_at(i);
            let expected = reference.get(&key(m, c)).copied().unwrap_or(0.0);
            prop_assert_eq!(m.value(c).to_bits(), expected.to_bits(), "{:?}", c);
            prop_assert_eq!(m.is_occupied_index(i), expected > m.occupied_above);
            if expected > m.occupied_above {
                occupied.push(c);
            }
        }
        let inside = |&(x, y): &(i64, i64)| {
            let (x, y) = (x - i64::from(m.offset.ix), y - i64::from(m.offset.iy));
            (0..i64::from(g.width)).contains(&x) && (0..i64::from(g.height)).contains(&y)
        };
        prop_assert!(reference.keys().all(inside));
        prop_assert_eq!(m.occupied_cells().collect::<Vec<_>>(), occupied);
        prop_assert!(!m.is_occupied_index(g.len()));
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// A rectangle's occupied cells read by words are those `is_occupied` finds cell by
        /// cell, in the same order, wherever the rectangle lies (across tiles, past the grid's
        /// edges, outside it), also where unknown cells count as occupied.
        #[test]
        fn occupied_in_is_is_occupied_over_the_rectangle(
            (res, inserts) in inserts_strategy(),
            occupied in prop::sample::select(vec![0.5f32, -0.5]),
            corner in (-40i32..360, -40i32..360),
            size in (0i32..150, 0i32..150),
        ) {
            let p = SlamParams {
                resolution_m: res,
                log_odds_occupied: occupied,
                ..params(MapKind::LogOdds)
            };
            let mut m = Map::new(&p);
            for ((x, y, theta), points, surface) in &inserts {
                m.insert_scan(&Pose2::new(*x, *y, *theta), &to_points(points), &to_points(surface));
            }
            let lo = Cell::new(corner.0 - 20, corner.1 - 20);
            let hi = Cell::new(lo.ix + size.0, lo.iy + size.1);
            let mut read = Vec::new();
            m.occupied_in(lo, hi, |c| read.push(c));
            let mut expected = Vec::new();
            for iy in lo.iy..=hi.iy {
                for ix in lo.ix..=hi.ix {
                    if m.is_occupied(Cell::new(ix, iy)) {
                        expected.push(Cell::new(ix, iy));
                    }
                }
            }
            prop_assert_eq!(read, expected);
        }

        /// Hits: whatever the order of growth, the tiles hold what a map keyed by cell holds.
        #[test]
        fn hits_match_a_reference_keyed_by_cell((res, inserts) in inserts_strategy()) {
            let mut m = Map::new(&SlamParams { resolution_m: res, ..params(MapKind::Hits) });
            let mut reference = HashMap::new();
            for ((x, y, theta), points, surface) in &inserts {
                let pose = Pose2::new(*x, *y, *theta);
                let (points, surface) = (to_points(points), to_points(surface));
                m.insert_scan(&pose, &points, &surface);
                // Surface points outside the returns' box are dropped (random ones may be).
                let g = *m.geometry();
                for p in points.iter().chain(&surface) {
                    let c = g.cell_of(pose.transform_point(p));
                    if g.contains(c) {
                        *reference.entry(key(&m, c)).or_insert(0.0) += 1.0;
                    }
                }
            }
            check_against(&m, &reference)?;
        }

        /// Log-odds, also with a threshold below 0 (unknown cells then count as occupied): the
        /// tiles and their lazily allocated stamps hold what a map keyed by cell holds.
        #[test]
        fn log_odds_match_a_reference_keyed_by_cell(
            (res, inserts) in inserts_strategy(),
            occupied in prop::sample::select(vec![0.5f32, -0.5]),
        ) {
            let p = SlamParams {
                resolution_m: res,
                log_odds_occupied: occupied,
                ..params(MapKind::LogOdds)
            };
            let mut m = Map::new(&p);
            let mut reference: HashMap<(i64, i64), f32> = HashMap::new();
            for (scan, ((x, y, theta), points, surface)) in inserts.iter().enumerate() {
                let pose = Pose2::new(*x, *y, *theta);
                let (points, surface) = (to_points(points), to_points(surface));
                m.insert_scan(&pose, &points, &surface);
                let g = *m.geometry();
                // Each cell inside the grid changes once per scan: hits first, then free space.
                let mut changed = HashSet::new();
                let mut update = |c: Cell, change: &dyn Fn(f32) -> f32| {
                    if g.contains(c) && changed.insert(key(&m, c)) {
                        let v = reference.entry(key(&m, c)).or_insert(0.0);
                        *v = change(*v);
                    }
                };
                let world: Vec<_> = points.iter().map(|q| pose.transform_point(q)).collect();
                for q in &world {
                    update(g.cell_of(*q), &|v| (v + p.log_odds_hit).min(p.log_odds_clamp));
                }
                for q in &surface {
                    let c = g.cell_of(pose.transform_point(q));
                    update(c, &|v| (v + p.log_odds_hit).min(p.log_odds_clamp));
                }
                let start = g.cell_of(pose.position());
                for k in 0..world.len() {
                    if let Some(end) = free_end(&world, k, pose.position(), p.log_odds_free_margin_m) {
                        trace_ray(start, g.cell_of(end), |c| {
                            update(c, &|v| (v + p.log_odds_miss).max(-p.log_odds_clamp));
                        });
                    }
                }
                prop_assert_eq!(m.scans_inserted() as usize, scan + 1);
            }
            check_against(&m, &reference)?;
        }
    }

    #[test]
    fn non_finite_input_is_ignored() {
        let mut m = Map::new(&params(MapKind::LogOdds));
        m.insert(&Pose2::identity(), &[Point2::new(f64::NAN, 0.0)]);
        assert!(m.is_empty());
        m.insert(&Pose2::identity(), &[]);
        assert!(m.is_empty());
    }
}
