//! Moving obstacles seen by the laser alone (issue 15): the returns that land where the map
//! knows free space are cut into clusters, and each cluster is tracked over scans by a
//! constant-velocity Kalman filter with nearest-neighbour association (the textbook
//! multi-target tracker; Bar-Shalom & Li, and what costmap layers for people do in nav2). The
//! tracks' predicted positions are what the loop keeps out of the map and the static
//! occupancy matrix, and what it plans and yields around.
//!
//! Nothing here knows the simulator: the input is points in the world frame with the time of
//! their scan, so a mover is whatever the scans show moving.

use odoless_robot::nalgebra::{Matrix2, Matrix2x4, Matrix4, Point2, Vector2, Vector4};
use serde::{Deserialize, Serialize};

/// The tracker's settings (`planner.movers.*`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MoverParams {
    /// Track moving obstacles at all. Default true.
    pub enabled: bool,
    /// Consecutive returns (in beam order) closer than this belong to one cluster, m.
    /// Default 0.1.
    pub cluster_gap_m: f64,
    /// A cluster needs at least this many returns. Default 3.
    pub min_cluster_points: usize,
    /// A cluster wider than this is structure the map does not hold yet (a wall first seen),
    /// not a mover, m. Default 0.8.
    pub max_cluster_size_m: f64,
    /// A cluster is associated with a track whose predicted position is within this, m.
    /// Default 0.35.
    pub gate_m: f64,
    /// A track counts (is kept out of the map, planned around) after this many associated
    /// scans. Default 5.
    pub confirm_scans: u32,
    /// A track counts only once it has moved this far from where it was first seen, m (the
    /// mean of its last `confirm_scans` clusters from the mean of its first): the noise and
    /// mixed returns at an edge stay where they are (on `noisy-sensor` they made tracks that
    /// stood in the robot's way), a mover moves. A mover that stops later stays tracked.
    /// Default 0.1.
    pub min_travel_m: f64,
    /// A confirmed track is dropped after this long without a cluster, s. Default 1.
    pub max_unseen_s: f64,
    /// A track not yet confirmed is dropped after this long without a cluster: a mover shows
    /// on every scan, the noise and mixed returns of a laser at an edge come and go. s.
    /// Default 0.1.
    pub tentative_unseen_s: f64,
    /// Acceleration noise of the constant-velocity model, m/s². Default 1.
    pub accel_sigma_mps2: f64,
    /// Noise of a cluster's centre as a measurement, m. Default 0.03.
    pub measurement_sigma_m: f64,
    /// Returns further than this from the laser are not looked at for movers, m. Default 5.
    pub max_range_m: f64,
}

impl Default for MoverParams {
    fn default() -> Self {
        Self {
            enabled: true,
            cluster_gap_m: 0.1,
            min_cluster_points: 3,
            max_cluster_size_m: 0.8,
            gate_m: 0.35,
            confirm_scans: 5,
            min_travel_m: 0.1,
            max_unseen_s: 1.0,
            tentative_unseen_s: 0.1,
            accel_sigma_mps2: 1.0,
            measurement_sigma_m: 0.03,
            max_range_m: 5.0,
        }
    }
}

impl MoverParams {
    /// Rejects nonsense; the error names the field.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (field, v) in [
            ("movers.cluster_gap_m", self.cluster_gap_m),
            ("movers.max_cluster_size_m", self.max_cluster_size_m),
            ("movers.gate_m", self.gate_m),
            ("movers.min_travel_m", self.min_travel_m),
            ("movers.max_unseen_s", self.max_unseen_s),
            ("movers.tentative_unseen_s", self.tentative_unseen_s),
            ("movers.accel_sigma_mps2", self.accel_sigma_mps2),
            ("movers.measurement_sigma_m", self.measurement_sigma_m),
            ("movers.max_range_m", self.max_range_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err((field, format!("must be a positive number, not {v}")));
            }
        }
        Ok(())
    }
}

/// A cluster of returns: its centre and its radius (half its extent), world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cluster {
    /// The centre of the returns' bounding box.
    pub centre: Point2<f64>,
    /// Half the box's diagonal, m.
    pub radius_m: f64,
}

