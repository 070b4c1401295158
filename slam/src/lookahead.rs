//! A delayed decision between two places (`SlamParams::lookahead_scans`). Along a corridor or
//! after a turn in place, a scan can fit a place a metre from the truth as well as the truth,
//! or better: the submap was built from a few viewpoints only, and its details near one of
//! them pull the scan there. The scan alone cannot tell the two apart, and neither can the
//! motion prior of a robot that starts and stops (its constant-velocity prediction is 1 m
//! off at one scan in twenty on the CARMEN logs). A few scans more can: where the robot went
//! on, the wrong place must be paid for, by scans that fit worse or by a trajectory that
//! jumps back. So where the window holds such a second place, the SLAM follows both (the
//! second in a fork of its local state) for a few scans and keeps the one that scores better
//! over all of them, the way a particle filter keeps its better particle, with two.
//!
//! The score of a side is the sum of its fits, the forking scan's included, less
//! `lookahead_step_change_weight` per m² of the changes between its consecutive steps (a step
//! a metre longer than the one before and one a metre shorter after it is what a slip along
//! a corridor leaves). Measured on the CARMEN logs, the match never replaced (so the same
//! trajectory as without the lookahead), over twelve perturbed starts of ACES and Intel: of
//! 352 second places, 27 were right (the match more than 0.3 m off the reference's step, the
//! second place within it); this score keeps 25 of those and 2 of the 308 wrong ones. The
//! fits alone keep 14 and 5; the fits of the later scans alone 26 and 8; the later scans
//! scored on the map before the fork (thinner walls, no scan of either side in it) 9 and 75.

use crate::Estimate;
use odoless_robot::Pose2;

/// A fork of the SLAM that took the second place at one scan, and the two sides since.
#[derive(Debug)]
pub(crate) struct Pending<S> {
    /// The SLAM's state with the second place taken (no loop closure of its own: the
    /// keyframes wait until the decision).
    pub fork: S,
    /// Scans still to follow after the forking one.
    left: usize,
    /// The poses before the forking scan (the one before that, if any, and the last).
    before: (Option<Pose2>, Pose2),
    /// Each side's fits and poses, from the forking scan on.
    main: Side,
    fork_side: Side,
    /// The fork's estimates, from the forking scan on.
    pub fork_estimates: Vec<Estimate>,
}

/// What one side did since the fork.
#[derive(Debug, Default)]
struct Side {
    fits: f64,
    poses: Vec<Pose2>,
}

impl Side {
    fn push(&mut self, e: &Estimate) {
        self.fits += e.fit;
        self.poses.push(e.pose);
    }

    /// The fits less `weight` per m² of the changes between consecutive steps, the step into
    /// the forking scan included.
    fn score(&self, before: &(Option<Pose2>, Pose2), weight: f64) -> f64 {
        let poses: Vec<Pose2> = before
            .0
            .iter()
            .chain(std::iter::once(&before.1))
            .chain(&self.poses)
            .copied()
            .collect();
        let steps: Vec<Pose2> = poses.windows(2).map(|w| w[0].between(&w[1])).collect();
        let changes: f64 = steps
            .windows(2)
            .map(|s| (s[1].x() - s[0].x()).powi(2) + (s[1].y() - s[0].y()).powi(2))
            .sum();
        self.fits - weight * changes
    }
}

impl<S> Pending<S> {
    /// A fork at a scan the match placed at `main` and the fork at `fork` (their estimates),
    /// after the poses `before`, to follow for `scans` more.
    pub fn new(
        fork: S,
        scans: usize,
        before: (Option<Pose2>, Pose2),
        main: &Estimate,
        forked_at: Estimate,
    ) -> Self {
        let (mut m, mut f) = (Side::default(), Side::default());
        m.push(main);
        f.push(&forked_at);
        Self {
            fork,
            left: scans,
            before,
            main: m,
            fork_side: f,
            fork_estimates: vec![forked_at],
        }
    }

    /// Adds one later scan as each side placed it; whether the comparison is complete.
    pub fn tally(&mut self, main: &Estimate, fork: Estimate) -> bool {
        self.main.push(main);
        self.fork_side.push(&fork);
        self.fork_estimates.push(fork);
        self.left = self.left.saturating_sub(1);
        self.left == 0
    }

    /// The two sides' scores, the match's first (see the module's note).
    pub fn scores(&self, step_change_weight: f64) -> (f64, f64) {
        (
            self.main.score(&self.before, step_change_weight),
            self.fork_side.score(&self.before, step_change_weight),
        )
    }

    /// Whether the second place won (a tie keeps the match).
    pub fn fork_wins(&self, step_change_weight: f64) -> bool {
        let (main, fork) = self.scores(step_change_weight);
        fork > main
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64, fit: f64) -> Estimate {
        Estimate {
            fit,
            ..Estimate::uncertain(0.0, Pose2::new(x, 0.0, 0.0), None)
        }
    }

    /// A robot driving a metre a scan: the match slipped a metre on at the forking scan and
    /// came back two scans later; the fork stayed on the reference. With fits a little better
    /// along the slip, the steps' changes decide; with much better fits, the fits do.
    #[test]
    fn a_slip_that_jumps_back_loses_unless_its_scans_fit_clearly_better() {
        let before = (Some(Pose2::new(-1.0, 0.0, 0.0)), Pose2::new(0.0, 0.0, 0.0));
        let run = |slip_fit: f64| {
            let mut p = Pending::new((), 2, before, &at(2.0, slip_fit), at(1.0, 0.8));
            assert!(!p.tally(&at(3.0, slip_fit), at(2.0, 0.8)));
            assert!(p.tally(&at(3.0, slip_fit), at(3.0, 0.8)));
            p
        };
        // Steps along the slip: 1, 2, 1, 0: changes 1, 1, 1 (3 m²); along the fork none.
        let p = run(0.85);
        let (m, f) = p.scores(0.05);
        assert!((m - (3.0 * 0.85 - 0.15)).abs() < 1e-12 && (f - 2.4).abs() < 1e-12);
        assert!(p.fork_wins(0.05));
        assert!(!p.fork_wins(0.0), "on fits alone the slip wins");
        assert!(
            !run(0.9).fork_wins(0.05),
            "fits 0.1 better a scan outweigh 3 m² at 0.05"
        );
        assert_eq!(p.fork_estimates.len(), 3);
    }
}
