//! Typed errors of the planner crate. Bad input is one of these, never a panic.

use crate::occupancy::CellClass;
use thiserror::Error;

/// Why a plan could not be made.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlanError {
    /// A parameter is out of range.
    #[error("invalid planner parameter `{field}`: {reason}")]
    InvalidParam {
        /// The offending field of [`crate::PlannerParams`].
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The grid geometry or the inflation radius given to the occupancy matrix is unusable.
    #[error("invalid occupancy matrix: {0}")]
    InvalidGrid(String),
    /// The start or goal is not a finite point inside the occupancy matrix.
    #[error("{which} ({x}, {y}) m lies outside the occupancy matrix")]
    OutsideMatrix {
        /// `"start"` or `"goal"`.
        which: &'static str,
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
    },
    /// The goal touches a cell where the robot centre cannot be.
    #[error("goal ({x}, {y}) m is not free: it touches a blocked cell (class {class:?})")]
    GoalBlocked {
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
        /// The class of the first blocked cell it touches.
        class: CellClass,
    },
    /// The start touches an obstacle cell (not just the safety zone), or no free cell lies within
    /// the escape radius along an obstacle-free straight line.
    #[error(
        "start ({x}, {y}) m is blocked and cannot escape to a free cell within {escape_max_m} m"
    )]
    StartBlocked {
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
        /// The escape radius used, metres.
        escape_max_m: f64,
    },
    /// Start and goal lie in different connected regions of free cells: no valid path exists.
    #[error("goal is unreachable: start and goal lie in different connected free regions")]
    Unreachable,
    /// The sampling region does not overlap the matrix.
    #[error("the sampling region does not overlap the occupancy matrix")]
    EmptySamplingRegion,
    /// The iteration limit was reached without connecting start and goal.
    #[error("no path found within {iterations} iterations")]
    IterationLimit {
        /// Iterations spent.
        iterations: u32,
    },
    /// The planning budget was spent without connecting start and goal.
    #[error("no path found within the planning budget of {budget_ms} ms ({iterations} iterations)")]
    BudgetSpent {
        /// Iterations spent.
        iterations: u32,
        /// The budget, ms (see `PlannerParams::budget_ms`).
        budget_ms: f64,
    },
}
