//! The per-cell score g(i) of paper eq. 3, precomputed over the map, and its max-pooled
//! pyramid for the fast matcher (Olson 2009; Hess et al. 2016, Cartographer's
//! `PrecomputationGrid2D`).
//!
//! Level 0 holds g itself as a small integer: the paper's binary g ∈ {0, 1}, a dilated binary
//! map, or a distance-transform likelihood in 0..=255. Level h holds, for every cell c, the
//! maximum of level 0 over the 2^h × 2^h cells `c + [0, 2^h)²`, so that one lookup bounds the
//! score of a whole block of translations. Integer scores make "the same score" exact.
//!
//! For the branch and bound, level h also comes packed as quads: one `u32` per cell holding
//! level h − 1 at `c`, `c + (2^(h−1), 0)`, `c + (0, 2^(h−1))` and `c + (2^(h−1), 2^(h−1))`,
//! the bounds of a level-h node's four children, so that one load serves all four.
//!
//! All of that is some 40 bytes a cell (seven pooled levels), five times the map's own, so the
//! levels and quads are tiled on the map's lattice of 64 × 64-cell tiles ([`Map`]) and a tile
//! is allocated only where it can hold a non-zero value: on level 0 within the kernel's reach
//! of an occupied cell, on level h within 2^h cells of a non-zero tile of level 0 (towards −x
//! and −y, the way the pooling looks). Everywhere else reads 0. Memory then grows with the
//! area observed, as the map's does, and growing the map's box only re-lays the tile slots.
//! A grid whose dense form is small ([`DENSE_MAX_BYTES`], e.g. the paper's 1 cm arena) is
//! stored dense instead: there every lookup of the branch and bound is one indexed load, the
//! tile lookup's slot and shifts make it some 1.6 times slower (`odoless bench matcher` on
//! tiles: 0.30 ms instead of 0.19 ms), and the memory saved would be a few megabytes. Both
//! layouts hold the same values, so every matcher returns the same on either.

use crate::map::{CellRect, Map, TILE_BITS};
use crate::{ScoreKind, SlamParams};
use odoless_robot::{Cell, GridGeometry};

/// Cells per tile side (the map's).
const TILE: usize = 1 << TILE_BITS;
/// A cell's column (or row) within its tile.
const TILE_MASK: usize = TILE - 1;
/// Cells per tile.
pub(crate) const TILE_CELLS: usize = TILE * TILE;

/// The largest grid kept dense, in bytes of its dense levels and quads: 8 MiB is some 210 000
/// cells (4.6 m × 4.6 m at 1 cm, 23 m × 23 m at 5 cm). The simulated scenarios at 1 cm (the
/// paper's arena 3.7 MB, the corridor 5.2 MB) stay dense and keep the branch and bound's
/// one-load lookups; a building at 5 cm (fr101: 6.3 million cells, 250 MB dense) is tiled.
pub const DENSE_MAX_BYTES: usize = 8 << 20;

/// A tile of one level (`u8`) or of its quads (`u32`), row-major.
pub(crate) type Tile<T> = Box<[T; TILE_CELLS]>;

/// What an unallocated tile of a level reads: zeros, so that a tiled lookup needs no branch.
pub(crate) static ZERO_LEVEL: [u8; TILE_CELLS] = [0; TILE_CELLS];
/// What an unallocated tile of quads reads.
pub(crate) static ZERO_QUADS: [u32; TILE_CELLS] = [0; TILE_CELLS];

/// One level (or one level's quads) of the grid.
#[derive(Clone, Debug)]
pub(crate) enum Plane<T> {
    /// Row-major over the grid.
    Dense(Vec<T>),
    /// One slot per tile of the lattice over the grid, row-major, `None` where every cell is
    /// 0.
    Tiled(Vec<Option<Tile<T>>>),
}

/// Where the grid lies on the map's tile lattice. Cells are addressed in the tile index's
/// frame: the grid's cell (ix, iy) is (ix + shift.0, iy + shift.1) there, in the tile of slot
/// `(y >> TILE_BITS) << stride_bits | (x >> TILE_BITS)`, so that the tiles' cells never move
/// when the grid grows. A row of slots is a power of two long (the map's tile columns rounded
/// up): the matchers' tiled lookups then find the slot with shifts, no multiplication.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Lattice {
    /// The grid's cell (0, 0) counted in cells from the map's anchor.
    offset: Cell,
    /// `offset` modulo the tile size: the grid's cell (0, 0) in the tile index's frame.
    pub(crate) shift: (usize, usize),
    /// Tile columns (the map's).
    cols: usize,
    /// Tile rows.
    rows: usize,
    /// Slots per row of tiles, log 2.
    pub(crate) stride_bits: u32,
    /// The grid's columns.
    width: usize,
    /// The grid's rows.
    height: usize,
}

/// An inclusive rectangle of cells in the tile index's frame, inside one tile.
#[derive(Clone, Copy, Debug)]
struct Span {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

impl Lattice {
    fn new(geometry: &GridGeometry, offset: Cell) -> Self {
        let t = TILE as i32;
        let shift = (
            offset.ix.rem_euclid(t) as usize,
            offset.iy.rem_euclid(t) as usize,
        );
        let (width, height) = (geometry.width as usize, geometry.height as usize);
        let tiles = |shift: usize, n: usize| {
            if n == 0 {
                0
            } else {
                (shift + n - 1) / TILE + 1
            }
        };
        Self {
            offset,
            shift,
            cols: tiles(shift.0, width),
            rows: tiles(shift.1, height),
            stride_bits: tiles(shift.0, width).next_power_of_two().trailing_zeros(),
            width,
            height,
        }
    }

    /// The lattice position (in tiles from the anchor) of slot 0.
    fn tile_min(&self) -> Cell {
        let t = TILE as i32;
        Cell::new(self.offset.ix.div_euclid(t), self.offset.iy.div_euclid(t))
    }

    /// The slot of the tile holding cell (`x`, `y`) of the index frame.
    #[inline]
    pub(crate) fn slot(&self, x: usize, y: usize) -> usize {
        self.slot_of(x >> TILE_BITS, y >> TILE_BITS)
    }

    /// The slot of tile (`tx`, `ty`) of the lattice over the grid.
    #[inline]
    fn slot_of(&self, tx: usize, ty: usize) -> usize {
        (ty << self.stride_bits) | tx
    }

    /// Slots in a tile index.
    fn slots(&self) -> usize {
        self.rows << self.stride_bits
    }

    /// The index of cell (`x`, `y`) of the index frame within its tile.
    #[inline]
    pub(crate) fn local(x: usize, y: usize) -> usize {
        ((y & TILE_MASK) << TILE_BITS) | (x & TILE_MASK)
    }

    /// The tiles that `rect` (grid cells, inside the grid) meets, each with its slot and the
    /// part of `rect` in it.
    fn tiles_of(&self, rect: CellRect) -> impl Iterator<Item = (usize, Span)> + '_ {
        let (x0, x1) = (
            rect.min.ix as usize + self.shift.0,
            rect.max.ix as usize + self.shift.0,
        );
        let (y0, y1) = (
            rect.min.iy as usize + self.shift.1,
            rect.max.iy as usize + self.shift.1,
        );
        (y0 >> TILE_BITS..=y1 >> TILE_BITS).flat_map(move |ty| {
            (x0 >> TILE_BITS..=x1 >> TILE_BITS).map(move |tx| {
                let span = Span {
                    x0: x0.max(tx << TILE_BITS),
                    x1: x1.min(((tx + 1) << TILE_BITS) - 1),
                    y0: y0.max(ty << TILE_BITS),
                    y1: y1.min(((ty + 1) << TILE_BITS) - 1),
                };
                (self.slot_of(tx, ty), span)
            })
        })
    }

    /// The whole grid as a rectangle, `None` when it has no cells.
    fn all(&self) -> Option<CellRect> {
        (self.width > 0 && self.height > 0).then(|| CellRect {
            min: Cell::new(0, 0),
            max: Cell::new(self.width as i32 - 1, self.height as i32 - 1),
        })
    }
}

