//! The map the scans are written into (paper §3: "the points at which obstacles in the global
//! coordinate system were detected", Fig. 3's "put the points on the map").
//!
//! Two kinds share one growable dense grid: the paper's bag of hits, and a log-odds occupancy
//! grid that also records the free space along each beam, so that outliers and moved objects
//! fade. The grid grows by whole cells when a point falls outside it, so the map is not tied to
//! a fixed box; all world↔cell conversions go through [`GridGeometry`]. This module knows
//! nothing about matching.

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
    /// Hits: number of hits. Log-odds: the log-odds of occupancy.
    values: Vec<f32>,
    /// The scan number that last updated each cell (log-odds: one update per cell per scan).
    stamps: Vec<u32>,
    hit: f32,
    miss: f32,
    clamp: f32,
    occupied_above: f32,
    scans: u32,
    dirty: Option<CellRect>,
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
            values: Vec::new(),
            stamps: Vec::new(),
            hit: params.log_odds_hit,
            miss: params.log_odds_miss,
            clamp: params.log_odds_clamp,
            occupied_above: match params.map_kind {
                MapKind::Hits => 0.5,
                MapKind::LogOdds => params.log_odds_occupied,
            },
            scans: 0,
            dirty: None,
            grow_margin_m: 0.5,
            free_margin_m: params.log_odds_free_margin_m,
        }
    }

    /// Which kind of map this is.
    pub fn kind(&self) -> MapKind {
        self.kind
    }

    /// The grid's current extent; it changes when the map grows.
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

    /// The cell's raw value (hits: hit count; log-odds: log-odds), 0 outside the grid.
    pub fn value(&self, cell: Cell) -> f32 {
        self.geometry.index_of(cell).map_or(0.0, |i| self.values[i])
    }

    /// Whether the cell holds an obstacle (hits: at least one hit; log-odds: above the
    /// occupied threshold).
    pub fn is_occupied(&self, cell: Cell) -> bool {
        self.value(cell) > self.occupied_above
    }

    /// Whether the cell of row-major index `index` holds an obstacle.
    pub fn is_occupied_index(&self, index: usize) -> bool {
        self.values
            .get(index)
            .is_some_and(|v| *v > self.occupied_above)
    }

    /// The occupied cells.
    pub fn occupied_cells(&self) -> impl Iterator<Item = Cell> + '_ {
        self.values
            .iter()
            .enumerate()
            .filter(|(_, v)| **v > self.occupied_above)
            .map(|(i, _)| self.geometry.cell_at(i))
    }

    /// The centres of the occupied cells in world metres: the obstacle points for the planner.
    pub fn obstacle_points_m(&self) -> Vec<Point2<f64>> {
        self.occupied_cells()
            .map(|c| self.geometry.center_of(c))
            .collect()
    }

    /// Returns and clears the rectangle of cells changed since the last call, in the current
    /// grid's cells. After growth it covers the whole grid.
    pub fn take_dirty(&mut self) -> Option<CellRect> {
        self.dirty.take()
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
        let mut touched = CellRect::of(g.cell_of(world[0]));
        match self.kind {
            MapKind::Hits => {
                for p in world.iter().chain(&surface) {
                    let c = g.cell_of(*p);
                    if let Some(i) = g.index_of(c) {
                        self.values[i] += 1.0;
                        touched.include(c);
                    }
                }
            }
            MapKind::LogOdds => {
                for p in world.iter().chain(&surface) {
                    let c = g.cell_of(*p);
                    if let Some(i) = g.index_of(c) {
                        if self.stamps[i] != stamp {
                            self.stamps[i] = stamp;
                            self.values[i] = (self.values[i] + self.hit).min(self.clamp);
                        }
                        touched.include(c);
                    }
                }
                let start = g.cell_of(origin);
                touched.include(start);
                for k in 0..world.len() {
                    let Some(free_end) = free_end(&world, k, origin, self.free_margin_m) else {
                        continue;
                    };
                    let end = g.cell_of(free_end);
                    let (values, stamps) = (&mut self.values, &mut self.stamps);
                    let (miss, clamp) = (self.miss, self.clamp);
                    trace_ray(start, end, |c| {
                        if let Some(i) = g.index_of(c)
                            && stamps[i] != stamp
                        {
                            stamps[i] = stamp;
                            values[i] = (values[i] + miss).max(-clamp);
                        }
                    });
                }
            }
        }
        self.dirty = Some(match self.dirty {
            Some(d) => d.union(&touched),
            None => touched,
        });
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

    /// Re-lays the grid to cover the current-grid cells `min ..= max`, keeping every value.
    fn resize(&mut self, min: Cell, max: Cell) {
        let old = self.geometry;
        let res = old.resolution_m;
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
        let mut values = vec![0.0; geometry.len()];
        let mut stamps = vec![0; geometry.len()];
        for iy in 0..old.height as i32 {
            for ix in 0..old.width as i32 {
                let from = old.index_of(Cell::new(ix, iy));
                let to = geometry.index_of(Cell::new(ix - min.ix, iy - min.iy));
                if let (Some(f), Some(t)) = (from, to) {
                    values[t] = self.values[f];
                    stamps[t] = self.stamps[f];
                }
            }
        }
        self.geometry = geometry;
        self.offset = offset;
        self.values = values;
        self.stamps = stamps;
        self.dirty = Some(CellRect {
            min: Cell::new(0, 0),
            max: Cell::new(geometry.width as i32 - 1, geometry.height as i32 - 1),
        });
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

    #[test]
    fn non_finite_input_is_ignored() {
        let mut m = Map::new(&params(MapKind::LogOdds));
        m.insert(&Pose2::identity(), &[Point2::new(f64::NAN, 0.0)]);
        assert!(m.is_empty());
        m.insert(&Pose2::identity(), &[]);
        assert!(m.is_empty());
    }
}
