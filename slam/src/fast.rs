//! The fast exact matcher: branch and bound over the max-pooled score pyramid (Olson 2009,
//! "Real-time correlative scan matching"; Hess et al. 2016, Cartographer's
//! `FastCorrelativeScanMatcher2D`). It returns exactly the brute force's optimum — the same
//! Data_fit (eq. 3) and the same z under the tie-break of [`WindowIndex::tie_key`] — for every
//! input, because
//! - both score the same cells (the scan is rotated once per angle by
//!   [`crate::discrete::rotated_cells`], then moved by whole cells),
//! - a node of level h covers the translations `[x0, x0 + 2^h) × [y0, y0 + 2^h)` of one angle,
//!   and its bound Σ pool_h(cell + (x0, y0)) is at least the score of each of them,
//! - a node is dropped only when its bound is below the best score found, or equal to it while
//!   no candidate inside it can have a smaller tie key than the best one.
//!
//! With a [`Penalty`] (the motion prior) the search maximises score · SCALE − cost(z); a node's
//! bound is then its score bound less the smallest cost of its candidates, which is still at
//! least the value of each of them, so the optimum is again the brute force's.

use crate::brute_force::{WindowOptimum, better};
use crate::discrete::{RotatedScans, ScaledPoints};
use crate::{NonholonomicAt, Penalty, ScoreGrid, SearchWindow, WindowIndex};
use odoless_robot::Pose2;
use odoless_robot::nalgebra::Point2;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Node {
    angle: usize,
    x0: i32,
    y0: i32,
    level: u32,
    bound: u32,
}

struct Search<'a> {
    grid: &'a ScoreGrid,
    scans: &'a RotatedScans,
    window: SearchWindow,
    penalty: Penalty,
    /// The [`Nonholonomic`] cost's terms at each angle of the window (empty without it).
    nonholonomic: Vec<NonholonomicAt>,
    /// The best (penalised value, z) so far, and its score.
    best: Option<(i64, WindowIndex)>,
    best_score: u32,
    lookups: u64,
    /// Translations no candidate may have: the square of half-side `r` cells around
    /// (`dx`, `dy`), at every angle (see [`Exclusion`]).
    exclude: Option<Exclusion>,
}

/// The translations `[dx − r, dx + r] × [dy − r, dy + r]` (window cells) that a search
/// leaves out ([`Only::exclude`]): is there another place, away from an optimum, that scores
/// nearly as well? A corridor's doors or a building's repeated rooms make such a second
/// optimum metres from the first, which a test of the optimum's neighbourhood cannot see. The
/// search's optimum, when there is one, is the brute force's over the same candidates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Exclusion {
    /// Centre, window cells.
    pub dx: i32,
    /// Centre, window cells.
    pub dy: i32,
    /// Half-side, cells.
    pub r: i32,
}

impl Exclusion {
    fn holds(&self, x: i32, y: i32) -> bool {
        (x - self.dx).abs() <= self.r && (y - self.dy).abs() <= self.r
    }

    /// Whether the block `[x0, x0 + size) × [y0, y0 + size)` lies inside.
    fn covers(&self, x0: i32, y0: i32, size: i32) -> bool {
        self.holds(x0, y0) && self.holds(x0 + size - 1, y0 + size - 1)
    }
}

/// Smallest square over the integers in `[a, b]`.
fn min_sq(a: i32, b: i32) -> i64 {
    if a <= 0 && 0 <= b {
        0
    } else {
        let m = i64::from(a.abs().min(b.abs()));
        m * m
    }
}

