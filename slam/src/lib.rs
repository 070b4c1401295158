//! Odometry-free SLAM from a scanning laser alone (paper §3). Depends on `odoless-robot` only.
//!
//! The steps of the paper's Fig. 3, one module each: [`filter`] decides which beams are
//! Data_valid (eq. 2), [`map`] holds the 1 cm map the scans are written into (eq. 1),
//! [`score`] precomputes g(i) of eq. 3, the matchers minimise f(z) over the [`SearchWindow`] of
//! Fig. 5 — the paper's [`brute_force`] search and the [`fast`] exact branch and bound that
//! returns the same optimum — and [`Slam`] runs them once per scan. Beyond the paper, each a
//! parameter in [`SlamParams`]: a tolerant score, sub-cell refinement ([`refine`]), a
//! constant-velocity motion prior and deskewing ([`motion`]), a quality gate ([`gate`]), a
//! log-odds map, and a wide relocalisation window. No wall-clock time is read anywhere: time
//! comes with the scans.

pub mod brute_force;
pub mod consistency;
pub mod corrected;
pub mod discrete;
mod error;
pub mod fast;
pub mod filter;
pub mod gate;
mod last_scan;
mod lookahead;
pub mod loop_closure;
pub mod loop_closure_worker;
pub mod map;
pub mod matcher;
pub mod motion;
mod params;
pub mod pose_graph;
pub mod refine;
mod ridge;
pub mod score;
mod slam;
pub mod surface;
mod window;

#[cfg(test)]
mod synth;

pub use consistency::{Consistency, Correction};
pub use corrected::CorrectedFrame;
pub use error::SlamError;
pub use filter::{
    BeamClass, BeamDirections, FilteredScan, ScanPoint, classify, filter_scan, filter_scan_with,
};
pub use gate::Uncertainty;
pub use map::Map;
pub use matcher::{MatchResult, match_in_window, match_scan, match_step, second_place};
pub use params::{MapKind, MatcherKind, ScoreKind, SlamParams};
pub use score::ScoreGrid;
pub use slam::{Estimate, Slam, TrajectoryPoint};
pub use window::{Nonholonomic, NonholonomicAt, Penalty, SearchWindow, WindowIndex};
