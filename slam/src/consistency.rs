//! How well a trajectory agrees with its own scans, with no reference at all: each scan is
//! matched again, in a small window around its pose, against a map of its neighbours' scans
//! placed at their poses, and the correction the match asks for is that pose's disagreement
//! with the laser data. A self-consistent trajectory asks for corrections of the order of the
//! matcher's own noise; a pose off by 5 cm from where its neighbours put the walls asks for
//! 5 cm. Any trajectory of the log can be scored this way, the SLAM's or a reference's, which
//! is how one tells whose error a relative-pose figure measures.

use crate::filter::{ScanPoint, filter_scan};
use crate::map::Map;
use crate::matcher::match_in_window;
use crate::score::ScoreGrid;
use crate::slam::thin;
use crate::surface::{SurfaceJoin, surface_samples};
use crate::{SearchWindow, SlamError, SlamParams};
use odoless_robot::nalgebra::Point2;
use odoless_robot::{LaserSpec, Pose2, Scan};

/// One scan's re-match.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correction {
    /// The pose the re-match found.
    pub pose: Pose2,
    /// How far it lies from the trajectory's pose, m.
    pub translation_m: f64,
    /// How far its heading lies from the trajectory's, rad (absolute).
    pub rotation_rad: f64,
    /// The match's fit (1 − f(z) of eq. 2) at the window optimum.
    pub fit: f64,
    /// Whether the window optimum lies on the window's border: the laser asks for at least
    /// this correction, perhaps more than the window holds.
    pub on_border: bool,
}

/// A scan filtered as the SLAM filters it, with the points it is written and matched with.
struct Prepared {
    /// All valid points, for the neighbours' map.
    points: Vec<Point2<f64>>,
    /// Interpolated samples along joined surfaces, for the neighbours' map.
    surface: Vec<Point2<f64>>,
    /// The thinned points the SLAM localises with, for the re-match.
    sparse: Vec<Point2<f64>>,
}

/// The scans of a log with one pose each, ready to be re-matched one at a time (each
/// [`Consistency::correction`] is independent of the others, so callers may run them in
/// parallel and still get the same figures).
pub struct Consistency {
    params: SlamParams,
    scans: Vec<Prepared>,
    poses: Vec<Pose2>,
}

impl Consistency {
    /// Filters each scan with `params` (the same Data_valid and surface joining as the SLAM,
    /// without deskewing: a trajectory carries no velocity, and deskewing with its poses'
    /// finite differences changed nothing on a simulated fast-turns run and raised the
    /// corrections on exp1.dat). `scans` and `poses` pair up by index; the poses are the
    /// laser's.
    pub fn new(
        params: SlamParams,
        spec: &LaserSpec,
        scans: &[Scan],
        poses: &[Pose2],
    ) -> Result<Self, SlamError> {
        params.validate()?;
        if scans.len() != poses.len() {
            return Err(SlamError::ScansWithoutPoses {
                scans: scans.len(),
                poses: poses.len(),
            });
        }
        let join = SurfaceJoin {
            max_gap_m: params.surface_max_gap_m,
            max_residual_m: params.surface_max_residual_m,
            spacing_m: params.resolution_m / 2.0,
        };
        let scans = scans
            .iter()
            .map(|scan| {
                let valid: Vec<ScanPoint> = filter_scan(scan, spec, &params).points;
                let points: Vec<Point2<f64>> = valid.iter().map(|p| p.local).collect();
                let surface = surface_samples(&valid, &points, &join);
                let sparse = thin(&valid, &points, params.localisation_voxel_m)
                    .step_by(params.localisation_stride)
                    .collect();
                Prepared {
                    points,
                    surface,
                    sparse,
                }
            })
            .collect();
        Ok(Self {
            params,
            scans,
            poses: poses.to_vec(),
        })
    }

    /// The map all the scans make at their poses (e.g. to draw the corrections on).
    pub fn map(&self) -> Map {
        let mut map = Map::new(&self.params);
        for (scan, pose) in self.scans.iter().zip(&self.poses) {
            if !scan.points.is_empty() {
                map.insert_scan(pose, &scan.points, &scan.surface);
            }
        }
        map
    }

    /// The number of scans.
    pub fn len(&self) -> usize {
        self.scans.len()
    }

    /// Whether there are no scans.
    pub fn is_empty(&self) -> bool {
        self.scans.is_empty()
    }

