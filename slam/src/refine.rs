//! Sub-cell refinement of the window's best pose: Gauss–Newton on the bilinearly interpolated
//! score grid (as in Hector SLAM), started at the window optimum and confined to its
//! neighbourhood (one cell, one angle step), so it can only polish the answer, never move it to
//! another basin.

use crate::ScoreGrid;
use odoless_robot::Pose2;
use odoless_robot::nalgebra::{Matrix3, Point2, Vector3};

/// Reads g between cell centres: the grid's frame and scale taken once per pass, so that a
/// sample is multiplications only (the refinement samples every point four or five times).
struct Sampler<'a> {
    grid: &'a ScoreGrid,
    /// Cells per metre.
    inv_res: f64,
    origin_m: [f64; 2],
    /// Normalises a stored value to [0, 1].
    scale: f64,
    width: i64,
    height: i64,
}

impl<'a> Sampler<'a> {
    fn new(grid: &'a ScoreGrid) -> Self {
        let g = grid.geometry();
        Self {
            grid,
            inv_res: 1.0 / g.resolution_m,
            origin_m: g.origin_m,
            scale: 1.0 / f64::from(grid.max_value().max(1)),
            width: g.width as i64,
            height: g.height as i64,
        }
    }

    /// g interpolated between cell centres, normalised to [0, 1], and its gradient in world
    /// metres.
    #[inline]
    fn sample(&self, p: Point2<f64>) -> (f64, f64, f64) {
        let u = (p.x - self.origin_m[0]) * self.inv_res - 0.5;
        let v = (p.y - self.origin_m[1]) * self.inv_res - 0.5;
        // Inside the grid (the common case) the four cells are read directly; `u as i64` is
        // the floor of a non-negative u.
        let (i, j) = (u as i64, v as i64);
        let (v00, v10, v01, v11, fx, fy) =
            if u >= 0.0 && v >= 0.0 && i + 1 < self.width && j + 1 < self.height {
                let [a, b, c, d] = self.grid.corners(i as usize, j as usize);
                let (a, b, c, d) = (f64::from(a), f64::from(b), f64::from(c), f64::from(d));
                (a, b, c, d, u - i as f64, v - j as f64)
            } else {
                let (i, j) = (u.floor(), v.floor());
                let (fx, fy) = (u - i, v - j);
                let (i, j) = (i as i32, j as i32);
                let at =
                    |x: i32, y: i32| f64::from(self.grid.value(odoless_robot::Cell::new(x, y)));
                (
                    at(i, j),
                    at(i + 1, j),
                    at(i, j + 1),
                    at(i + 1, j + 1),
                    fx,
                    fy,
                )
            };
        let value = (1.0 - fy) * ((1.0 - fx) * v00 + fx * v10) + fy * ((1.0 - fx) * v01 + fx * v11);
        let dx = (1.0 - fy) * (v10 - v00) + fy * (v11 - v01);
        let dy = (1.0 - fx) * (v01 - v00) + fx * (v11 - v10);
        let gradient = self.scale * self.inv_res;
        (value * self.scale, dx * gradient, dy * gradient)
    }
}

/// One pass over the points at `pose`: Σ (1 − M(T p))² (what the refinement minimises) and the
/// Gauss–Newton system JᵀJ, Jᵀr.
fn linearise(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    pose: &Pose2,
) -> (f64, Matrix3<f64>, Vector3<f64>) {
    let sampler = Sampler::new(grid);
    let (s, c) = pose.theta().sin_cos();
    let (tx, ty) = (pose.x(), pose.y());
    // The six distinct entries of the symmetric JᵀJ and the three of Jᵀr, as scalars.
    let (mut cost, mut hxx, mut hxy, mut hxt, mut hyy, mut hyt, mut htt) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut bx, mut by, mut bt) = (0.0, 0.0, 0.0);
    for p in points {
        let world = Point2::new(c * p.x - s * p.y + tx, s * p.x + c * p.y + ty);
        let (m, gx, gy) = sampler.sample(world);
        let r = 1.0 - m;
        cost += r * r;
        // ∂(T p)/∂θ = (−s·px − c·py, c·px − s·py); residual derivative is −∇M·∂(T p)/∂ξ.
        let dth = gx * (-s * p.x - c * p.y) + gy * (c * p.x - s * p.y);
        let (jx, jy, jt) = (-gx, -gy, -dth);
        hxx += jx * jx;
        hxy += jx * jy;
        hxt += jx * jt;
        hyy += jy * jy;
        hyt += jy * jt;
        htt += jt * jt;
        bx += jx * r;
        by += jy * r;
        bt += jt * r;
    }
    let h = Matrix3::new(hxx, hxy, hxt, hxy, hyy, hyt, hxt, hyt, htt);
    (cost, h, Vector3::new(bx, by, bt))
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
    refine_with_outcome(grid, points, start, max_shift_m, max_turn_rad).0
}

