//! Motion without odometry: a constant-velocity estimate from the last two poses, used to
//! centre the search (the prior) and to undo the motion during the 18.8 ms sweep (deskewing).

use odoless_robot::Pose2;
use odoless_robot::nalgebra::Point2;

/// The sensor's velocity in its own frame.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Velocity {
    /// Forward speed, m/s.
    pub vx_mps: f64,
    /// Leftward speed, m/s.
    pub vy_mps: f64,
    /// Turn rate, rad/s, counter-clockwise positive.
    pub omega_radps: f64,
}

impl Velocity {
    /// The velocity that takes `from` to `to` in `dt_s` seconds; `None` for a non-positive or
    /// non-finite interval.
    pub fn between(from: &Pose2, to: &Pose2, dt_s: f64) -> Option<Velocity> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return None;
        }
        let d = from.between(to);
        let v = Velocity {
            vx_mps: d.x() / dt_s,
            vy_mps: d.y() / dt_s,
            omega_radps: d.theta() / dt_s,
        };
        [v.vx_mps, v.vy_mps, v.omega_radps]
            .iter()
            .all(|x| x.is_finite())
            .then_some(v)
    }

    /// The motion over `dt_s` seconds, in the sensor's frame at its start.
    pub fn motion(&self, dt_s: f64) -> Pose2 {
        Pose2::new(
            self.vx_mps * dt_s,
            self.vy_mps * dt_s,
            self.omega_radps * dt_s,
        )
    }

    /// Constant-velocity prediction (style point 4: `last_pose * last_delta`).
    pub fn predict(&self, last: &Pose2, dt_s: f64) -> Pose2 {
        last.compose(&self.motion(dt_s))
    }

    /// A point measured `dt_s` after the scan's start, in the sensor frame of that moment,
    /// expressed in the sensor frame at the scan's start (deskewing).
    pub fn deskew(&self, p: &Point2<f64>, dt_s: f64) -> Point2<f64> {
        let a = self.omega_radps * dt_s;
        // Within one sweep |a| is a few hundredths of a radian: the Taylor series to a⁷ is
        // then exact to ~1e-17 and much cheaper than sin and cos for every point.
        let (s, c) = if a.abs() < 0.05 {
            let a2 = a * a;
            (
                a * (1.0 - a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0))),
                1.0 - a2 / 2.0 * (1.0 - a2 / 12.0 * (1.0 - a2 / 30.0 * (1.0 - a2 / 56.0))),
            )
        } else {
            a.sin_cos()
        };
        Point2::new(
            c * p.x - s * p.y + self.vx_mps * dt_s,
            s * p.x + c * p.y + self.vy_mps * dt_s,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prediction_extrapolates_and_deskew_undoes_the_sweep() {
        let a = Pose2::new(0.0, 0.0, 0.0);
        let b = Pose2::new(0.0125, 0.0, 0.025);
        let v = Velocity::between(&a, &b, 0.025).unwrap();
        assert!((v.vx_mps - 0.5).abs() < 1e-9 && (v.omega_radps - 1.0).abs() < 1e-9);
        let c = v.predict(&b, 0.025);
        assert!((c.theta() - 0.05).abs() < 1e-9);
        // A robot turning at 1 rad/s sees a point straight ahead at 1 m; 10 ms later that point
        // appears rotated by −0.01 rad. Deskewing puts it back.
        let turn = Velocity {
            omega_radps: 1.0,
            ..Velocity::default()
        };
        let seen = Point2::new(0.01f64.cos(), -0.01f64.sin());
        let fixed = turn.deskew(&seen, 0.01);
        assert!((fixed - Point2::new(1.0, 0.0)).norm() < 1e-9);
        assert!(Velocity::between(&a, &b, 0.0).is_none());
    }
}

#[cfg(test)]
mod deskew_tests {
    use super::*;
    use crate::synth::World;
    use crate::{SlamParams, filter_scan};
    use odoless_robot::LaserSpec;

    /// A scan taken while driving at 0.5 m/s and turning at 1 rad/s, deskewed with the true
    /// velocity, lies on the world's surfaces as seen from the pose at the scan's start.
    #[test]
    fn deskewing_puts_a_moving_scan_back_on_the_walls() {
        let world = World::arena();
        let spec = LaserSpec::default();
        let start = Pose2::new(1.0, 0.9, 0.3);
        let v = Velocity {
            vx_mps: 0.5,
            vy_mps: 0.0,
            omega_radps: 1.0,
        };
        let motion = Pose2::new(v.vx_mps, v.vy_mps, v.omega_radps);
        let scan = world.scan(&start, &spec, 0.0, 1, 0.0, motion);
        let pts = filter_scan(&scan, &spec, &SlamParams::default()).points;
        // Distance of a world point to the nearest surface, along the beam from `start`.
        let err = |p: Point2<f64>| {
            let w = start.transform_point(&p);
            let d = w - start.position();
            let r = world
                .range(start.position(), d / d.norm())
                .unwrap_or(f64::INFINITY);
            (r - d.norm()).abs()
        };
        let mean = |f: &dyn Fn(&crate::ScanPoint) -> Point2<f64>| {
            let e: Vec<f64> = pts.iter().map(|p| err(f(p))).filter(|e| *e < 0.5).collect();
            e.iter().sum::<f64>() / e.len() as f64
        };
        let raw = mean(&|p| p.local);
        let fixed = mean(&|p| v.deskew(&p.local, p.dt_s));
        assert!(
            fixed < 1e-3 && raw > 5.0 * fixed,
            "raw {raw} m, deskewed {fixed} m"
        );
    }
}
