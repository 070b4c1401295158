//! The pure scan-to-map matcher (style point 5): a function of borrowed inputs that returns a
//! result struct. It minimises f(z) = 1 − Data_fit(z)/Data_valid (paper eq. 2) over the search
//! window around `guess` (Fig. 5), by brute force or by the fast exact search, and optionally
//! refines the winner below one cell.

use crate::brute_force::{WindowOptimum, brute_force_match};
use crate::fast::{Exclusion, Only, Prepared, fast_match};
use crate::refine::{refine, refine_with_outcome};
use crate::{MatcherKind, Nonholonomic, Penalty, ScoreGrid, SearchWindow, SlamParams, WindowIndex};
use odoless_robot::Pose2;
use odoless_robot::nalgebra::Point2;

/// The outcome of one match.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatchResult {
    /// The estimated sensor pose: the window optimum, refined when refinement is on.
    pub pose: Pose2,
    /// The window optimum itself (guess moved by `z`).
    pub window_pose: Pose2,
    /// The winning correction z of eq. 2, in window steps.
    pub z: WindowIndex,
    /// Data_fit(z) (eq. 3) at the window optimum, in units of g.
    pub score: u32,
    /// Data_fit / (Data_valid · g_max) = 1 − f(z): 1 when every point lands on the best cell.
    pub fit: f64,
    /// Whether the optimum lies on the window's border.
    pub on_border: bool,
    /// Data_valid: the number of points matched.
    pub points: usize,
    /// Grid lookups made by the search.
    pub lookups: u64,
}

/// Matches `points` (sensor frame) against `grid` in the window of `params` around `guess`.
pub fn match_scan(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    guess: Pose2,
    params: &SlamParams,
) -> MatchResult {
    match_in_window(
        grid,
        points,
        guess,
        &SearchWindow::from_params(params),
        params,
    )
}

/// Matches in an explicit window (e.g. the wide relocalisation window); the matcher kind and
/// refinement come from `params`. No motion prior: the best score wins.
pub fn match_in_window(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    guess: Pose2,
    window: &SearchWindow,
    params: &SlamParams,
) -> MatchResult {
    match_step(grid, points, None, guess, window, params, 0.0, None)
}

/// Matches in an explicit window with the motion prior of `params`
/// (`prior_translation_weight`, `prior_rotation_weight`) around `guess`, scaled by
/// `prior_scale` (0: none, 1: as given): the optimum maximises the fit less the prior's cost.
/// For a step from the pose `from` (the previous one; `None`: not a step),
/// `params.nonholonomic_weight` makes a step sideways out of the headings it turned through
/// cost fit too (see [`crate::Nonholonomic`]). `start`, a smaller window's match around the
/// same `guess` with the same points and angle step, is one of this window's candidates: the
/// fast matcher starts from it and prunes sooner (the same optimum; the brute force scores
/// every candidate anyway).
#[allow(clippy::too_many_arguments)]
pub fn match_step(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    from: Option<&Pose2>,
    guess: Pose2,
    window: &SearchWindow,
    params: &SlamParams,
    prior_scale: f64,
    start: Option<&MatchResult>,
) -> MatchResult {
    let penalty = step_penalty(grid, points, from, &guess, window, params, prior_scale);
    let opt: WindowOptimum = match params.matcher {
        MatcherKind::BruteForce => brute_force_match(grid, points, &guess, window, &penalty),
        MatcherKind::Fast => fast_match(
            grid,
            points,
            &guess,
            window,
            &penalty,
            None,
            start.map(|m| (m.z, m.score)),
        ),
    };
    result_of(grid, points, &guess, window, params, opt)
}