/// Cuts `points` (world frame, in beam order) into clusters: a gap larger than
/// `cluster_gap_m` between consecutive points starts a new one; clusters with too few points
/// or wider than `max_cluster_size_m` are dropped.
pub fn clusters(points: &[Point2<f64>], params: &MoverParams) -> Vec<Cluster> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=points.len() {
        let split = i == points.len() || (points[i] - points[i - 1]).norm() > params.cluster_gap_m;
        if !split {
            continue;
        }
        let run = &points[start..i];
        start = i;
        if run.len() < params.min_cluster_points.max(1) {
            continue;
        }
        let (mut lo, mut hi) = (run[0], run[0]);
        for p in run {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let extent = hi - lo;
        if extent.norm() > params.max_cluster_size_m {
            continue;
        }
        out.push(Cluster {
            centre: lo + extent / 2.0,
            radius_m: extent.norm() / 2.0,
        });
    }
    out
}

/// One tracked mover.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// Stable id, in order of creation.
    pub id: u32,
    /// State [x, y, vx, vy] at `stamp_s`.
    state: Vector4<f64>,
    covariance: Matrix4<f64>,
    /// Time of the state, s.
    pub stamp_s: f64,
    /// Time of the last associated cluster, s.
    pub seen_s: f64,
    /// Time of its first cluster, s.
    pub born_s: f64,
    /// Scans with an associated cluster.
    pub hits: u32,
    /// The largest radius its clusters had, m (a laser sees one side of a mover: its
    /// clusters are arcs, narrower than the body).
    pub radius_m: f64,
    /// Where it was first seen: the mean of its first `confirm_scans` cluster centres.
    pub origin: Point2<f64>,
    /// The last `confirm_scans` cluster centres, newest last: their mean is where it is now
    /// for the travel test, so that one cluster of something else within the gate (the far
    /// side of a post, a mixed return) cannot make a post travel.
    recent: std::collections::VecDeque<Point2<f64>>,
    /// Whether it counts: seen on `confirm_scans` scans and moved `min_travel_m`.
    pub confirmed: bool,
}

impl Track {
    /// The position at `stamp_s`.
    pub fn position(&self) -> Point2<f64> {
        Point2::new(self.state[0], self.state[1])
    }

    /// The velocity, m/s.
    pub fn velocity(&self) -> Vector2<f64> {
        Vector2::new(self.state[2], self.state[3])
    }

    /// The position predicted `dt_s` after `stamp_s` (constant velocity).
    pub fn position_after(&self, dt_s: f64) -> Point2<f64> {
        self.position() + self.velocity() * dt_s
    }

    fn predict(&mut self, stamp_s: f64, params: &MoverParams) {
        let dt = (stamp_s - self.stamp_s).max(0.0);
        let mut f = Matrix4::identity();
        f[(0, 2)] = dt;
        f[(1, 3)] = dt;
        // White acceleration: Q = σa² · [dt⁴/4, dt³/2; dt³/2, dt²] per axis.
        let q = params.accel_sigma_mps2.powi(2);
        let (a, b, c) = (dt.powi(4) / 4.0 * q, dt.powi(3) / 2.0 * q, dt * dt * q);
        let mut noise = Matrix4::zeros();
        for (i, j) in [(0, 2), (1, 3)] {
            noise[(i, i)] = a;
            noise[(i, j)] = b;
            noise[(j, i)] = b;
            noise[(j, j)] = c;
        }
        self.state = f * self.state;
        self.covariance = f * self.covariance * f.transpose() + noise;
        self.stamp_s = stamp_s;
    }

    fn correct(&mut self, z: Point2<f64>, params: &MoverParams) {
        let h = Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
        let r = Matrix2::identity() * params.measurement_sigma_m.powi(2);
        let s = h * self.covariance * h.transpose() + r;
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let k = self.covariance * h.transpose() * s_inv;
        let innovation = z.coords - h * self.state;
        self.state += k * innovation;
        self.covariance = (Matrix4::identity() - k * h) * self.covariance;
    }
}

/// The tracks, updated once per scan.
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    params: MoverParams,
    tracks: Vec<Track>,
    next_id: u32,
}

impl Tracker {
    /// No tracks yet.
    pub fn new(params: MoverParams) -> Self {
        Self {
            params,
            tracks: Vec::new(),
            next_id: 0,
        }
    }

    /// The settings.
    pub fn params(&self) -> &MoverParams {
        &self.params
    }

