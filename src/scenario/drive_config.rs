//! The configuration file of `odoless drive` (`robot.toml`): a scenario's parameter sections
//! without the world, plus the devices'. `odoless drive` reads it; `odoless sim robot` reads
//! its motor calibration, so that the simulated controller turns duties back into the wheel
//! speeds the real one would.

use crate::nav::{NavConfig, NavParams};
use crate::scenario::ScenarioError;
use odoless_hw::{RoboClawParams, UtmParams};
use odoless_planner::PlannerParams;
use odoless_planner::follower::{FollowerParams, SkidSteerLimits};
use odoless_robot::Pose2;
use odoless_robot::nalgebra::Point2;
use odoless_slam::SlamParams;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Half the side of the default `nav.area_m`: a square of ±5 m around the start.
pub const DEFAULT_AREA_HALF_M: f64 = 5.0;

/// The robot's kinematics as the loop needs them (the simulator's `RobotConfig` without its
/// physics-only wheelbase). Defaults: the simulated robot's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotParams {
    /// Start pose `[x_m, y_m, heading_deg]` of the laser in the map frame. Default `[0, 0, 0]`
    /// (the map frame is where the robot starts); `--start` overrides it.
    pub start: [f64; 3],
    /// Footprint `[length along heading, width]`, metres. Default `[0.20, 0.16]`.
    pub footprint_m: [f64; 2],
    /// Distance between the left and right wheel centre lines, metres. Default 0.14.
    pub track_m: f64,
    /// Skid-steer slip factor χ ≥ 1 in ω = (v_r − v_l)/(χ·track). Default 1.5.
    pub slip: f64,
    /// Wheel speed limit, m/s. Default 0.5.
    pub max_wheel_speed_mps: f64,
    /// Wheel acceleration limit, m/s². Default 2.0.
    pub max_wheel_accel_mps2: f64,
}

impl Default for RobotParams {
    fn default() -> Self {
        let r = odoless_sim::RobotConfig::default();
        Self {
            start: [0.0, 0.0, 0.0],
            footprint_m: r.footprint_m,
            track_m: r.track_m,
            slip: r.slip,
            max_wheel_speed_mps: r.max_wheel_speed_mps,
            max_wheel_accel_mps2: r.max_wheel_accel_mps2,
        }
    }
}

impl RobotParams {
    /// Rejects nonsense, naming the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.start.iter().any(|v| !v.is_finite()) {
            return Err("robot.start must be finite".into());
        }
        for (name, v) in [
            ("robot.footprint_m[0]", self.footprint_m[0]),
            ("robot.footprint_m[1]", self.footprint_m[1]),
            ("robot.track_m", self.track_m),
            ("robot.max_wheel_speed_mps", self.max_wheel_speed_mps),
            ("robot.max_wheel_accel_mps2", self.max_wheel_accel_mps2),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be positive, got {v}"));
            }
        }
        if !(self.slip.is_finite() && self.slip >= 1.0) {
            return Err(format!("robot.slip must be at least 1, got {}", self.slip));
        }
        Ok(())
    }
}

/// The configuration file of `odoless drive`: the scenario's parameter sections without the
/// world, plus the devices'. Every section and key is optional.
///
/// `nav.area_m` (the extent of the occupancy matrix) defaults to a square of ±5 m around the
/// start; `time_limit_s` (default 120, as in a scenario) bounds the run in sensor time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriveConfig {
    /// Sensor time after which the run ends `timeout`, seconds. Default 120.
    pub time_limit_s: f64,
    /// The robot's kinematics and start pose.
    pub robot: RobotParams,
    /// SLAM parameters.
    pub slam: SlamParams,
    /// Occupancy matrix and planner parameters.
    pub planner: PlannerParams,
    /// Path follower parameters.
    pub follower: FollowerParams,
    /// Loop parameters.
    pub nav: NavParams,
    /// The RoboClaw: address, channels, wheel-speed calibration, watchdog.
    pub motors: RoboClawParams,
    /// The UTM-30LX driver: timeouts, intensities, clock pairing.
    pub utm: UtmParams,
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            time_limit_s: 120.0,
            robot: RobotParams::default(),
            slam: SlamParams::default(),
            planner: PlannerParams::default(),
            follower: FollowerParams::default(),
            nav: NavParams::default(),
            motors: RoboClawParams::default(),
            utm: UtmParams::default(),
        }
    }
}

