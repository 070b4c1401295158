//! Surfaces between neighbouring beams: the cells a wall covers between two returns.
//!
//! Beyond the paper. A beam grazing a wall samples it sparsely (1° beams meeting a wall 1 m to
//! the side 10 m ahead land 1.7 m apart), and the map of such a wall is a dotted line whose
//! dots sit where *that* scan's beams fell. A later scan from a little further along lands its
//! dots elsewhere, so the matcher prefers the pose that lines its dots up with the old ones —
//! the old pose: in a corridor the estimate stops moving although the robot does. Writing the
//! wall between two neighbouring returns that lie on one straight surface makes the wall
//! continuous, so that where along it a point lands no longer matters and what does constrain
//! the pose (the corridor's end, a door frame) decides.

use crate::ScanPoint;
use odoless_robot::nalgebra::Point2;

/// How far a surface may be extended between two returns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceJoin {
    /// Largest gap between two neighbouring returns that is filled, m (0: never).
    pub max_gap_m: f64,
    /// The two returns, and their outer neighbours, must lie within this of the straight line
    /// through those neighbours, m.
    pub max_residual_m: f64,
    /// Spacing of the samples written between the two returns, m (half a map cell).
    pub spacing_m: f64,
}

/// A gap longer than this many times the longer of its neighbouring gaps is not a surface's
/// sampling but a hole in it (a doorway between two stretches of one wall): along a wall the
/// spacing of 1° beams grows by under 40 % per beam out to 10 m for a wall 1 m to the side.
const MAX_GAP_GROWTH: f64 = 2.0;

/// Points (in the sensor frame) along the surface between each pair of neighbouring returns
/// `points[k]`, `points[k + 1]` that lies on one straight surface with `points[k − 1]` and
/// `points[k + 2]`: all four from consecutive beams, the gap at most `join.max_gap_m` and at
/// most [`MAX_GAP_GROWTH`] times its neighbouring gaps, and the middle two within
/// `join.max_residual_m` of the line through the outer two. `valid` gives each point's beam
/// (`points` may be the deskewed positions of `valid`, in the same order). The returns
/// themselves are not included.
pub fn surface_samples(
    valid: &[ScanPoint],
    points: &[Point2<f64>],
    join: &SurfaceJoin,
) -> Vec<Point2<f64>> {
    let mut out = Vec::new();
    if join.max_gap_m <= 0.0 || join.spacing_m <= 0.0 || valid.len() != points.len() {
        return out;
    }
    let n = points.len();
    let next_beam = |k: usize| valid[k + 1].step == valid[k].step + 1;
    for k in 1..n.saturating_sub(2) {
        if !(next_beam(k - 1) && next_beam(k) && next_beam(k + 1)) {
            continue;
        }
        let (a, p, q, b) = (points[k - 1], points[k], points[k + 1], points[k + 2]);
        let gap = (q - p).norm();
        let outer = (p - a).norm().max((b - q).norm());
        if !(gap > join.spacing_m && gap <= join.max_gap_m && gap <= MAX_GAP_GROWTH * outer) {
            continue;
        }
        let line = b - a;
        let len = line.norm();
        if len <= 0.0 {
            continue;
        }
        let off = |x: Point2<f64>| ((x - a).perp(&line) / len).abs();
        if off(p) > join.max_residual_m || off(q) > join.max_residual_m {
            continue;
        }
        let samples = (gap / join.spacing_m).floor() as usize;
        out.extend((1..samples).map(|i| p + (q - p) * (i as f64 / samples as f64)));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan(points: &[(f64, f64)], steps: &[u32]) -> (Vec<ScanPoint>, Vec<Point2<f64>>) {
        let pts: Vec<Point2<f64>> = points.iter().map(|&(x, y)| Point2::new(x, y)).collect();
        let valid = pts
            .iter()
            .zip(steps)
            .map(|(p, &step)| ScanPoint {
                local: *p,
                step,
                dt_s: 0.0,
                range_m: p.coords.norm(),
            })
            .collect();
        (valid, pts)
    }

    const JOIN: SurfaceJoin = SurfaceJoin {
        max_gap_m: 2.0,
        max_residual_m: 0.05,
        spacing_m: 0.025,
    };

    /// 1° beams along a wall 1 m to the left, 3 to 12 m ahead: the gaps between returns are
    /// filled, every sample lies on the wall, and the wall is covered without holes.
    #[test]
    fn a_grazing_wall_is_filled_between_its_returns() {
        let wall: Vec<(f64, f64)> = (5..19)
            .map(|deg| {
                let a = f64::from(deg).to_radians();
                (1.0 / a.tan(), 1.0)
            })
            .rev()
            .collect();
        let steps: Vec<u32> = (0..wall.len() as u32).collect();
        let (valid, pts) = scan(&wall, &steps);
        let s = surface_samples(&valid, &pts, &JOIN);
        assert!(!s.is_empty());
        assert!(s.iter().all(|p| (p.y - 1.0).abs() < 1e-9));
        // Between the second and the second-to-last return, no stretch longer than the spacing
        // (plus rounding) is left empty.
        let mut xs: Vec<f64> = s
            .iter()
            .map(|p| p.x)
            .chain(pts.iter().map(|p| p.x))
            .collect();
        xs.sort_by(f64::total_cmp);
        let (lo, hi) = (pts[1].x, pts[pts.len() - 2].x);
        let inner: Vec<f64> = xs.into_iter().filter(|x| *x >= lo && *x <= hi).collect();
        let widest = inner.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
        assert!(widest <= 2.0 * JOIN.spacing_m, "widest hole {widest} m");
    }

    #[test]
    fn corners_doorways_and_beam_gaps_are_not_filled() {
        // A corner: the surface turns between the middle two returns.
        let corner = [(2.0, 0.0), (2.0, 0.2), (2.0, 0.4), (1.8, 0.4), (1.6, 0.4)];
        let (v, p) = scan(&corner, &[0, 1, 2, 3, 4]);
        let s = surface_samples(&v, &p, &JOIN);
        assert!(
            s.iter()
                .all(|q| (q.x - 2.0).abs() < 1e-9 || (q.y - 0.4).abs() < 1e-9),
            "{s:?}"
        );
        assert!(!s.iter().any(|q| q.x < 1.99 && q.y < 0.39));
        // A doorway: one wall, regular 0.2 m samples, then a 1 m hole.
        let door = [
            (2.0, 0.0),
            (2.0, 0.2),
            (2.0, 0.4),
            (2.0, 1.4),
            (2.0, 1.6),
            (2.0, 1.8),
        ];
        let (v, p) = scan(&door, &[0, 1, 2, 3, 4, 5]);
        let s = surface_samples(&v, &p, &JOIN);
        assert!(s.iter().all(|q| !(q.y > 0.45 && q.y < 1.35)), "{s:?}");
        assert!(s.iter().any(|q| q.y > 0.2 && q.y < 0.4));
        // Missing beams in between (no return, or filtered out): no surface is assumed.
        let (v, p) = scan(&door[..3], &[0, 1, 5]);
        assert!(surface_samples(&v, &p, &JOIN).is_empty());
        let off = SurfaceJoin {
            max_gap_m: 0.0,
            ..JOIN
        };
        let (v, p) = scan(&door[..3], &[0, 1, 2]);
        assert!(surface_samples(&v, &p, &off).is_empty());
    }
}