/// A tile of zeros, allocated on the heap directly (no 16 KiB temporary on the stack).
fn zeroed_tile<T: Copy + Default>() -> Tile<T> {
    vec![T::default(); TILE_CELLS]
        .into_boxed_slice()
        .try_into()
        .unwrap_or_else(|_| unreachable!("a vector of TILE_CELLS elements"))
}

impl<T: Copy + Default + PartialEq> Plane<T> {
    /// A plane of zeros over `lattice`.
    fn zeros(lattice: &Lattice, dense: bool) -> Self {
        if dense {
            Plane::Dense(vec![T::default(); lattice.width * lattice.height])
        } else {
            Plane::Tiled(
                std::iter::repeat_with(|| None)
                    .take(lattice.slots())
                    .collect(),
            )
        }
    }

    /// The plane re-laid from `old` onto `new` (a grid that holds the old one), every cell
    /// keeping its value: tiles keep their places on the lattice, a dense plane's rows are
    /// copied to where its cells lie in the new grid (dense or tiled). A cell the new grid
    /// does not hold (only if the grid shrank) is dropped: the caller recomputes then.
    fn relaid(self, old: &Lattice, new: &Lattice, dense: bool) -> Self {
        let tiles = match self {
            Plane::Tiled(tiles) if !dense => tiles,
            source => {
                let mut out = Self::zeros(new, dense);
                source.copy_into(old, &mut out, new);
                return out;
            }
        };
        let mut slots: Vec<Option<Tile<T>>> =
            std::iter::repeat_with(|| None).take(new.slots()).collect();
        let (from, to) = (old.tile_min(), new.tile_min());
        for (k, tile) in tiles.into_iter().enumerate() {
            let Some(tile) = tile else { continue };
            let tx = from.ix + (k & ((1 << old.stride_bits) - 1)) as i32 - to.ix;
            let ty = from.iy + (k >> old.stride_bits) as i32 - to.iy;
            if (0..new.cols as i32).contains(&tx) && (0..new.rows as i32).contains(&ty) {
                slots[new.slot_of(tx as usize, ty as usize)] = Some(tile);
            }
        }
        Plane::Tiled(slots)
    }

    /// Copies every cell of this plane (over `from`) to the same cell of `to` (over
    /// `lattice`, zeros), a row at a time and within a row a tile at a time; cells outside
    /// `lattice`'s grid are left out, and tiles that would read only zeros unallocated.
    fn copy_into(&self, from: &Lattice, to: &mut Self, lattice: &Lattice) {
        // The grid's cell (0, 0) of `from` in `lattice`'s grid cells.
        let (dx, dy) = (
            from.offset.ix - lattice.offset.ix,
            from.offset.iy - lattice.offset.iy,
        );
        // The columns of `from` that land in `lattice`'s grid.
        let x0 = (-dx).max(0) as usize;
        let x1 = (from.width as i32).min(lattice.width as i32 - dx).max(0) as usize;
        if x0 >= x1 {
            return;
        }
        let mut row = vec![T::default(); from.width];
        for iy in 0..from.height {
            let ty = iy as i32 + dy;
            if !(0..lattice.height as i32).contains(&ty) {
                continue;
            }
            let ty = ty as usize;
            let src: &[T] = match self {
                Plane::Dense(v) => &v[iy * from.width..(iy + 1) * from.width],
                Plane::Tiled(_) => {
                    for (ix, cell) in row.iter_mut().enumerate().take(x1).skip(x0) {
                        *cell = self.at(from, ix, iy);
                    }
                    &row
                }
            };
            let tx0 = (x0 as i32 + dx) as usize;
            match to {
                Plane::Dense(v) => {
                    let at = ty * lattice.width + tx0;
                    v[at..at + x1 - x0].copy_from_slice(&src[x0..x1]);
                }
                Plane::Tiled(tiles) => {
                    // Runs of the row within one tile of the target lattice.
                    let y = ty + lattice.shift.1;
                    let mut ix = x0;
                    while ix < x1 {
                        let x = (ix as i32 + dx) as usize + lattice.shift.0;
                        let n = (TILE - (x & TILE_MASK)).min(x1 - ix);
                        let run = &src[ix..ix + n];
                        if run.iter().any(|&v| v != T::default()) {
                            let i = Lattice::local(x, y);
                            tiles[lattice.slot(x, y)].get_or_insert_with(zeroed_tile)[i..i + n]
                                .copy_from_slice(run);
                        }
                        ix += n;
                    }
                }
            }
        }
    }

    /// The value of grid cell (`ix`, `iy`), which must lie inside the grid.
    #[inline]
    fn at(&self, lattice: &Lattice, ix: usize, iy: usize) -> T {
        match self {
            Plane::Dense(v) => v[iy * lattice.width + ix],
            Plane::Tiled(tiles) => {
                let (x, y) = (ix + lattice.shift.0, iy + lattice.shift.1);
                tiles[lattice.slot(x, y)]
                    .as_ref()
                    .map_or(T::default(), |t| t[Lattice::local(x, y)])
            }
        }
    }

    /// Whether the tile in `slot` holds memory (always, when dense).
    fn holds(&self, slot: usize) -> bool {
        match self {
            Plane::Dense(_) => true,
            Plane::Tiled(tiles) => tiles[slot].is_some(),
        }
    }

    /// Writes the cells `span` of the tile in `slot` from `scratch` (laid out as a tile).
    /// An unallocated tile is allocated only when `nonzero`: else it keeps reading 0.
    fn write(
        &mut self,
        lattice: &Lattice,
        slot: usize,
        span: &Span,
        scratch: &[T; TILE_CELLS],
        nonzero: bool,
    ) {
        let n = span.x1 - span.x0 + 1;
        match self {
            Plane::Dense(v) => {
                let (sx, sy) = lattice.shift;
                for y in span.y0..=span.y1 {
                    let src = Lattice::local(span.x0, y);
                    let dst = (y - sy) * lattice.width + span.x0 - sx;
                    v[dst..dst + n].copy_from_slice(&scratch[src..src + n]);
                }
            }
            Plane::Tiled(tiles) => {
                if tiles[slot].is_none() && !nonzero {
                    return;
                }
                let tile = tiles[slot].get_or_insert_with(zeroed_tile);
                if n == TILE && span.y1 - span.y0 + 1 == TILE {
                    **tile = *scratch;
                    return;
                }
                for y in span.y0..=span.y1 {
                    let i = Lattice::local(span.x0, y);
                    tile[i..i + n].copy_from_slice(&scratch[i..i + n]);
                }
            }
        }
    }

    /// Heap bytes held.
    fn bytes(&self) -> usize {
        match self {
            Plane::Dense(v) => v.capacity() * size_of::<T>(),
            Plane::Tiled(tiles) => {
                tiles.capacity() * size_of::<Option<Tile<T>>>()
                    + tiles.iter().flatten().count() * TILE_CELLS * size_of::<T>()
            }
        }
    }

    /// Tiles allocated (0 when dense).
    fn tiles(&self) -> usize {
        match self {
            Plane::Dense(_) => 0,
            Plane::Tiled(tiles) => tiles.iter().flatten().count(),
        }
    }
}

/// How a grid's levels are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Layout {
    /// Dense up to [`DENSE_MAX_BYTES`], tiled above.
    Auto,
    /// Always dense (tests: the reference layout).
    #[cfg_attr(not(test), allow(dead_code))]
    Dense,
    /// Always tiled (tests: the tiled path on small grids).
    #[cfg_attr(not(test), allow(dead_code))]
    Tiled,
}

/// The stamp of one occupied cell on g, a row at a time: row `dy` holds `values` from column
/// `dx0` on (0 where the stamp does not reach), so that a stamp is clipped once per row.
#[derive(Clone, Debug)]
struct Kernel {
    rows: Vec<(i32, i32, Vec<u8>)>,
    /// The largest |dx| or |dy| of the stamp.
    reach: i32,
}

