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

use crate::map::{CellRect, Map};
use crate::{ScoreKind, SlamParams};
use odoless_robot::{Cell, GridGeometry};

/// g(i) and its pyramid, on the map's grid.
#[derive(Clone, Debug)]
pub struct ScoreGrid {
    geometry: GridGeometry,
    levels: Vec<Vec<u8>>,
    /// `quads[h]` for h in 1..=levels + 1 (`quads[0]` is empty): see the module doc.
    quads: Vec<Vec<u32>>,
    kernel: Vec<(i32, i32, u8)>,
    kernel_reach: i32,
    max_value: u8,
}

impl ScoreGrid {
    /// The score grid of `map` for `params.score`, with `params.pyramid_levels` pooled levels.
    pub fn build(map: &Map, params: &SlamParams) -> Self {
        let (kernel, max_value) = kernel(params);
        let kernel_reach = kernel
            .iter()
            .map(|(x, y, _)| x.abs().max(y.abs()))
            .max()
            .unwrap_or(0);
        let geometry = *map.geometry();
        let levels = (0..=params.pyramid_levels)
            .map(|_| vec![0u8; geometry.len()])
            .collect();
        let mut grid = Self {
            geometry,
            quads: empty_quads(&geometry, params.pyramid_levels),
            levels,
            kernel,
            kernel_reach,
            max_value,
        };
        if let Some(all) = CellRect::of(Cell::new(0, 0))
            .expanded(0, i32::MAX / 2)
            .clipped(&geometry)
        {
            grid.recompute(map, all);
        }
        grid
    }

    /// A score grid directly from level-0 values (row-major over `geometry`): for tests and
    /// benchmarks that need arbitrary maps.
    pub fn from_values(geometry: GridGeometry, values: Vec<u8>, pyramid_levels: u32) -> Self {
        let mut values = values;
        values.resize(geometry.len(), 0);
        let max_value = values.iter().copied().max().unwrap_or(0).max(1);
        let mut levels = vec![values];
        levels.extend((0..pyramid_levels).map(|_| vec![0u8; geometry.len()]));
        let mut grid = Self {
            geometry,
            quads: empty_quads(&geometry, pyramid_levels),
            levels,
            kernel: vec![(0, 0, max_value)],
            kernel_reach: 0,
            max_value,
        };
        if let Some(all) = CellRect::of(Cell::new(0, 0))
            .expanded(0, i32::MAX / 2)
            .clipped(&geometry)
        {
            grid.pool(all);
        }
        grid
    }

    /// Brings the grid up to date with `map` after inserts: only the changed rectangle (and what
    /// depends on it) is recomputed, unless the map grew.
    pub fn update(&mut self, map: &mut Map) {
        let Some(dirty) = map.take_dirty() else {
            return;
        };
        if *map.geometry() != self.geometry {
            self.geometry = *map.geometry();
            for level in &mut self.levels {
                *level = vec![0u8; self.geometry.len()];
            }
            self.quads = empty_quads(&self.geometry, self.pyramid_levels());
            if let Some(all) = dirty
                .expanded(i32::MAX / 2, i32::MAX / 2)
                .clipped(&self.geometry)
            {
                self.recompute(map, all);
            }
            return;
        }
        if let Some(r) = dirty
            .expanded(self.kernel_reach, self.kernel_reach)
            .clipped(&self.geometry)
        {
            self.recompute(map, r);
        }
    }

