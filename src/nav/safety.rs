//! The reactive safety layer (issue 15): the robot's footprint swept over the motion the wheels
//! are about to make, until it could have stopped, turns included, against what this scan shows
//! (its nearest returns too, which the SLAM map drops: the paper's 15 cm filter is for the map,
//! not for collisions) and the tracked movers where they will be meanwhile. It catches what the
//! plan cannot: an obstacle first seen up close, a mover coming from the side or a front
//! corner, a turn that would swing a corner into something.
//!
//! Everything is in the robot's frame at the scan: x forward, y left, the laser at the origin.

use crate::nav::movers::Mover;
use odoless_robot::nalgebra::{Point2, Vector2};

/// The rectangle the robot occupies, centred on the laser, and the room it keeps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footprint {
    /// Along x, m.
    pub length_m: f64,
    /// Along y, m.
    pub width_m: f64,
    /// Room kept around it, m (range noise, the scan's skew at speed).
    pub margin_m: f64,
}

impl Footprint {
    /// How far `p` lies outside the rectangle grown by the margin, m (negative inside): the
    /// larger of the two axis distances, which is all a "does it touch" test needs.
    fn outside_m(&self, p: Point2<f64>) -> f64 {
        let hx = 0.5 * self.length_m + self.margin_m;
        let hy = 0.5 * self.width_m + self.margin_m;
        (p.x.abs() - hx).max(p.y.abs() - hy)
    }

    /// The circumscribed radius of the grown rectangle, m.
    pub fn radius_m(&self) -> f64 {
        (0.5 * self.length_m + self.margin_m).hypot(0.5 * self.width_m + self.margin_m)
    }

    /// The distance between `p` and the grown rectangle, m (0 inside): for a disc.
    fn distance_m(&self, p: Point2<f64>) -> f64 {
        let hx = 0.5 * self.length_m + self.margin_m;
        let hy = 0.5 * self.width_m + self.margin_m;
        let dx = (p.x.abs() - hx).max(0.0);
        let dy = (p.y.abs() - hy).max(0.0);
        dx.hypot(dy)
    }
}

/// A body velocity: forward speed and yaw rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Twist {
    /// m/s, forward positive.
    pub v_mps: f64,
    /// rad/s, counter-clockwise positive.
    pub omega_radps: f64,
}

/// The robot's pose `t_s` into the motion `twist` (a circular arc), in the frame it starts in.
fn pose_after(twist: Twist, t_s: f64) -> (Point2<f64>, f64) {
    let th = twist.omega_radps * t_s;
    let p = if twist.omega_radps.abs() < 1e-9 {
        Point2::new(twist.v_mps * t_s, 0.0)
    } else {
        let r = twist.v_mps / twist.omega_radps;
        Point2::new(r * th.sin(), r * (1.0 - th.cos()))
    };
    (p, th)
}

/// `p` seen from the pose `(at, heading_rad)`.
fn seen_from(p: Point2<f64>, at: Point2<f64>, heading_rad: f64) -> Point2<f64> {
    let (s, c) = heading_rad.sin_cos();
    let d = p - at;
    Point2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
}

/// How long the footprint is swept for `twist`, s: until its fastest point (the centre, or a
/// corner in a turn) has moved `stop_distance_m`.
fn horizon_s(footprint: &Footprint, twist: Twist, stop_distance_m: f64) -> f64 {
    let speed = twist
        .v_mps
        .abs()
        .max(twist.omega_radps.abs() * footprint.radius_m());
    if speed < 1e-6 {
        0.0
    } else {
        stop_distance_m / speed
    }
}

/// Whether `twist`, kept until the robot's fastest point has moved `stop_distance_m`, brings
/// the footprint into one of `points` (returns of this scan, robot frame) or into a mover's
/// body where the mover will be by then (`movers`, robot frame). A point the footprint already
/// covers only counts if the motion goes deeper into it, so that the robot may always move away
/// from what touches it.
pub fn blocked(
    footprint: &Footprint,
    twist: Twist,
    stop_distance_m: f64,
    points: &[Point2<f64>],
    movers: &[Mover],
) -> bool {
    let horizon = horizon_s(footprint, twist, stop_distance_m);
    if horizon <= 0.0 {
        return false;
    }
    // Poses every centimetre of the fastest point's travel.
    let steps = (stop_distance_m / 0.01).ceil().max(1.0) as u32;
    let poses: Vec<(f64, Point2<f64>, f64)> = (1..=steps)
        .map(|k| {
            let t = horizon * f64::from(k) / f64::from(steps);
            let (at, th) = pose_after(twist, t);
            (t, at, th)
        })
        .collect();
    let into_point = |p: &Point2<f64>| {
        let now = footprint.outside_m(*p);
        poses.iter().any(|&(_, at, th)| {
            let later = footprint.outside_m(seen_from(*p, at, th));
            later < 0.0 && later < now - 1e-4
        })
    };
    let into_mover = |m: &Mover| {
        let now = footprint.distance_m(m.position) - m.radius_m;
        poses.iter().any(|&(t, at, th)| {
            let later = footprint.distance_m(seen_from(m.at(t), at, th)) - m.radius_m;
            later <= 0.0 && later < now - 1e-4
        })
    };
    // Only what lies within reach of the sweep can be hit.
    let reach = footprint.radius_m() + stop_distance_m;
    points
        .iter()
        .filter(|p| p.coords.norm() <= reach)
        .any(into_point)
        || movers
            .iter()
            .filter(|m| {
                m.position.coords.norm() <= reach + m.radius_m + m.velocity.norm() * horizon
            })
            .any(into_mover)
}