impl Search<'_> {
    fn da(&self, angle: usize) -> i32 {
        angle as i32 - self.window.angular_steps
    }

    /// A key no candidate of the node can beat (see [`WindowIndex::tie_key`]).
    /// The smallest dx² + dy² over the node's translations.
    fn min_translation_sq(&self, n: &Node) -> i64 {
        let w = self.window.linear_cells;
        let size = 1i32 << n.level;
        min_sq(n.x0, (n.x0 + size - 1).min(w)) + min_sq(n.y0, (n.y0 + size - 1).min(w))
    }

    fn lower_key(&self, n: &Node) -> (i64, i32, i32, i32) {
        let da = self.da(n.angle);
        let sq = self.min_translation_sq(n);
        (sq + i64::from(da) * i64::from(da), da, n.x0, n.y0)
    }

    /// An upper bound of the penalised value of the node's candidates: its score bound less
    /// the smallest cost over its translations (all of one angle).
    fn value_bound(&self, n: &Node) -> i64 {
        let da = i64::from(self.da(n.angle));
        i64::from(n.bound) * Penalty::SCALE
            - self.penalty.per_cell2 * self.min_translation_sq(n)
            - self.penalty.per_step2 * da * da
            - self.nonholonomic_cost(n)
    }

    /// The smallest [`Nonholonomic`] cost over the node's translations.
    fn nonholonomic_cost(&self, n: &Node) -> i64 {
        match (&self.penalty.nonholonomic, self.nonholonomic.get(n.angle)) {
            (Some(c), Some(at)) => {
                let w = self.window.linear_cells;
                let size = 1i32 << n.level;
                let x = (n.x0, (n.x0 + size - 1).min(w));
                let y = (n.y0, (n.y0 + size - 1).min(w));
                c.cost(at, x, y)
            }
            _ => 0,
        }
    }

    /// The node's order key: its value bound (highest first) and lower key.
    fn key(&self, n: &Node) -> NodeKey {
        (std::cmp::Reverse(self.value_bound(n)), self.lower_key(n))
    }

    /// Whether no candidate of the node can beat the best so far (or it is excluded), from
    /// its key computed once (a key does not change as the search goes on; the best does).
    fn prunable_by(&self, n: &Node, key: &NodeKey) -> bool {
        if self
            .exclude
            .is_some_and(|e| e.covers(n.x0, n.y0, 1 << n.level))
        {
            return true;
        }
        match self.best {
            None => false,
            Some((s, z)) => {
                let b = key.0.0;
                b < s || (b == s && key.1 >= z.tie_key())
            }
        }
    }

    /// Searches the node, whose [`Search::key`] the caller computed: at one cell its value
    /// bound is the candidate's value itself (the same sums as [`Penalty::value`]).
    fn descend(&mut self, n: Node, key: &NodeKey) {
        if n.level == 0 {
            if self.exclude.is_some_and(|e| e.holds(n.x0, n.y0)) {
                return;
            }
            let z = WindowIndex {
                dx: n.x0,
                dy: n.y0,
                da: self.da(n.angle),
            };
            let value = key.0.0;
            if better(value, z, self.best) {
                self.best = Some((value, z));
                self.best_score = n.bound;
            }
            return;
        }
        let level = n.level - 1;
        let half = 1i32 << level;
        let w = self.window.linear_cells;
        // The children inside the window, scored in one pass over the points.
        let (x1, y1) = (n.x0 + half, n.y0 + half);
        let (wide, tall) = (x1 <= w, y1 <= w);
        let bounds = self
            .scans
            .quad_scores(n.angle, self.grid, n.level, (n.x0, n.y0));
        let all = [(n.x0, n.y0), (x1, n.y0), (n.x0, y1), (x1, y1)];
        let inside = [true, wide, tall, wide && tall];
        let mut offsets = [(n.x0, n.y0); 4];
        let mut child_bounds = [0u32; 4];
        let mut count = 0;
        for k in 0..4 {
            if inside[k] {
                offsets[count] = all[k];
                child_bounds[count] = bounds[k];
                count += 1;
            }
        }
        let bounds = child_bounds;
        self.lookups += (count * self.scans.len(n.angle)) as u64;
        let mut children = [n; 4];
        for k in 0..count {
            children[k] = Node {
                angle: n.angle,
                x0: offsets[k].0,
                y0: offsets[k].1,
                level,
                bound: bounds[k],
            };
        }
        // Most promising first: highest bound, then smallest lower key (unique per node).
        let mut keyed = [(NodeKey::default(), n); 4];
        for k in 0..count {
            keyed[k] = (self.key(&children[k]), children[k]);
        }
        let keyed = &mut keyed[..count];
        keyed.sort_unstable_by_key(|a| a.0);
        for (key, c) in keyed.iter() {
            if !self.prunable_by(c, key) {
                self.descend(*c, key);
            }
        }
    }
}

