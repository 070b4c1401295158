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
//! reflectivity = 1.0               # any object, mover or [world.arena]: how strongly it returns
//!                                  # the laser (1 = a painted wall; in (0, 20]), default 1
//!                                  # "polygon": points_m = [[x, y], …] round the outline,
//!                                  # convex or not (an outline that crosses itself is an error)
//! [[world.movers]]                 # a cylinder on a path: radius_m, waypoints_m, speed_mps,
//!                                  # start_delay_s, back_and_forth, waits_s (one per waypoint),
//!                                  # appear_s, disappear_s (absent before and after)
//! [robot]                          # start = [x_m, y_m, heading_deg], footprint_m, track_m, slip, …
//! [laser]                          # noise model; [laser.spec] the PP values
//! [physics]                        # rate_hz
//! [clutter]                        # optional: objects placed by seed (count, sizes, gaps)
//! [slam]                           # odoless_slam::SlamParams (paper mode: see slam docs)
//! [planner]                        # odoless_planner::PlannerParams
//! [follower]                       # odoless_planner::follower::FollowerParams
//! [nav]                            # odoless::nav::NavParams
//! [[goals]]
//! position_m = [1.0, 1.8]
//! [expect]                         # what must hold at the end (see `Expectations`)
//! outcome = "reached"
//! max_ate_rmse_m = 0.01
//! ```
//!
//! `odoless run --set key=value` overrides any key by its dotted path (`slam.window_linear_m`).

pub mod drive_config;
pub mod html;
pub mod report;
pub mod run;

use crate::nav::{NavParams, Outcome};
use odoless_planner::PlannerParams;
use odoless_planner::follower::FollowerParams;
use odoless_sim::{
    LaserConfig, ObjectConfig, PhysicsConfig, RobotConfig, Sim, SimConfig, WorldConfig,
};
use odoless_slam::SlamParams;
use rand::{Rng, SeedableRng};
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
    /// Objects placed by seed, added to `world.objects`.
    #[serde(default)]
    pub clutter: Option<ClutterConfig>,
    /// SLAM parameters.
    #[serde(default)]
    pub slam: SlamParams,
    /// Occupancy matrix and planner parameters.
    #[serde(default)]
    pub planner: PlannerParams,
    /// Path follower parameters.
    #[serde(default)]
    pub follower: FollowerParams,
    /// Loop parameters.
    #[serde(default)]
    pub nav: NavParams,
    /// Goals, visited in order.
    #[serde(default)]
    pub goals: Vec<Goal>,
    /// What must hold at the end of the run.
    #[serde(default)]
    pub expect: Expectations,
}

/// What a run of the scenario must show. A scenario that cannot hold its expectations yet
/// keeps them and says so in `known_failure`; it is reported, not deleted or loosened.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Expectations {
    /// The outcome. Default `reached`.
    pub outcome: Outcome,
    /// Goals reached; default: all of them when the outcome is `reached`.
    pub goals_reached: Option<usize>,
    /// Contacts with obstacles allowed. Default 0.
    pub max_collisions: u64,
    /// Bound on the SLAM's absolute trajectory error (RMSE), metres. Default 0.03.
    pub max_ate_rmse_m: Option<f64>,
    /// Bound on the heading error (RMSE), degrees. Default none.
    pub max_heading_rmse_deg: Option<f64>,
    /// Smallest distance between the robot's footprint and any obstacle, metres. Default none.
    pub min_clearance_m: Option<f64>,
    /// Replans that must have happened. Default 0.
    pub min_replans: u64,
    /// The run must end within this much simulated time, seconds. Default none.
    pub max_sim_time_s: Option<f64>,
    /// When set, the scenario is a known failure: the reason, reported with the result.
    pub known_failure: Option<String>,
}

impl Default for Expectations {
    fn default() -> Self {
        Self {
            outcome: Outcome::Reached,
            goals_reached: None,
            max_collisions: 0,
            max_ate_rmse_m: Some(0.03),
            max_heading_rmse_deg: None,
            min_clearance_m: None,
            min_replans: 0,
            max_sim_time_s: None,
            known_failure: None,
        }
    }
}

