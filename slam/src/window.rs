//! The search window of paper Fig. 5, shared by every matcher.

use crate::SlamParams;
use odoless_robot::Pose2;

/// The set of candidate corrections z = (δx, δy, δφ) around a guess (paper Fig. 5): δx and δy
/// are whole map cells in `[−linear_cells, linear_cells]` (the paper: −5..5 cm every 1 cm, the
/// map resolution), δφ is `k·angular_step_rad` for k in `[−angular_steps, angular_steps]`
/// (the paper: −5..5° every 0.2°). The paper's window holds 11 × 11 × 51 = 6171 poses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchWindow {
    /// Half-width in cells of the translational search, in both x and y.
    pub linear_cells: i32,
    /// Half-width in angle steps of the rotational search.
    pub angular_steps: i32,
    /// One angle step, rad.
    pub angular_step_rad: f64,
}

/// One candidate of a [`SearchWindow`], as integer offsets: δx = `dx`·resolution, δy =
/// `dy`·resolution (world axes), δφ = `da`·angular step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct WindowIndex {
    /// x offset, cells.
    pub dx: i32,
    /// y offset, cells.
    pub dy: i32,
    /// Rotation offset, angle steps.
    pub da: i32,
}

impl WindowIndex {
    /// The deterministic tie-break shared by all matchers: among candidates with the same
    /// score, the one with the smallest key wins. The key is `(dx² + dy² + da², da, dx, dy)`,
    /// compared lexicographically: the correction of smallest |z| (in window steps), then the
    /// smallest rotation, x and y offset.
    pub fn tie_key(&self) -> (i64, i32, i32, i32) {
        let sq = |v: i32| i64::from(v) * i64::from(v);
        (
            sq(self.dx) + sq(self.dy) + sq(self.da),
            self.da,
            self.dx,
            self.dy,
        )
    }
}

/// A quadratic cost on the correction z, in units of g scaled by [`Penalty::SCALE`]: the
/// motion prior as a Gaussian on the step (a MAP estimate, as Cartographer's real-time matcher
/// weights its score by the distance from the prediction). Along a corridor the score alone is
/// a ridge on which the best pose by a hair can be metres from the truth, and in a rectilinear
/// room a turn of 90° can score as well as none; the cost makes a far candidate win only when
/// the scan clearly prefers it. The paper has none (zero).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Penalty {
    /// Cost per squared cell of translation (dx² + dy²), in units of g / [`Penalty::SCALE`].
    pub per_cell2: i64,
    /// Cost per squared angle step (da²), in units of g / [`Penalty::SCALE`].
    pub per_step2: i64,
}

impl Penalty {
    /// Scores are compared as `score · SCALE − cost`, so that fractional costs stay exact
    /// integers and every matcher finds the same optimum.
    pub const SCALE: i64 = 1024;

    /// The cost of a match of `points` points on a grid whose best cell is worth `g_max`:
    /// `per_m2` and `per_rad2` are in units of the normalised fit (a step of d m and a turn of
    /// a rad lose `per_m2·d² + per_rad2·a²` of fit). Non-finite or negative weights are zero.
    pub fn from_fit_weights(
        per_m2: f64,
        per_rad2: f64,
        points: usize,
        g_max: u32,
        resolution_m: f64,
        angular_step_rad: f64,
    ) -> Self {
        let full = points as f64 * f64::from(g_max) * Self::SCALE as f64;
        let cost = |w: f64, unit: f64| {
            let c = (w * unit * unit * full).round();
            if c.is_finite() && c > 0.0 {
                c.min(1e15) as i64
            } else {
                0
            }
        };
        Self {
            per_cell2: cost(per_m2, resolution_m),
            per_step2: cost(per_rad2, angular_step_rad),
        }
    }

    /// The penalised value of `score` at `z`.
    pub fn value(&self, score: u32, z: WindowIndex) -> i64 {
        let sq = |v: i32| i64::from(v) * i64::from(v);
        i64::from(score) * Self::SCALE
            - self.per_cell2 * (sq(z.dx) + sq(z.dy))
            - self.per_step2 * sq(z.da)
    }

    /// Whether there is no cost at all (the paper).
    pub fn is_zero(&self) -> bool {
        self.per_cell2 == 0 && self.per_step2 == 0
    }
}

/// The pyramid levels whose roots the branch and bound over a window of ±`linear_m` needs (a
/// root block about a quarter of the window's span, at least 8 cells), at most `max_levels`:
/// a grid searched only with such windows keeps no more (the same optima, less pooling).
pub(crate) fn root_levels(linear_m: f64, resolution_m: f64, max_levels: u32) -> u32 {
    let span_cells = 2.0 * linear_m / resolution_m + 1.0;
    let levels = (span_cells / 4.0).max(8.0).log2().ceil() as u32;
    levels.min(max_levels)
}

impl SearchWindow {
    /// The window of the paper's parameters: `params.window_linear_m` rounded to whole cells,
    /// `params.window_angular_rad` rounded to whole `params.angular_step_rad`.
    pub fn from_params(params: &SlamParams) -> Self {
        Self::new(
            params.window_linear_m,
            params.window_angular_rad,
            params.angular_step_rad,
            params.resolution_m,
        )
    }

