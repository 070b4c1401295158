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
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Penalty {
    /// Cost per squared cell of translation (dx² + dy²), in units of g / [`Penalty::SCALE`].
    pub per_cell2: i64,
    /// Cost per squared angle step (da²), in units of g / [`Penalty::SCALE`].
    pub per_step2: i64,
    /// The cost of a step a wheeled robot cannot make (see [`Nonholonomic`]), when set.
    pub nonholonomic: Option<Nonholonomic>,
}

/// A wheeled robot (differential or skid-steer) drives along its heading: over a step from a
/// pose at heading θ₀ to one at θ₁, turning one way, its displacement points within the
/// double cone of the headings between θ₀ and θ₁ (forward or back); a step sideways out of
/// that cone is one it cannot make, whatever the scan says. Along a corridor or in a
/// rectilinear room the score can hold a near-equal optimum a metre to the side of the truth;
/// this cost, zero inside the cone and within `tolerance_m` of it (slip, a laser mounted off
/// the axis, a heading that does not turn monotonically), lets such an optimum win only when
/// the scan clearly prefers it. Its value at a candidate is the squared distance of the
/// displacement outside the cone (|lateral|·cos h − |along|·sin h for the half-turn h, the
/// lateral and along components taken about the mid heading), less the tolerance, times the
/// weight. It is exact in every matcher: the same floating-point sums at every candidate, and
/// over a block of translations a bound no candidate of the block goes below.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nonholonomic {
    /// The guess less the step's start pose (the previous pose), world frame, m.
    guess_from_start_m: (f64, f64),
    /// The start's heading, rad.
    start_theta_rad: f64,
    /// The guess's heading less the start's, rad.
    guess_turn_rad: f64,
    angular_step_rad: f64,
    resolution_m: f64,
    tolerance_m: f64,
    /// Cost per m² outside the cone and its tolerance, in units of g / [`Penalty::SCALE`].
    per_m2: f64,
}

/// The [`Nonholonomic`] cost's terms at one rotation of the window: the lateral and along
/// components of a candidate's step as `c₀ + c₁·dx + c₂·dy`, and the half-turn's cosine and
/// sine.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NonholonomicAt {
    lateral: [f64; 3],
    along: [f64; 3],
    cos_half_turn: f64,
    sin_half_turn: f64,
}

