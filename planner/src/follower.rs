//! Following a planned path with a skid-steer robot: pure pursuit with turn-in-place.
//!
//! The follower knows the robot's kinematics (track, slip factor χ, wheel speed and acceleration
//! limits) and the path; it turns the estimated pose into wheel speeds. It reads no clock: the
//! time step comes with each call (one scan period in the loop).

use odoless_robot::nalgebra::Point2;
use odoless_robot::{Pose2, WheelCmd};
use serde::{Deserialize, Serialize};

/// Parameters of the path follower.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FollowerParams {
    /// Pure-pursuit look-ahead distance along the path, metres. Default 0.15.
    pub lookahead_m: f64,
    /// Cruise speed of the robot centre, m/s. Default 0.3.
    pub max_speed_mps: f64,
    /// Yaw-rate limit, rad/s. Default 1.0.
    pub max_turn_rate_radps: f64,
    /// Heading error above which the robot stops and turns in place, radians. Default 0.6.
    pub turn_in_place_rad: f64,
    /// Heading error below which a turn in place ends, radians. Default 0.25.
    pub turn_done_rad: f64,
    /// Proportional gain of the turn in place, (rad/s) per rad. Default 2.5.
    pub turn_gain: f64,
    /// Distance to the goal inside which the speed ramps down, metres. Default 0.25.
    pub slow_radius_m: f64,
    /// Clearance (distance from the robot centre to the nearest obstacle) below which the
    /// speed ramps down, metres. Default 0.22.
    pub slow_clearance_m: f64,
    /// Lowest forward speed while driving (not turning in place), m/s. Default 0.05.
    pub min_speed_mps: f64,
}

impl Default for FollowerParams {
    fn default() -> Self {
        Self {
            lookahead_m: 0.15,
            max_speed_mps: 0.3,
            max_turn_rate_radps: 1.0,
            turn_in_place_rad: 0.6,
            turn_done_rad: 0.25,
            turn_gain: 2.5,
            slow_radius_m: 0.25,
            slow_clearance_m: 0.22,
            min_speed_mps: 0.05,
        }
    }
}

impl FollowerParams {
    /// Rejects values that cannot work, naming the field.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("follower.lookahead_m", self.lookahead_m),
            ("follower.max_speed_mps", self.max_speed_mps),
            ("follower.max_turn_rate_radps", self.max_turn_rate_radps),
            ("follower.turn_in_place_rad", self.turn_in_place_rad),
            ("follower.turn_done_rad", self.turn_done_rad),
            ("follower.turn_gain", self.turn_gain),
            ("follower.slow_radius_m", self.slow_radius_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be positive, got {v}"));
            }
        }
        if self.turn_done_rad > self.turn_in_place_rad {
            return Err("follower.turn_done_rad must not exceed follower.turn_in_place_rad".into());
        }
        if !(0.0..=self.max_speed_mps).contains(&self.min_speed_mps) {
            return Err("follower.min_speed_mps must lie in [0, max_speed_mps]".into());
        }
        if self.slow_clearance_m.is_nan() || self.slow_clearance_m < 0.0 {
            return Err("follower.slow_clearance_m must not be negative".into());
        }
        Ok(())
    }
}

/// What the follower needs to know of the robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SkidSteerLimits {
    /// Wheel track, metres.
    pub track_m: f64,
    /// Skid-steer slip factor χ ≥ 1: ω = (v_r − v_l)/(χ·track).
    pub slip: f64,
    /// Wheel speed limit, m/s.
    pub max_wheel_speed_mps: f64,
    /// Wheel acceleration limit, m/s².
    pub max_wheel_accel_mps2: f64,
}

impl SkidSteerLimits {
    /// Wheel speeds for a body velocity `(v, ω)`, scaled down together (keeping the curvature)
    /// when a wheel would exceed its limit.
    pub fn wheels_for(&self, v_mps: f64, omega_radps: f64) -> WheelCmd {
        let half = 0.5 * omega_radps * self.slip * self.track_m;
        let (l, r) = (v_mps - half, v_mps + half);
        let biggest = l.abs().max(r.abs());
        let k = if biggest > self.max_wheel_speed_mps {
            self.max_wheel_speed_mps / biggest
        } else {
            1.0
        };
        WheelCmd::new(l * k, r * k)
    }
}

/// What one step of the follower decided.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FollowStep {
    /// The wheel command.
    pub cmd: WheelCmd,
    /// The robot is within the goal tolerance of the path's last point.
    pub at_goal: bool,
    /// The robot is turning in place.
    pub turning_in_place: bool,
    /// Distance to the path's end, metres.
    pub remaining_m: f64,
}

/// Pure pursuit with turn-in-place for a skid-steer robot. Keeps the progress along the path so
/// that the look-ahead point never moves backwards.
#[derive(Clone, Debug)]
pub struct Follower {
    params: FollowerParams,
    limits: SkidSteerLimits,
    last: WheelCmd,
    progress: usize,
    turning: bool,
}