/// Moves `mover` (navigation frame) into the frame of the robot at `at`, heading `heading_rad`.
pub fn mover_seen_from(mover: &Mover, at: Point2<f64>, heading_rad: f64) -> Mover {
    let (s, c) = heading_rad.sin_cos();
    let v = mover.velocity;
    Mover {
        position: seen_from(mover.position, at, heading_rad),
        velocity: Vector2::new(c * v.x + s * v.y, -s * v.x + c * v.y),
        ..*mover
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FOOT: Footprint = Footprint {
        length_m: 0.20,
        width_m: 0.16,
        margin_m: 0.01,
    };
    const FORWARD: Twist = Twist {
        v_mps: 0.3,
        omega_radps: 0.0,
    };
    const TURN_LEFT: Twist = Twist {
        v_mps: 0.0,
        omega_radps: 1.0,
    };

    fn still(x: f64, y: f64) -> Mover {
        Mover {
            position: Point2::new(x, y),
            velocity: Vector2::zeros(),
            radius_m: 0.08,
            tracked_s: 10.0,
        }
    }

    /// Straight ahead within the stopping distance blocks driving on; beside the robot, behind
    /// it or beyond the stopping distance it does not.
    #[test]
    fn what_lies_ahead_within_the_stopping_distance_blocks_driving() {
        let ahead = [Point2::new(0.13, 0.0)];
        assert!(blocked(&FOOT, FORWARD, 0.04, &ahead, &[]));
        let front_corner = [Point2::new(0.13, 0.085)];
        assert!(blocked(&FOOT, FORWARD, 0.04, &front_corner, &[]));
        for p in [
            Point2::new(0.17, 0.0),
            Point2::new(0.0, 0.12),
            Point2::new(-0.13, 0.0),
        ] {
            assert!(!blocked(&FOOT, FORWARD, 0.04, &[p], &[]), "{p}");
        }
        // Backing away from it is allowed.
        let back = Twist {
            v_mps: -0.05,
            omega_radps: 0.0,
        };
        assert!(!blocked(&FOOT, back, 0.04, &ahead, &[]));
    }

    /// A turn in place swings the front-left corner forward-left and the back-right corner
    /// back-right: a post just beyond the front-left corner's side (which driving straight
    /// never touches) blocks a left turn, not a right one.
    #[test]
    fn a_turn_that_swings_a_corner_into_something_is_blocked() {
        let post = [Point2::new(0.085, 0.098)];
        assert!(!blocked(&FOOT, FORWARD, 0.04, &post, &[]));
        assert!(blocked(&FOOT, TURN_LEFT, 0.04, &post, &[]));
        let turn_right = Twist {
            v_mps: 0.0,
            omega_radps: -1.0,
        };
        assert!(!blocked(&FOOT, turn_right, 0.04, &post, &[]));
    }

    /// A mover coming at the robot's side is not in the sweep now, but will be by the time the
    /// robot could stop: driving on is blocked. The same mover walking away is not.
    #[test]
    fn a_mover_that_will_be_in_the_way_blocks_the_motion() {
        let mut m = still(0.1, -0.2);
        m.velocity = Vector2::new(0.0, 0.4);
        assert!(!blocked(&FOOT, FORWARD, 0.04, &[], &[still(0.1, -0.2)]));
        assert!(blocked(&FOOT, FORWARD, 0.04, &[], &[m]));
        m.velocity = Vector2::new(0.0, -0.4);
        assert!(!blocked(&FOOT, FORWARD, 0.04, &[], &[m]));
        // Standing still, nothing is swept.
        let stop = Twist {
            v_mps: 0.0,
            omega_radps: 0.0,
        };
        assert!(!blocked(
            &FOOT,
            stop,
            0.04,
            &[Point2::new(0.105, 0.0)],
            &[m]
        ));
    }

    #[test]
    fn movers_are_moved_into_the_robots_frame() {
        let mut m = still(1.0, 2.0);
        m.velocity = Vector2::new(0.0, 0.2);
        let seen = mover_seen_from(&m, Point2::new(1.0, 1.0), std::f64::consts::FRAC_PI_2);
        assert!((seen.position - Point2::new(1.0, 0.0)).norm() < 1e-12);
        assert!((seen.velocity - Vector2::new(0.2, 0.0)).norm() < 1e-12);
    }
}
