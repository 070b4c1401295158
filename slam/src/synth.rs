//! Test helper: analytic scans of worlds made of line segments and circles, without the
//! simulator.

use odoless_robot::nalgebra::{Point2, Vector2};
use odoless_robot::{LaserSpec, Pose2, Scan};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A world of segments and circles.
#[derive(Clone, Debug, Default)]
pub struct World {
    pub segments: Vec<(Point2<f64>, Point2<f64>)>,
    pub circles: Vec<(Point2<f64>, f64)>,
}

impl World {
    /// A 2 m × 2 m arena (0..2 on both axes) with two boxes and a cylinder, like the paper's.
    pub fn arena() -> Self {
        let mut w = World::default();
        w.add_box(Point2::new(0.0, 0.0), Point2::new(2.0, 2.0));
        w.add_box(Point2::new(0.4, 1.3), Point2::new(0.7, 1.5));
        w.add_box(Point2::new(1.35, 0.35), Point2::new(1.6, 0.75));
        w.circles.push((Point2::new(1.45, 1.45), 0.08));
        w
    }

    /// A long straight wall only, along y = 1 m.
    pub fn one_wall() -> Self {
        World {
            segments: vec![(Point2::new(-20.0, 1.0), Point2::new(20.0, 1.0))],
            circles: vec![],
        }
    }

    /// The outline of the axis-aligned box `lo`..`hi`.
    pub fn add_box(&mut self, lo: Point2<f64>, hi: Point2<f64>) {
        let c = [lo, Point2::new(hi.x, lo.y), hi, Point2::new(lo.x, hi.y)];
        for i in 0..4 {
            self.segments.push((c[i], c[(i + 1) % 4]));
        }
    }

    /// Distance along the ray from `o` in unit direction `d` to the nearest surface.
    pub fn range(&self, o: Point2<f64>, d: Vector2<f64>) -> Option<f64> {
        let mut best = f64::INFINITY;
        for (a, b) in &self.segments {
            let e = b - a;
            let den = d.x * e.y - d.y * e.x;
            if den.abs() < 1e-12 {
                continue;
            }
            let ao = a - o;
            let t = (ao.x * e.y - ao.y * e.x) / den;
            let u = (ao.x * d.y - ao.y * d.x) / den;
            if t > 1e-9 && (0.0..=1.0).contains(&u) {
                best = best.min(t);
            }
        }
        for (c, r) in &self.circles {
            let oc = o - c;
            let b = oc.dot(&d);
            let disc = b * b - (oc.norm_squared() - r * r);
            if disc >= 0.0 {
                let t = -b - disc.sqrt();
                if t > 1e-9 {
                    best = best.min(t);
                }
            }
        }
        best.is_finite().then_some(best)
    }

    /// A scan from `pose` with Gaussian range noise σ = `noise_m` (0: exact), stamped `stamp_s`.
    /// The sensor moves with `motion_per_s` (in its own frame) during the sweep.
    pub fn scan(
        &self,
        pose: &Pose2,
        spec: &LaserSpec,
        noise_m: f64,
        seed: u64,
        stamp_s: f64,
        motion_per_s: Pose2,
    ) -> Scan {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let ranges_mm = (spec.amin..=spec.amax)
            .map(|step| {
                let dt = f64::from(step - spec.amin) * spec.step_time_s();
                let m = Pose2::new(
                    motion_per_s.x() * dt,
                    motion_per_s.y() * dt,
                    motion_per_s.theta() * dt,
                );
                let at = pose.compose(&m);
                let a = at.theta() + spec.angle_rad(step);
                match self.range(at.position(), Vector2::new(a.cos(), a.sin())) {
                    Some(r) if r < 30.0 => {
                        let n = if noise_m > 0.0 {
                            gauss(&mut rng) * noise_m
                        } else {
                            0.0
                        };
                        ((r + n) * 1000.0).round().max(23.0) as u32
                    }
                    _ => 1,
                }
            })
            .collect();
        Scan {
            stamp_s,
            first_step: spec.amin,
            ranges_mm,
            intensities: None,
        }
    }
}

/// A standard normal sample (Box–Muller).
pub fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = rng.random_range(1e-12..1.0);
    let v: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// A square patch of returns 0.5 m to 1 m ahead of the sensor and up to 0.5 m to its left,
/// every 5 cm, each in the middle of a 5 cm cell (the anchor then lies at (−0.5, −0.5) m from a
/// first sensor at the origin: cells 20..=30 × 10..=20 from it), so that no two share a cell.
pub fn patch() -> Vec<Point2<f64>> {
    (0..=10)
        .flat_map(|i| {
            (0..=10)
                .map(move |j| Point2::new(0.525 + 0.05 * f64::from(i), 0.025 + 0.05 * f64::from(j)))
        })
        .collect()
}

/// One random insert: the sensor pose and its points and surface points, sensor frame.
pub type Insert = ((f64, f64, f64), Vec<(f64, f64)>, Vec<(f64, f64)>);

/// A cell side (1 or 5 cm) and a few scans at poses spread over some 300 cells, each point
/// within 80 cells of its sensor, so that a map grows in every direction over several tiles.
pub fn inserts_strategy() -> impl proptest::strategy::Strategy<Value = (f64, Vec<Insert>)> {
    use proptest::prelude::*;
    prop::sample::select(vec![0.01, 0.05]).prop_flat_map(|res| {
        let (reach, range) = (150.0 * res, 80.0 * res);
        let point = (-range..range, -range..range);
        let insert = (
            (-reach..reach, -reach..reach, -3.2..3.2f64),
            prop::collection::vec(point.clone(), 1..40),
            prop::collection::vec(point, 0..10),
        );
        (Just(res), prop::collection::vec(insert, 1..7))
    })
}

/// The points of `(x, y)` pairs.
pub fn to_points(v: &[(f64, f64)]) -> Vec<Point2<f64>> {
    v.iter().map(|&(x, y)| Point2::new(x, y)).collect()
}