/// The cost [`match_step`] takes off each candidate's score: the motion prior around `guess`
/// and, for a step from `from`, the nonholonomic cost.
fn step_penalty(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    from: Option<&Pose2>,
    guess: &Pose2,
    window: &SearchWindow,
    params: &SlamParams,
    prior_scale: f64,
) -> Penalty {
    let g_max = u32::from(grid.max_value());
    let resolution_m = grid.geometry().resolution_m;
    Penalty {
        nonholonomic: from.and_then(|from| {
            Nonholonomic::new(
                from,
                guess,
                params.nonholonomic_weight * prior_scale,
                params.nonholonomic_tolerance_m,
                points.len(),
                g_max,
                resolution_m,
                window.angular_step_rad,
            )
        }),
        ..Penalty::from_fit_weights(
            params.prior_translation_weight * prior_scale,
            params.prior_rotation_weight * prior_scale,
            points.len(),
            g_max,
            resolution_m,
            window.angular_step_rad,
        )
    }
}

/// The match at a window optimum: its pose (refined when `params.refine`), fit and border.
fn result_of(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    guess: &Pose2,
    window: &SearchWindow,
    params: &SlamParams,
    opt: WindowOptimum,
) -> MatchResult {
    let res = grid.geometry().resolution_m;
    let window_pose = window.pose_of(guess, opt.z, res);
    let pose = if params.refine {
        refine(grid, points, &window_pose, res, window.angular_step_rad)
    } else {
        window_pose
    };
    let full = points.len() as f64 * f64::from(grid.max_value());
    MatchResult {
        pose,
        window_pose,
        z: opt.z,
        score: opt.score,
        fit: if full > 0.0 {
            f64::from(opt.score) / full
        } else {
            0.0
        },
        on_border: window.on_border(opt.z),
        points: points.len(),
        lookups: opt.lookups,
    }
}

/// A second place for `points` in the step's window around `guess` (as [`match_step`] with
/// the full prior): the best candidate more than `exclusion_m` (along either axis) from the
/// match `m`, at any of the window's angles, whose score less its prior and nonholonomic costs reaches
/// `m.fit − margin`; `None` when the window holds no such place. The fast search starts from
/// that threshold, so a window without one is rejected after the roots' bounds and a few
/// branches (the brute force's optimum over the same candidates otherwise).
#[allow(clippy::too_many_arguments)]
pub fn second_place(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    from: Option<&Pose2>,
    guess: Pose2,
    window: &SearchWindow,
    params: &SlamParams,
    m: &MatchResult,
    exclusion_m: f64,
    margin: f64,
) -> Option<MatchResult> {
    let res = grid.geometry().resolution_m;
    let full = points.len() as f64 * f64::from(grid.max_value());
    let min_score = ((m.fit - margin) * full).ceil();
    if !(min_score > 0.0 && full > 0.0) {
        return None;
    }
    let exclude = Exclusion {
        dx: ((m.window_pose.x() - guess.x()) / res).round() as i32,
        dy: ((m.window_pose.y() - guess.y()) / res).round() as i32,
        r: (exclusion_m / res).round() as i32,
    };
    let penalty = step_penalty(grid, points, from, &guess, window, params, 1.0);
    let only = Only {
        min_score: Some(min_score as u32),
        exclude: Some(exclude),
        start: None,
    };
    let opt = Prepared::new(grid, points, &guess, window, None).search(&penalty, only)?;
    Some(result_of(grid, points, &guess, window, params, opt))
}

