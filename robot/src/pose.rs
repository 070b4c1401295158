//! Planar rigid poses (paper eq. 1).

use nalgebra::{Isometry2, Point2, Vector2};
use serde::{Deserialize, Serialize};

/// A planar pose: position in metres and heading in radians (counter-clockwise from the world x
/// axis), in f64. It maps points from the pose's own frame into the parent frame:
/// `p_world = pose.transform_point(p_local)`, which is the paper's eq. 1 with
/// `(x_r, y_r, φ_r)` the pose of the laser in the global frame.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Pose2(pub Isometry2<f64>);

impl Pose2 {
    /// The pose at `(x_m, y_m)` with heading `theta_rad`.
    #[inline]
    pub fn new(x_m: f64, y_m: f64, theta_rad: f64) -> Self {
        Self(Isometry2::new(Vector2::new(x_m, y_m), theta_rad))
    }

    /// The identity pose (origin, heading 0).
    #[inline]
    pub fn identity() -> Self {
        Self(Isometry2::identity())
    }

    /// x position, metres.
    #[inline]
    pub fn x(&self) -> f64 {
        self.0.translation.x
    }

    /// y position, metres.
    #[inline]
    pub fn y(&self) -> f64 {
        self.0.translation.y
    }

    /// Heading in radians, normalised to (−π, π].
    #[inline]
    pub fn theta(&self) -> f64 {
        self.0.rotation.angle()
    }

    /// Position as a point, metres.
    #[inline]
    pub fn position(&self) -> Point2<f64> {
        Point2::new(self.x(), self.y())
    }

    /// `self ∘ other`: first `other` (expressed in `self`'s frame), then `self`.
    /// With `self` the robot's pose in the world and `other` a motion in the robot frame,
    /// the result is the robot's pose after that motion.
    #[inline]
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        Pose2(self.0 * other.0)
    }

    /// The inverse pose: `p.compose(&p.inverse())` is the identity.
    #[inline]
    pub fn inverse(&self) -> Pose2 {
        Pose2(self.0.inverse())
    }

    /// The pose of `other` expressed in `self`'s frame: `self.compose(&self.between(other)) == other`.
    #[inline]
    pub fn between(&self, other: &Pose2) -> Pose2 {
        Pose2(self.0.inv_mul(&other.0))
    }

    /// Paper eq. 1: maps a point from this pose's frame (`ˢX, ˢY`) into the parent frame
    /// (`ᵐX, ᵐY`) by the rotation φ_r followed by the translation (x_r, y_r).
    #[inline]
    pub fn transform_point(&self, p: &Point2<f64>) -> Point2<f64> {
        self.0.transform_point(p)
    }

    /// The inverse of [`Pose2::transform_point`]: a parent-frame point in this pose's frame.
    #[inline]
    pub fn inverse_transform_point(&self, p: &Point2<f64>) -> Point2<f64> {
        self.0.inverse_transform_point(p)
    }

    /// Euclidean distance between the two positions, metres.
    #[inline]
    pub fn distance_m(&self, other: &Pose2) -> f64 {
        (self.0.translation.vector - other.0.translation.vector).norm()
    }

    /// Smallest absolute heading difference, radians in [0, π].
    #[inline]
    pub fn heading_error_rad(&self, other: &Pose2) -> f64 {
        self.between(other).theta().abs()
    }
}

impl std::ops::Mul for Pose2 {
    type Output = Pose2;
    fn mul(self, rhs: Pose2) -> Pose2 {
        self.compose(&rhs)
    }
}

impl std::fmt::Display for Pose2 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "x {:.4} m, y {:.4} m, θ {:.3}°",
            self.x(),
            self.y(),
            self.theta().to_degrees()
        )
    }
}

/// Serialised as `[x_m, y_m, theta_rad]`.
impl Serialize for Pose2 {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        [self.x(), self.y(), self.theta()].serialize(s)
    }
}

impl<'de> Deserialize<'de> for Pose2 {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let [x, y, t] = <[f64; 3]>::deserialize(d)?;
        Ok(Pose2::new(x, y, t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    fn pose() -> impl Strategy<Value = Pose2> {
        (-50.0..50.0f64, -50.0..50.0f64, -PI..PI).prop_map(|(x, y, t)| Pose2::new(x, y, t))
    }

    fn close(a: &Pose2, b: &Pose2) -> bool {
        a.distance_m(b) < 1e-9 && a.heading_error_rad(b) < 1e-9
    }

    proptest! {
        #[test]
        fn compose_with_inverse_is_identity(p in pose()) {
            prop_assert!(close(&p.compose(&p.inverse()), &Pose2::identity()));
            prop_assert!(close(&p.inverse().compose(&p), &Pose2::identity()));
        }

        #[test]
        fn between_round_trips(a in pose(), b in pose()) {
            prop_assert!(close(&a.compose(&a.between(&b)), &b));
        }

        #[test]
        fn compose_is_associative(a in pose(), b in pose(), c in pose()) {
            prop_assert!(close(&((a * b) * c), &(a * (b * c))));
        }

        #[test]
        fn transform_round_trips_and_matches_eq1(p in pose(), x in -10.0..10.0f64, y in -10.0..10.0f64) {
            let local = Point2::new(x, y);
            let world = p.transform_point(&local);
            let (s, c) = p.theta().sin_cos();
            // Eq. 1 written out.
            prop_assert!((world.x - (c * x - s * y + p.x())).abs() < 1e-9);
            prop_assert!((world.y - (s * x + c * y + p.y())).abs() < 1e-9);
            let back = p.inverse_transform_point(&world);
            prop_assert!((back - local).norm() < 1e-9);
            // Composition acts on points as successive transforms.
            let q = Pose2::new(0.3, -0.2, 0.7);
            let a = p.compose(&q).transform_point(&local);
            let b = p.transform_point(&q.transform_point(&local));
            prop_assert!((a - b).norm() < 1e-9);
        }
    }

    #[test]
    fn heading_is_normalised() {
        let p = Pose2::new(0.0, 0.0, 3.0 * PI / 2.0);
        assert!((p.theta() + PI / 2.0).abs() < 1e-12);
    }
}