/// A node's order key (see [`Search::key`]).
type NodeKey = (std::cmp::Reverse<i64>, (i64, i32, i32, i32));

/// Point passes (angles × root groups × points) below which the roots are bounded on one
/// thread: a few milliseconds of work, against some 20 µs to start a thread. The robot's
/// small windows (11 to 51 angles, 50 000 passes) stay on one; a log's ±80° window (641
/// angles, about a million passes) is split.
const PARALLEL_MIN_PASSES: usize = 1 << 18;

/// Threads to bound `passes` point passes of roots with: the cores there are (at most 4),
/// one below [`PARALLEL_MIN_PASSES`].
fn threads_for(passes: usize) -> usize {
    static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    if passes < PARALLEL_MIN_PASSES {
        return 1;
    }
    let cores = *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    cores.min(4)
}

/// The pyramid level of the root nodes for `window` on `grid`: root blocks about a quarter of
/// the translation span, at least 8 cells, and no more levels than the grid has. Measured on the
/// paper-arena survey (`odoless bench matcher`): one root covering the whole window has bounds
/// so loose that most of them are expanded; many small roots cost one pass over the points
/// each. The paper's 11-cell span gets 8-cell roots (2 × 2 per angle), the 101-cell wide window
/// 32-cell roots (4 × 4 per angle).
pub fn top_level(grid: &ScoreGrid, window: &SearchWindow) -> u32 {
    let span = (2 * window.linear_cells + 1) as u32;
    let quarter = span.div_ceil(4).max(8);
    let needed = u32::BITS - (quarter - 1).leading_zeros();
    needed.min(grid.pyramid_levels())
}

/// Branch and bound over the window; the same optimum as
/// [`crate::brute_force::brute_force_match`]. `max_level` caps the pyramid level of the roots
/// (`None`: [`top_level`]); `start` is a candidate already scored to start from (see
/// [`Only::start`]), which leaves the optimum as it is.
pub fn fast_match(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    guess: &Pose2,
    window: &SearchWindow,
    penalty: &Penalty,
    max_level: Option<u32>,
    start: Option<(WindowIndex, u32)>,
) -> WindowOptimum {
    Prepared::new(grid, points, guess, window, max_level)
        .search(
            penalty,
            Only {
                start,
                ..Only::default()
            },
        )
        .unwrap_or(WindowOptimum {
            z: WindowIndex::default(),
            score: 0,
            lookups: 0,
        })
}

/// The best candidate of the window whose score is at least `min_score`, or `None` when no
/// candidate reaches it (no penalty). Starting from the threshold as the best value found
/// prunes every node whose bound is below it, so a window that holds no match is rejected
/// after the roots' bounds alone: what makes a loop-closure search over several metres and
/// many older submaps affordable (Hess et al. 2016, §V-C). Its optimum, when there is one, is
/// the brute force's.
pub fn fast_match_at_least(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    guess: &Pose2,
    window: &SearchWindow,
    min_score: u32,
) -> Option<WindowOptimum> {
    Prepared::new(grid, points, guess, window, None).search(
        &Penalty::default(),
        Only {
            min_score: Some(min_score),
            exclude: None,
            start: None,
        },
    )
}

/// Which candidates a search may return: those scoring at least `min_score`, outside
/// `exclude`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Only {
    /// The smallest score returned (none: any).
    pub min_score: Option<u32>,
    /// The translations never returned (none: all allowed).
    pub exclude: Option<Exclusion>,
    /// A candidate of the window already scored, (z, Data_fit at z), to start from instead of
    /// the prediction when it is better: a smaller window's optimum around the same guess,
    /// with the same points and angle step. It is one of the window's candidates, so the
    /// optimum is the same; the search only prunes sooner.
    pub start: Option<(WindowIndex, u32)>,
}

