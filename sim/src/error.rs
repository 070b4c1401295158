//! Errors of the simulator.

/// Why a simulation could not be built or run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The configuration describes something impossible; the message names the key.
    #[error("invalid simulation config: {0}")]
    Config(String),
    /// The robot's start footprint overlaps an obstacle or leaves the arena.
    #[error("robot start pose {pose} overlaps an obstacle or a wall")]
    StartBlocked {
        /// The start pose, printed.
        pose: String,
    },
}
