//! The simulated robot: a rapier2d world built from a scenario's arena, a four-wheeled
//! skid-steer robot driven through the ICR model, and a simulated Hokuyo UTM-30LX that casts
//! each beam from the pose the robot has at that beam's time.
//!
//! [`Sim`] implements the seam traits `Laser` and `Drive`; ground truth (the true pose, a label
//! and the noise-free range per beam, contacts) is only available from `Sim`'s own methods.
//! rapier's f32 types never leave this crate.

mod config;
mod error;
mod laser;
mod polygon;
mod raycast;
mod sim;
mod skid_steer;
mod world;

pub use config::{
    ArenaConfig, LaserConfig, MoverConfig, ObjectConfig, PhysicsConfig, RobotConfig, SimConfig,
    WorldConfig,
};
pub use error::SimError;
pub use laser::{BeamLabel, ScanTruth, SimLaser};
pub use raycast::{RayHit, SweepScene};
pub use sim::{ContactStats, Sim};
pub use skid_steer::SkidSteer;
