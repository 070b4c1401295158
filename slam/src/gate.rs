//! The quality gate: when is a match too poor to trust, or too poor to write into the map?
//! Never let one bad match corrupt the map.

use crate::filter::ScanPoint;
use odoless_robot::nalgebra::{Matrix2, Vector2};

/// Why an estimate is uncertain.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Uncertainty {
    /// Too few valid points (an empty scan, all error codes).
    TooFewPoints,
    /// The best fit Data_fit/Data_valid is below `min_fit`.
    PoorFit,
    /// The optimum lies on the window's border: the true pose may lie outside it.
    OnBorder,
    /// The scan constrains the pose in one direction only (e.g. a single wall).
    Degenerate,
}

/// How well the scan's surfaces pin down the translation: the ratio of the smallest to the
/// largest eigenvalue of Σ w·n nᵀ over surface normals n. The normals come from line fits to
/// runs of consecutive points about 20 cm long (shorter baselines drown in 1 cm range noise),
/// weighted by the run's point count. Near 0 for a single wall or a corridor, up to 1 for
/// surfaces facing every way.
pub fn constraint_ratio(points: &[ScanPoint]) -> f64 {
    let mut info = Matrix2::<f64>::zeros();
    let mut start = 0;
    while start < points.len() {
        // Grow a run of neighbours (no gap in steps or space) until it spans 20 cm.
        let mut end = start + 1;
        while end < points.len()
            && points[end].step - points[end - 1].step <= 3
            && (points[end].local - points[end - 1].local).norm() < 0.05
            && (points[end - 1].local - points[start].local).norm() < 0.2
        {
            end += 1;
        }
        let run = &points[start..end];
        start = end;
        if run.len() < 5 || (run[run.len() - 1].local - run[0].local).norm() < 0.1 {
            continue;
        }
        let n = run.len() as f64;
        let mean = run.iter().fold(Vector2::zeros(), |m, p| m + p.local.coords) / n;
        let cov = run.iter().fold(Matrix2::zeros(), |c, p| {
            let d = p.local.coords - mean;
            c + d * d.transpose()
        }) / n;
        let e = cov.symmetric_eigen();
        let k = if e.eigenvalues[0] < e.eigenvalues[1] {
            0
        } else {
            1
        };
        let normal: Vector2<f64> = e.eigenvectors.column(k).into_owned();
        info += normal * normal.transpose() * n;
    }
    let eig = info.symmetric_eigenvalues();
    let (lo, hi) = (eig.min(), eig.max());
    if hi > 0.0 && lo.is_finite() {
        (lo / hi).max(0.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use odoless_robot::nalgebra::Point2;

    fn points(f: impl Fn(u32) -> Point2<f64>, n: u32) -> Vec<ScanPoint> {
        (0..n)
            .map(|s| ScanPoint {
                local: f(s),
                step: s,
                dt_s: 0.0,
                range_m: f(s).coords.norm(),
            })
            .collect()
    }

    #[test]
    fn one_wall_is_degenerate_a_corner_is_not() {
        let wall = points(|s| Point2::new(1.0, -1.0 + 0.005 * f64::from(s)), 400);
        assert!(constraint_ratio(&wall) < 1e-6);
        // With 1 cm noise a wall is still a wall.
        let noisy = points(
            |s| {
                Point2::new(
                    1.0 + 0.01 * ((f64::from(s) * 12.9898).sin() * 43758.5).fract(),
                    -1.0 + 0.005 * f64::from(s),
                )
            },
            400,
        );
        assert!(
            constraint_ratio(&noisy) < 0.005,
            "{}",
            constraint_ratio(&noisy)
        );
        let corner = points(
            |s| {
                if s < 200 {
                    Point2::new(1.0, -1.0 + 0.005 * f64::from(s))
                } else {
                    Point2::new(1.0 - 0.005 * f64::from(s - 200), 0.0)
                }
            },
            400,
        );
        assert!(constraint_ratio(&corner) > 0.5);
        assert_eq!(constraint_ratio(&[]), 0.0);
    }
}
