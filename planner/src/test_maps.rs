//! Small maps shared by the unit tests.

use crate::occupancy::Occupancy;
use odoless_robot::GridGeometry;
use odoless_robot::nalgebra::Point2;
use std::ops::Range;

/// A `size × size` matrix of 1 cm cells with a one-cell wall of obstacle points at `x_m`
/// covering the cell rows `rows`, inflated by `inflation_m`.
pub(crate) fn wall_map(size: u32, x_m: f64, rows: Range<i32>, inflation_m: f64) -> Occupancy {
    let g = GridGeometry {
        origin_m: [0.0, 0.0],
        resolution_m: 0.01,
        width: size,
        height: size,
    };
    let wall: Vec<Point2<f64>> = rows
        .map(|k| Point2::new(x_m, f64::from(k) * 0.01 + 0.005))
        .collect();
    Occupancy::from_points(g, &wall, inflation_m, false).expect("valid test map")
}