/// A candidate no real one ties with: its tie key is larger than any window's.
const NO_CANDIDATE: WindowIndex = WindowIndex {
    dx: 1 << 24,
    dy: 1 << 24,
    da: 1 << 24,
};

/// The part of a search that depends on the points and the window only: the scan rotated to
/// every angle of the window, the prediction's score and the roots' bounds. Searched more than
/// once (an optimum, then a second one elsewhere), it is computed once.
pub struct Prepared<'a> {
    grid: &'a ScoreGrid,
    window: SearchWindow,
    scans: RotatedScans,
    /// Data_fit at z = 0 and the lookups it took.
    centre: (u32, u64),
    /// Every root with its bound, and the lookups the bounds took.
    roots: Vec<Node>,
    root_lookups: u64,
}

impl<'a> Prepared<'a> {
    /// Rotates `points` to every angle of `window` around `guess` and bounds the roots (at
    /// [`top_level`], capped by `max_level`).
    pub fn new(
        grid: &'a ScoreGrid,
        points: &[Point2<f64>],
        guess: &Pose2,
        window: &SearchWindow,
        max_level: Option<u32>,
    ) -> Self {
        Self::with_threads(grid, points, guess, window, max_level, None)
    }

    /// [`Self::new`] with the roots bounded on `threads` threads (`None`: as many as the
    /// work is worth, see [`threads_for`]).
    fn with_threads(
        grid: &'a ScoreGrid,
        points: &[Point2<f64>],
        guess: &Pose2,
        window: &SearchWindow,
        max_level: Option<u32>,
        threads: Option<usize>,
    ) -> Self {
        let top =
            max_level.map_or_else(|| top_level(grid, window), |m| m.min(grid.pyramid_levels()));
        let size = 1i32 << top;
        let w = window.linear_cells;
        let scaled = ScaledPoints::new(points, grid.geometry());
        // Quads read up to `size` beyond a root's origin (see `RotatedScans::quad_scores`).
        let scans = RotatedScans::new(&scaled, guess, window, grid, w, w + size);
        let centre_angle = window.angular_steps as usize;
        let [s0] = scans.scores(centre_angle, grid, 0, [(0, 0)]);
        let centre = (s0, scans.len(centre_angle) as u64);
        // The roots, scored a 2 × 2 group at a time (one pass over the points, one load each).
        let origins: Vec<(i32, i32)> = (-w..=w)
            .step_by(2 * size as usize)
            .flat_map(|y0| (-w..=w).step_by(2 * size as usize).map(move |x0| (x0, y0)))
            .collect();
        // Each angle's roots are bounded on their own: in a wide window (hundreds of angles,
        // each a pass over the points per 2 × 2 group of roots) the angles are split over
        // the cores, and the roots joined in angle order, so the result is the same.
        let angles = window.angular_count();
        let bound_angles = |range: std::ops::Range<usize>| {
            let mut roots = Vec::with_capacity(4 * origins.len() * range.len());
            let mut lookups = 0;
            for angle in range {
                for &(x0, y0) in &origins {
                    let bounds = scans.quad_scores(angle, grid, top + 1, (x0, y0));
                    let group = [
                        (x0, y0),
                        (x0 + size, y0),
                        (x0, y0 + size),
                        (x0 + size, y0 + size),
                    ];
                    for (k, &(rx, ry)) in group.iter().enumerate() {
                        if rx <= w && ry <= w {
                            lookups += scans.len(angle) as u64;
                            roots.push(Node {
                                angle,
                                x0: rx,
                                y0: ry,
                                level: top,
                                bound: bounds[k],
                            });
                        }
                    }
                }
            }
            (roots, lookups)
        };
        let threads = threads.unwrap_or_else(|| threads_for(angles * origins.len() * points.len()));
        let (roots, root_lookups) = if threads <= 1 {
            bound_angles(0..angles)
        } else {
            let chunk = angles.div_ceil(threads);
            std::thread::scope(|scope| {
                let parts: Vec<_> = (0..angles)
                    .step_by(chunk)
                    .map(|a0| {
                        let part = a0..(a0 + chunk).min(angles);
                        let bound_angles = &bound_angles;
                        scope.spawn(move || bound_angles(part))
                    })
                    .collect();
                let mut roots = Vec::new();
                let mut lookups = 0;
                for part in parts {
                    // A panic in a part is a bug of this function: passed on as it is.
                    let (r, l) = part.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
                    roots.extend(r);
                    lookups += l;
                }
                (roots, lookups)
            })
        };
        Self {
            grid,
            window: *window,
            scans,
            centre,
            roots,
            root_lookups,
        }
    }