impl Kernel {
    fn new(stamp: &[(i32, i32, u8)]) -> Self {
        let reach = stamp
            .iter()
            .map(|(x, y, _)| x.abs().max(y.abs()))
            .max()
            .unwrap_or(0);
        let mut rows = Vec::new();
        for dy in -reach..=reach {
            let row: Vec<_> = stamp.iter().filter(|e| e.1 == dy).collect();
            let (Some(lo), Some(hi)) =
                (row.iter().map(|e| e.0).min(), row.iter().map(|e| e.0).max())
            else {
                continue;
            };
            let mut values = vec![0u8; (hi - lo + 1) as usize];
            for &&(dx, _, v) in &row {
                let slot = &mut values[(dx - lo) as usize];
                *slot = (*slot).max(v);
            }
            rows.push((dy, lo, values));
        }
        Self { rows, reach }
    }

    /// Stamps the occupied index-frame cell (`x`, `y`) on `scratch` (a tile), within `span`:
    /// each cell keeps the largest value any stamp leaves on it.
    fn stamp(&self, scratch: &mut [u8], x: usize, y: usize, span: &Span) {
        for (dy, dx0, values) in &self.rows {
            let yy = y as i64 + i64::from(*dy);
            if yy < span.y0 as i64 || yy > span.y1 as i64 {
                continue;
            }
            let xa = x as i64 + i64::from(*dx0);
            let lo = xa.max(span.x0 as i64);
            let hi = (xa + values.len() as i64 - 1).min(span.x1 as i64);
            if lo > hi {
                continue;
            }
            let i = Lattice::local(lo as usize, yy as usize);
            let n = (hi - lo + 1) as usize;
            let src = &values[(lo - xa) as usize..][..n];
            for (d, s) in scratch[i..i + n].iter_mut().zip(src) {
                *d = (*d).max(*s);
            }
        }
    }
}

/// g(i) and its pyramid, on the map's grid.
#[derive(Clone, Debug)]
pub struct ScoreGrid {
    geometry: GridGeometry,
    lattice: Lattice,
    layout: Layout,
    /// Levels 0 ..= `pyramid_levels`.
    levels: Vec<Plane<u8>>,
    /// `quads[h − 1]` for h in 1 ..= `pyramid_levels` + 1: see the module doc.
    quads: Vec<Plane<u32>>,
    kernel: Kernel,
    max_value: u8,
}

impl ScoreGrid {
    /// A grid of no cells, to be laid out and computed.
    fn empty(kernel: Kernel, max_value: u8, pyramid_levels: u32, layout: Layout) -> Self {
        let geometry = GridGeometry {
            origin_m: [0.0, 0.0],
            resolution_m: 1.0,
            width: 0,
            height: 0,
        };
        let lattice = Lattice::new(&geometry, Cell::new(0, 0));
        Self {
            geometry,
            lattice,
            layout,
            levels: (0..=pyramid_levels)
                .map(|_| Plane::zeros(&lattice, true))
                .collect(),
            quads: (0..=pyramid_levels)
                .map(|_| Plane::zeros(&lattice, true))
                .collect(),
            kernel,
            max_value,
        }
    }

    /// The score grid of `map` for `params.score`, with `params.pyramid_levels` pooled levels.
    pub fn build(map: &Map, params: &SlamParams) -> Self {
        Self::build_in(map, params, Layout::Auto)
    }

    /// [`Self::build`] in `layout`.
    pub(crate) fn build_in(map: &Map, params: &SlamParams, layout: Layout) -> Self {
        let (stamp, max_value) = kernel(params);
        let mut grid = Self::empty(
            Kernel::new(&stamp),
            max_value,
            params.pyramid_levels,
            layout,
        );
        grid.relayout(*map.geometry(), map.lattice_offset());
        if let Some(all) = grid.lattice.all() {
            grid.recompute(map, &[all]);
        }
        grid
    }

    /// A score grid directly from level-0 values (row-major over `geometry`): for tests and
    /// benchmarks that need arbitrary maps.
    pub fn from_values(geometry: GridGeometry, values: Vec<u8>, pyramid_levels: u32) -> Self {
        Self::from_values_in(
            geometry,
            values,
            pyramid_levels,
            Layout::Auto,
            Cell::new(0, 0),
        )
    }

    /// [`Self::from_values`] in `layout`, with the grid's cell (0, 0) at `offset` on the tile
    /// lattice (so that tests can put tile boundaries anywhere).
    pub(crate) fn from_values_in(
        geometry: GridGeometry,
        values: Vec<u8>,
        pyramid_levels: u32,
        layout: Layout,
        offset: Cell,
    ) -> Self {
        let mut values = values;
        values.resize(geometry.len(), 0);
        let max_value = values.iter().copied().max().unwrap_or(0).max(1);
        let mut grid = Self::empty(
            Kernel::new(&[(0, 0, max_value)]),
            max_value,
            pyramid_levels,
            layout,
        );
        grid.relayout(geometry, offset);
        let Some(all) = grid.lattice.all() else {
            return grid;
        };
        let lattice = grid.lattice;
        let (sx, sy) = lattice.shift;
        let mut scratch = zeroed_tile::<u8>();
        for (slot, span) in lattice.tiles_of(all) {
            let n = span.x1 - span.x0 + 1;
            let mut nonzero = false;
            for y in span.y0..=span.y1 {
                let src = (y - sy) * lattice.width + span.x0 - sx;
                let i = Lattice::local(span.x0, y);
                scratch[i..i + n].copy_from_slice(&values[src..src + n]);
                nonzero |= values[src..src + n].iter().any(|&v| v != 0);
            }
            grid.levels[0].write(&lattice, slot, &span, &scratch, nonzero);
        }
        grid.pool(&[all]);
        grid
    }

    /// Brings the grid up to date with `map` after inserts: only around the cells whose
    /// occupancy changed (and what depends on them) is recomputed, unless the map grew.
    pub fn update(&mut self, map: &mut Map) {
        let grown_from = map.take_growth();
        let dirty = map.take_dirty();
        if dirty.is_empty() && grown_from.is_none() {
            return;
        }
        let reach = self.kernel.reach;
        let (geometry, offset) = (*map.geometry(), map.lattice_offset());
        let mut border = Vec::new();
        if geometry != self.geometry || offset != self.lattice.offset {
            // After growth the grid need only be recomputed where it changed and along the
            // border of what it covered, if it covered exactly the map's old extent: outside
            // that extent the map holds nothing but the changes, and the cells inside read
            // nothing outside it but those (level 0 within the kernel's reach, the pyramid
            // within its blocks, which the recomputation of the border's ring reaches).
            let was = (self.geometry, self.lattice.offset);
            let old = grown_from.filter(|o| {
                was.0.width as i32 == o.max.ix - o.min.ix + 1
                    && was.0.height as i32 == o.max.iy - o.min.iy + 1
                    && was.1 == Cell::new(offset.ix + o.min.ix, offset.iy + o.min.iy)
            });
            self.relayout(geometry, offset);
            match old {
                // At least one cell wide: the pyramid's blocks of the cells just outside
                // the old extent's low sides reach into it, whatever the kernel's reach.
                Some(o) => border = ring(&o, reach.max(1)),
                None => {
                    if let Some(all) = self.lattice.all() {
                        self.recompute(map, &[all]);
                    }
                    return;
                }
            }
        }
        let rects = merged(
            dirty
                .iter()
                .map(|d| d.expanded(reach, reach))
                .chain(border)
                .filter_map(|r| r.clipped(&self.geometry)),
        );
        self.recompute(map, &rects);
    }

    /// Lays the grid out over `geometry` (the map's cell (0, 0) at `offset` on the lattice),
    /// dense or tiled by its size. Every cell keeps its value (no cell moves); the caller
    /// recomputes what changed.
    fn relayout(&mut self, geometry: GridGeometry, offset: Cell) {
        let (old, new) = (self.lattice, Lattice::new(&geometry, offset));
        let cell_bytes = self.levels.len() * size_of::<u8>() + self.quads.len() * size_of::<u32>();
        let dense = match self.layout {
            Layout::Auto => new.width * new.height * cell_bytes <= DENSE_MAX_BYTES,
            Layout::Dense => true,
            Layout::Tiled => false,
        };
        for p in &mut self.levels {
            *p = std::mem::replace(p, Plane::Dense(Vec::new())).relaid(&old, &new, dense);
        }
        for p in &mut self.quads {
            *p = std::mem::replace(p, Plane::Dense(Vec::new())).relaid(&old, &new, dense);
        }
        self.geometry = geometry;
        self.lattice = new;
    }

