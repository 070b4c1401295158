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

impl Uncertainty {
    /// The name used in reports (snake_case, as every other report key).
    pub fn as_str(self) -> &'static str {
        match self {
            Uncertainty::TooFewPoints => "too_few_points",
            Uncertainty::PoorFit => "poor_fit",
            Uncertainty::OnBorder => "on_border",
            Uncertainty::Degenerate => "degenerate",
        }
    }
}

/// How well the scan's surfaces pin down the translation: the ratio of the smallest to the
/// largest eigenvalue of Σ w·n nᵀ over surface normals n. The normals come from line fits to
/// runs of consecutive points about 20 cm long (shorter baselines drown in 1 cm range noise)
/// and at least 5 points, weighted by the run's point count. Neighbours belong to one surface
/// when they lie within 5 cm, or, farther out, within 2.5 times the arc between their beams
/// (a surface up to 66° oblique): the end wall of a long corridor, 15 m away, has its points
/// 6.5 cm apart on a UTM-30LX and pins the pose along the corridor as well as any near wall.
/// Near 0 for a single wall or a corridor without an end in sight, up to 1 for surfaces facing
/// every way.
pub fn constraint_ratio(points: &[ScanPoint]) -> f64 {
    const RUN_M: f64 = 0.2;
    const RUN_POINTS: usize = 5;
    let neighbours = |a: &ScanPoint, b: &ScanPoint| {
        let gap = (b.local - a.local).norm();
        // Most neighbours lie within 5 cm: the arc (two arc tangents) only for the others.
        gap < 0.05
            || gap
                < 2.5
                    * a.range_m.min(b.range_m)
                    * (b.local.y.atan2(b.local.x) - a.local.y.atan2(a.local.x)).abs()
    };
    let mut info = Matrix2::<f64>::zeros();
    let mut start = 0;
    while start < points.len() {
        // Grow a run of neighbours (no gap in steps or space) until it spans 20 cm and holds
        // 5 points.
        let mut end = start + 1;
        while end < points.len()
            && points[end].step - points[end - 1].step <= 3
            && neighbours(&points[end - 1], &points[end])
            && ((points[end - 1].local - points[start].local).norm() < RUN_M
                || end - start < RUN_POINTS)
        {
            end += 1;
        }
        let run = &points[start..end];
        start = end;
        if run.len() < RUN_POINTS || (run[run.len() - 1].local - run[0].local).norm() < 0.1 {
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

    /// A UTM-30LX scan (0.25° steps over 270°) in the middle of a 2 m corridor, looking along
    /// it: with no end in sight it is degenerate; with the end wall 15 m away (its points
    /// 6.5 cm apart) it is not.
    #[test]
    fn the_end_of_a_long_corridor_pins_the_pose_along_it() {
        let scan = |end_m: Option<f64>| -> Vec<ScanPoint> {
            (0..=1080u32)
                .filter_map(|s| {
                    let a = (-135.0 + 0.25 * f64::from(s)).to_radians();
                    let (dy, dx) = a.sin_cos();
                    // The side walls y = ±1, the end wall.
                    let mut r = f64::INFINITY;
                    if dy.abs() > 1e-9 {
                        r = r.min(1.0 / dy.abs());
                    }
                    if let Some(e) = end_m.filter(|_| dx > 1e-9) {
                        r = r.min(e / dx);
                    }
                    (r <= 30.0).then(|| ScanPoint {
                        local: Point2::new(r * dx, r * dy),
                        step: s,
                        dt_s: 0.0,
                        range_m: r,
                    })
                })
                .collect()
        };
        let open = constraint_ratio(&scan(None));
        let closed = constraint_ratio(&scan(Some(15.0)));
        assert!(open < 0.02, "open corridor: {open}");
        assert!(closed > 0.02, "corridor with an end wall: {closed}");
    }
}