/// Largest step, m and rad, that still counts as convergence when it no longer lowers the
/// cost: a tenth of a 1 cm cell, 0.06°; a step that long that fails is a basin's floor reached
/// to within the grid's interpolation, not a slope left half-way.
const SETTLED_STEP: f64 = 1e-3;

/// [`refine`], and whether the refinement settled: it stopped on a step below 0.1 mm and
/// 0.006° (or one below [`SETTLED_STEP`] that did not lower the cost), not on the bounds, the
/// iteration limit or a flat grid. Only a settled refinement has found the basin's floor.
pub fn refine_with_outcome(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    start: &Pose2,
    max_shift_m: f64,
    max_turn_rad: f64,
) -> (Pose2, bool) {
    if points.is_empty() {
        return (*start, false);
    }
    let mut pose = *start;
    // The cost of a step's result and the system for the next step come from one pass.
    let (mut best, mut h, mut b) = linearise(grid, points, &pose);
    for _ in 0..8 {
        // Levenberg damping keeps the step sane where the grid is flat.
        let damped = h + Matrix3::from_diagonal(&(h.diagonal() * 1e-3 + Vector3::repeat(1e-9)));
        let Some(step) = damped.try_inverse().map(|inv| -(inv * b)) else {
            return (pose, false);
        };
        if !step.iter().all(|v| v.is_finite()) {
            return (pose, false);
        }
        let next = Pose2::new(pose.x() + step.x, pose.y() + step.y, pose.theta() + step.z);
        let shift = next.between(start);
        if (next.x() - start.x()).abs() > max_shift_m
            || (next.y() - start.y()).abs() > max_shift_m
            || shift.theta().abs() > max_turn_rad
        {
            return (pose, false);
        }
        let (c_next, h_next, b_next) = linearise(grid, points, &next);
        if c_next >= best {
            return (pose, step.iter().all(|v| v.abs() < SETTLED_STEP));
        }
        // 0.1 mm and 0.006°: two orders of magnitude below the 1 cm cell, where further
        // steps change nothing that matters and only cost passes over the points.
        let converged = step.x.abs() < 1e-4 && step.y.abs() < 1e-4 && step.z.abs() < 1e-4;
        pose = next;
        (best, h, b) = (c_next, h_next, b_next);
        if converged {
            return (pose, true);
        }
    }
    (pose, false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::score::Layout;
    use odoless_robot::{Cell, GridGeometry};
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// The refinement reads level 0 bilinearly; on a tiled grid its corners may lie in up
        /// to four tiles. It returns the same pose, to the bit, as on the dense grid.
        #[test]
        fn tiled_and_dense_refine_alike(
            w in 10u32..150,
            h in 10u32..150,
            seed in any::<u64>(),
            offset in (-64i32..64, -64i32..64),
            points in prop::collection::vec((-0.6..0.6f64, -0.6..0.6f64), 1..40),
            start in (-0.1..1.6f64, -0.1..1.6f64, -3.2..3.2f64),
        ) {
            let geometry = GridGeometry {
                origin_m: [0.0, 0.0],
                resolution_m: 0.01,
                width: w,
                height: h,
            };
            // Ramps that wrap every 64 steps, so that the gradient steps go somewhere.
            let values: Vec<u8> = (0..geometry.len())
                .map(|i| {
                    let (x, y) = ((i % w as usize) as u64, (i / w as usize) as u64);
                    let v = (x * 7 + y * 13 + (seed % 97)) % 64;
                    (v * 4) as u8
                })
                .collect();
            let dense = ScoreGrid::from_values_in(
                geometry, values.clone(), 3, Layout::Dense, Cell::new(0, 0),
            );
            let tiled = ScoreGrid::from_values_in(
                geometry, values, 3, Layout::Tiled, Cell::new(offset.0, offset.1),
            );
            let points: Vec<Point2<f64>> = points.iter().map(|&(x, y)| Point2::new(x, y)).collect();
            let start = Pose2::new(start.0, start.1, start.2);
            let a = refine(&dense, &points, &start, 0.01, 0.01);
            let b = refine(&tiled, &points, &start, 0.01, 0.01);
            prop_assert_eq!(
                (a.x().to_bits(), a.y().to_bits(), a.theta().to_bits()),
                (b.x().to_bits(), b.y().to_bits(), b.theta().to_bits())
            );
        }
    }
}