    /// Recomputes level 0 on `rect` from the map, then the pyramid above it.
    fn recompute(&mut self, map: &Map, rect: CellRect) {
        let g = self.geometry;
        let w = g.width as usize;
        let level0 = &mut self.levels[0];
        for iy in rect.min.iy..=rect.max.iy {
            let row = iy as usize * w;
            level0[row + rect.min.ix as usize..=row + rect.max.ix as usize].fill(0);
        }
        let source = rect
            .expanded(self.kernel_reach, self.kernel_reach)
            .clipped(&g);
        if let Some(source) = source {
            for iy in source.min.iy..=source.max.iy {
                for ix in source.min.ix..=source.max.ix {
                    let i = iy as usize * w + ix as usize;
                    if !map.is_occupied_index(i) {
                        continue;
                    }
                    for &(kx, ky, v) in &self.kernel {
                        let (x, y) = (ix + kx, iy + ky);
                        if x < rect.min.ix || x > rect.max.ix || y < rect.min.iy || y > rect.max.iy
                        {
                            continue;
                        }
                        let j = y as usize * w + x as usize;
                        if level0[j] < v {
                            level0[j] = v;
                        }
                    }
                }
            }
        }
        self.pool(rect);
    }

    /// Recomputes the pooled levels over everything that depends on level-0 cells in `rect`.
    /// Row by row over slices, so that the maxima vectorise.
    fn pool(&mut self, rect: CellRect) {
        let g = self.geometry;
        let (w, h) = (g.width as usize, g.height as usize);
        let zeros = vec![0u8; w];
        for level in 1..self.levels.len() {
            let half = 1usize << (level - 1);
            let reach = (1i32 << level) - 1;
            let Some(r) = rect.expanded(reach, 0).clipped(&g) else {
                continue;
            };
            let (x0, x1) = (r.min.ix as usize, r.max.ix as usize + 1);
            let (lower, upper) = self.levels.split_at_mut(level);
            let prev = &lower[level - 1];
            let cur = &mut upper[0];
            for iy in r.min.iy as usize..=r.max.iy as usize {
                let (a, b) = (
                    padded_row(prev, iy, w, h, &zeros),
                    padded_row(prev, iy + half, w, h, &zeros),
                );
                let out = &mut cur[iy * w..(iy + 1) * w];
                // Columns whose right half lies inside the grid, then the rest.
                let split = x1.min(w.saturating_sub(half)).max(x0);
                for x in x0..split {
                    out[x] = a[x].max(a[x + half]).max(b[x]).max(b[x + half]);
                }
                for x in split..x1 {
                    out[x] = a[x].max(b[x]);
                }
            }
        }
        for level in 1..self.quads.len() {
            let half = 1usize << (level - 1);
            let reach = (1i32 << level) - 1;
            let Some(r) = rect.expanded(reach, 0).clipped(&g) else {
                continue;
            };
            let (x0, x1) = (r.min.ix as usize, r.max.ix as usize + 1);
            let prev = &self.levels[level - 1];
            let quads = &mut self.quads[level];
            for iy in r.min.iy as usize..=r.max.iy as usize {
                let (a, b) = (
                    padded_row(prev, iy, w, h, &zeros),
                    padded_row(prev, iy + half, w, h, &zeros),
                );
                let out = &mut quads[iy * w..(iy + 1) * w];
                let split = x1.min(w.saturating_sub(half)).max(x0);
                let pack = |p: u8, q: u8, r: u8, s: u8| {
                    u32::from(p) | u32::from(q) << 8 | u32::from(r) << 16 | u32::from(s) << 24
                };
                for x in x0..split {
                    out[x] = pack(a[x], a[x + half], b[x], b[x + half]);
                }
                for x in split..x1 {
                    out[x] = pack(a[x], 0, b[x], 0);
                }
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

    /// Level `level` as a row-major slice (level 0 is g itself).
    pub fn level(&self, level: u32) -> &[u8] {
        &self.levels[level as usize]
    }

    /// Level `level` (1 ..= [`Self::pyramid_levels`] + 1) as quads of level `level − 1` (see
    /// the module doc), row-major.
    pub fn quads(&self, level: u32) -> &[u32] {
        &self.quads[level as usize]
    }

    /// g of `cell`, 0 outside the grid.
    pub fn value(&self, cell: Cell) -> u8 {
        self.geometry
            .index_of(cell)
            .map_or(0, |i| self.levels[0][i])
    }

    /// The largest value g can take (1 for the binary scores, 255 for the likelihood).
    pub fn max_value(&self) -> u8 {
        self.max_value
    }
}

/// Quad levels 1 ..= `levels` + 1 of zeros (index 0 unused).
fn empty_quads(geometry: &GridGeometry, levels: u32) -> Vec<Vec<u32>> {
    (0..=levels + 1)
        .map(|h| {
            if h == 0 {
                Vec::new()
            } else {
                vec![0; geometry.len()]
            }
        })
        .collect()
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

/// Row `y` of a `w`-wide level, or a row of zeros below the grid (pooling reaches past its
/// top edge).
fn padded_row<'a>(level: &'a [u8], y: usize, w: usize, h: usize, zeros: &'a [u8]) -> &'a [u8] {
    if y < h {
        &level[y * w..(y + 1) * w]
    } else {
        zeros
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MapKind;
    use odoless_robot::Pose2;
    use odoless_robot::nalgebra::Point2;

    fn params(score: ScoreKind) -> SlamParams {
        SlamParams {
            score,
            map_kind: MapKind::Hits,
            ..SlamParams::default()
        }
    }

    #[test]
    fn pooled_levels_are_block_maxima() {
        let geometry = GridGeometry {
            origin_m: [0.0, 0.0],
            resolution_m: 0.01,
            width: 37,
            height: 23,
        };
        let values: Vec<u8> = (0..geometry.len())
            .map(|i| ((i * 7919) % 13) as u8 * 19)
            .collect();
        let grid = ScoreGrid::from_values(geometry, values.clone(), 4);
        for level in 0..=4u32 {
            let n = 1i32 << level;
            for iy in 0..23 {
                for ix in 0..37 {
                    let mut m = 0;
                    for y in iy..(iy + n).min(23) {
                        for x in ix..(ix + n).min(37) {
                            m = m.max(values[(y * 37 + x) as usize]);
                        }
                    }
                    assert_eq!(grid.level(level)[(iy * 37 + ix) as usize], m);
                    // The quad of level + 1 holds level at the four child corners.
                    let q = grid.quads(level + 1)[(iy * 37 + ix) as usize];
                    let at = |x: i32, y: i32| {
                        if x < 37 && y < 23 {
                            u32::from(grid.level(level)[(y * 37 + x) as usize])
                        } else {
                            0
                        }
                    };
                    let want = at(ix, iy)
                        | at(ix + n, iy) << 8
                        | at(ix, iy + n) << 16
                        | at(ix + n, iy + n) << 24;
                    assert_eq!(q, want, "quad {} at ({ix}, {iy})", level + 1);
                }
            }
        }
    }

    #[test]
    fn incremental_update_equals_a_rebuild() {
        for score in [ScoreKind::Binary, ScoreKind::Dilated, ScoreKind::Likelihood] {
            let p = params(score);
            let mut map = Map::new(&p);
            let wall: Vec<Point2<f64>> = (0..200)
                .map(|i| Point2::new(1.0, -1.0 + 0.01 * f64::from(i)))
                .collect();
            map.insert(&Pose2::identity(), &wall);
            let mut grid = ScoreGrid::build(&map, &p);
            map.take_dirty();
            map.insert(&Pose2::new(0.1, 0.2, 0.3), &wall);
            map.insert(&Pose2::new(0.0, 0.0, 2.0), &wall);
            grid.update(&mut map);
            let fresh = ScoreGrid::build(&map, &p);
            assert_eq!(grid.geometry(), fresh.geometry());
            for level in 0..=p.pyramid_levels {
                assert!(
                    grid.level(level) == fresh.level(level),
                    "{score:?} level {level}"
                );
                assert!(
                    grid.quads(level + 1) == fresh.quads(level + 1),
                    "{score:?} quads {}",
                    level + 1
                );
            }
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
}
