//! Obstacle detection (occupancy matrix, safety zone; paper §4) and RRT path planning (paper §5).
//!
//! The crate takes obstacles as points in world metres (e.g. the SLAM map) or as a grid of
//! blocked cells (e.g. a PGM map), builds the [`Occupancy`] matrix with its safety zone, and
//! plans with the paper's RRT or with RRT-Connect / RRT* ([`Planner`]), all sharing one exact
//! edge check ([`supercover`]). [`plan`] returns the raw path and its smoothed version
//! ([`smooth()`]), as in the paper's Figs. 15–16. It knows nothing of the simulator, the
//! hardware or the SLAM internals, and reads no clock: the same seed gives the same tree and path.
//!
//! ```
//! use odoless_planner::{plan, Occupancy, PlannerParams, Planner};
//! use odoless_robot::{nalgebra::Point2, GridGeometry};
//! let grid = GridGeometry { origin_m: [0.0, 0.0], resolution_m: 0.01, width: 200, height: 200 };
//! let wall: Vec<Point2<f64>> = (0..150).map(|k| Point2::new(1.0, k as f64 * 0.01)).collect();
//! let occ = Occupancy::from_points(grid, &wall, 0.17, false).unwrap();
//! let params = PlannerParams { planner: Planner::RrtConnect, ..Default::default() };
//! let p = plan(&occ, Point2::new(0.3, 0.3), Point2::new(1.7, 0.3), &params).unwrap();
//! assert!(occ.path_is_free(&p.smoothed));
//! ```

pub mod audit;
pub mod components;
pub mod dilate;
pub mod edt;
mod error;
mod escape;
pub mod follower;
pub mod movers;
pub mod nearest;
pub mod occupancy;
mod params;
pub mod pgm;
pub mod ros_map;
mod rrt;
mod rrt_connect;
mod rrt_star;
mod search;
pub mod smooth;
pub mod supercover;
#[cfg(test)]
mod test_maps;
pub mod tree;

pub use error::PlanError;
pub use escape::escape_start;
pub use occupancy::{CellClass, Occupancy, Update};
pub use params::{Planner, PlannerParams};
pub use pgm::{MapError, MapFile, load_map};
pub use ros_map::{load_any_map, load_ros_map};
pub use search::{CELLS_PER_MS, Plan, SearchResult, plan, search, smooth_result};
pub use smooth::{path_length, smooth};
pub use tree::Tree;
