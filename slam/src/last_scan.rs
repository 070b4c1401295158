//! A second opinion from the last inserted scan alone. The submap a scan is matched against
//! holds ten to twenty scans: along a corridor, or where the robot turned in place, the place
//! it is at and a place a metre on can score within a hair of each other there, and the
//! window's prediction decides. The last inserted scan, taken a step before from nearly where
//! the robot is, sees the same surroundings without the older scans' view of them; matched
//! against it, the scan often points at the other place. Its answer is a candidate only: the
//! submap decides, and takes it only where it fits clearly better than the match did (the
//! match was a local optimum that the small window or the prior held on to).

use crate::matcher::{MatchResult, match_in_window};
use crate::slam::match_along;
use crate::{Map, MapKind, ScoreGrid, SearchWindow, SlamParams};
use odoless_robot::Pose2;
use odoless_robot::nalgebra::Point2;

/// Candidates closer than this to the match are the same place, m.
const SAME_PLACE_M: f64 = 0.3;
/// Half-width of the local searches that score a place on either grid, m and rad.
const LOCAL_M: f64 = 0.1;
const LOCAL_RAD: f64 = std::f64::consts::PI / 180.0;
/// Pooled levels of the last scan's grid. It is built at every insertion over the scan's whole
/// reach and searched once, so its pooling costs more than wider root blocks save: 3 (8-cell
/// blocks) against the 5 of the window's roots took its build and search 8.81 → 7.63 G
/// instructions on ACES (callgrind, loop closure inline; the whole replay 32.8 → 31.6 G), the
/// trajectory the same to the bit.
const LEVELS: u32 = 3;

/// The score grid of the last inserted scan alone, at its pose.
#[derive(Clone, Debug)]
pub(crate) struct LastScan {
    grid: ScoreGrid,
}

impl LastScan {
    /// The scan's returns and its surfaces (map frame: written at `pose`), as hits (one scan's
    /// free space says nothing its returns do not), and their score grid.
    pub fn new(
        params: &SlamParams,
        pose: &Pose2,
        points: &[Point2<f64>],
        surface: &[Point2<f64>],
    ) -> Self {
        // Fewer levels than the window's roots use (see `LEVELS`): the same optima, the
        // branch and bound being exact on any pyramid.
        let own = SlamParams {
            map_kind: MapKind::Hits,
            pyramid_levels: LEVELS.min(params.pyramid_levels),
            ..params.clone()
        };
        let mut map = Map::new(&own);
        map.insert_scan(pose, points, surface);
        Self {
            grid: ScoreGrid::build(&map, &own),
        }
    }