    /// Recomputes level 0 on `rects` (grid cells, inside the grid) from the map, then the
    /// pyramid above them.
    fn recompute(&mut self, map: &Map, rects: &[CellRect]) {
        let lattice = self.lattice;
        let k = self.kernel.reach as usize;
        // The grid in the index frame, inclusive.
        let (gx0, gy0) = lattice.shift;
        let (gx1, gy1) = (gx0 + lattice.width - 1, gy0 + lattice.height - 1);
        let mut scratch = zeroed_tile::<u8>();
        for (slot, span) in rects.iter().flat_map(|&r| lattice.tiles_of(r)) {
            // The occupied cells that can reach the span: within the kernel's reach, in the
            // grid, read a tile row (one word) at a time.
            let (sx0, sx1) = (span.x0.saturating_sub(k).max(gx0), (span.x1 + k).min(gx1));
            let (sy0, sy1) = (span.y0.saturating_sub(k).max(gy0), (span.y1 + k).min(gy1));
            let mut stamped = false;
            for y in sy0..=sy1 {
                for tx in sx0 >> TILE_BITS..=sx1 >> TILE_BITS {
                    let mut bits = map.occupied_word(tx, y) & columns(tx, sx0, sx1);
                    while bits != 0 {
                        if !stamped {
                            clear(&mut scratch[..], &span);
                            stamped = true;
                        }
                        let x = (tx << TILE_BITS) + bits.trailing_zeros() as usize;
                        bits &= bits - 1;
                        self.kernel.stamp(&mut scratch[..], x, y, &span);
                    }
                }
            }
            if !stamped {
                if !self.levels[0].holds(slot) {
                    continue;
                }
                clear(&mut scratch[..], &span);
            }
            let nonzero = stamped && any_nonzero(&scratch[..], &span);
            self.levels[0].write(&lattice, slot, &span, &scratch, nonzero);
        }
        self.pool(rects);
    }

    /// Recomputes the pooled levels and the quads over everything that depends on level-0
    /// cells in `rects`: level h on each grown by 2^h − 1 cells towards −x and −y (merged
    /// where they overlap, so that no cell is pooled twice over).
    fn pool(&mut self, rects: &[CellRect]) {
        // The tiled pooling's scratch tiles, for every level and rectangle.
        let mut scratch = self
            .is_tiled()
            .then(|| (zeroed_tile::<u8>(), zeroed_tile::<u32>()));
        for level in 1..=self.levels.len() {
            let reach = (1i32 << level) - 1;
            let grown = merged(
                rects
                    .iter()
                    .filter_map(|r| r.expanded(reach, 0).clipped(&self.geometry)),
            );
            for r in grown {
                match scratch.as_mut() {
                    Some(scratch) => self.pool_tiled(level, r, scratch),
                    None => self.pool_dense(level, r),
                }
            }
        }
    }

    /// [`Self::pool`] of level `level` over `r` on dense planes, row by row over slices, so
    /// that the maxima vectorise.
    fn pool_dense(&mut self, level: usize, r: CellRect) {
        let g = self.geometry;
        let (w, h) = (g.width as usize, g.height as usize);
        let zeros = vec![0u8; w];
        let half = 1usize << (level - 1);
        let (x0, x1) = (r.min.ix as usize, r.max.ix as usize + 1);
        let (lower, upper) = self.levels.split_at_mut(level);
        let prev = dense(&lower[level - 1]);
        let mut cur = upper.first_mut().map(dense_mut);
        let quads = dense_mut(&mut self.quads[level - 1]);
        for iy in r.min.iy as usize..=r.max.iy as usize {
            let (a, b) = (
                padded_row(prev, iy, w, h, &zeros),
                padded_row(prev, iy + half, w, h, &zeros),
            );
            // Columns whose right half lies inside the grid, then the rest.
            let split = x1.min(w.saturating_sub(half)).max(x0);
            if let Some(cur) = cur.as_mut() {
                let out = &mut cur[iy * w..(iy + 1) * w];
                for x in x0..split {
                    out[x] = a[x].max(a[x + half]).max(b[x]).max(b[x + half]);
                }
                for x in split..x1 {
                    out[x] = a[x].max(b[x]);
                }
            }
            let out = &mut quads[iy * w..(iy + 1) * w];
            for x in x0..split {
                out[x] = pack(a[x], a[x + half], b[x], b[x + half]);
            }
            for x in split..x1 {
                out[x] = pack(a[x], 0, b[x], 0);
            }
        }
    }

    /// [`Self::pool`] of level `level` over `r` on tiled planes, a tile at a time (`scratch`:
    /// two tiles to compute unallocated ones in). The cells `c + (2^(h−1), 0)` etc. of a
    /// tile's cells lie in the tiles `q` and `q + 1` columns (rows) on, `q` = 2^(h−1) / 64, at
    /// a fixed column (row) offset: each source row is two tile rows side by side, and a
    /// row of the tile is computed from four slices in one vectorised pass. Cells outside the
    /// grid hold 0 in every allocated tile (nothing writes there), as the dense pooling's zero
    /// padding has it. A tile whose sources are all unallocated and that holds nothing itself
    /// stays unallocated.
    fn pool_tiled(&mut self, level: usize, r: CellRect, scratch: &mut (Tile<u8>, Tile<u32>)) {
        let lattice = self.lattice;
        let (cols, rows) = (lattice.cols, lattice.rows);
        let (level_tile, quad_tile) = scratch;
        let half = 1usize << (level - 1);
        let (q, m) = (half >> TILE_BITS, half & TILE_MASK);
        let (lower, upper) = self.levels.split_at_mut(level);
        let Plane::Tiled(prev) = &lower[level - 1] else {
            unreachable!("every plane has the grid's layout")
        };
        let mut cur = upper.first_mut();
        let quads = &mut self.quads[level - 1];
        let tile = |tx: usize, ty: usize| -> &[u8; TILE_CELLS] {
            if tx < cols && ty < rows {
                prev[lattice.slot_of(tx, ty)]
                    .as_deref()
                    .unwrap_or(&ZERO_LEVEL)
            } else {
                &ZERO_LEVEL
            }
        };
        for (slot, span) in lattice.tiles_of(r) {
            let (tx, ty) = (
                slot & ((1 << lattice.stride_bits) - 1),
                slot >> lattice.stride_bits,
            );
            let held = quads.holds(slot) || cur.as_ref().is_some_and(|l| l.holds(slot));
            let source_cols = [tx, tx + q, tx + q + 1];
            let unallocated = [ty, ty + q, ty + q + 1].iter().all(|&y| {
                source_cols
                    .iter()
                    .all(|&x| std::ptr::eq(tile(x, y), &ZERO_LEVEL))
            });
            if !held && unallocated {
                continue;
            }
            let (c0, c1) = (span.x0 & TILE_MASK, (span.x1 & TILE_MASK) + 1);
            // Allocated tiles are computed in place; others in the scratch tiles first, to
            // be allocated only if the span turns out non-zero.
            let direct = quads.holds(slot) && cur.as_ref().is_none_or(|l| l.holds(slot));
            let mut nonzero = false;
            let mut dst_quads = direct.then(|| tiled_mut(quads, slot));
            let mut dst_level = if direct {
                cur.as_mut().map(|l| tiled_mut(l, slot))
            } else {
                None
            };
            for y in span.y0..=span.y1 {
                let row = y & TILE_MASK;
                let (yb, rb) = (ty + q + ((row + m) >> TILE_BITS), (row + m) & TILE_MASK);
                let a1 = joined(
                    tile_row(tile(tx + q, ty), row),
                    tile_row(tile(tx + q + 1, ty), row),
                );
                let b1 = joined(
                    tile_row(tile(tx + q, yb), rb),
                    tile_row(tile(tx + q + 1, yb), rb),
                );
                let sources = [
                    &tile_row(tile(tx, ty), row)[c0..c1],
                    &a1[m + c0..m + c1],
                    &tile_row(tile(tx, yb), rb)[c0..c1],
                    &b1[m + c0..m + c1],
                ];
                let cells = (row << TILE_BITS) + c0..(row << TILE_BITS) + c1;
                match (&mut dst_quads, &mut dst_level) {
                    (Some(quads), level) => {
                        let level = level.as_mut().map(|l| &mut l[cells.clone()]);
                        pool_row(sources, level, &mut quads[cells]);
                    }
                    (None, _) => {
                        let lt = &mut level_tile[cells.clone()];
                        pool_row(sources, Some(&mut *lt), &mut quad_tile[cells]);
                        nonzero |= lt.iter().fold(0, |acc, &v| acc | v) != 0;
                    }
                }
            }
            if !direct {
                if let Some(cur) = cur.as_mut() {
                    cur.write(&lattice, slot, &span, level_tile, nonzero);
                }
                quads.write(&lattice, slot, &span, quad_tile, nonzero);
            }
        }
    }