/// Objects scattered by seed: cylinders and boxes inside the arena, each at least `min_gap_m`
/// from the others (so the passages between them stay wider than the safety zone) and at least
/// `keep_clear_m` from the start and every goal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClutterConfig {
    /// Number of objects. Default 10.
    pub count: usize,
    /// Seed of the placement (independent of the run's seed). Default 0.
    pub seed: u64,
    /// Smallest and largest object radius (half the box side), metres. Default [0.04, 0.1].
    pub size_m: [f64; 2],
    /// Smallest distance between two objects' surfaces, metres. Default 0.4.
    pub min_gap_m: f64,
    /// Smallest distance from an object's surface to the start and to each goal, metres.
    /// Default 0.3.
    pub keep_clear_m: f64,
    /// Smallest distance from an object's surface to the walls, metres. Default 0.05.
    pub wall_gap_m: f64,
}

impl Default for ClutterConfig {
    fn default() -> Self {
        Self {
            count: 10,
            seed: 0,
            size_m: [0.04, 0.1],
            min_gap_m: 0.4,
            keep_clear_m: 0.3,
            wall_gap_m: 0.05,
        }
    }
}

impl ClutterConfig {
    /// Rejects sizes and gaps that cannot be meant, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        let [lo, hi] = self.size_m;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
            return Err(format!(
                "clutter.size_m must be [smallest, largest] with 0 < smallest <= largest, got [{lo}, {hi}]"
            ));
        }
        if self.count > MAX_CLUTTER {
            return Err(format!(
                "clutter.count must be at most {MAX_CLUTTER}, got {}",
                self.count
            ));
        }
        for (key, v) in [
            ("clutter.min_gap_m", self.min_gap_m),
            ("clutter.keep_clear_m", self.keep_clear_m),
            ("clutter.wall_gap_m", self.wall_gap_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{key} must be zero or positive, got {v}"));
            }
        }
        Ok(())
    }
}

/// The most clutter objects a scenario may ask for (each is placed by up to 2000 tries).
pub const MAX_CLUTTER: usize = 10_000;

/// The paper's arena, `scenarios/paper-arena.toml`, built into the program: the benchmarks'
/// default scenario, so that they run from any folder.
pub const PAPER_ARENA_TOML: &str = include_str!("../../scenarios/paper-arena.toml");

/// The name the built-in paper arena goes by in messages.
pub const PAPER_ARENA_NAME: &str = "paper-arena (built in)";

/// The 8 m room of `odoless bench loop`, `scenarios/bench/room-8m.toml`, built in likewise.
pub const ROOM_8M_TOML: &str = include_str!("../../scenarios/bench/room-8m.toml");

/// The name the built-in 8 m room goes by in messages.
pub const ROOM_8M_NAME: &str = "room-8m (built in)";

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
    /// The scenario is well-formed but the simulator refused it.
    #[error("{path}: cannot build the simulation: {source}")]
    Sim {
        /// The file.
        path: PathBuf,
        /// What the simulator said.
        #[source]
        source: odoless_sim::SimError,
    },
}

/// Expands folders into their `*.toml` files, sorted; files are kept as given. A folder with
/// no scenario file in it is an error (a folder named like a file, `suite.toml/`, said only
/// "no scenario files found").
pub fn scenario_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, ScenarioError> {
    use crate::inputs::{InputsError, expand_folders, has_extension};
    expand_folders(paths, |f| has_extension(f, "toml"), "*.toml scenario file").map_err(|e| match e
    {
        InputsError::Io { path, source } => ScenarioError::Io { path, source },
        InputsError::Empty { path, what } => ScenarioError::Invalid {
            path,
            message: format!("a folder with no {what} in it"),
        },
    })
}

/// Loads a scenario and builds its simulation (`seed` in place of the scenario's own).
pub fn load_sim(path: &Path, seed: Option<u64>) -> Result<(Scenario, Sim), ScenarioError> {
    let scenario = Scenario::from_file(path)?;
    let sim =
        Sim::new(&scenario.sim_config(), seed.unwrap_or(scenario.seed)).map_err(|source| {
            ScenarioError::Sim {
                path: path.to_path_buf(),
                source,
            }
        })?;
    Ok((scenario, sim))
}

