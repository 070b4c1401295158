//! The seam between odoless's algorithms (`slam`, `planner`, the navigation loop) and its
//! backends (the simulator and the real robot).
//!
//! This crate knows the message types that cross the seam — [`Pose2`], [`LaserSpec`], [`Scan`],
//! [`WheelCmd`] — and the two backend traits, [`Laser`] and [`Drive`]. It knows nothing of
//! physics engines or serial ports, so the algorithms built on it cannot tell which backend feeds
//! them. Ground truth never crosses this seam.
//!
//! It also holds [`GridGeometry`], the one type that converts between metres and grid cells, so
//! the SLAM map and the planner's occupancy matrix agree on every half-cell.

mod device;
mod grid;
mod laser;
mod pose;
mod scan;
mod wheel;

pub use device::{DeviceError, Drive, Laser};
pub use grid::{Cell, GridGeometry, floor_as_i32, floor_as_i64};
pub use laser::LaserSpec;
pub use pose::Pose2;
pub use scan::{RangeCode, Scan};
pub use wheel::WheelCmd;

/// nalgebra re-exported so that every crate above the seam uses the same geometry types.
pub use nalgebra;
