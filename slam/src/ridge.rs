//! Whether a match sits on a ridge of the score: along a corridor the scan fits nearly as well
//! a few decimetres on as where it matched, and the match does not pin the pose along it.
//! The loop closure turns such matches down as closures; the local SLAM keeps the prediction's
//! answer there (see [`crate::SlamParams::first_window_verify_ridge_ratio`]).

use crate::brute_force::brute_force_match;
use crate::{Penalty, ScoreGrid, SearchWindow};
use odoless_robot::Pose2;
use odoless_robot::nalgebra::Point2;

/// The best Data_fit (eq. 3) of `points` at `pose` moved `shift_m` along +x, −x, +y and −y,
/// and with `diagonals` also along the four diagonals (a corridor at any angle to the grid):
/// near the optimum's own score on a ridge, well below it where the scan pins the pose.
pub(crate) fn ridge_score(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    pose: &Pose2,
    shift_m: f64,
    diagonals: bool,
) -> u32 {
    let single = SearchWindow::new(0.0, 0.0, 1.0, grid.geometry().resolution_m);
    let d = shift_m * std::f64::consts::FRAC_1_SQRT_2;
    let axes = [
        (shift_m, 0.0),
        (-shift_m, 0.0),
        (0.0, shift_m),
        (0.0, -shift_m),
    ];
    let diagonal = [(d, d), (-d, d), (d, -d), (-d, -d)];
    axes.into_iter()
        .chain(diagonal.into_iter().filter(|_| diagonals))
        .map(|(dx, dy)| {
            let shifted = Pose2::new(pose.x() + dx, pose.y() + dy, pose.theta());
            brute_force_match(grid, points, &shifted, &single, &Penalty::default()).score
        })
        .max()
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Map, SlamParams};

    /// Data_fit of `scan` at the origin.
    fn at_origin(grid: &ScoreGrid, scan: &[Point2<f64>]) -> u32 {
        let single = SearchWindow::new(0.0, 0.0, 1.0, grid.geometry().resolution_m);
        brute_force_match(grid, scan, &Pose2::identity(), &single, &Penalty::default()).score
    }

    /// Two parallel walls (a corridor along x) leave a ridge along it; a corner pins the pose.
    #[test]
    fn a_corridor_is_a_ridge_and_a_corner_is_not() {
        let p = SlamParams::default();
        let wall = |y: f64| -> Vec<Point2<f64>> {
            (0..400)
                .map(|i| Point2::new(-2.0 + 0.01 * f64::from(i), y))
                .collect()
        };
        let mut corridor: Vec<Point2<f64>> = wall(0.5);
        corridor.extend(wall(-0.5));
        let mut map = Map::new(&p);
        map.insert(&Pose2::identity(), &corridor);
        let grid = ScoreGrid::build(&map, &p);
        let scan: Vec<Point2<f64>> = corridor
            .iter()
            .filter(|q| q.x.abs() < 1.0)
            .copied()
            .collect();
        let at = at_origin(&grid, &scan);
        let along = ridge_score(&grid, &scan, &Pose2::identity(), 0.3, true);
        assert!(f64::from(along) >= 0.95 * f64::from(at), "{along} of {at}");

        let mut corner: Vec<Point2<f64>> = wall(0.5);
        corner.extend((0..100).map(|i| Point2::new(2.0, 0.5 - 0.01 * f64::from(i))));
        let mut map = Map::new(&p);
        map.insert(&Pose2::identity(), &corner);
        let grid = ScoreGrid::build(&map, &p);
        let scan: Vec<Point2<f64>> = corner.iter().filter(|q| q.x > 1.0).copied().collect();
        let at = at_origin(&grid, &scan);
        let moved = ridge_score(&grid, &scan, &Pose2::identity(), 0.3, true);
        assert!(f64::from(moved) < 0.7 * f64::from(at), "{moved} of {at}");
    }
}
