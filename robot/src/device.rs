//! The two backend traits: what the algorithms may ask of a laser and of the wheels.

use crate::{LaserSpec, Scan, WheelCmd};

/// Why a backend could not deliver a scan or take a command.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// No answer within the allowed time.
    #[error("{device}: timed out after {waited_ms} ms waiting for {what}")]
    Timeout {
        /// Which device.
        device: String,
        /// What was awaited (e.g. the reply to a command).
        what: String,
        /// How long, ms.
        waited_ms: u64,
    },
    /// The device is gone (unplugged, connection closed).
    #[error("{device}: device lost: {reason}")]
    Disconnected {
        /// Which device.
        device: String,
        /// What the OS or the transport said.
        reason: String,
    },
    /// The device answered something the protocol does not allow, or refused a command.
    #[error("{device}: {command}: {reason}")]
    Protocol {
        /// Which device.
        device: String,
        /// The command that failed.
        command: String,
        /// What went wrong.
        reason: String,
    },
    /// A recording or a simulation has no more scans.
    #[error("end of data")]
    EndOfData,
    /// Any other I/O failure.
    #[error("{device}: {source}")]
    Io {
        /// Which device.
        device: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// A planar scanning laser. `next_scan` blocks until the next sweep is complete: on hardware that
/// is 25 ms of real time, in simulation it advances the physics by one scan period. Time thus
/// comes through this seam, with the scans.
pub trait Laser {
    /// The device's geometry and timing.
    fn spec(&self) -> &LaserSpec;
    /// The next complete sweep.
    fn next_scan(&mut self) -> Result<Scan, DeviceError>;
}

/// The wheels of a skid-steer robot. `stop` must always work, and is called on every error path.
pub trait Drive {
    /// Sets the left and right wheel speeds until the next command.
    fn command(&mut self, cmd: WheelCmd) -> Result<(), DeviceError>;
    /// Brings the wheels to zero speed.
    fn stop(&mut self) -> Result<(), DeviceError>;
}