impl Follower {
    /// A follower at rest.
    pub fn new(params: FollowerParams, limits: SkidSteerLimits) -> Self {
        Self {
            params,
            limits,
            last: WheelCmd::STOP,
            progress: 0,
            turning: false,
        }
    }

    /// Index of the path segment the robot was last projected onto.
    pub fn progress(&self) -> usize {
        self.progress
    }

    /// Forgets the progress along the path (call after replanning).
    pub fn reset_path(&mut self) {
        self.progress = 0;
    }

    /// Tells the follower the robot was stopped (so the acceleration ramp starts from zero).
    pub fn stopped(&mut self) {
        self.last = WheelCmd::STOP;
        self.turning = false;
    }

    /// One control step: the wheel command that moves the robot at `pose` along `path`, whose
    /// last point is the goal (`goal_tolerance_m`); `clearance_m` is the distance from the robot
    /// centre to the nearest known obstacle, `dt_s` the time until the next step.
    pub fn step(
        &mut self,
        pose: &Pose2,
        path: &[Point2<f64>],
        goal_tolerance_m: f64,
        clearance_m: f64,
        dt_s: f64,
    ) -> FollowStep {
        let Some(goal) = path.last().copied() else {
            return self.finish(WheelCmd::STOP, true, false, 0.0, dt_s);
        };
        let here = pose.position();
        let to_goal = (goal - here).norm();
        if to_goal <= goal_tolerance_m {
            return self.finish(WheelCmd::STOP, true, false, to_goal, dt_s);
        }
        let (target, remaining) = self.lookahead(here, path);
        let local = pose.inverse_transform_point(&target);
        let alpha = local.y.atan2(local.x);
        let p = &self.params;
        if alpha.abs() > p.turn_in_place_rad || (self.turning && alpha.abs() > p.turn_done_rad) {
            self.turning = true;
            let omega = (p.turn_gain * alpha).clamp(-p.max_turn_rate_radps, p.max_turn_rate_radps);
            let cmd = self.limits.wheels_for(0.0, omega);
            return self.finish(cmd, false, true, remaining, dt_s);
        }
        self.turning = false;
        // Speed: cruise, ramped down near the goal and near obstacles, and slower in tight turns.
        let goal_scale = (remaining / p.slow_radius_m).min(1.0);
        let clear_scale = if p.slow_clearance_m > 0.0 {
            (clearance_m / p.slow_clearance_m).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let turn_scale = 1.0 - 0.5 * (alpha.abs() / p.turn_in_place_rad).min(1.0);
        let v = (p.max_speed_mps * goal_scale.min(clear_scale) * turn_scale)
            .max(p.min_speed_mps)
            .min(p.max_speed_mps);
        // Pure pursuit: the arc through the look-ahead point has curvature 2·sin α / L.
        let l = local.coords.norm().max(1e-6);
        let mut omega = v * 2.0 * alpha.sin() / l;
        let mut v = v;
        if omega.abs() > p.max_turn_rate_radps {
            let k = p.max_turn_rate_radps / omega.abs();
            omega *= k;
            v *= k;
        }
        let cmd = self.limits.wheels_for(v, omega);
        self.finish(cmd, false, false, remaining, dt_s)
    }

    /// The look-ahead point and the remaining path length from the robot's projection onto the
    /// path (searching forward from the last progress only).
    fn lookahead(&mut self, here: Point2<f64>, path: &[Point2<f64>]) -> (Point2<f64>, f64) {
        if path.len() == 1 {
            return (path[0], (path[0] - here).norm());
        }
        let last_seg = path.len() - 2;
        let mut best = (f64::INFINITY, self.progress.min(last_seg), 0.0);
        for i in self.progress.min(last_seg)..=last_seg {
            let (a, b) = (path[i], path[i + 1]);
            let ab = b - a;
            let len2 = ab.norm_squared();
            let u = if len2 > 0.0 {
                ((here - a).dot(&ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let d = (a + ab * u - here).norm();
            if d < best.0 {
                best = (d, i, u);
            }
        }
        let (_, seg, u) = best;
        self.progress = seg;
        // Walk lookahead_m along the path from the projection.
        let mut left = self.params.lookahead_m;
        let mut point = path[seg] + (path[seg + 1] - path[seg]) * u;
        let mut remaining = (path[seg + 1] - point).norm();
        let mut target = None;
        for i in seg..=last_seg {
            let end = path[i + 1];
            let d = (end - point).norm();
            if target.is_none() {
                if d >= left {
                    target = Some(point + (end - point) * (left / d.max(1e-12)));
                } else {
                    left -= d;
                }
            }
            if i > seg {
                remaining += (path[i + 1] - path[i]).norm();
            }
            point = end;
        }
        (target.unwrap_or(path[path.len() - 1]), remaining)
    }

    /// Applies the wheel acceleration limit against the last command.
    fn finish(
        &mut self,
        cmd: WheelCmd,
        at_goal: bool,
        turning_in_place: bool,
        remaining_m: f64,
        dt_s: f64,
    ) -> FollowStep {
        let dv = self.limits.max_wheel_accel_mps2 * dt_s.max(0.0);
        let ramp = |last: f64, want: f64| last + (want - last).clamp(-dv, dv);
        let cmd = WheelCmd::new(
            ramp(self.last.left_mps, cmd.left_mps),
            ramp(self.last.right_mps, cmd.right_mps),
        );
        self.last = cmd;
        FollowStep {
            cmd,
            at_goal,
            turning_in_place,
            remaining_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> SkidSteerLimits {
        SkidSteerLimits {
            track_m: 0.14,
            slip: 1.5,
            max_wheel_speed_mps: 0.5,
            max_wheel_accel_mps2: 2.0,
        }
    }

    /// Integrates the skid-steer model for `dt`.
    fn drive(p: &Pose2, cmd: WheelCmd, l: &SkidSteerLimits, dt: f64) -> Pose2 {
        let v = 0.5 * (cmd.left_mps + cmd.right_mps);
        let w = (cmd.right_mps - cmd.left_mps) / (l.slip * l.track_m);
        p.compose(&Pose2::new(v * dt, 0.0, w * dt))
    }

    fn run(path: &[Point2<f64>], start: Pose2) -> (Pose2, usize, f64) {
        let l = limits();
        let mut f = Follower::new(FollowerParams::default(), l);
        let mut pose = start;
        let mut max_dev: f64 = 0.0;
        for k in 0..4000 {
            let s = f.step(&pose, path, 0.03, 1.0, 0.025);
            if s.at_goal {
                return (pose, k, max_dev);
            }
            assert!(s.cmd.left_mps.abs() <= 0.5 + 1e-9 && s.cmd.right_mps.abs() <= 0.5 + 1e-9);
            pose = drive(&pose, s.cmd, &l, 0.025);
            let dev = path
                .windows(2)
                .map(|w| {
                    let ab = w[1] - w[0];
                    let u = ((pose.position() - w[0]).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                    (w[0] + ab * u - pose.position()).norm()
                })
                .fold(f64::INFINITY, f64::min);
            max_dev = max_dev.max(dev);
        }
        panic!("goal not reached, ended at {pose}");
    }

    #[test]
    fn reaches_the_end_of_an_l_shaped_path() {
        let path = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
        ];
        let (end, steps, dev) = run(&path, Pose2::new(0.0, 0.0, 0.0));
        assert!(end.distance_m(&Pose2::new(1.0, 1.0, 0.0)) <= 0.03);
        assert!(dev < 0.08, "left the path by {dev} m");
        assert!(steps < 600, "{steps} steps");
    }

    #[test]
    fn turns_in_place_when_facing_away() {
        let l = limits();
        let mut f = Follower::new(FollowerParams::default(), l);
        let path = [Point2::new(0.0, 0.0), Point2::new(-1.0, 0.0)];
        let mut s = f.step(&Pose2::identity(), &path, 0.03, 1.0, 0.025);
        for _ in 0..20 {
            s = f.step(&Pose2::identity(), &path, 0.03, 1.0, 0.025);
        }
        assert!(s.turning_in_place);
        assert!((s.cmd.left_mps + s.cmd.right_mps).abs() < 1e-9);
        let w = (s.cmd.right_mps - s.cmd.left_mps) / (l.slip * l.track_m);
        assert!((w.abs() - 1.0).abs() < 1e-9, "ω = {w}");
    }

    #[test]
    fn respects_the_acceleration_limit() {
        let l = limits();
        let mut f = Follower::new(FollowerParams::default(), l);
        let path = [Point2::new(0.0, 0.0), Point2::new(2.0, 0.0)];
        let s = f.step(&Pose2::identity(), &path, 0.03, 1.0, 0.025);
        assert!(s.cmd.left_mps <= 2.0 * 0.025 + 1e-12);
    }

    #[test]
    fn slows_down_near_obstacles() {
        let l = limits();
        let path = [Point2::new(0.0, 0.0), Point2::new(2.0, 0.0)];
        let speed = |clearance: f64| {
            let mut f = Follower::new(FollowerParams::default(), l);
            let mut s = f.step(&Pose2::identity(), &path, 0.03, clearance, 0.025);
            for _ in 0..40 {
                s = f.step(&Pose2::identity(), &path, 0.03, clearance, 0.025);
            }
            0.5 * (s.cmd.left_mps + s.cmd.right_mps)
        };
        assert!(speed(0.05) < 0.5 * speed(1.0));
    }
}