    /// The grid geometry (the map's).
    pub fn geometry(&self) -> &GridGeometry {
        &self.geometry
    }

    /// Number of pooled levels above level 0.
    pub fn pyramid_levels(&self) -> u32 {
        (self.levels.len() - 1) as u32
    }

    /// Whether grid cell (`ix`, `iy`) lies inside the grid.
    #[inline]
    fn inside(&self, ix: i32, iy: i32) -> bool {
        (ix as u32 as usize) < self.lattice.width && (iy as u32 as usize) < self.lattice.height
    }

    /// g of `cell`, 0 outside the grid.
    #[inline]
    pub fn value(&self, cell: Cell) -> u8 {
        self.level_value(0, cell)
    }

    /// Level `level` (0 ..= [`Self::pyramid_levels`]) at `cell`, 0 outside the grid.
    #[inline]
    pub fn level_value(&self, level: u32, cell: Cell) -> u8 {
        if self.inside(cell.ix, cell.iy) {
            self.level_at(level, cell.ix as usize, cell.iy as usize)
        } else {
            0
        }
    }

    /// The quad of level `level` (1 ..= [`Self::pyramid_levels`] + 1) at `cell` (see the
    /// module doc), 0 outside the grid.
    pub fn quad_value(&self, level: u32, cell: Cell) -> u32 {
        if self.inside(cell.ix, cell.iy) {
            self.quads[level as usize - 1].at(&self.lattice, cell.ix as usize, cell.iy as usize)
        } else {
            0
        }
    }

    /// Level `level` at grid cell (`ix`, `iy`), which must lie inside the grid.
    #[inline]
    pub(crate) fn level_at(&self, level: u32, ix: usize, iy: usize) -> u8 {
        self.levels[level as usize].at(&self.lattice, ix, iy)
    }

    /// Level 0 at (`i`, `j`), (`i` + 1, `j`), (`i`, `j` + 1) and (`i` + 1, `j` + 1), which
    /// must lie inside the grid: the corners of a bilinear interpolation, from one tile when
    /// they share it.
    #[inline]
    pub(crate) fn corners(&self, i: usize, j: usize) -> [u8; 4] {
        match &self.levels[0] {
            Plane::Dense(v) => {
                let (w, k) = (self.lattice.width, j * self.lattice.width + i);
                [v[k], v[k + 1], v[k + w], v[k + w + 1]]
            }
            Plane::Tiled(tiles) => {
                let (x, y) = (i + self.lattice.shift.0, j + self.lattice.shift.1);
                if x & TILE_MASK != TILE_MASK && y & TILE_MASK != TILE_MASK {
                    let t = tiles[self.lattice.slot(x, y)]
                        .as_deref()
                        .unwrap_or(&ZERO_LEVEL);
                    let k = Lattice::local(x, y);
                    [t[k], t[k + 1], t[k + TILE], t[k + TILE + 1]]
                } else {
                    let at = |i, j| self.level_at(0, i, j);
                    [at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)]
                }
            }
        }
    }

    /// Level `level` as stored, for the matchers' inner loops.
    pub(crate) fn level_plane(&self, level: u32) -> &Plane<u8> {
        &self.levels[level as usize]
    }

    /// The quads of level `level` (1 ..= [`Self::pyramid_levels`] + 1) as stored.
    pub(crate) fn quad_plane(&self, level: u32) -> &Plane<u32> {
        &self.quads[level as usize - 1]
    }

    /// Where the grid lies on the tile lattice.
    pub(crate) fn lattice(&self) -> &Lattice {
        &self.lattice
    }

    /// Whether the levels are stored in tiles (else dense, a small grid).
    pub fn is_tiled(&self) -> bool {
        matches!(self.levels[0], Plane::Tiled(_))
    }

    /// Bytes held by the levels and quads (their allocated tiles and tile slots, or their dense
    /// arrays): the grid's memory, which grows with the area observed once it is tiled.
    pub fn memory_bytes(&self) -> usize {
        let levels: usize = self.levels.iter().map(Plane::bytes).sum();
        levels + self.quads.iter().map(Plane::bytes).sum::<usize>()
    }

    /// Tiles allocated over all levels and quads (0 when dense).
    pub fn allocated_tiles(&self) -> usize {
        let levels: usize = self.levels.iter().map(Plane::tiles).sum();
        levels + self.quads.iter().map(Plane::tiles).sum::<usize>()
    }

    /// The largest value g can take (1 for the binary scores, 255 for the likelihood).
    pub fn max_value(&self) -> u8 {
        self.max_value
    }
}

/// The bits of tile column `tx` for the index-frame columns `x0 ..= x1`.
fn columns(tx: usize, x0: usize, x1: usize) -> u64 {
    let base = tx << TILE_BITS;
    let lo = x0.max(base) - base;
    let hi = x1.min(base + TILE_MASK) - base;
    (u64::MAX >> (TILE_MASK - hi)) & (u64::MAX << lo)
}

/// Zeros the cells `span` of a tile-shaped scratch.
fn clear(scratch: &mut [u8], span: &Span) {
    let n = span.x1 - span.x0 + 1;
    for y in span.y0..=span.y1 {
        let i = Lattice::local(span.x0, y);
        scratch[i..i + n].fill(0);
    }
}

/// Four level values packed into a quad (see the module doc).
#[inline]
fn pack(p: u8, q: u8, r: u8, s: u8) -> u32 {
    u32::from(p) | u32::from(q) << 8 | u32::from(r) << 16 | u32::from(s) << 24
}

/// Row `y` of a `w`-wide dense level, or a row of zeros above the grid (pooling reaches past
/// its top edge).
fn padded_row<'a>(level: &'a [u8], y: usize, w: usize, h: usize, zeros: &'a [u8]) -> &'a [u8] {
    if y < h {
        &level[y * w..(y + 1) * w]
    } else {
        zeros
    }
}

/// A dense plane's values.
fn dense<T>(plane: &Plane<T>) -> &[T] {
    match plane {
        Plane::Dense(v) => v,
        Plane::Tiled(_) => unreachable!("every plane has the grid's layout"),
    }
}

/// A dense plane's values, to write.
fn dense_mut<T>(plane: &mut Plane<T>) -> &mut [T] {
    match plane {
        Plane::Dense(v) => v,
        Plane::Tiled(_) => unreachable!("every plane has the grid's layout"),
    }
}

