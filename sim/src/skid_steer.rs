//! Skid-steer kinematics: from wheel speeds to body velocity (Mandow et al. 2007).

use crate::config::RobotConfig;
use odoless_robot::WheelCmd;

/// The wheel state of a four-wheeled skid-steer robot. The two wheels on each side turn at one
/// speed. The body velocity follows the ICR model of Mandow et al. (2007) with symmetric
/// instantaneous centres of rotation: forward speed `v = (v_r + v_l)/2`, no lateral speed, and
/// yaw rate `ω = (v_r − v_l)/(χ·track)` — the slip factor χ ≥ 1 says how much the skidding
/// wheels lose of the turn a differential drive would make.
#[derive(Clone, Debug)]
pub struct SkidSteer {
    cfg: RobotConfig,
    /// Actual left wheel speed, m/s.
    pub left_mps: f64,
    /// Actual right wheel speed, m/s.
    pub right_mps: f64,
}

impl SkidSteer {
    /// Wheels at rest.
    pub fn new(cfg: &RobotConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            left_mps: 0.0,
            right_mps: 0.0,
        }
    }

    /// Moves the actual wheel speeds toward `cmd` for `dt_s`, respecting the speed and
    /// acceleration limits (each side independently).
    pub fn advance(&mut self, cmd: WheelCmd, dt_s: f64) {
        let vmax = self.cfg.max_wheel_speed_mps;
        let dv = self.cfg.max_wheel_accel_mps2 * dt_s;
        let ramp = |actual: f64, wanted: f64| {
            let wanted = if wanted.is_finite() {
                wanted.clamp(-vmax, vmax)
            } else {
                0.0
            };
            actual + (wanted - actual).clamp(-dv, dv)
        };
        self.left_mps = ramp(self.left_mps, cmd.left_mps);
        self.right_mps = ramp(self.right_mps, cmd.right_mps);
    }

    /// Forward speed, m/s, and yaw rate, rad/s, of the body.
    pub fn body_velocity(&self) -> (f64, f64) {
        let v = 0.5 * (self.right_mps + self.left_mps);
        let omega = (self.right_mps - self.left_mps) / (self.cfg.slip * self.cfg.track_m);
        (v, omega)
    }

    /// Wheel centres in the body frame, metres: front-left, rear-left, front-right, rear-right.
    pub fn wheel_positions_m(&self) -> [[f64; 2]; 4] {
        let (hx, hy) = (0.5 * self.cfg.wheelbase_m, 0.5 * self.cfg.track_m);
        [[hx, hy], [-hx, hy], [hx, -hy], [-hx, -hy]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_speed_and_acceleration() {
        let cfg = RobotConfig::default();
        let mut s = SkidSteer::new(&cfg);
        s.advance(WheelCmd::new(5.0, -5.0), 0.005);
        assert!((s.left_mps - 0.01).abs() < 1e-12);
        assert!((s.right_mps + 0.01).abs() < 1e-12);
        for _ in 0..1000 {
            s.advance(WheelCmd::new(5.0, -5.0), 0.005);
        }
        assert_eq!((s.left_mps, s.right_mps), (0.5, -0.5));
        s.advance(WheelCmd::new(f64::NAN, 0.0), 0.005);
        assert!(s.left_mps < 0.5);
    }

    #[test]
    fn turn_rate_follows_icr_model() {
        let cfg = RobotConfig::default();
        let mut s = SkidSteer::new(&cfg);
        s.left_mps = -0.2;
        s.right_mps = 0.2;
        let (v, w) = s.body_velocity();
        assert_eq!(v, 0.0);
        assert!((w - 0.4 / (1.5 * 0.14)).abs() < 1e-12);
    }
}