impl DriveConfig {
    /// Reads a configuration file.
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        Self::from_toml(&crate::scenario::read_text(path)?, path)
    }

    /// Parses and validates configuration text; errors name `path`, the line and the key.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let cfg: DriveConfig = crate::scenario::parse_toml(text, path)?;
        cfg.validate().map_err(|message| ScenarioError::Invalid {
            path: path.to_path_buf(),
            message,
        })?;
        Ok(cfg)
    }

    /// Rejects impossible values, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        self.robot.validate()?;
        self.slam.validate().map_err(|e| format!("slam: {e}"))?;
        self.planner
            .validate()
            .map_err(|e| format!("planner: {e}"))?;
        self.follower.validate()?;
        self.motors.validate()?;
        self.utm.validate()?;
        self.nav.validate()?;
        if !(self.time_limit_s.is_finite() && self.time_limit_s > 0.0) {
            return Err(format!(
                "time_limit_s must be positive, got {}",
                self.time_limit_s
            ));
        }
        if let Some(a) = self.nav.area_m {
            crate::nav::check_area(a, self.slam.resolution_m)?;
        }
        Ok(())
    }

    /// The effective configuration: `start` applied, `nav.area_m` set (±5 m around the start
    /// by default). Goals must lie inside the area.
    pub fn resolve(mut self, start: Option<[f64; 3]>, goals: &[[f64; 2]]) -> Result<Self, String> {
        if let Some(s) = start {
            self.robot.start = s;
        }
        let [x, y, _] = self.robot.start;
        let h = DEFAULT_AREA_HALF_M;
        let area = *self.nav.area_m.get_or_insert([x - h, y - h, x + h, y + h]);
        self.validate()?;
        let inside = |p: [f64; 2]| {
            (area[0]..=area[2]).contains(&p[0]) && (area[1]..=area[3]).contains(&p[1])
        };
        if !inside([x, y]) {
            return Err(format!(
                "the start ({x}, {y}) lies outside nav.area_m {area:?}"
            ));
        }
        for (i, g) in goals.iter().enumerate() {
            if !inside(*g) {
                return Err(format!(
                    "goal {} ({}, {}) lies outside nav.area_m {area:?}",
                    i + 1,
                    g[0],
                    g[1]
                ));
            }
        }
        Ok(self)
    }

    /// The loop's configuration for these goals.
    pub fn nav_config(&self, goals: &[[f64; 2]]) -> NavConfig {
        let r = &self.robot;
        NavConfig {
            nav: self.nav.clone(),
            slam: self.slam.clone(),
            planner: self.planner.clone(),
            follower: self.follower.clone(),
            limits: SkidSteerLimits {
                track_m: r.track_m,
                slip: r.slip,
                max_wheel_speed_mps: r.max_wheel_speed_mps,
                max_wheel_accel_mps2: r.max_wheel_accel_mps2,
            },
            footprint_m: r.footprint_m,
            time_limit_s: self.time_limit_s,
            start: Pose2::new(r.start[0], r.start[1], r.start[2].to_radians()),
            goals: goals
                .iter()
                .map(|g| (Point2::new(g[0], g[1]), self.nav.goal_tolerance_m))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_errors_name_file_line_and_key() {
        let path = Path::new("robot.toml");
        let e = DriveConfig::from_toml(
            "[nav]\ngoal_tolerance_m = 0.1\n\n[motors]\nspeed = 3\n",
            path,
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("robot.toml:5:"), "{e}");
        assert!(e.contains("speed"), "{e}");
        let e = DriveConfig::from_toml("[motors]\naddress = 3\n", path)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("robot.toml") && e.contains("motors.address"),
            "{e}"
        );
        let e = DriveConfig::from_toml("[robot]\nslip = 0.5\n", path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("robot.slip"), "{e}");
    }

    #[test]
    fn the_default_area_is_a_square_around_the_start() {
        let cfg = DriveConfig::default()
            .resolve(Some([1.0, 2.0, 90.0]), &[[3.0, 4.0]])
            .unwrap();
        assert_eq!(cfg.nav.area_m, Some([-4.0, -3.0, 6.0, 7.0]));
        assert_eq!(cfg.robot.start, [1.0, 2.0, 90.0]);
        let nc = cfg.nav_config(&[[3.0, 4.0]]);
        assert_eq!(nc.goals, vec![(Point2::new(3.0, 4.0), 0.05)]);
        assert!((nc.start.theta() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let e = DriveConfig::default()
            .resolve(None, &[[9.0, 0.0]])
            .unwrap_err();
        assert!(e.contains("goal 1 (9, 0) lies outside nav.area_m"), "{e}");
    }

    #[test]
    fn the_effective_config_round_trips_through_toml() {
        let cfg = DriveConfig::default().resolve(None, &[]).unwrap();
        let text = toml::to_string(&cfg).unwrap();
        assert_eq!(
            DriveConfig::from_toml(&text, Path::new("c.toml")).unwrap(),
            cfg
        );
    }
}