/// One row of the pooling: level h (when kept) and its quads from level h − 1 at the cells,
/// `(half, 0)`, `(0, half)` and `(half, half)` on (`sources`, each as long as `quads`).
#[inline]
fn pool_row(sources: [&[u8]; 4], level: Option<&mut [u8]>, quads: &mut [u32]) {
    let n = quads.len();
    let [a0, a1, b0, b1] = sources.map(|s| &s[..n]);
    match level {
        Some(level) => {
            let level = &mut level[..n];
            for c in 0..n {
                let (p, q, r, s) = (a0[c], a1[c], b0[c], b1[c]);
                level[c] = p.max(q).max(r).max(s);
                quads[c] = pack(p, q, r, s);
            }
        }
        None => {
            for c in 0..n {
                quads[c] = pack(a0[c], a1[c], b0[c], b1[c]);
            }
        }
    }
}

/// The allocated tile in `slot` of a tiled plane.
fn tiled_mut<T>(plane: &mut Plane<T>, slot: usize) -> &mut [T; TILE_CELLS] {
    match plane {
        Plane::Tiled(tiles) => tiles[slot]
            .as_deref_mut()
            .unwrap_or_else(|| unreachable!("only allocated tiles are computed in place")),
        Plane::Dense(_) => unreachable!("every plane has the grid's layout"),
    }
}

/// Row `row` of a tile.
#[inline]
fn tile_row(tile: &[u8; TILE_CELLS], row: usize) -> &[u8; TILE] {
    tile[row << TILE_BITS..][..TILE]
        .try_into()
        .unwrap_or_else(|_| unreachable!("a tile row is TILE cells"))
}

/// Two tile rows side by side.
#[inline]
fn joined(left: &[u8; TILE], right: &[u8; TILE]) -> [u8; 2 * TILE] {
    let mut row = [0u8; 2 * TILE];
    row[..TILE].copy_from_slice(left);
    row[TILE..].copy_from_slice(right);
    row
}

/// Whether any cell of `span` in a tile-shaped scratch is non-zero.
fn any_nonzero(scratch: &[u8], span: &Span) -> bool {
    let n = span.x1 - span.x0 + 1;
    (span.y0..=span.y1).any(|y| {
        let i = Lattice::local(span.x0, y);
        scratch[i..i + n].iter().any(|&v| v != 0)
    })
}

/// The stamp that one occupied cell leaves on g: `(dx, dy, value)` for every cell it reaches,
/// and g's largest value.
fn kernel(params: &SlamParams) -> (Vec<(i32, i32, u8)>, u8) {
    let res = params.resolution_m;
    let reach = (params.score_radius_m / res).floor() as i32;
    let mut k = Vec::new();
    match params.score {
        ScoreKind::Binary => (vec![(0, 0, 1)], 1),
        ScoreKind::Dilated => {
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    let d = f64::from(dx * dx + dy * dy).sqrt() * res;
                    if d <= params.score_radius_m + 1e-9 {
                        k.push((dx, dy, 1));
                    }
                }
            }
            (k, 1)
        }
        ScoreKind::Likelihood => {
            let s2 = 2.0 * params.likelihood_sigma_m * params.likelihood_sigma_m;
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    let d2 = f64::from(dx * dx + dy * dy) * res * res;
                    if d2.sqrt() > params.score_radius_m + 1e-9 {
                        continue;
                    }
                    let v = (255.0 * (-d2 / s2).exp()).round() as u8;
                    if v > 0 {
                        k.push((dx, dy, v));
                    }
                }
            }
            (k, 255)
        }
    }
}

/// `rects` with every pair whose bounding rectangle is no larger than the two together
/// replaced by it, until no such pair is left: a cover of the same cells in which no cell is
/// counted much more than once, and no large empty area is added.
/// The cells outside `r` within `reach` of it (corners included), as up to four rectangles.
fn ring(r: &CellRect, reach: i32) -> Vec<CellRect> {
    let rect = |x0, y0, x1, y1| CellRect {
        min: Cell::new(x0, y0),
        max: Cell::new(x1, y1),
    };
    let (lo, hi) = (r.min, r.max);
    vec![
        rect(lo.ix - reach, lo.iy - reach, lo.ix - 1, hi.iy + reach),
        rect(hi.ix + 1, lo.iy - reach, hi.ix + reach, hi.iy + reach),
        rect(lo.ix, lo.iy - reach, hi.ix, lo.iy - 1),
        rect(lo.ix, hi.iy + 1, hi.ix, hi.iy + reach),
    ]
}

