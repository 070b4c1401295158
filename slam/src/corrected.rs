//! The frame the closed loop navigates in once loop closure has corrected the map (issue 14:
//! "the planner's occupancy matrix follows the corrected map").
//!
//! The local SLAM keeps its own frame for good (see [`crate::loop_closure`]); the robot, its
//! goals and its planner live in the world frame, which the optimised graph approximates
//! better once loops have closed. So the closed loop moves into each optimisation's result:
//! its pose is the local pose carried by the correction of the last optimised keyframe
//! (Cartographer's local-to-global transform), and its map is the optimised map of the
//! keyframes up to that optimisation with the keyframes since written at their corrected
//! poses. An optimisation is moved into `apply_lag_keyframes` keyframes after the keyframe
//! that triggered it ([`crate::loop_closure_worker::Closer::snapshot_at`]), so that the robot
//! moves the same way whether the loop closure runs on its thread or inline.

use crate::loop_closure::Snapshot;
use crate::{Map, SlamParams};
use odoless_robot::Pose2;
use odoless_robot::nalgebra::Point2;
use std::collections::VecDeque;

/// The corrected frame: the transform from the local frame and the map in it.
#[derive(Clone, Debug)]
pub struct CorrectedFrame {
    /// Global pose = `transform` ∘ local pose.
    pub transform: Pose2,
    /// Every keyframe so far at its corrected pose.
    pub map: Map,
    /// How many optimisations have been moved into (1 for the first).
    pub applied: u32,
}

impl CorrectedFrame {
    /// A local pose in the corrected frame.
    pub fn place(&self, local: &Pose2) -> Pose2 {
        self.transform.compose(local)
    }
}

/// A keyframe the next snapshot may not hold yet: to be written into the frame it brings.
#[derive(Clone, Debug)]
struct Recent {
    index: usize,
    local: Pose2,
    points: Vec<Point2<f64>>,
    surface: Vec<Point2<f64>>,
}

/// Follows the optimisations as the loop closure leaves them.
#[derive(Clone, Debug)]
pub(crate) struct Follower {
    lag_keyframes: usize,
    /// Keyframes after the newest that a snapshot still to come can hold, oldest first.
    recent: VecDeque<Recent>,
    keyframes: usize,
    frame: Option<CorrectedFrame>,
}

impl Follower {
    pub fn new(params: &SlamParams) -> Self {
        Self {
            lag_keyframes: params.loop_closure.apply_lag_keyframes,
            recent: VecDeque::new(),
            keyframes: 0,
            frame: None,
        }
    }

    pub fn frame(&self) -> Option<&CorrectedFrame> {
        self.frame.as_ref()
    }

    /// Takes in the next keyframe (index = keyframes so far); returns how many keyframes the
    /// snapshot to move into may hold (`None` before the lag has passed).
    pub fn add_keyframe(
        &mut self,
        local: Pose2,
        points: &[Point2<f64>],
        surface: &[Point2<f64>],
    ) -> Option<usize> {
        if let Some(f) = &mut self.frame {
            f.map
                .insert_scan(&f.transform.compose(&local), points, surface);
        }
        self.recent.push_back(Recent {
            index: self.keyframes,
            local,
            points: points.to_vec(),
            surface: surface.to_vec(),
        });
        self.keyframes += 1;
        self.keyframes.checked_sub(self.lag_keyframes)
    }

    /// Moves into `snapshot` (if any) of an optimisation with at most `upto` keyframes, then
    /// forgets the keyframes that no later snapshot can leave out (it will hold more than
    /// `upto`).
    pub fn apply(&mut self, snapshot: Option<Snapshot>, upto: usize) {
        if let Some(s) = snapshot {
            let transform = s.last_global.compose(&s.last_local.inverse());
            let mut map = s.map;
            for r in self.recent.iter().filter(|r| r.index >= s.keyframes) {
                map.insert_scan(&transform.compose(&r.local), &r.points, &r.surface);
            }
            let applied = self.frame.as_ref().map_or(0, |f| f.applied) + 1;
            self.frame = Some(CorrectedFrame {
                transform,
                map,
                applied,
            });
        }
        while self.recent.front().is_some_and(|r| r.index <= upto) {
            self.recent.pop_front();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snapshot(keyframes: usize, last_local: Pose2, last_global: Pose2) -> Snapshot {
        Snapshot {
            keyframes,
            last_local,
            last_global,
            map: Map::new(&SlamParams::default()),
        }
    }

    /// A snapshot is asked for `lag` keyframes late; moving into it corrects the frame by its
    /// last keyframe's correction and writes the keyframes it does not hold at their
    /// corrected poses; the keyframes no later snapshot can leave out are forgotten.
    #[test]
    fn a_snapshot_moves_the_frame_and_rewrites_the_keyframes_since() {
        let params = SlamParams {
            loop_closure: crate::loop_closure::LoopClosureParams {
                apply_lag_keyframes: 2,
                ..Default::default()
            },
            ..SlamParams::default()
        };
        let mut f = Follower::new(&params);
        let wall: Vec<Point2<f64>> = (0..40)
            .map(|i| Point2::new(2.0, -1.0 + 0.05 * f64::from(i)))
            .collect();
        let pose = |i: usize| Pose2::new(0.1 * i as f64, 0.0, 0.0);
        assert_eq!(f.add_keyframe(pose(0), &wall, &[]), None);
        assert_eq!(f.add_keyframe(pose(1), &wall, &[]), Some(0));
        f.apply(None, 0);
        assert!(f.frame().is_none());
        assert_eq!(f.add_keyframe(pose(2), &wall, &[]), Some(1));
        // The optimisation after keyframe 1 (2 keyframes) moved it 0.3 m along y.
        let s = snapshot(2, pose(1), Pose2::new(0.1, 0.3, 0.0));
        f.apply(Some(s), 1);
        let frame = f.frame().expect("moved into the snapshot");
        assert_eq!(frame.applied, 1);
        let corrected = frame.place(&pose(2));
        assert!((corrected.x() - 0.2).abs() < 1e-12 && (corrected.y() - 0.3).abs() < 1e-12);
        // Keyframe 2 is in the corrected map, 0.3 m up: its wall's cells are occupied there.
        let g = frame.map.geometry();
        let at = |x: f64, y: f64| frame.map.is_occupied(g.cell_of(Point2::new(x, y)));
        assert!(at(2.2, 0.3 + 0.5) && !at(2.2, -0.95));
        // Only keyframe 2 is kept for a later snapshot (which holds more than 1).
        assert_eq!(f.recent.len(), 1);
        assert_eq!(f.add_keyframe(pose(3), &wall, &[]), Some(2));
        f.apply(None, 2);
        assert_eq!(f.recent.len(), 1);
    }
}