/// Tracking without a window: the prediction `guess` polished directly by the sub-cell
/// refinement, bounded by the first window (`params.first_window_*`). `None` unless the
/// refinement settled inside those bounds (see [`refine_with_outcome`]): then the pose is the
/// floor of the prediction's basin, which at 40 Hz, where the constant-velocity prediction is
/// millimetres off, is the first window's answer without its search. Its fit is the Data_fit
/// at the refined pose; the caller decides whether it stands.
pub fn track(
    grid: &ScoreGrid,
    points: &[Point2<f64>],
    guess: Pose2,
    params: &SlamParams,
) -> Option<MatchResult> {
    if points.is_empty() || grid.max_value() == 0 {
        return None;
    }
    let (pose, settled) = refine_with_outcome(
        grid,
        points,
        &guess,
        params.first_window_linear_m,
        params.first_window_angular_rad,
    );
    if !settled {
        return None;
    }
    // Data_fit (eq. 3) at the refined pose: a window of that one pose.
    let single = SearchWindow::new(
        0.0,
        0.0,
        params.angular_step_rad,
        grid.geometry().resolution_m,
    );
    let score = brute_force_match(grid, points, &pose, &single, &Penalty::default()).score;
    let full = points.len() as f64 * f64::from(grid.max_value());
    Some(MatchResult {
        pose,
        window_pose: pose,
        z: WindowIndex::default(),
        score,
        fit: f64::from(score) / full,
        on_border: false,
        points: points.len(),
        lookups: points.len() as u64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::World;
    use crate::{Map, filter_scan};
    use odoless_robot::LaserSpec;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A random pose in the arena from which no beam is shorter than 20 cm.
    fn free_pose(world: &World, rng: &mut ChaCha8Rng) -> Pose2 {
        loop {
            let p = Pose2::new(
                rng.random_range(0.25..1.75),
                rng.random_range(0.25..1.75),
                rng.random_range(-3.1..3.1),
            );
            let clear = (0..72).all(|k| {
                let a = f64::from(k) * 5f64.to_radians();
                world
                    .range(
                        p.position(),
                        odoless_robot::nalgebra::Vector2::new(a.cos(), a.sin()),
                    )
                    .is_some_and(|r| r > 0.2)
            });
            if clear {
                return p;
            }
        }
    }

    fn points_of(
        world: &World,
        pose: &Pose2,
        noise: f64,
        seed: u64,
        p: &SlamParams,
    ) -> Vec<Point2<f64>> {
        let spec = LaserSpec::default();
        let scan = world.scan(pose, &spec, noise, seed, 0.0, Pose2::identity());
        filter_scan(&scan, &spec, p)
            .points
            .iter()
            .map(|q| q.local)
            .collect()
    }

    /// Cartographer-style round trip: a scan inserted at a seeded random true pose, matched from
    /// a perturbed guess inside the window, comes back within one cell and 0.2°.
    fn round_trip(params: &SlamParams, noise_m: f64, seeds: std::ops::Range<u64>) {
        let world = World::arena();
        for seed in seeds {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let truth = free_pose(&world, &mut rng);
            let mut map = Map::new(params);
            map.insert(&truth, &points_of(&world, &truth, noise_m, seed, params));
            let grid = ScoreGrid::build(&map, params);
            let guess = Pose2::new(
                truth.x() + rng.random_range(-0.04..0.04),
                truth.y() + rng.random_range(-0.04..0.04),
                truth.theta() + rng.random_range(-4.0..4.0f64).to_radians(),
            );
            let all = points_of(&world, &truth, noise_m, seed + 1000, params);
            let pts: Vec<_> = all
                .iter()
                .step_by(params.localisation_stride)
                .copied()
                .collect();
            let m = match_scan(&grid, &pts, guess, params);
            let dx = (m.pose.x() - truth.x()).abs();
            let dy = (m.pose.y() - truth.y()).abs();
            let dth = m.pose.heading_error_rad(&truth).to_degrees();
            assert!(
                dx <= params.resolution_m && dy <= params.resolution_m && dth <= 0.2,
                "seed {seed}: true {truth}, guess {guess}, found {} (fit {:.3}, z {:?})",
                m.pose,
                m.fit,
                m.z
            );
        }
    }

    /// The paper's matcher and score (brute force, binary g) on all points of an exact scan.
    /// (With every 20th point, N = 20, the binary score has plateaus wider than 0.2°: the tie
    /// goes to the smallest |z| and the error reaches a few tenths of a degree.)
    #[test]
    fn round_trip_paper_matcher_exact_scan() {
        let params = SlamParams {
            localisation_stride: 1,
            ..SlamParams::paper()
        };
        round_trip(&params, 0.0, 0..40);
    }

    /// A seeded random pose in the arena and the score grid of one noisy scan from it, with
    /// the generator to draw the rest of the test from.
    fn mapped_at_random(
        world: &World,
        seed: u64,
        params: &SlamParams,
    ) -> (ChaCha8Rng, Pose2, ScoreGrid) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let truth = free_pose(world, &mut rng);
        let mut map = Map::new(params);
        map.insert(&truth, &points_of(world, &truth, 0.01, seed, params));
        let grid = ScoreGrid::build(&map, params);
        (rng, truth, grid)
    }

    /// Tracking (the prediction refined, no window) from predictions a few millimetres and a
    /// few tenths of a degree off, as at 40 Hz: it nearly always settles, within 3 mm and 0.2°
    /// of the truth, on average as close as the first window's answer, and fits at least as
    /// well (measured: 0.4–1.1 % better, off the cells).
    #[test]
    fn tracking_settles_where_the_first_window_would() {
        let params = SlamParams::default();
        let world = World::arena();
        let first = SearchWindow::first_from_params(&params).expect("a first window");
        let mut unsettled = 0;
        // Errors against the truth, summed: tracked (m, °), first window (m, °).
        let mut sums = [0.0f64; 4];
        for seed in 0..40u64 {
            let (mut rng, truth, grid) = mapped_at_random(&world, seed, &params);
            let guess = Pose2::new(
                truth.x() + rng.random_range(-0.004..0.004),
                truth.y() + rng.random_range(-0.004..0.004),
                truth.theta() + rng.random_range(-0.3..0.3f64).to_radians(),
            );
            let pts = points_of(&world, &truth, 0.01, seed + 1000, &params);
            let Some(t) = track(&grid, &pts, guess, &params) else {
                unsettled += 1;
                continue;
            };
            let w = match_step(&grid, &pts, None, guess, &first, &params, 1.0, None);
            let (tm, td) = (
                t.pose.distance_m(&truth),
                t.pose.heading_error_rad(&truth).to_degrees(),
            );
            assert!(
                tm < 0.003 && td < 0.2,
                "seed {seed}: tracked {} vs {truth}",
                t.pose
            );
            sums[0] += tm;
            sums[1] += td;
            sums[2] += w.pose.distance_m(&truth);
            sums[3] += w.pose.heading_error_rad(&truth).to_degrees();
            assert!(
                t.fit >= w.fit - 0.005,
                "seed {seed}: fits {} {}",
                t.fit,
                w.fit
            );
        }
        // Where it does not settle, the first window is searched.
        assert!(unsettled <= 4, "{unsettled} of 40 did not settle");
        // As accurate as the window's answer (measured: 37 of 40 settle, 1.02 mm / 0.053° on
        // average beside the first window's 0.99 mm / 0.052° on the same 37).
        assert!(
            sums[0] <= 1.1 * sums[2] && sums[1] <= 1.1 * sums[3],
            "{sums:?}"
        );
    }

    /// A prediction outside the right basin (3 cm off: beyond the first window's ±2 cm
    /// bounds) is not tracked: the refinement reaches the bounds or the iteration limit
    /// before it settles, and the first window is searched instead.
    #[test]
    fn tracking_refuses_a_prediction_beyond_its_bounds() {
        let params = SlamParams::default();
        let world = World::arena();
        let mut refused = 0;
        for seed in 0..20u64 {
            let (_, truth, grid) = mapped_at_random(&world, seed, &params);
            let guess = Pose2::new(truth.x() + 0.03, truth.y() - 0.03, truth.theta());
            let pts = points_of(&world, &truth, 0.01, seed + 1000, &params);
            match track(&grid, &pts, guess, &params) {
                None => refused += 1,
                // Settled inside the bounds: then it cannot have reached the truth, 4 cm away.
                Some(t) => assert!(
                    t.pose.distance_m(&guess) <= 2f64.sqrt() * params.first_window_linear_m,
                    "seed {seed}: {}",
                    t.pose
                ),
            }
        }
        assert!(refused >= 15, "refused {refused} of 20");
    }

    #[test]
    fn round_trip_default_settings_noisy_scan() {
        round_trip(&SlamParams::default(), 0.01, 0..40);
    }

    /// A corridor slip: in a bare corridor (two parallel walls, no end in range) a scan one
    /// metre on matches equally well anywhere along it. Without a prior the best score by a
    /// hair, metres away in a ±1.6 m window, wins; with the motion prior as a cost the
    /// predicted pose does, and the walls still fix the lateral position and heading.
    #[test]
    fn a_corridor_slip_is_held_by_the_motion_prior() {
        let world = World {
            segments: vec![
                (Point2::new(-60.0, -0.8), Point2::new(60.0, -0.8)),
                (Point2::new(-60.0, 0.8), Point2::new(60.0, 0.8)),
            ],
            circles: vec![],
        };
        let params = SlamParams {
            resolution_m: 0.05,
            score_radius_m: 0.2,
            likelihood_sigma_m: 0.07,
            max_range_m: 20.0,
            ..SlamParams::default()
        };
        // The map of the corridor from x = −4 m to 4 m, scanned every metre.
        let truth = Pose2::new(1.0, 0.05, 0.02);
        let mut map = Map::new(&params);
        for k in 0..9u32 {
            let p = Pose2::new(f64::from(k) - 4.0, 0.0, 0.0);
            map.insert(&p, &points_of(&world, &p, 0.01, u64::from(k), &params));
        }
        let grid = ScoreGrid::build(&map, &params);
        let pts = points_of(&world, &truth, 0.01, 2, &params);
        // The prediction: the last step again (1 m on), 10 cm and 1° off the truth.
        let guess = Pose2::new(0.9, 0.0, 0.0);
        let window = SearchWindow::new(1.6, 1.4, 0.25f64.to_radians(), 0.05);
        let free = match_in_window(&grid, &pts, guess, &window, &params);
        let held = match_step(
            &grid,
            &pts,
            None,
            guess,
            &window,
            &SlamParams {
                prior_translation_weight: 0.01,
                prior_rotation_weight: 0.01,
                ..params.clone()
            },
            1.0,
            None,
        );
        let along = |p: &Pose2| (p.x() - truth.x()).abs();
        eprintln!(
            "free {} fit {} held {} fit {}",
            free.pose, free.fit, held.pose, held.fit
        );
        // Measured: without the prior 1.64 m back along the corridor; with the weights of the
        // CARMEN defaults 0.40 m back (the ridge is not flat to 0.004 of fit, and 0.01 per m²
        // is a weak prior: a slip is held to a fraction, not removed).
        assert!(along(&free.pose) > 1.0, "no prior: {}", free.pose);
        assert!(
            along(&held.pose) < 0.45 && along(&held.pose) < along(&free.pose) / 3.0,
            "prior: {}",
            held.pose
        );
        assert!((held.pose.y() - truth.y()).abs() < 0.03, "{}", held.pose);
        assert!(held.pose.heading_error_rad(&truth).to_degrees() < 0.5);
    }

    /// A corridor with a pillar every 2 m looks the same from every pillar: the window around a
    /// scan's match holds a second place 2 m along it, and `second_place` finds it; in the
    /// arena, where every place looks different, it finds none.
    #[test]
    fn a_second_place_is_found_where_the_corridor_repeats_and_nowhere_else() {
        let mut world = World::default();
        world.add_box(Point2::new(-9.0, -0.8), Point2::new(9.0, 0.8));
        for k in -4..=4 {
            let x = 2.0 * f64::from(k);
            world.add_box(Point2::new(x - 0.3, 0.5), Point2::new(x + 0.3, 0.8));
        }
        let params = SlamParams {
            resolution_m: 0.05,
            score_radius_m: 0.2,
            likelihood_sigma_m: 0.07,
            max_range_m: 3.0,
            prior_translation_weight: 0.0,
            prior_rotation_weight: 0.0,
            ..SlamParams::default()
        };
        // The corridor mapped from three places 2 m apart, so that it is known well past the
        // window either way.
        let mut map = Map::new(&params);
        for x in [-2.0, 0.0, 2.0] {
            let at = Pose2::new(x, 0.0, 0.0);
            map.insert(&at, &points_of(&world, &at, 0.0, 1, &params));
        }
        let grid = ScoreGrid::build(&map, &params);
        let pts = points_of(&world, &Pose2::new(0.1, 0.0, 0.0), 0.0, 2, &params);
        let guess = Pose2::new(0.0, 0.0, 0.0);
        let window = SearchWindow::new(2.5, 0.2, 0.5f64.to_radians(), 0.05);
        let m = match_step(&grid, &pts, None, guess, &window, &params, 1.0, None);
        // Every place 2 m apart fits alike: the match is one of them, the second another.
        let on_a_pillar = |x: f64| ((x - 0.1).rem_euclid(2.0) - 1.0).abs() > 0.94;
        assert!(
            on_a_pillar(m.pose.x()) && m.pose.y().abs() < 0.06,
            "match {}",
            m.pose
        );
        let b = second_place(&grid, &pts, None, guess, &window, &params, &m, 0.5, 0.2)
            .expect("a second place 2 m along");
        assert!(
            on_a_pillar(b.pose.x())
                && (b.pose.x() - m.pose.x()).abs() > 1.8
                && b.pose.y().abs() < 0.06,
            "second place {} (fit {:.3}; match {} fit {:.3})",
            b.pose,
            b.fit,
            m.pose,
            m.fit
        );
        assert!(b.fit >= m.fit - 0.2, "{} {}", b.fit, m.fit);
        // Closer than the exclusion is the same place; a margin it does not reach is no place.
        assert!(second_place(&grid, &pts, None, guess, &window, &params, &m, 5.0, 0.2).is_none());
        let better = MatchResult {
            fit: b.fit + 0.01,
            ..m
        };
        assert!(
            second_place(
                &grid, &pts, None, guess, &window, &params, &better, 0.5, 0.0
            )
            .is_none()
        );
        // The arena: no second place within 0.07 of fit.
        let arena = World::arena();
        let at = Pose2::new(1.0, 1.0, 0.3);
        let mut map = Map::new(&params);
        map.insert(&at, &points_of(&arena, &at, 0.0, 3, &params));
        let grid = ScoreGrid::build(&map, &params);
        let pts = points_of(&arena, &at, 0.0, 4, &params);
        let window = SearchWindow::new(0.6, 0.2, 0.5f64.to_radians(), 0.05);
        let m = match_step(&grid, &pts, None, at, &window, &params, 1.0, None);
        assert!(second_place(&grid, &pts, None, at, &window, &params, &m, 0.3, 0.07).is_none());
    }

    #[test]
    fn fast_equals_brute_force_on_real_maps() {
        let world = World::arena();
        for score in [
            crate::ScoreKind::Binary,
            crate::ScoreKind::Dilated,
            crate::ScoreKind::Likelihood,
        ] {
            let params = SlamParams {
                score,
                refine: false,
                ..SlamParams::default()
            };
            for seed in 0..6 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let truth = free_pose(&world, &mut rng);
                let mut map = Map::new(&params);
                map.insert(&truth, &points_of(&world, &truth, 0.01, seed, &params));
                let grid = ScoreGrid::build(&map, &params);
                let guess = Pose2::new(truth.x() + 0.02, truth.y() - 0.03, truth.theta() + 0.03);
                let pts = points_of(&world, &truth, 0.01, seed + 7, &params);
                let fast = match_scan(&grid, &pts, guess, &params);
                let brute = match_scan(
                    &grid,
                    &pts,
                    guess,
                    &SlamParams {
                        matcher: MatcherKind::BruteForce,
                        ..params.clone()
                    },
                );
                assert_eq!(
                    (fast.score, fast.z),
                    (brute.score, brute.z),
                    "{score:?} seed {seed}"
                );
                assert!(
                    fast.lookups < brute.lookups,
                    "{} vs {}",
                    fast.lookups,
                    brute.lookups
                );
            }
        }
    }
}