/// Loads a scenario (the built-in paper arena when `path` is `None`, so that a command's
/// default does not depend on the working folder) and builds its simulation.
pub fn load_sim_or_default(
    path: Option<&Path>,
    seed: Option<u64>,
) -> Result<(Scenario, Sim), ScenarioError> {
    match path {
        Some(p) => load_sim(p, seed),
        None => {
            let name = Path::new(PAPER_ARENA_NAME);
            let scenario = Scenario::from_toml(PAPER_ARENA_TOML, name)?;
            let sim = Sim::new(&scenario.sim_config(), seed.unwrap_or(scenario.seed)).map_err(
                |source| ScenarioError::Sim {
                    path: name.to_path_buf(),
                    source,
                },
            )?;
            Ok((scenario, sim))
        }
    }
}

/// The name of a scenario argument in messages: the file, or the built-in paper arena.
pub fn scenario_name(path: Option<&Path>) -> String {
    path.map_or(PAPER_ARENA_NAME.into(), |p| p.display().to_string())
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        Self::from_toml(&read_text(path)?, path)
    }

    /// Parses and validates scenario text; `path` is used in error messages.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let scenario: Scenario = parse_toml(text, path)?;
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
        // Before the clutter is placed by `sim_config`.
        if let Some(c) = &self.clutter {
            c.validate()?;
        }
        self.sim_config().validate()?;
        self.slam.validate().map_err(|e| format!("slam: {e}"))?;
        self.planner
            .validate()
            .map_err(|e| format!("planner: {e}"))?;
        self.follower.validate()?;
        self.nav.validate()?;
        if !(self.time_limit_s.is_finite() && self.time_limit_s > 0.0) {
            return Err(format!(
                "time_limit_s must be positive, got {}",
                self.time_limit_s
            ));
        }
        let a = &self.world.arena;
        let inside =
            |x: f64, y: f64| (0.0..=a.width_m).contains(&x) && (0.0..=a.height_m).contains(&y);
        let [x, y, _] = self.robot.start;
        if !inside(x, y) {
            return Err(format!(
                "robot.start [{x}, {y}, …] lies outside the arena ({} m × {} m)",
                a.width_m, a.height_m
            ));
        }
        for (i, g) in self.goals.iter().enumerate() {
            let [x, y] = g.position_m;
            if !inside(x, y) {
                return Err(format!(
                    "goals[{i}].position_m [{x}, {y}] lies outside the arena"
                ));
            }
            if let Some(t) = g.tolerance_m
                && !(t.is_finite() && t > 0.0)
            {
                return Err(format!("goals[{i}].tolerance_m must be positive, got {t}"));
            }
        }
        let area = self.nav.area_m.unwrap_or([0.0, 0.0, a.width_m, a.height_m]);
        crate::nav::check_area(area, self.slam.resolution_m)?;
        Ok(())
    }

    /// The simulator's part of the scenario (with the clutter placed).
    pub fn sim_config(&self) -> SimConfig {
        let mut world = self.world.clone();
        if let Some(c) = &self.clutter {
            world.objects.extend(self.place_clutter(c));
        }
        SimConfig {
            world,
            robot: self.robot.clone(),
            laser: self.laser.clone(),
            physics: self.physics.clone(),
        }
    }
}

