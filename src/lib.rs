//! odoless: the wiring library behind the `odoless` command line. It ties the seam crate
//! (`odoless-robot`), the simulator, the SLAM, the planner and the hardware backend together:
//! scenario files, the command line, benchmarks and pictures.

// First, so that its `out!` and `outln!` macros are in scope in every module below.
#[macro_use]
pub mod stdout;
pub mod bench;
pub mod calibrate;
pub mod cli;
pub mod consistency;
pub mod drive_cmd;
pub mod eval;
pub mod logs;
pub mod movers;
pub mod nav;
pub mod noise;
pub mod output;
pub mod picture;
pub mod plan;
pub mod progress;
pub mod record;
pub mod replay;
pub mod report;
pub mod run;
pub mod run_cmd;
pub mod safety;
pub mod scan_cmd;
pub mod scenario;
pub mod sim_cmd;
pub mod sim_laser;
pub mod sim_robot;
pub mod sweep;
