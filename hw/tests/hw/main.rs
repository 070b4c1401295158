//! The hw crate against recorded bytes of a real UTM-30LX, against its own virtual device over a
//! real pty and TCP, and against corrupt streams.

mod common;
mod real_device;
mod recorded;
mod resilience;
mod roboclaw;
mod scip_fuzz;
mod virtual_device;