fn merged(rects: impl Iterator<Item = CellRect>) -> Vec<CellRect> {
    let area =
        |r: &CellRect| i64::from(r.max.ix - r.min.ix + 1) * i64::from(r.max.iy - r.min.iy + 1);
    let mut out: Vec<CellRect> = Vec::new();
    for mut r in rects {
        // Absorb every rectangle that merges with r; the grown r may absorb more.
        let mut i = 0;
        while i < out.len() {
            let u = r.union(&out[i]);
            if area(&u) <= area(&r) + area(&out[i]) {
                r = u;
                out.swap_remove(i);
                i = 0;
            } else {
                i += 1;
            }
        }
        out.push(r);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MapKind;
    use crate::synth::{inserts_strategy, patch, to_points};
    use odoless_robot::Pose2;
    use odoless_robot::nalgebra::Point2;
    use proptest::prelude::*;

    fn params(score: ScoreKind) -> SlamParams {
        SlamParams {
            score,
            map_kind: MapKind::Hits,
            ..SlamParams::default()
        }
    }

    /// Every level and quad of `grid` cell by cell, and `corners` where it applies.
    fn assert_same(grid: &ScoreGrid, other: &ScoreGrid, what: &str) {
        assert_eq!(grid.geometry(), other.geometry(), "{what}");
        let g = *grid.geometry();
        for iy in 0..g.height as i32 {
            for ix in 0..g.width as i32 {
                let c = Cell::new(ix, iy);
                for level in 0..=grid.pyramid_levels() {
                    let (a, b) = (grid.level_value(level, c), other.level_value(level, c));
                    assert_eq!(a, b, "{what}: level {level} at {c:?}");
                    let (a, b) = (
                        grid.quad_value(level + 1, c),
                        other.quad_value(level + 1, c),
                    );
                    assert_eq!(a, b, "{what}: quads {} at {c:?}", level + 1);
                }
            }
        }
    }

    #[test]
    fn pooled_levels_are_block_maxima() {
        let geometry = GridGeometry {
            origin_m: [0.0, 0.0],
            resolution_m: 0.01,
            width: 137,
            height: 93,
        };
        let (w, h) = (geometry.width as i32, geometry.height as i32);
        let values: Vec<u8> = (0..geometry.len())
            .map(|i| ((i * 7919) % 13) as u8 * 19)
            .collect();
        // Dense, and tiled with tile boundaries through the middle of the grid.
        for (layout, offset) in [
            (Layout::Dense, Cell::new(0, 0)),
            (Layout::Tiled, Cell::new(-37, 50)),
        ] {
            let grid = ScoreGrid::from_values_in(geometry, values.clone(), 4, layout, offset);
            assert_eq!(grid.is_tiled(), layout == Layout::Tiled);
            for level in 0..=4u32 {
                let n = 1i32 << level;
                for iy in 0..h {
                    for ix in 0..w {
                        let mut m = 0;
                        for y in iy..(iy + n).min(h) {
                            for x in ix..(ix + n).min(w) {
                                m = m.max(values[(y * w + x) as usize]);
                            }
                        }
                        let c = Cell::new(ix, iy);
                        assert_eq!(grid.level_value(level, c), m, "{layout:?} {level} {c:?}");
                        // The quad of level + 1 holds level at the four child corners.
                        let at =
                            |x: i32, y: i32| u32::from(grid.level_value(level, Cell::new(x, y)));
                        let want = at(ix, iy)
                            | at(ix + n, iy) << 8
                            | at(ix, iy + n) << 16
                            | at(ix + n, iy + n) << 24;
                        let q = grid.quad_value(level + 1, c);
                        assert_eq!(q, want, "{layout:?} quad {} at {c:?}", level + 1);
                    }
                }
            }
        }
    }

    #[test]
    fn incremental_update_equals_a_rebuild() {
        for score in [ScoreKind::Binary, ScoreKind::Dilated, ScoreKind::Likelihood] {
            for layout in [Layout::Dense, Layout::Tiled] {
                let p = params(score);
                let mut map = Map::new(&p);
                let wall: Vec<Point2<f64>> = (0..200)
                    .map(|i| Point2::new(1.0, -1.0 + 0.01 * f64::from(i)))
                    .collect();
                map.insert(&Pose2::identity(), &wall);
                let mut grid = ScoreGrid::build_in(&map, &p, layout);
                map.take_dirty();
                map.insert(&Pose2::new(0.1, 0.2, 0.3), &wall);
                map.insert(&Pose2::new(0.0, 0.0, 2.0), &wall);
                grid.update(&mut map);
                let fresh = ScoreGrid::build_in(&map, &p, Layout::Dense);
                assert_same(&grid, &fresh, &format!("{score:?} {layout:?}"));
            }
        }
    }

    /// A grid kept up to date while its map grows, scan by scan, in every direction and from
    /// a few tiles past the dense limit (the automatic layout turns tiled on the way), reads
    /// after each growth what a grid built afresh reads: only the changes and the border of
    /// the old extent are recomputed, every other cell keeps its value through the re-layout.
    #[test]
    fn growth_recomputes_only_the_changes_and_equals_a_rebuild() {
        let p = SlamParams {
            map_kind: MapKind::LogOdds,
            resolution_m: 0.02,
            ..params(ScoreKind::Likelihood)
        };
        let ring = |r: f64, n: usize| -> Vec<Point2<f64>> {
            (0..n)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / n as f64;
                    Point2::new(r * a.cos(), r * a.sin())
                })
                .collect()
        };
        for layout in [Layout::Auto, Layout::Dense, Layout::Tiled] {
            let mut map = Map::new(&p);
            map.insert(&Pose2::identity(), &ring(0.5, 400));
            let mut grid = ScoreGrid::build_in(&map, &p, layout);
            map.take_dirty();
            let mut was_dense = !grid.is_tiled();
            let mut grew = 0;
            // Each scan farther out, from poses off the centre: the map grows every time,
            // towards both sides of both axes in turn.
            for k in 1..8 {
                let r = 0.4 * 1.5f64.powi(k);
                let pose = Pose2::new(0.2 * f64::from(k % 3), -0.1 * f64::from(k % 2), 0.1);
                let before = *map.geometry();
                map.insert(&pose, &ring(r, 3000));
                if *map.geometry() != before {
                    assert!(map.take_growth_peek(), "scan {k}: growth after an update");
                    grew += 1;
                }
                grid.update(&mut map);
                let fresh = ScoreGrid::build_in(&map, &p, Layout::Dense);
                assert_same(&grid, &fresh, &format!("{layout:?} after scan {k}"));
                if layout == Layout::Auto && was_dense && grid.is_tiled() {
                    was_dense = false;
                }
            }
            assert!(grew >= 5, "the map grew at {grew} of 7 scans");
            if layout == Layout::Auto {
                assert!(!was_dense, "the automatic layout went from dense to tiled");
            }
            // Growth with changes pending (two scans between updates) takes the full path,
            // and equals a rebuild too.
            map.insert(&Pose2::new(0.3, 0.3, 0.0), &ring(7.0, 3000));
            map.insert(&Pose2::new(-0.3, 0.3, 0.0), &ring(9.0, 3000));
            assert!(!map.take_growth_peek());
            grid.update(&mut map);
            let fresh = ScoreGrid::build_in(&map, &p, Layout::Dense);
            assert_same(&grid, &fresh, &format!("{layout:?} after two scans"));
        }
    }

    /// Log-odds: walls far apart (their changes in tiles of their own), one seen again and
    /// again until its cells stop changing, then seen through until they turn free; after
    /// every scan the incrementally updated grid equals one built afresh, in both layouts.
    #[test]
    fn changes_in_separate_tiles_and_cleared_walls_update_as_a_rebuild() {
        let wall = |x: f64, y0: f64| -> Vec<Point2<f64>> {
            (0..120)
                .map(|i| Point2::new(x, y0 + 0.01 * f64::from(i)))
                .collect()
        };
        for layout in [Layout::Dense, Layout::Tiled] {
            let p = SlamParams {
                map_kind: MapKind::LogOdds,
                ..params(ScoreKind::Likelihood)
            };
            let mut map = Map::new(&p);
            // The first scan spans the whole area, so that no later scan grows the grid.
            let corners = [
                Point2::new(-2.5, -2.5),
                Point2::new(2.5, -2.5),
                Point2::new(-2.5, 2.5),
                Point2::new(2.5, 2.5),
            ];
            map.insert(&Pose2::identity(), &corners);
            let mut grid = ScoreGrid::build_in(&map, &p, layout);
            let mut scans: Vec<Vec<Point2<f64>>> = Vec::new();
            for _ in 0..6 {
                scans.push([wall(1.0, -0.6), wall(-1.8, 1.0)].concat());
            }
            // Beams through the near wall to one behind it: its cells lose their hits.
            for _ in 0..12 {
                scans.push(wall(2.0, -0.6));
            }
            let geometry = *map.geometry();
            for (k, scan) in scans.iter().enumerate() {
                map.insert(&Pose2::identity(), scan);
                assert_eq!(*map.geometry(), geometry, "scan {k} grew the map");
                grid.update(&mut map);
                let fresh = ScoreGrid::build_in(&map, &p, Layout::Dense);
                assert_same(&grid, &fresh, &format!("{layout:?} scan {k}"));
            }
            let near = map.geometry().cell_of(Point2::new(1.0, 0.0));
            assert!(!map.is_occupied(near), "the near wall was cleared");
            assert!(map.take_dirty().is_empty());
        }
    }

    #[test]
    fn likelihood_peaks_on_the_obstacle() {
        let p = params(ScoreKind::Likelihood);
        let mut map = Map::new(&p);
        map.insert(&Pose2::identity(), &[Point2::new(0.5, 0.0)]);
        let grid = ScoreGrid::build(&map, &p);
        let c = map.geometry().cell_of(Point2::new(0.5, 0.0));
        assert_eq!(grid.value(c), 255);
        let next = grid.value(Cell::new(c.ix + 1, c.iy));
        assert!(next > 0 && next < 255);
        assert_eq!(grid.value(Cell::new(c.ix + 4, c.iy)), 0);
    }

    /// Two patches of walls 200 m apart: the score grid holds the tiles near them, some 1.3 MB,
    /// not the 315 MB of its dense levels over the box around them.
    #[test]
    fn memory_grows_with_the_area_observed_not_the_bounding_box() {
        // The CARMEN settings: 5 cm cells, a likelihood stamp reaching 4 cells.
        let p = SlamParams {
            resolution_m: 0.05,
            score: ScoreKind::Likelihood,
            score_radius_m: 0.2,
            likelihood_sigma_m: 0.07,
            ..params(ScoreKind::Likelihood)
        };
        let mut map = Map::new(&p);
        map.insert(&Pose2::identity(), &patch());
        let mut grid = ScoreGrid::build(&map, &p);
        map.take_dirty();
        // The first patch alone is a small grid, kept dense.
        assert!(!grid.is_tiled());
        let far = Pose2::new(160.0, 120.0, 0.0);
        map.insert(&far, &patch());
        grid.update(&mut map);
        let g = *grid.geometry();
        assert_eq!((g.width, g.height), (3241, 2431));
        let dense_bytes = g.len() * 8 * (1 + 4);
        assert_eq!(dense_bytes, 315_154_840);
        assert!(grid.is_tiled());
        // g is non-zero on cells 16..=34 × 6..=24 from the anchor near the first patch, all in
        // tile (0, 0) with the pooled levels (they reach towards −x and −y, off the grid),
        // and on 3216..=3234 × 2406..=2424 near the far one, in tile (50, 37). Level h is
        // non-zero 2^h − 1 cells further left and down: from h = 5 into tile column 49, from
        // h = 6 into row 36, at h = 7 over tiles 48..=50 × 35..=37; the quads of level 8 (level
        // 7 packed at +128 cells) over 46..=50 × 33..=37.
        let far_levels = 5 + 2 + 4 + 9; // levels 0..=4, 5, 6, 7
        let far_quads = 4 + 2 + 4 + 9 + 25; // quads 1..=4, 5, 6, 7, 8
        assert_eq!(grid.allocated_tiles(), 16 + far_levels + far_quads);
        // Tiles of 4096 cells, 1 byte a cell on the levels and 4 on the quads, and 16 indices
        // of 38 rows of 64 slots (the 51 tile columns rounded up) of 8 bytes.
        let slots = 16 * 38 * 64 * 8;
        let expected = (8 + far_levels) * 4096 + (8 + far_quads) * 4 * 4096 + slots;
        assert_eq!(grid.memory_bytes(), expected);
        assert_eq!(expected, 1_277_952);
        assert!(grid.memory_bytes() * 240 < dense_bytes);
        // And it reads what the dense grid of the same map holds.
        let dense = ScoreGrid::build_in(&map, &p, Layout::Dense);
        assert_eq!(dense.memory_bytes(), dense_bytes);
        for pose in [Pose2::identity(), far] {
            for q in patch() {
                let c = g.cell_of(pose.transform_point(&q));
                assert_eq!(grid.value(c), 255);
                for level in 0..=7 {
                    for d in [-200, -130, -70, -20, -5, -1, 0, 1, 5] {
                        let c = Cell::new(c.ix + d, c.iy + d / 2);
                        assert_eq!(grid.level_value(level, c), dense.level_value(level, c));
                        let q = (
                            grid.quad_value(level + 1, c),
                            dense.quad_value(level + 1, c),
                        );
                        assert_eq!(q.0, q.1);
                    }
                }
            }
        }
    }

    /// g and its pyramid the way they were computed before tiles, on one dense row-major array
    /// per level: every occupied cell of the grid stamps the kernel, level h takes the maximum
    /// of level h − 1 at the four child corners (0 beyond the grid), and the quads pack them.
    fn dense_reference(map: &Map, p: &SlamParams) -> (Vec<Vec<u8>>, Vec<Vec<u32>>) {
        let g = *map.geometry();
        let (w, h) = (g.width as i32, g.height as i32);
        let (stamp, _) = kernel(p);
        let mut level0 = vec![0u8; g.len()];
        for i in 0..g.len() {
            let c = g.cell_at(i);
            if !map.is_occupied(c) {
                continue;
            }
            for &(dx, dy, v) in &stamp {
                let (x, y) = (c.ix + dx, c.iy + dy);
                if (0..w).contains(&x) && (0..h).contains(&y) {
                    let j = (y * w + x) as usize;
                    level0[j] = level0[j].max(v);
                }
            }
        }
        let mut levels = vec![level0];
        let mut quads = Vec::new();
        for level in 1..=p.pyramid_levels + 1 {
            let half = 1i32 << (level - 1);
            let prev = levels.last().expect("level 0");
            let at = |x: i32, y: i32| {
                if x < w && y < h {
                    prev[(y * w + x) as usize]
                } else {
                    0
                }
            };
            let (mut next, mut packed) = (vec![0u8; g.len()], vec![0u32; g.len()]);
            for y in 0..h {
                for x in 0..w {
                    let c = [
                        at(x, y),
                        at(x + half, y),
                        at(x, y + half),
                        at(x + half, y + half),
                    ];
                    let i = (y * w + x) as usize;
                    next[i] = c[0].max(c[1]).max(c[2]).max(c[3]);
                    packed[i] = u32::from_le_bytes(c);
                }
            }
            quads.push(packed);
            levels.push(next);
        }
        levels.truncate(p.pyramid_levels as usize + 1);
        (levels, quads)
    }

    /// `grid` against the dense reference of `map`: every level and quad at every cell, the
    /// bilinear corners, and 0 outside the grid.
    fn check_against(grid: &ScoreGrid, map: &Map, p: &SlamParams) -> Result<(), TestCaseError> {
        let (levels, quads) = dense_reference(map, p);
        let g = *map.geometry();
        prop_assert_eq!(grid.geometry(), &g);
        let (w, h) = (g.width as i32, g.height as i32);
        for (level, values) in levels.iter().enumerate() {
            for (i, &v) in values.iter().enumerate() {
                let c = g.cell_at(i);
                prop_assert_eq!(
                    grid.level_value(level as u32, c),
                    v,
                    "level {} {:?}",
                    level,
                    c
                );
            }
            for c in [
                Cell::new(-1, 0),
                Cell::new(0, -1),
                Cell::new(w, 0),
                Cell::new(0, h),
            ] {
                prop_assert_eq!(grid.level_value(level as u32, c), 0);
            }
        }
        for (k, values) in quads.iter().enumerate() {
            for (i, &v) in values.iter().enumerate() {
                let c = g.cell_at(i);
                prop_assert_eq!(
                    grid.quad_value(k as u32 + 1, c),
                    v,
                    "quads {} {:?}",
                    k + 1,
                    c
                );
            }
        }
        for iy in 0..(h - 1).max(0) {
            for ix in 0..(w - 1).max(0) {
                let at = |x: i32, y: i32| levels[0][(y * w + x) as usize];
                let want = [
                    at(ix, iy),
                    at(ix + 1, iy),
                    at(ix, iy + 1),
                    at(ix + 1, iy + 1),
                ];
                prop_assert_eq!(grid.corners(ix as usize, iy as usize), want);
            }
        }
        Ok(())
    }

    /// With a hits map (values only grow) a tile is allocated only where it holds a non-zero
    /// value.
    fn assert_no_empty_tiles(grid: &ScoreGrid) -> Result<(), TestCaseError> {
        fn check<T: Copy + Default + PartialEq>(plane: &Plane<T>) -> Result<(), TestCaseError> {
            if let Plane::Tiled(tiles) = plane {
                for tile in tiles.iter().flatten() {
                    prop_assert!(tile.iter().any(|&v| v != T::default()));
                }
            }
            Ok(())
        }
        for plane in &grid.levels {
            check(plane)?;
        }
        for plane in &grid.quads {
            check(plane)?;
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// On random small maps that grow in every direction, the tiled grid (and the dense
        /// one, and the automatic choice) updated scan by scan reads exactly what the dense
        /// grid computed the old way from the same map holds, on every level and quad.
        #[test]
        fn tiled_lookups_equal_a_dense_reference(
            (res, inserts) in inserts_strategy(),
            score in prop::sample::select(vec![
                ScoreKind::Binary, ScoreKind::Dilated, ScoreKind::Likelihood,
            ]),
            kind in prop::sample::select(vec![MapKind::Hits, MapKind::LogOdds]),
            // Below 0 unknown cells count as occupied: every tile of the grid is non-zero.
            occupied in prop::sample::select(vec![0.5f32, 0.5, -0.5]),
            levels in 0u32..=8,
            radius_cells in 0.0..5.0f64,
        ) {
            let p = SlamParams {
                resolution_m: res,
                score,
                map_kind: kind,
                log_odds_occupied: occupied,
                pyramid_levels: levels,
                score_radius_m: radius_cells * res,
                likelihood_sigma_m: 0.4 * radius_cells.max(0.5) * res,
                ..SlamParams::default()
            };
            let mut map = Map::new(&p);
            let mut grids: Vec<ScoreGrid> = [Layout::Tiled, Layout::Dense, Layout::Auto]
                .iter()
                .map(|&l| ScoreGrid::build_in(&map, &p, l))
                .collect();
            for ((x, y, theta), points, surface) in &inserts {
                let (points, surface) = (to_points(points), to_points(surface));
                map.insert_scan(&Pose2::new(*x, *y, *theta), &points, &surface);
                for grid in &mut grids {
                    // Each grid sees the same dirty rectangle.
                    grid.update(&mut map.clone());
                }
                map.take_dirty();
                for grid in &grids {
                    check_against(grid, &map, &p)?;
                }
                prop_assert!(grids[0].is_tiled() && !grids[1].is_tiled());
                if kind == MapKind::Hits {
                    assert_no_empty_tiles(&grids[0])?;
                }
            }
        }
    }
}