    /// Re-matches scan `i` in `window` around its pose against a map of the scans up to
    /// `neighbours` before and after it (itself excluded). `None` when the scan has fewer
    /// valid points than the SLAM would match, or no neighbour has any.
    pub fn correction(
        &self,
        i: usize,
        neighbours: usize,
        window: &SearchWindow,
    ) -> Option<Correction> {
        let scan = self.scans.get(i)?;
        if scan.sparse.is_empty() || scan.points.len() < self.params.min_points.max(1) {
            return None;
        }
        let mut map = Map::new(&self.params);
        let last = (i + neighbours).min(self.scans.len() - 1);
        for j in i.saturating_sub(neighbours)..=last {
            let other = &self.scans[j];
            if j != i && !other.points.is_empty() {
                map.insert_scan(&self.poses[j], &other.points, &other.surface);
            }
        }
        if map.is_empty() {
            return None;
        }
        let grid = ScoreGrid::build(&map, &self.params);
        let pose = self.poses[i];
        let m = match_in_window(&grid, &scan.sparse, pose, window, &self.params);
        Some(Correction {
            pose: m.pose,
            translation_m: pose.distance_m(&m.pose),
            rotation_rad: pose.heading_error_rad(&m.pose),
            fit: m.fit,
            on_border: m.on_border,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::World;
    use odoless_robot::nalgebra::Point2 as P;

    /// The paper's arena with one more box in the middle: structure in every direction.
    fn world() -> World {
        let mut w = World::arena();
        w.add_box(P::new(0.9, 0.9), P::new(1.1, 1.05));
        w
    }

    fn drive(n: usize) -> Vec<Pose2> {
        (0..n)
            .map(|i| {
                let t = i as f64;
                Pose2::new(0.5 + 0.06 * t, 0.45 + 0.02 * t, 0.3 + 0.05 * t)
            })
            .collect()
    }

    fn setup(poses: &[Pose2]) -> (SlamParams, LaserSpec, Vec<Scan>) {
        let params = SlamParams::default();
        let spec = LaserSpec::utm_30lx();
        let w = world();
        let scans = poses
            .iter()
            .enumerate()
            .map(|(i, p)| w.scan(p, &spec, 0.0, i as u64, i as f64 * 0.025, Pose2::identity()))
            .collect();
        (params, spec, scans)
    }

    #[test]
    fn a_consistent_trajectory_asks_for_corrections_below_a_cell() {
        let truth = drive(12);
        let (params, spec, scans) = setup(&truth);
        let c = Consistency::new(params.clone(), &spec, &scans, &truth).unwrap();
        let window = SearchWindow::new(0.1, 2f64.to_radians(), params.angular_step_rad, 0.01);
        for i in 0..truth.len() {
            let k = c
                .correction(i, 3, &window)
                .expect("every scan has neighbours");
            assert!(k.translation_m < 0.01, "scan {i}: {k:?}");
            assert!(k.rotation_rad < 0.3f64.to_radians(), "scan {i}: {k:?}");
        }
    }

    #[test]
    fn a_displaced_pose_is_found_and_moved_back_to_its_neighbours() {
        let truth = drive(12);
        let (params, spec, scans) = setup(&truth);
        let mut poses = truth.clone();
        let off = Pose2::new(0.04, -0.03, 1.5f64.to_radians());
        poses[6] = truth[6].compose(&off);
        let c = Consistency::new(params.clone(), &spec, &scans, &poses).unwrap();
        let window = SearchWindow::new(0.1, 3f64.to_radians(), params.angular_step_rad, 0.01);
        let k = c.correction(6, 3, &window).unwrap();
        assert!(
            (k.translation_m - poses[6].distance_m(&truth[6])).abs() < 0.01,
            "{k:?}"
        );
        assert!(k.pose.distance_m(&truth[6]) < 0.01, "{k:?}");
        assert!(k.pose.heading_error_rad(&truth[6]) < 0.3f64.to_radians());
        // Its neighbours, matched against a map that includes the displaced scan among three
        // good ones on each side, stay put.
        for i in [3, 9] {
            assert!(c.correction(i, 3, &window).unwrap().translation_m < 0.01);
        }
    }

    #[test]
    fn one_pass_of_corrections_halves_a_trajectorys_jitter() {
        let truth = drive(14);
        let (params, spec, scans) = setup(&truth);
        // Every other pose pushed off by 3.6 cm and 1°, alternately to either side.
        let jittered: Vec<Pose2> = truth
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let s = [0.0, 1.0, 0.0, -1.0][i % 4];
                p.compose(&Pose2::new(0.03 * s, -0.02 * s, s * 1f64.to_radians()))
            })
            .collect();
        let error = |poses: &[Pose2]| {
            poses
                .iter()
                .zip(&truth)
                .map(|(p, t)| p.distance_m(t))
                .sum::<f64>()
                / 14.0
        };
        let c = Consistency::new(params.clone(), &spec, &scans, &jittered).unwrap();
        let window = SearchWindow::new(0.1, 3f64.to_radians(), params.angular_step_rad, 0.01);
        let next: Vec<Pose2> = (0..c.len())
            .map(|i| c.correction(i, 3, &window).unwrap().pose)
            .collect();
        let (before, after) = (error(&jittered), error(&next));
        assert_eq!(c.map().scans_inserted(), 14);
        assert!(before > 0.015, "{before}");
        assert!(after < 0.6 * before, "{before} -> {after}");
    }

    #[test]
    fn a_lone_scan_or_a_short_pose_list_is_no_panic() {
        let truth = drive(2);
        let (params, spec, scans) = setup(&truth);
        assert!(Consistency::new(params.clone(), &spec, &scans, &truth[..1]).is_err());
        let c = Consistency::new(params.clone(), &spec, &scans[..1], &truth[..1]).unwrap();
        let window = SearchWindow::from_params(&params);
        assert_eq!(c.correction(0, 3, &window), None);
        assert_eq!(c.correction(5, 3, &window), None);
        let empty = Consistency::new(params, &spec, &[], &[]).unwrap();
        assert!(empty.is_empty());
    }
}
