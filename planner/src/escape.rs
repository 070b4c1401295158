//! Escape of a start caught in the safety zone (beyond the paper). After a map update the robot
//! can find its centre inside the newly grown gray zone of Fig. 7; it then first moves straight
//! to the nearest free cell centre, along a line that crosses no obstacle cell, and plans from
//! there. A start inside an obstacle cell does not escape.

use crate::occupancy::{CellClass, Occupancy};
use crate::supercover;
use odoless_robot::Cell;
use odoless_robot::nalgebra::Point2;

/// The centre of the free cell nearest to `start` (Euclidean, lowest cell index on ties) that
/// lies in free region `region` within `max_m`, reachable from `start` along a straight line
/// that touches no obstacle cell and stays in the matrix. `None` if `start` touches an obstacle
/// cell or no such cell exists.
pub fn escape_start(
    occ: &Occupancy,
    start: Point2<f64>,
    region: u32,
    max_m: f64,
) -> Option<Point2<f64>> {
    let g = *occ.geometry();
    let no_obstacle = |a: Point2<f64>, b: Point2<f64>| {
        supercover::walk(occ.to_cells(a), occ.to_cells(b), |c, r| {
            matches!(
                occ.class(Cell::new(c, r)),
                Some(CellClass::Free | CellClass::Safety | CellClass::Unknown)
            )
        })
    };
    if region == 0 || !no_obstacle(start, start) {
        return None;
    }
    let u = occ.to_cells(start);
    let reach = (max_m / g.resolution_m).ceil() as i32 + 1;
    let home = g.cell_of(start);
    let max2 = (max_m / g.resolution_m).powi(2);
    let mut candidates: Vec<(f64, usize)> = Vec::new();
    for r in home.iy - reach..=home.iy + reach {
        for c in home.ix - reach..=home.ix + reach {
            let Some(i) = g.index_of(Cell::new(c, r)) else {
                continue;
            };
            let d2 = (f64::from(c) + 0.5 - u[0]).powi(2) + (f64::from(r) + 0.5 - u[1]).powi(2);
            if d2 <= max2 && occ.classes()[i] == CellClass::Free {
                candidates.push((d2, i));
            }
        }
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    candidates.into_iter().find_map(|(_, i)| {
        let centre = g.center_of(g.cell_at(i));
        (occ.region_of(centre) == region && occ.point_free(centre) && no_obstacle(start, centre))
            .then_some(centre)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use odoless_robot::GridGeometry;

    fn occ() -> Occupancy {
        let g = GridGeometry {
            origin_m: [0.0, 0.0],
            resolution_m: 0.01,
            width: 60,
            height: 60,
        };
        Occupancy::from_points(g, &[Point2::new(0.305, 0.305)], 0.1, false).unwrap()
    }

    #[test]
    fn escapes_to_the_nearest_free_cell_outside_the_zone() {
        let o = occ();
        let start = Point2::new(0.365, 0.305); // 6 cells right of the obstacle
        let region = o.region_of(Point2::new(0.05, 0.05));
        let e = escape_start(&o, start, region, 0.2).unwrap();
        // (40, 30) is exactly 10 cells from the obstacle (safety zone); (40, 29) and (40, 31)
        // are free and √17 cells from the start; the lower index wins.
        assert_eq!(o.geometry().cell_of(e), Cell::new(40, 29));
        assert!(o.point_free(e));
    }

    #[test]
    fn no_escape_from_inside_an_obstacle_or_beyond_the_radius() {
        let o = occ();
        let region = o.region_of(Point2::new(0.05, 0.05));
        assert!(escape_start(&o, Point2::new(0.305, 0.305), region, 0.2).is_none());
        assert!(escape_start(&o, Point2::new(0.315, 0.305), region, 0.05).is_none());
    }
}
