//! Scenario files: the world, the robot, the laser, the goals and the seed of one run.
//!
//! A scenario is TOML read with serde; every table rejects unknown keys, and every error names
//! the file, the line and column, and the offending key. Schema (all lengths in metres, angles
//! in degrees where the key says `_deg`):
//!
//! ```toml
//! name = "paper-arena"             # required
//! description = "…"
//! seed = 1                         # default 0
//! time_limit_s = 120.0             # default 120
//! [world.arena]                    # required; width_m, height_m, wall_thickness_m
//! [[world.objects]]                # shape = "box" | "cylinder" | "polygon"
//! shape = "box"
//! center_m = [0.5, 1.0]
//! size_m = [0.3, 0.2]
//! angle_deg = 0.0
//! [robot]                          # start = [x_m, y_m, heading_deg], footprint_m, track_m, slip, …
//! [laser]                          # noise model; [laser.spec] the PP values
//! [physics]                        # rate_hz
//! [[goals]]
//! position_m = [1.0, 1.8]
//! ```

use odoless_sim::{LaserConfig, PhysicsConfig, RobotConfig, SimConfig, WorldConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One goal of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Goal {
    /// Goal position, metres.
    pub position_m: [f64; 2],
    /// How close the robot centre must come, metres. Default: the navigation default.
    #[serde(default)]
    pub tolerance_m: Option<f64>,
}

/// A scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, used in reports.
    pub name: String,
    /// What the scenario is for.
    #[serde(default)]
    pub description: String,
    /// Seed of every random stream in the run.
    #[serde(default)]
    pub seed: u64,
    /// Simulated time limit, seconds. Default 120.
    #[serde(default = "default_time_limit_s")]
    pub time_limit_s: f64,
    /// The arena and its objects.
    pub world: WorldConfig,
    /// The robot.
    #[serde(default)]
    pub robot: RobotConfig,
    /// The laser model.
    #[serde(default)]
    pub laser: LaserConfig,
    /// Physics settings.
    #[serde(default)]
    pub physics: PhysicsConfig,
    /// Goals, visited in order.
    #[serde(default)]
    pub goals: Vec<Goal>,
}

fn default_time_limit_s() -> f64 {
    120.0
}

/// Why a scenario could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not fit the schema.
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line of the offending key or value.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong, naming the key.
        message: String,
    },
    /// The values are well-formed but impossible.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the key.
        message: String,
    },
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// Parses and validates scenario text; `path` is used in error messages.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| {
            let (line, column) = e
                .span()
                .map(|s| line_column(text, s.start))
                .unwrap_or((1, 1));
            ScenarioError::Parse {
                path: path.to_path_buf(),
                line,
                column,
                message: e.message().trim().to_string(),
            }
        })?;
        scenario
            .validate()
            .map_err(|message| ScenarioError::Invalid {
                path: path.to_path_buf(),
                message,
            })?;
        Ok(scenario)
    }

    /// Rejects impossible values, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        self.sim_config().validate()?;
        if !(self.time_limit_s.is_finite() && self.time_limit_s > 0.0) {
            return Err(format!(
                "time_limit_s must be positive, got {}",
                self.time_limit_s
            ));
        }
        let a = &self.world.arena;
        for (i, g) in self.goals.iter().enumerate() {
            let [x, y] = g.position_m;
            if !(0.0..=a.width_m).contains(&x) || !(0.0..=a.height_m).contains(&y) {
                return Err(format!(
                    "goals[{i}].position_m [{x}, {y}] lies outside the arena"
                ));
            }
        }
        Ok(())
    }

    /// The simulator's part of the scenario.
    pub fn sim_config(&self) -> SimConfig {
        SimConfig {
            world: self.world.clone(),
            robot: self.robot.clone(),
            laser: self.laser.clone(),
            physics: self.physics.clone(),
        }
    }
}

/// 1-based line and column of byte offset `at` in `text`.
fn line_column(text: &str, at: usize) -> (usize, usize) {
    let before = &text[..at.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before
        .rfind('\n')
        .map_or(before.len(), |i| before.len() - i - 1)
        + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_column_counts_from_one() {
        assert_eq!(line_column("ab\ncd", 0), (1, 1));
        assert_eq!(line_column("ab\ncd", 4), (2, 2));
    }
}
