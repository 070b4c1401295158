//! The hardware backend: the Hokuyo UTM-30LX over SCIP 2.0, a virtual UTM-30LX that serves any
//! [`odoless_robot::Laser`] through the same protocol, and the motor controller.
//!
//! Each driver is a pure protocol codec ([`scip`], [`roboclaw`]) plus a transport generic over
//! `Read + Write` ([`transport`]), so the same code runs against the device, a pty, a socket or
//! recorded bytes. Protocol reference: `shared/docs/scip2.md`.

pub mod pty;
pub mod reconnect;
pub mod recording;
pub mod roboclaw;
pub mod scip;
pub mod serve;
pub mod transport;
pub mod utm;
pub mod virtual_roboclaw;
pub mod virtual_utm;

pub use pty::PtyDevice;
pub use reconnect::{Failure, Reconnect, Recovered};
pub use roboclaw::{Channel, RoboClaw, RoboClawParams, RoboClawStats};
pub use serve::{ServeError, serve_pty, serve_tcp};
pub use transport::{AnyLink, Connect, ConnectFn, Endpoint, Transport, open_serial};
pub use utm::{DeviceIdentity, UtmLaser, UtmParams, UtmSession, UtmStats};
pub use virtual_roboclaw::{RoboClawLog, VirtualRoboClaw, VirtualRoboClawPty};
pub use virtual_utm::{ServeEnd, VirtualUtm, VirtualUtmConfig, VirtualUtmStats};