    /// The best candidate under `penalty` among those `only` allows (see
    /// [`fast_match_at_least`], [`Exclusion`]); `None` when none qualifies.
    pub fn search(&self, penalty: &Penalty, only: Only) -> Option<WindowOptimum> {
        let Only {
            min_score,
            exclude,
            start,
        } = only;
        let mut search = Search {
            grid: self.grid,
            scans: &self.scans,
            window: self.window,
            penalty: *penalty,
            nonholonomic: penalty.nonholonomic.map_or_else(Vec::new, |c| {
                let a = self.window.angular_steps;
                (-a..=a).map(|da| c.at(da)).collect()
            }),
            best: None,
            best_score: 0,
            lookups: self.centre.1 + self.root_lookups,
            exclude,
        };
        // The prediction itself first (z = 0): a good best score from the start, so that the
        // roots' bounds prune at once.
        let s0 = self.centre.0;
        search.best = Some((
            penalty.value(s0, WindowIndex::default()),
            WindowIndex::default(),
        ));
        search.best_score = s0;
        let centre_excluded = exclude.is_some_and(|e| e.holds(0, 0));
        if centre_excluded && min_score.is_none() {
            search.best = None;
            search.best_score = 0;
        }
        if let Some(min) = min_score.filter(|&m| s0 < m || centre_excluded) {
            search.best = Some((i64::from(min) * Penalty::SCALE - 1, NO_CANDIDATE));
            search.best_score = 0;
        }
        if let Some((z, score)) = start
            && self.window.contains(z)
            && !exclude.is_some_and(|e| e.holds(z.dx, z.dy))
            && min_score.is_none_or(|m| score >= m)
        {
            let value = penalty.value(score, z);
            if better(value, z, search.best) {
                search.best = Some((value, z));
                search.best_score = score;
            }
        }
        // Thousands of roots in a wide window: each one's key computed once, not at each
        // comparison or test (the keys are unique, so the order is the children's).
        let mut roots: Vec<(NodeKey, Node)> = self
            .roots
            .iter()
            .map(|n| (search.key(n), *n))
            .filter(|(key, n)| !search.prunable_by(n, key))
            .collect();
        roots.sort_unstable_by_key(|a| a.0);
        for (key, n) in roots {
            if !search.prunable_by(&n, &key) {
                search.descend(n, &key);
            }
        }
        let z = search.best.map_or(WindowIndex::default(), |(_, z)| z);
        if z == NO_CANDIDATE || min_score.is_some_and(|m| search.best_score < m) {
            return None;
        }
        Some(WindowOptimum {
            z,
            score: search.best_score,
            lookups: search.lookups,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Nonholonomic;
    use crate::brute_force::brute_force_match;
    use crate::score::Layout;
    use odoless_robot::{Cell, GridGeometry};
    use proptest::prelude::*;

    /// A random map: walls, blobs and noise of random values (binary or 0..=255), so that
    /// plateaus and exact ties are common.
    fn map_strategy() -> impl Strategy<Value = (GridGeometry, Vec<u8>, u32)> {
        (
            20u32..90,
            20u32..90,
            any::<u64>(),
            prop_oneof![Just(1u8), Just(3u8), Just(255u8)],
            0.0..0.4f64,
            0u32..7,
        )
            .prop_map(|(w, h, seed, top, density, levels)| {
                let geometry = GridGeometry {
                    origin_m: [-0.3, -0.25],
                    resolution_m: 0.01,
                    width: w,
                    height: h,
                };
                let mut s = seed;
                let mut next = move || {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    s
                };
                let mut values = vec![0u8; geometry.len()];
                // A few straight walls.
                for _ in 0..(next() % 4) {
                    let horizontal = next() % 2 == 0;
                    let at = (next() % u64::from(if horizontal { h } else { w })) as usize;
                    let v = 1 + (next() % u64::from(top)) as u8;
                    let v = v.min(top);
                    for k in 0..(if horizontal { w } else { h }) as usize {
                        let i = if horizontal {
                            at * w as usize + k
                        } else {
                            k * w as usize + at
                        };
                        values[i] = v;
                    }
                }
                // Random cells.
                for v in values.iter_mut() {
                    if (next() % 1000) as f64 / 1000.0 < density {
                        *v = (1 + next() % u64::from(top)) as u8;
                    }
                }
                (geometry, values, levels)
            })
    }

    fn points_strategy() -> impl Strategy<Value = Vec<Point2<f64>>> {
        prop::collection::vec((-0.8..0.8f64, -0.8..0.8f64), 0..60)
            .prop_map(|v| v.into_iter().map(|(x, y)| Point2::new(x, y)).collect())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        /// The key correctness proof: on any map, scan, guess and window the fast matcher finds
        /// the brute force's optimum — the same score and the same z — on a dense grid and on
        /// a tiled one, with the tile boundaries anywhere.
        #[test]
        fn fast_equals_brute_force(
            (geometry, values, levels) in map_strategy(),
            points in points_strategy(),
            gx in 0.0..0.7f64,
            gy in 0.0..0.6f64,
            gt in -3.2..3.2f64,
            linear_cells in 0i32..9,
            angular_steps in 0i32..8,
            step_deg in 0.05..3.0f64,
            layout in prop::sample::select(vec![Layout::Auto, Layout::Tiled]),
            offset in (-64i32..64, -64i32..64),
            penalty in prop_oneof![
                Just((0i64, 0i64)),
                (0i64..5000, 0i64..5000),
                (0i64..400_000, 0i64..400_000),
            ],
            nonholonomic in prop::option::of((
                -0.4..0.4f64, -0.4..0.4f64, -3.2..3.2f64, 0.0..0.1f64, 0.0..100.0f64,
            )),
        ) {
            let guess = Pose2::new(gx - 0.3, gy - 0.25, gt);
            // A step from a start near the guess, with a cost for going sideways.
            let nonholonomic = nonholonomic.and_then(|(sx, sy, st, tolerance_m, per_m2)| {
                let start = Pose2::new(guess.x() + sx, guess.y() + sy, st);
                let (res, g_max) = (geometry.resolution_m, 255);
                let step = step_deg.to_radians();
                Nonholonomic::new(&start, &guess, per_m2, tolerance_m, points.len(), g_max, res, step)
            });
            let penalty = Penalty { per_cell2: penalty.0, per_step2: penalty.1, nonholonomic };
            let offset = Cell::new(offset.0, offset.1);
            let grid = ScoreGrid::from_values_in(geometry, values, levels, layout, offset);
            prop_assert_eq!(grid.is_tiled(), layout == Layout::Tiled);
            let window = SearchWindow {
                linear_cells,
                angular_steps,
                angular_step_rad: step_deg.to_radians(),
            };
            let brute = brute_force_match(&grid, &points, &guess, &window, &penalty);
            let fast = fast_match(&grid, &points, &guess, &window, &penalty, None, None);
            prop_assert_eq!((fast.score, fast.z), (brute.score, brute.z));
            // With a threshold: the same optimum when it reaches it, none when it does not.
            let min = brute.score.saturating_sub(3) + (gx * 7.0) as u32;
            if penalty.is_zero() {
                let above = fast_match_at_least(&grid, &points, &guess, &window, min);
                if brute.score >= min {
                    let a = above.expect("the optimum reaches the threshold");
                    prop_assert_eq!((a.score, a.z), (brute.score, brute.z));
                } else {
                    prop_assert!(above.is_none());
                }
            }
            // Elsewhere: the best candidate outside a square round the optimum, by brute
            // force over the same candidates.
            if penalty.is_zero() {
                let exclude = Exclusion { dx: brute.z.dx, dy: brute.z.dy, r: (gy * 5.0) as i32 };
                let min = (brute.score / 2).max(1);
                let g = grid.geometry();
                let scaled = ScaledPoints::new(&points, g);
                let mut best: Option<(i64, WindowIndex)> = None;
                for da in -window.angular_steps..=window.angular_steps {
                    let cells = scaled.cells(&guess, &window, da, g);
                    for dy in -window.linear_cells..=window.linear_cells {
                        for dx in -window.linear_cells..=window.linear_cells {
                            if exclude.holds(dx, dy) {
                                continue;
                            }
                            let score: u32 = cells
                                .iter()
                                .map(|c| u32::from(grid.value(Cell::new(c.ix + dx, c.iy + dy))))
                                .sum();
                            let z = WindowIndex { dx, dy, da };
                            if score >= min && better(i64::from(score), z, best) {
                                best = Some((i64::from(score), z));
                            }
                        }
                    }
                }
                let prepared = Prepared::new(&grid, &points, &guess, &window, None);
                let only = |exclude| Only {
                    min_score: Some(min),
                    exclude,
                    start: None,
                };
                // Searched twice, as the loop closure does: first the optimum, then elsewhere.
                let first = prepared.search(&penalty, only(None)).map(|f| (f.score, f.z));
                prop_assert_eq!(first, (brute.score >= min).then_some((brute.score, brute.z)));
                let found = prepared.search(&penalty, only(Some(exclude)));
                prop_assert_eq!(
                    found.map(|f| (i64::from(f.score), f.z)),
                    best,
                    "exclusion {:?}",
                    exclude
                );
            }
            // Started from a smaller window's optimum (the first window's, around the same
            // guess): the same optimum as the brute force over the whole window.
            let small = SearchWindow {
                linear_cells: linear_cells / 2,
                angular_steps: angular_steps / 2,
                ..window
            };
            let inner = fast_match(&grid, &points, &guess, &small, &penalty, None, None);
            let from = fast_match(
                &grid, &points, &guess, &window, &penalty, None, Some((inner.z, inner.score)),
            );
            prop_assert_eq!((from.score, from.z), (brute.score, brute.z));
            // The roots bounded on several threads are the roots bounded on one, in order.
            let one = Prepared::with_threads(&grid, &points, &guess, &window, None, Some(1));
            let three = Prepared::with_threads(&grid, &points, &guess, &window, None, Some(3));
            prop_assert_eq!(&one.roots, &three.roots);
            prop_assert_eq!(one.root_lookups, three.root_lookups);
            let found = three.search(&penalty, Only::default()).map(|f| (f.score, f.z));
            prop_assert_eq!(found, Some((brute.score, brute.z)));
            // And with every possible cap on the pyramid.
            for cap in 0..=levels {
                let f = fast_match(&grid, &points, &guess, &window, &penalty, Some(cap), None);
                prop_assert_eq!((f.score, f.z), (brute.score, brute.z), "cap {}", cap);
            }
        }
    }

    #[test]
    fn an_empty_scan_or_empty_map_gives_the_guess() {
        let geometry = GridGeometry {
            origin_m: [0.0, 0.0],
            resolution_m: 0.01,
            width: 30,
            height: 30,
        };
        let grid = ScoreGrid::from_values(geometry, vec![0; 900], 3);
        let w = SearchWindow::paper();
        let p = [Point2::new(0.1, 0.1)];
        for pts in [&p[..], &[]] {
            let f = fast_match(
                &grid,
                pts,
                &Pose2::new(0.15, 0.15, 0.0),
                &w,
                &Penalty::default(),
                None,
                None,
            );
            assert_eq!((f.score, f.z), (0, WindowIndex::default()));
        }
    }
}