    /// A better place than `m` for `points` (the match against `submap` around the
    /// prediction `guess`), or `None`: the last scan's optimum over the normal window's
    /// translations at `m`'s heading, if it lies elsewhere, the last scan prefers it to `m`
    /// by `last_scan_check_margin` of fit, and `submap` fits it (searched locally) at least
    /// `last_scan_check_gain` times as well as `m`, with the local search's optimum inside
    /// it (on its border the submap has no optimum there, only a slope the move would slide
    /// down: infinite-corridor's scan 46, 0.75 m back along the corridor).
    pub fn better_place(
        &self,
        submap: &ScoreGrid,
        points: &[Point2<f64>],
        from: Option<&Pose2>,
        guess: &Pose2,
        m: &MatchResult,
        params: &SlamParams,
    ) -> Option<MatchResult> {
        let (step, res) = (params.angular_step_rad, params.resolution_m);
        let q = match_along(
            &self.grid,
            points,
            from,
            guess,
            m.window_pose.theta(),
            params,
        );
        if q.pose.distance_m(&m.pose) <= SAME_PLACE_M {
            return None;
        }
        let local = SearchWindow::new(LOCAL_M, LOCAL_RAD, step, res);
        let at_match = match_in_window(&self.grid, points, m.pose, &local, params);
        if q.fit <= at_match.fit + params.last_scan_check_margin {
            return None;
        }
        let there = match_in_window(submap, points, q.pose, &local, params);
        (!there.on_border && there.fit >= m.fit * params.last_scan_check_gain).then_some(there)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::World;
    use odoless_robot::nalgebra::Vector2;

    fn params() -> SlamParams {
        SlamParams {
            resolution_m: 0.05,
            window_linear_m: 1.6,
            angular_step_rad: 0.5f64.to_radians(),
            score_radius_m: 0.2,
            likelihood_sigma_m: 0.07,
            pyramid_levels: 5,
            last_scan_check_margin: 0.03,
            ..SlamParams::default()
        }
    }

    /// The returns of a 1° scan of `world` from `pose`, in the sensor frame.
    fn scan(world: &World, pose: &Pose2) -> Vec<Point2<f64>> {
        (0..360)
            .filter_map(|k| {
                let a = f64::from(k).to_radians();
                let d = Vector2::new((pose.theta() + a).cos(), (pose.theta() + a).sin());
                let r = world.range(pose.position(), d)?;
                Some(Point2::new(r * a.cos(), r * a.sin()))
            })
            .collect()
    }

    /// A hall with boxes in it; the robot took its last scan at 2 m and is now at 3 m, but the
    /// match stopped where it was (a local optimum a step short, as after a turn in place).
    fn hall() -> World {
        let mut w = World::default();
        w.add_box(Point2::new(0.0, 0.0), Point2::new(10.0, 4.0));
        w.add_box(Point2::new(1.0, 0.6), Point2::new(1.4, 1.0));
        w.add_box(Point2::new(4.5, 2.8), Point2::new(5.2, 3.3));
        w.add_box(Point2::new(7.0, 0.8), Point2::new(7.3, 1.6));
        w
    }

    fn match_near(grid: &ScoreGrid, points: &[Point2<f64>], at: &Pose2) -> MatchResult {
        let p = params();
        let small = SearchWindow::new(0.05, 1f64.to_radians(), p.angular_step_rad, p.resolution_m);
        match_in_window(grid, points, *at, &small, &p)
    }

    #[test]
    fn the_last_scan_points_at_the_place_a_step_on_and_the_submap_confirms_it() {
        let p = params();
        let world = hall();
        let (before, truth) = (Pose2::new(2.0, 2.0, 0.0), Pose2::new(3.0, 2.0, 0.0));
        let last = scan(&world, &before);
        let mut map = Map::new(&p);
        map.insert_scan(
            &Pose2::new(1.0, 2.0, 0.0),
            &scan(&world, &Pose2::new(1.0, 2.0, 0.0)),
            &[],
        );
        map.insert_scan(&before, &last, &[]);
        let submap = ScoreGrid::build(&map, &p);
        let check = LastScan::new(&p, &before, &last, &[]);
        let now = scan(&world, &truth);
        // Stuck a step short: the prediction (no motion) and the match there.
        let stuck = match_near(&submap, &now, &before);
        let better = check
            .better_place(&submap, &now, None, &before, &stuck, &p)
            .expect("a better place");
        assert!(better.pose.distance_m(&truth) < 0.05, "{:?}", better.pose);
        assert!(
            better.fit > stuck.fit * 1.02,
            "{} against {}",
            better.fit,
            stuck.fit
        );
        // Where the match already is the right place there is nothing to move to.
        let right = match_near(&submap, &now, &truth);
        assert!(
            check
                .better_place(&submap, &now, None, &before, &right, &p)
                .is_none()
        );
        // Off, nothing moves: a margin the last scan cannot give.
        let strict = SlamParams {
            last_scan_check_margin: 1.0,
            ..p.clone()
        };
        assert!(
            check
                .better_place(&submap, &now, None, &before, &stuck, &strict)
                .is_none()
        );
    }

    /// Along a featureless corridor the submap fits a metre on no better than where the match
    /// is: the last scan's answer, whatever it is, does not move the match.
    #[test]
    fn along_a_featureless_corridor_nothing_moves() {
        let p = params();
        let world = World {
            segments: vec![
                (Point2::new(-40.0, 0.0), Point2::new(40.0, 0.0)),
                (Point2::new(-40.0, 2.0), Point2::new(40.0, 2.0)),
            ],
            circles: vec![],
        };
        let (before, truth) = (Pose2::new(0.0, 1.0, 0.0), Pose2::new(1.0, 1.0, 0.0));
        let last = scan(&world, &before);
        let mut map = Map::new(&p);
        map.insert_scan(&before, &last, &[]);
        let submap = ScoreGrid::build(&map, &p);
        let check = LastScan::new(&p, &before, &last, &[]);
        let now = scan(&world, &truth);
        let stuck = match_near(&submap, &now, &before);
        assert!(
            check
                .better_place(&submap, &now, None, &before, &stuck, &p)
                .is_none()
        );
    }
}
