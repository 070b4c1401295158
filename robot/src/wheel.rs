//! Wheel speed commands.

use serde::{Deserialize, Serialize};

/// Commanded ground speeds of the left and right wheel sides of a skid-steer robot, m/s,
/// positive forward. Backends clamp them to their limits.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct WheelCmd {
    /// Left side, m/s.
    pub left_mps: f64,
    /// Right side, m/s.
    pub right_mps: f64,
}

impl WheelCmd {
    /// Both sides at rest.
    pub const STOP: WheelCmd = WheelCmd {
        left_mps: 0.0,
        right_mps: 0.0,
    };

    /// A command from left and right speeds, m/s.
    pub fn new(left_mps: f64, right_mps: f64) -> Self {
        Self {
            left_mps,
            right_mps,
        }
    }
}
