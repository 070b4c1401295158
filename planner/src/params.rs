//! The planner crate's one parameter struct: safety zone (paper §4) and RRT (paper §5).

use crate::error::PlanError;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Which tree planner [`crate::search`] runs. All three share one collision checker.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Planner {
    /// The paper's RRT (§5, Fig. 8): one tree from the start, one step per sample.
    #[default]
    Rrt,
    /// RRT-Connect (Kuffner & LaValle 2000): trees from start and goal, greedy connection.
    RrtConnect,
    /// RRT* (Karaman & Frazzoli 2011): choose-parent and rewiring in a shrinking ball.
    RrtStar,
}

impl Planner {
    /// Every planner, in a fixed order (benchmarks iterate over this).
    pub const ALL: [Planner; 3] = [Planner::Rrt, Planner::RrtConnect, Planner::RrtStar];

    /// The snake_case name used in parameter files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Planner::Rrt => "rrt",
            Planner::RrtConnect => "rrt_connect",
            Planner::RrtStar => "rrt_star",
        }
    }
}

impl fmt::Display for Planner {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Planner {
    type Err = PlanError;

    /// Accepts `rrt`, `rrt_connect` and `rrt_star`, also with `-` or without separator.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key: String = s
            .chars()
            .filter(|c| *c != '_' && *c != '-')
            .collect::<String>()
            .to_ascii_lowercase();
        match key.as_str() {
            "rrt" => Ok(Planner::Rrt),
            "rrtconnect" => Ok(Planner::RrtConnect),
            "rrtstar" => Ok(Planner::RrtStar),
            _ => Err(PlanError::InvalidParam {
                field: "planner",
                reason: format!("unknown planner {s:?} (expected rrt, rrt_connect or rrt_star)"),
            }),
        }
    }
}

/// Every tunable of obstacle detection and path planning. `Default` gives the paper's values
/// where the paper states one (500 iterations, §7), and common practice elsewhere.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerParams {
    /// Robot radius, metres: the robot is a disc around the sensor centre (paper §4). Default 0.15.
    pub robot_radius_m: f64,
    /// Clearance added to the robot radius to form the safety zone (paper Fig. 7), metres.
    /// Default 0.02.
    pub safety_margin_m: f64,
    /// Whether never-observed cells are blocked. Default false: the paper plans through them as
    /// free (§7) and updates the matrix when they are seen.
    pub unknown_blocked: bool,
    /// The planner. Default `rrt` (the paper's).
    pub planner: Planner,
    /// RRT step length, metres. Default `None`: 0.2 × the sampling region's diagonal (OMPL's
    /// default range).
    pub step_m: Option<f64>,
    /// Iteration limit: samples drawn before giving up, count. Default 500 (paper §7, Fig. 15).
    /// With a budget (`budget_ms`) it is the backstop.
    pub max_iterations: u32,
    /// The planning budget of one query, ms: what its collision checks may cost, counted in
    /// the cells they visit (`CELLS_PER_MS` per ms, measured on this project's 2-core
    /// machine), so that a query plans the same on every machine and under any load. A
    /// 30 m building needs tens of thousands of iterations where a room needs hundreds: a
    /// budget holds for both, an iteration count for one of them. `None` (default, and the
    /// paper) leaves only `max_iterations`.
    pub budget_ms: Option<f64>,
    /// Probability that q_rand is the goal itself (RRT and RRT*), 0..1. Default 0.05.
    pub goal_bias: f64,
    /// A new node this close to the goal tries an edge to it, metres. Default 0.05.
    pub goal_tolerance_m: f64,
    /// Whether every new node of RRT and RRT* also tries a straight edge to the goal, whatever
    /// the distance (RRT-Connect always connects greedily). Beyond the paper. Default true.
    pub connect_goal: bool,
    /// Sampling region `[min_x, min_y, max_x, max_y]`, metres (the paper limits it from below by
    /// the sensor's position, §7). Default `None`: the whole matrix.
    pub sampling_region_m: Option<[f64; 4]>,
    /// Seed of the ChaCha8 generator: the same seed gives the same tree and path. Default 0.
    pub seed: u64,
    /// RRT* rewiring-ball factor γ/γ* (≥ 1 keeps asymptotic optimality), dimensionless.
    /// Default 1.1 (OMPL's).
    pub rewire_factor: f64,
    /// RRT*: further iterations spent improving the path once one is found, count. Default 500.
    pub star_refine_iterations: u32,
    /// Whether to shortcut and smooth the raw path (paper Fig. 16). Default true.
    pub smooth: bool,
    /// Upper bound on shortcut + corner-cutting rounds, count. Default 40.
    pub smooth_rounds: u32,
    /// How far a start inside the safety zone may be moved to the nearest free cell, metres.
    /// Default 0.5.
    pub escape_max_m: f64,
    /// Moving obstacles: how they are told from the map and tracked (`planner.movers.*`).
    pub movers: crate::movers::MoverParams,
}