impl Nonholonomic {
    /// The cost of a step from `start` for a window around `guess` and a match of `points`
    /// points on a grid whose best cell is worth `g_max`: `per_m2` in units of the normalised
    /// fit (a step d m outside the cone's tolerance loses `per_m2·d²` of fit). `None` for a
    /// weight that is not positive and finite.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        start: &Pose2,
        guess: &Pose2,
        per_m2: f64,
        tolerance_m: f64,
        points: usize,
        g_max: u32,
        resolution_m: f64,
        angular_step_rad: f64,
    ) -> Option<Self> {
        let full = points as f64 * f64::from(g_max) * Penalty::SCALE as f64;
        let per_m2 = per_m2 * full;
        (per_m2.is_finite() && per_m2 > 0.0 && tolerance_m.is_finite()).then(|| Self {
            guess_from_start_m: (guess.x() - start.x(), guess.y() - start.y()),
            start_theta_rad: start.theta(),
            guess_turn_rad: guess.theta() - start.theta(),
            angular_step_rad,
            resolution_m,
            tolerance_m: tolerance_m.max(0.0),
            per_m2,
        })
    }

    /// The terms at rotation offset `da` (angle steps).
    pub fn at(&self, da: i32) -> NonholonomicAt {
        use std::f64::consts::{PI, TAU};
        let turn =
            (self.guess_turn_rad + f64::from(da) * self.angular_step_rad + PI).rem_euclid(TAU) - PI;
        let (s, c) = (self.start_theta_rad + 0.5 * turn).sin_cos();
        let (gx, gy) = self.guess_from_start_m;
        let r = self.resolution_m;
        let (sin_half_turn, cos_half_turn) = (0.5 * turn.abs()).sin_cos();
        NonholonomicAt {
            lateral: [-s * gx + c * gy, -s * r, c * r],
            along: [c * gx + s * gy, c * r, s * r],
            cos_half_turn,
            sin_half_turn,
        }
    }

    /// The smallest cost over the translations `[x0, x1] × [y0, y1]` (window cells) at the
    /// rotation of `at`; the cost itself when the block is one cell. The components are
    /// monotonic in dx and in dy (floating-point sums and products by a constant are), so
    /// their extremes over the block lie at its corners.
    pub fn cost(&self, at: &NonholonomicAt, x: (i32, i32), y: (i32, i32)) -> i64 {
        let extremes = |c: &[f64; 3]| {
            let v = |x: i32, y: i32| c[0] + c[1] * f64::from(x) + c[2] * f64::from(y);
            let (xl, xh) = if c[1] >= 0.0 { x } else { (x.1, x.0) };
            let (yl, yh) = if c[2] >= 0.0 { y } else { (y.1, y.0) };
            (v(xl, yl), v(xh, yh))
        };
        let (lo, hi) = extremes(&at.lateral);
        let least_lateral = if lo <= 0.0 && 0.0 <= hi {
            0.0
        } else {
            lo.abs().min(hi.abs())
        };
        let (lo, hi) = extremes(&at.along);
        let most_along = lo.abs().max(hi.abs());
        let outside =
            least_lateral * at.cos_half_turn - most_along * at.sin_half_turn - self.tolerance_m;
        if outside > 0.0 {
            (self.per_m2 * outside * outside).round().min(1e15) as i64
        } else {
            0
        }
    }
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
            nonholonomic: None,
        }
    }

    /// The penalised value of `score` at `z`.
    pub fn value(&self, score: u32, z: WindowIndex) -> i64 {
        let nonholonomic = self
            .nonholonomic
            .map_or(0, |n| n.cost(&n.at(z.da), (z.dx, z.dx), (z.dy, z.dy)));
        let sq = |v: i32| i64::from(v) * i64::from(v);
        i64::from(score) * Self::SCALE
            - self.per_cell2 * (sq(z.dx) + sq(z.dy))
            - self.per_step2 * sq(z.da)
            - nonholonomic
    }

    /// Whether there is no cost at all (the paper).
    pub fn is_zero(&self) -> bool {
        self.per_cell2 == 0 && self.per_step2 == 0 && self.nonholonomic.is_none()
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

    /// A step forward, or sideways after a quarter turn (turn, then drive), is one a wheeled
    /// robot makes and costs nothing; a metre sideways without turning costs the weight times
    /// the squared distance beyond the tolerance; a block's cost is its cheapest cell's.
    #[test]
    fn a_step_sideways_out_of_the_headings_it_turned_through_costs_fit() {
        let (res, step) = (0.05, 1f64.to_radians());
        let start = Pose2::new(2.0, 1.0, 0.0);
        // 100 points on a grid of g_max 10: the full score is 1000 g.
        let c = Nonholonomic::new(&start, &start, 0.5, 0.2, 100, 10, res, step).unwrap();
        let at = |dx: i32, dy: i32, da: i32| c.cost(&c.at(da), (dx, dx), (dy, dy));
        let full = 1000.0 * Penalty::SCALE as f64;
        assert_eq!(at(0, 0, 0), 0);
        assert_eq!(at(20, 0, 0), 0, "a metre forward");
        assert_eq!(at(-20, 0, 0), 0, "a metre back");
        assert_eq!(at(20, 3, 0), 0, "15 cm to the side: within the tolerance");
        assert_eq!(at(0, 20, 0), (0.5 * 0.8f64.powi(2) * full).round() as i64);
        assert_eq!(at(0, 20, 90), 0, "a quarter turn, then a metre");
        assert!(at(0, 20, 30) > 0 && at(0, 20, 30) < at(0, 20, 0));
        // The cost of a block is at most that of any of its cells.
        for (da, x, y) in [(10, (-3, 8), (5, 20)), (0, (-2, 2), (10, 20))] {
            let block = c.cost(&c.at(da), x, y);
            for dx in x.0..=x.1 {
                for dy in y.0..=y.1 {
                    assert!(block <= at(dx, dy, da));
                }
            }
        }
        assert_eq!(c.cost(&c.at(0), (-2, 2), (10, 20)), at(0, 10, 0));
        assert!(at(0, 10, 0) > 0);
        assert!(Nonholonomic::new(&start, &start, 0.0, 0.2, 100, 10, res, step).is_none());
    }

    #[test]
    fn degenerate_inputs_give_the_single_pose_window() {
        let w = SearchWindow::new(f64::NAN, -1.0, 0.0, 0.01);
        assert_eq!(w.len(), 1);
        assert!(!w.on_border(WindowIndex::default()));
    }
}