impl Scenario {
    /// Places the clutter: rejection sampling with a fixed-algorithm RNG, so the same seed gives
    /// the same objects on every machine. Gives up on an object after 2000 tries.
    fn place_clutter(&self, c: &ClutterConfig) -> Vec<ObjectConfig> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(c.seed);
        let a = &self.world.arena;
        let mut keep: Vec<[f64; 2]> = vec![[self.robot.start[0], self.robot.start[1]]];
        keep.extend(self.goals.iter().map(|g| g.position_m));
        // Existing objects, approximated by their bounding circles.
        let mut placed: Vec<([f64; 2], f64)> =
            self.world.objects.iter().map(bounding_circle).collect();
        let mut out = Vec::new();
        for k in 0..c.count {
            for _ in 0..2000 {
                let r = rng.random_range(c.size_m[0]..=c.size_m[1]);
                let m = r + c.wall_gap_m;
                if a.width_m <= 2.0 * m || a.height_m <= 2.0 * m {
                    break;
                }
                let p = [
                    rng.random_range(m..a.width_m - m),
                    rng.random_range(m..a.height_m - m),
                ];
                let box_shape = k % 2 == 1;
                // A box of half side r reaches r·√2 at its corners.
                let reach = if box_shape {
                    r * std::f64::consts::SQRT_2
                } else {
                    r
                };
                let d = |q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
                if keep.iter().any(|q| d(*q) < reach + c.keep_clear_m) {
                    continue;
                }
                if placed
                    .iter()
                    .any(|(q, rq)| d(*q) < reach + rq + c.min_gap_m)
                {
                    continue;
                }
                placed.push((p, reach));
                out.push(if box_shape {
                    ObjectConfig::Box {
                        center_m: p,
                        size_m: [2.0 * r, 2.0 * r],
                        angle_deg: rng.random_range(0.0..90.0),
                        reflectivity: 1.0,
                    }
                } else {
                    ObjectConfig::Cylinder {
                        center_m: p,
                        radius_m: r,
                        reflectivity: 1.0,
                    }
                });
                break;
            }
        }
        out
    }
}

/// Centre and radius of a circle around an object.
fn bounding_circle(o: &ObjectConfig) -> ([f64; 2], f64) {
    match o {
        ObjectConfig::Box {
            center_m, size_m, ..
        } => (*center_m, 0.5 * size_m[0].hypot(size_m[1])),
        ObjectConfig::Cylinder {
            center_m, radius_m, ..
        } => (*center_m, *radius_m),
        ObjectConfig::Polygon { points_m, .. } => {
            let n = points_m.len().max(1) as f64;
            let c = [
                points_m.iter().map(|p| p[0]).sum::<f64>() / n,
                points_m.iter().map(|p| p[1]).sum::<f64>() / n,
            ];
            let r = points_m
                .iter()
                .map(|p| (p[0] - c[0]).hypot(p[1] - c[1]))
                .fold(0.0, f64::max);
            (c, r)
        }
    }
}

/// Reads a text file; the error names it.
pub(crate) fn read_text(path: &Path) -> Result<String, ScenarioError> {
    std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Parses TOML into `T`; an error names `path`, the line and column, and the key.
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
) -> Result<T, ScenarioError> {
    toml::from_str(text).map_err(|e| {
        let (line, column) = e
            .span()
            .map(|s| line_column(text, s.start))
            .unwrap_or((1, 1));
        let mut message = e.message().trim().to_string();
        // A value of the wrong type: the message names the type, not the key; the line does.
        if let Some(key) = text.lines().nth(line - 1).and_then(key_of_line)
            && !message.contains(key)
        {
            message = format!("{key}: {message}");
        }
        ScenarioError::Parse {
            path: path.to_path_buf(),
            line,
            column,
            message,
        }
    })
}

/// The key a `key = value` line sets.
fn key_of_line(line: &str) -> Option<&str> {
    let (key, _) = line.split_once('=')?;
    let key = key.trim();
    let plain = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
    (!key.is_empty() && key.chars().all(plain)).then_some(key)
}

/// 1-based line and column of byte offset `at` in `text`.
pub(crate) fn line_column(text: &str, at: usize) -> (usize, usize) {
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

    #[test]
    fn a_type_error_names_its_key() {
        let e = Scenario::from_toml(
            "name = \"x\"\n[world.arena]\nwidth_m = \"two\"\n",
            Path::new("s.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("s.toml:3:11: width_m: invalid type"), "{e}");
        assert_eq!(key_of_line("  a.b = [1, 2]"), Some("a.b"));
        assert_eq!(key_of_line("[table]"), None);
    }
}