impl Default for PlannerParams {
    fn default() -> Self {
        Self {
            robot_radius_m: 0.15,
            safety_margin_m: 0.02,
            unknown_blocked: false,
            planner: Planner::Rrt,
            step_m: None,
            max_iterations: 500,
            budget_ms: None,
            goal_bias: 0.05,
            goal_tolerance_m: 0.05,
            connect_goal: true,
            sampling_region_m: None,
            seed: 0,
            rewire_factor: 1.1,
            star_refine_iterations: 500,
            smooth: true,
            smooth_rounds: 40,
            escape_max_m: 0.5,
            movers: crate::movers::MoverParams::default(),
        }
    }
}

impl PlannerParams {
    /// The safety-zone radius around obstacle cells: robot radius plus margin, metres.
    pub fn inflation_m(&self) -> f64 {
        self.robot_radius_m + self.safety_margin_m
    }

    /// Rejects nonsense, naming the field.
    pub fn validate(&self) -> Result<(), PlanError> {
        fn bad(field: &'static str, reason: impl Into<String>) -> Result<(), PlanError> {
            Err(PlanError::InvalidParam {
                field,
                reason: reason.into(),
            })
        }
        let non_negative = [
            ("robot_radius_m", self.robot_radius_m),
            ("safety_margin_m", self.safety_margin_m),
            ("goal_tolerance_m", self.goal_tolerance_m),
            ("escape_max_m", self.escape_max_m),
        ];
        for (field, v) in non_negative {
            if !v.is_finite() || v < 0.0 {
                return bad(field, format!("must be finite and ≥ 0, got {v}"));
            }
        }
        if let Err((field, reason)) = self.movers.validate() {
            return bad(field, reason);
        }
        if let Some(step) = self.step_m
            && (!step.is_finite() || step <= 0.0)
        {
            return bad("step_m", format!("must be finite and > 0, got {step}"));
        }
        if self.max_iterations == 0 {
            return bad("max_iterations", "must be ≥ 1");
        }
        if let Some(ms) = self.budget_ms
            && (!ms.is_finite() || ms <= 0.0)
        {
            return bad("budget_ms", format!("must be finite and > 0, got {ms}"));
        }
        if !(0.0..=1.0).contains(&self.goal_bias) {
            return bad(
                "goal_bias",
                format!("must lie in 0..=1, got {}", self.goal_bias),
            );
        }
        if !self.rewire_factor.is_finite() || self.rewire_factor <= 0.0 {
            return bad(
                "rewire_factor",
                format!("must be finite and > 0, got {}", self.rewire_factor),
            );
        }
        if let Some([x0, y0, x1, y1]) = self.sampling_region_m
            && !([x0, y0, x1, y1].iter().all(|v| v.is_finite()) && x1 > x0 && y1 > y0)
        {
            return bad(
                "sampling_region_m",
                format!(
                    "must be finite [min_x, min_y, max_x, max_y] with max > min, got {:?}",
                    [x0, y0, x1, y1]
                ),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip_through_json() {
        let p = PlannerParams::default();
        p.validate().unwrap();
        assert_eq!(p.max_iterations, 500);
        let json = serde_json::to_string(&p).unwrap();
        let back: PlannerParams = serde_json::from_str(&json).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn missing_fields_take_defaults_and_unknown_fields_are_rejected() {
        let p: PlannerParams =
            serde_json::from_str(r#"{"planner":"rrt_connect","seed":7}"#).unwrap();
        assert_eq!(p.planner, Planner::RrtConnect);
        assert_eq!(p.seed, 7);
        assert_eq!(p.goal_bias, PlannerParams::default().goal_bias);
        assert!(serde_json::from_str::<PlannerParams>(r#"{"step":1.0}"#).is_err());
    }

    #[test]
    fn validate_names_the_bad_field() {
        let cases: [(&str, PlannerParams); 5] = [
            (
                "step_m",
                PlannerParams {
                    step_m: Some(0.0),
                    ..Default::default()
                },
            ),
            (
                "goal_bias",
                PlannerParams {
                    goal_bias: 1.5,
                    ..Default::default()
                },
            ),
            (
                "max_iterations",
                PlannerParams {
                    max_iterations: 0,
                    ..Default::default()
                },
            ),
            (
                "robot_radius_m",
                PlannerParams {
                    robot_radius_m: f64::NAN,
                    ..Default::default()
                },
            ),
            (
                "sampling_region_m",
                PlannerParams {
                    sampling_region_m: Some([1.0, 0.0, 0.5, 1.0]),
                    ..Default::default()
                },
            ),
        ];
        for (field, p) in cases {
            match p.validate() {
                Err(PlanError::InvalidParam { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: expected InvalidParam, got {other:?}"),
            }
        }
    }

    #[test]
    fn planner_names_parse() {
        for p in Planner::ALL {
            assert_eq!(p.name().parse::<Planner>().unwrap(), p);
        }
        assert_eq!(
            "RRT-Connect".parse::<Planner>().unwrap(),
            Planner::RrtConnect
        );
        assert!("prm".parse::<Planner>().is_err());
    }
}