    /// The small window searched first (`params.first_window_*`), when there is one.
    pub fn first_from_params(params: &SlamParams) -> Option<Self> {
        (params.first_window_linear_m > 0.0 || params.first_window_angular_rad > 0.0).then(|| {
            Self::new(
                params.first_window_linear_m,
                params.first_window_angular_rad,
                params.angular_step_rad,
                params.resolution_m,
            )
        })
    }

    /// The relocalisation window (`params.wide_window_*`, e.g. ±0.5 m, ±20°).
    pub fn wide_from_params(params: &SlamParams) -> Self {
        Self::new(
            params.wide_window_linear_m,
            params.wide_window_angular_rad,
            params.angular_step_rad,
            params.resolution_m,
        )
    }

    /// A window of half-widths `linear_m` and `angular_rad` on a grid of `resolution_m`.
    /// Non-finite or non-positive inputs give the single-pose window.
    pub fn new(linear_m: f64, angular_rad: f64, angular_step_rad: f64, resolution_m: f64) -> Self {
        let steps = |a: f64, s: f64| {
            let v = (a / s).round();
            if v.is_finite() && v > 0.0 {
                v.min(1e6) as i32
            } else {
                0
            }
        };
        Self {
            linear_cells: steps(linear_m, resolution_m),
            angular_steps: steps(angular_rad, angular_step_rad),
            angular_step_rad: if angular_step_rad.is_finite() && angular_step_rad > 0.0 {
                angular_step_rad
            } else {
                0.0
            },
        }
    }

    /// The paper's window on a 1 cm grid: ±5 cells, ±25 steps of 0.2°.
    pub fn paper() -> Self {
        Self::new(0.05, 5f64.to_radians(), 0.2f64.to_radians(), 0.01)
    }

    /// Number of translational offsets along one axis (11 for the paper).
    pub fn linear_count(&self) -> usize {
        (2 * self.linear_cells + 1) as usize
    }

    /// Number of rotations (51 for the paper).
    pub fn angular_count(&self) -> usize {
        (2 * self.angular_steps + 1) as usize
    }

    /// Number of candidate poses (6171 for the paper).
    pub fn len(&self) -> usize {
        self.linear_count() * self.linear_count() * self.angular_count()
    }

    /// A window always holds at least the guess itself.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Whether `z` is one of the window's candidates.
    pub fn contains(&self, z: WindowIndex) -> bool {
        z.dx.abs() <= self.linear_cells
            && z.dy.abs() <= self.linear_cells
            && z.da.abs() <= self.angular_steps
    }

    /// Whether `z` lies on the window's border in any of its three coordinates (a quality-gate
    /// signal: the true optimum may lie outside). A zero-width axis has no border.
    pub fn on_border(&self, z: WindowIndex) -> bool {
        (self.linear_cells > 0
            && (z.dx.abs() == self.linear_cells || z.dy.abs() == self.linear_cells))
            || (self.angular_steps > 0 && z.da.abs() == self.angular_steps)
    }

    /// The rotation of offset `da`, rad.
    pub fn angle_of(&self, da: i32) -> f64 {
        f64::from(da) * self.angular_step_rad
    }

    /// The candidate pose of `z` around `guess`: translation by whole cells in the world frame,
    /// rotation about the sensor (z = [δx, δy, δφ]ᵀ of paper eq. 2).
    pub fn pose_of(&self, guess: &Pose2, z: WindowIndex, resolution_m: f64) -> Pose2 {
        Pose2::new(
            guess.x() + f64::from(z.dx) * resolution_m,
            guess.y() + f64::from(z.dy) * resolution_m,
            guess.theta() + self.angle_of(z.da),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_window_has_6171_poses() {
        let w = SearchWindow::paper();
        assert_eq!((w.linear_cells, w.angular_steps), (5, 25));
        assert_eq!(w.len(), 6171);
        assert_eq!(SearchWindow::from_params(&SlamParams::paper()), w);
        let wide = SearchWindow::wide_from_params(&SlamParams::default());
        assert_eq!((wide.linear_cells, wide.angular_steps), (50, 100));
    }

    #[test]
    fn border_and_tie_key() {
        let w = SearchWindow::paper();
        assert!(w.on_border(WindowIndex {
            dx: 5,
            dy: 0,
            da: 0
        }));
        assert!(w.on_border(WindowIndex {
            dx: 0,
            dy: 0,
            da: -25
        }));
        assert!(!w.on_border(WindowIndex {
            dx: 4,
            dy: -4,
            da: 24
        }));
        let zero = WindowIndex::default();
        let a = WindowIndex {
            dx: 1,
            dy: 0,
            da: 0,
        };
        let b = WindowIndex {
            dx: 0,
            dy: 0,
            da: -1,
        };
        assert!(zero.tie_key() < a.tie_key());
        // Same |z|: the smaller rotation offset (−1 < 0) wins.
        assert!(b.tie_key() < a.tie_key());
    }

    #[test]
    fn degenerate_inputs_give_the_single_pose_window() {
        let w = SearchWindow::new(f64::NAN, -1.0, 0.0, 0.01);
        assert_eq!(w.len(), 1);
        assert!(!w.on_border(WindowIndex::default()));
    }
}