    /// Every track, tentative ones too.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// The confirmed tracks (seen on `confirm_scans` scans, moved `min_travel_m`): the movers
    /// the loop acts on.
    pub fn confirmed(&self) -> impl Iterator<Item = &Track> + '_ {
        self.tracks.iter().filter(|t| t.confirmed)
    }

    /// Takes in the clusters of the scan at `stamp_s`: predicts every track to it, associates
    /// each cluster with the nearest free track inside the gate (nearest pairs first, so the
    /// result does not depend on the clusters' order), corrects, starts a track per cluster
    /// left over and drops the tracks not seen for `max_unseen_s`.
    pub fn update(&mut self, stamp_s: f64, clusters: &[Cluster]) {
        for t in &mut self.tracks {
            t.predict(stamp_s, &self.params);
        }
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (ci, c) in clusters.iter().enumerate() {
            for (ti, t) in self.tracks.iter().enumerate() {
                let d = (c.centre - t.position()).norm();
                if d <= self.params.gate_m {
                    pairs.push((d, ti, ci));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut track_used = vec![false; self.tracks.len()];
        let mut cluster_used = vec![false; clusters.len()];
        for (_, ti, ci) in pairs {
            if track_used[ti] || cluster_used[ci] {
                continue;
            }
            track_used[ti] = true;
            cluster_used[ci] = true;
            let t = &mut self.tracks[ti];
            t.correct(clusters[ci].centre, &self.params);
            t.seen_s = stamp_s;
            t.hits += 1;
            t.radius_m = t.radius_m.max(clusters[ci].radius_m);
            let n = self.params.confirm_scans.max(1) as usize;
            if t.recent.len() == n {
                t.recent.pop_front();
            }
            t.recent.push_back(clusters[ci].centre);
            let mean = mean(&t.recent);
            if t.hits as usize <= n {
                t.origin = mean;
            }
            t.confirmed = t.confirmed
                || (t.hits as usize > n && (mean - t.origin).norm() >= self.params.min_travel_m);
        }
        for (c, used) in clusters.iter().zip(cluster_used) {
            if used {
                continue;
            }
            let s2 = self.params.measurement_sigma_m.powi(2);
            // Unknown velocity: a prior of about 1 m/s.
            let covariance = Matrix4::from_diagonal(&Vector4::new(s2, s2, 1.0, 1.0));
            self.tracks.push(Track {
                id: self.next_id,
                state: Vector4::new(c.centre.x, c.centre.y, 0.0, 0.0),
                covariance,
                stamp_s,
                seen_s: stamp_s,
                born_s: stamp_s,
                hits: 1,
                radius_m: c.radius_m,
                origin: c.centre,
                recent: std::collections::VecDeque::from([c.centre]),
                confirmed: false,
            });
            self.next_id += 1;
        }
        let p = &self.params;
        self.tracks.retain(|t| {
            let max = if t.confirmed {
                p.max_unseen_s
            } else {
                p.tentative_unseen_s
            };
            stamp_s - t.seen_s <= max
        });
    }
}

/// The mean of `points` (the origin when there are none).
fn mean(points: &std::collections::VecDeque<Point2<f64>>) -> Point2<f64> {
    let sum = points
        .iter()
        .fold(Vector2::zeros(), |sum, p| sum + p.coords);
    Point2::from(sum / points.len().max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arc(centre: Point2<f64>, r: f64, n: usize) -> Vec<Point2<f64>> {
        (0..n)
            .map(|i| {
                let a = -1.0 + 2.0 * i as f64 / (n - 1) as f64;
                centre + Vector2::new(-r * a.cos(), r * a.sin())
            })
            .collect()
    }

    #[test]
    fn clusters_split_at_gaps_and_drop_walls_and_specks() {
        let p = MoverParams::default();
        let mut points = arc(Point2::new(1.0, 0.0), 0.1, 8);
        points.push(Point2::new(3.0, 3.0)); // a speck
        points.extend((0..40).map(|i| Point2::new(0.0, 2.0 + 0.025 * f64::from(i)))); // 1 m of wall
        points.extend(arc(Point2::new(2.0, 1.0), 0.1, 6));
        let c = clusters(&points, &p);
        assert_eq!(c.len(), 2, "{c:?}");
        assert!(
            (c[0].centre - Point2::new(0.95, 0.0)).norm() < 0.06,
            "{c:?}"
        );
        assert!(
            (c[1].centre - Point2::new(1.95, 1.0)).norm() < 0.06,
            "{c:?}"
        );
    }

    /// Two movers crossing at right angles, 40 scans a second: each keeps its id and its
    /// velocity comes out within 3 cm/s.
    #[test]
    fn crossing_movers_keep_their_tracks_and_velocities() {
        let p = MoverParams {
            enabled: true,
            ..MoverParams::default()
        };
        let mut tracker = Tracker::new(p.clone());
        for k in 0..120 {
            let t = f64::from(k) * 0.025;
            let a = Point2::new(-1.0 + 0.3 * t, 0.0);
            let b = Point2::new(-0.1, -1.0 + 0.25 * t);
            let mut c = vec![
                Cluster {
                    centre: a,
                    radius_m: 0.08,
                },
                Cluster {
                    centre: b,
                    radius_m: 0.08,
                },
            ];
            if k % 2 == 1 {
                c.reverse();
            }
            tracker.update(t, &c);
        }
        let confirmed: Vec<&Track> = tracker.confirmed().collect();
        assert_eq!(confirmed.len(), 2, "{:?}", tracker.tracks());
        let v0 = confirmed[0].velocity();
        let v1 = confirmed[1].velocity();
        assert!((v0 - Vector2::new(0.3, 0.0)).norm() < 0.03, "{v0}");
        assert!((v1 - Vector2::new(0.0, 0.25)).norm() < 0.03, "{v1}");
        assert_eq!((confirmed[0].id, confirmed[1].id), (0, 1));
    }

    /// A cluster that stays where it is (the noise at an edge) never counts.
    #[test]
    fn a_cluster_that_does_not_move_is_no_mover() {
        let mut tracker = Tracker::new(MoverParams::default());
        for k in 0..80 {
            let jitter = if k % 2 == 0 { 0.01 } else { -0.01 };
            let c = [Cluster {
                centre: Point2::new(1.0 + jitter, 1.0),
                radius_m: 0.05,
            }];
            tracker.update(f64::from(k) * 0.025, &c);
        }
        assert_eq!(tracker.tracks().len(), 1);
        assert_eq!(tracker.confirmed().count(), 0);
    }

    /// A post whose track once takes in a cluster of something else inside the gate (what
    /// made a false mover of a post on `noisy-sensor`, seed 12: one cluster 0.13 m off moved
    /// the filtered position 0.1 m) does not travel.
    #[test]
    fn one_stray_cluster_does_not_make_a_post_travel() {
        let mut tracker = Tracker::new(MoverParams::default());
        for k in 0..80 {
            let stray = k == 6;
            let c = [Cluster {
                centre: if stray {
                    Point2::new(0.8, 0.8)
                } else {
                    Point2::new(1.0, 1.0)
                },
                radius_m: 0.05,
            }];
            tracker.update(f64::from(k) * 0.025, &c);
        }
        assert_eq!(tracker.tracks().len(), 1);
        assert_eq!(tracker.confirmed().count(), 0);
    }

    #[test]
    fn unseen_tracks_are_dropped_and_new_ones_wait_for_confirmation() {
        let p = MoverParams::default();
        let mut tracker = Tracker::new(p.clone());
        // 0.05 m per scan: the mean of its last 5 clusters lies 0.1 m from the mean of its
        // first 5 on the 7th scan, and it counts from the 8th (0.15 m, clear of rounding).
        let c = |k: u32| {
            [Cluster {
                centre: Point2::new(1.0 + 0.05 * f64::from(k), 1.0),
                radius_m: 0.05,
            }]
        };
        for k in 0..7 {
            tracker.update(f64::from(k) * 0.025, &c(k));
        }
        assert_eq!(tracker.confirmed().count(), 0);
        // A tentative track not seen for longer than `tentative_unseen_s` is gone …
        let mut lone = tracker.clone();
        lone.update(0.15 + p.tentative_unseen_s + 0.01, &[]);
        assert!(lone.tracks().is_empty());
        // … a confirmed one lasts `max_unseen_s`.
        tracker.update(0.175, &c(7));
        assert_eq!(tracker.confirmed().count(), 1);
        tracker.update(0.175 + p.max_unseen_s - 0.01, &[]);
        assert_eq!(tracker.confirmed().count(), 1);
        tracker.update(0.175 + p.max_unseen_s + 0.01, &[]);
        assert!(tracker.tracks().is_empty());
    }
}
