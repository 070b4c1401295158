//! Sub-cell refinement of the window's best pose: Gauss–Newton on the bilinearly interpolated
//! score grid (as in Hector SLAM), started at the window optimum and confined to its
//! neighbourhood (one cell, one angle step), so it can only polish the answer, never move it to
//! another basin.

use crate::ScoreGrid;
use odoless_robot::Pose2;
use odoless_robot::nalgebra::{Matrix3, Point2, Vector3};

/// g interpolated between cell centres, normalised to [0, 1], and its gradient in world metres.
fn sample(grid: &ScoreGrid, p: Point2<f64>) -> (f64, f64, f64) {
    let g = grid.geometry();
    let res = g.resolution_m;
    let u = (p.x - g.origin_m[0]) / res - 0.5;
    let v = (p.y - g.origin_m[1]) / res - 0.5;
    let (i, j) = (u.floor(), v.floor());
    let (fx, fy) = (u - i, v - j);
    let (i, j) = (i as i32, j as i32);
    let scale = 1.0 / f64::from(grid.max_value().max(1));
    let at = |x: i32, y: i32| f64::from(grid.value(odoless_robot::Cell::new(x, y))) * scale;
    let (v00, v10, v01, v11) = (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1));
    let value = (1.0 - fy) * ((1.0 - fx) * v00 + fx * v10) + fy * ((1.0 - fx) * v01 + fx * v11);
    let dx = ((1.0 - fy) * (v10 - v00) + fy * (v11 - v01)) / res;
    let dy = ((1.0 - fx) * (v01 - v00) + fx * (v11 - v10)) / res;
    (value, dx, dy)
}

/// Σ (1 − M(T p))² over the points: what the refinement minimises.
fn cost(grid: &ScoreGrid, points: &[Point2<f64>], pose: &Pose2) -> f64 {
    points
        .iter()
        .map(|p| {
            let (m, _, _) = sample(grid, pose.transform_point(p));
            (1.0 - m) * (1.0 - m)
        })
        .sum()
}

/// Refines `start` (the window optimum) within ±`max_shift_m` and ±`max_turn_rad` of it.
/// Returns `start` itself when no step lowers the cost.
pub fn refine(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    start: &Pose2,
    max_shift_m: f64,
    max_turn_rad: f64,
) -> Pose2 {
    if points.is_empty() {
        return *start;
    }
    let mut pose = *start;
    let mut best = cost(grid, points, &pose);
    for _ in 0..8 {
        let (s, c) = pose.theta().sin_cos();
        let mut h = Matrix3::<f64>::zeros();
        let mut b = Vector3::<f64>::zeros();
        for p in points {
            let (m, gx, gy) = sample(grid, pose.transform_point(p));
            let r = 1.0 - m;
            // ∂(T p)/∂θ = (−s·px − c·py, c·px − s·py); residual derivative is −∇M·∂(T p)/∂ξ.
            let dth = gx * (-s * p.x - c * p.y) + gy * (c * p.x - s * p.y);
            let j = Vector3::new(-gx, -gy, -dth);
            h += j * j.transpose();
            b += j * r;
        }
        // Levenberg damping keeps the step sane where the grid is flat.
        let damped = h + Matrix3::from_diagonal(&(h.diagonal() * 1e-3 + Vector3::repeat(1e-9)));
        let Some(step) = damped.try_inverse().map(|inv| -(inv * b)) else {
            break;
        };
        if !step.iter().all(|v| v.is_finite()) {
            break;
        }
        let next = Pose2::new(pose.x() + step.x, pose.y() + step.y, pose.theta() + step.z);
        let shift = next.between(start);
        if (next.x() - start.x()).abs() > max_shift_m
            || (next.y() - start.y()).abs() > max_shift_m
            || shift.theta().abs() > max_turn_rad
        {
            break;
        }
        let c_next = cost(grid, points, &next);
        if c_next >= best {
            break;
        }
        let converged = step.x.abs() < 1e-5 && step.y.abs() < 1e-5 && step.z.abs() < 1e-6;
        pose = next;
        best = c_next;
        if converged {
            break;
        }
    }
    pose
}
