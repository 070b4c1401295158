//! The paper's exhaustive search (§3, Fig. 5): every candidate of the window is scored and the
//! best kept. f(z) = 1 − Data_fit(z)/Data_valid (eq. 2) is smallest where Data_fit(z) =
//! Σ g(i) (eq. 3) is largest, so the search maximises the integer Data_fit.

use crate::discrete::ScaledPoints;
use crate::{Penalty, ScoreGrid, SearchWindow, WindowIndex};
use odoless_robot::nalgebra::Point2;
use odoless_robot::{Cell, Pose2};

/// The best candidate of a window search, before it is turned into a pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WindowOptimum {
    /// The winning correction.
    pub z: WindowIndex,
    /// Its Data_fit (eq. 3), in units of g.
    pub score: u32,
    /// Grid lookups made.
    pub lookups: u64,
}

/// Whether `(value, z)` beats `(best_value, best_z)`: a higher (penalised) value, or the same
/// value and a smaller [`WindowIndex::tie_key`].
pub fn better(value: i64, z: WindowIndex, best: Option<(i64, WindowIndex)>) -> bool {
    match best {
        None => true,
        Some((s, b)) => value > s || (value == s && z.tie_key() < b.tie_key()),
    }
}

/// Scores all `window.len()` candidates with one bounds-checked lookup per point each, and
/// keeps the best by score minus `penalty` (the paper: no penalty, the best score).
pub fn brute_force_match(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    guess: &Pose2,
    window: &SearchWindow,
    penalty: &Penalty,
) -> WindowOptimum {
    let g = grid.geometry();
    let mut best: Option<(i64, WindowIndex)> = None;
    let mut best_score = 0u32;
    let mut lookups = 0u64;
    let scaled = ScaledPoints::new(points, g);
    for da in -window.angular_steps..=window.angular_steps {
        let cells = scaled.cells(guess, window, da, g);
        for dy in -window.linear_cells..=window.linear_cells {
            for dx in -window.linear_cells..=window.linear_cells {
                let score: u32 = cells
                    .iter()
                    .map(|c| u32::from(grid.value(Cell::new(c.ix + dx, c.iy + dy))))
                    .sum();
                lookups += cells.len() as u64;
                let z = WindowIndex { dx, dy, da };
                let value = penalty.value(score, z);
                if better(value, z, best) {
                    best = Some((value, z));
                    best_score = score;
                }
            }
        }
    }
    let z = best.map_or(WindowIndex::default(), |(_, z)| z);
    WindowOptimum {
        z,
        score: best_score,
        lookups,
    }
}
