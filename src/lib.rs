//! odoless: the wiring library behind the `odoless` command line. It ties the seam crate
//! (`odoless-robot`), the simulator, the SLAM, the planner and the hardware backend together:
//! the closed loop (`nav`), scenario files and runs (`scenario`), logs, recordings and their
//! replay (`logs`), scoring (`eval`), pictures, and the command line over them.

// First, so that its `out!` and `outln!` macros are in scope in every module below.
#[macro_use]
pub mod stdout;
pub mod animation;
pub mod cli;
pub mod eval;
pub mod inputs;
pub mod live;
pub mod logs;
pub mod nav;
pub mod output;
pub mod picture;
pub mod progress;
pub mod scenario;
