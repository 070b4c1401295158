//! How noisy is the reference? The three-cornered hat (Grubbs 1948; clock metrology's way of
//! rating three clocks with no perfect one among them), applied to trajectories.
//!
//! Scoring against a reference that is itself an estimate (the CARMEN logs' gmapping poses)
//! measures the two errors together. Given a third, independent trajectory (the log's raw
//! odometry), the three pairwise differences tell each one's own error: if a, b and c have
//! independent errors of variances σa², σb², σc², then Var(a − b) = σa² + σb² and so on, and
//! σa² = (Var(a − b) + Var(a − c) − Var(b − c)) / 2.
//!
//! The quantity compared is the length of the displacement between two poses k apart, which
//! is the same in every frame: the odometry's heading drift and the trajectories' different
//! map frames do not enter it. A trajectory's systematic error (an odometry's scale) is its
//! own error and is charged to it. Errors that two trajectories share (gmapping follows the
//! odometry where the laser says little) make Var of their difference smaller: their σ come
//! out low and the third's high, so the two sharing errors are never charged for them.
//!
//! Each variance is given twice: plain, and robust, (1.4826 · MAD)², which equals it for
//! Gaussian errors but is not carried away by a few slips of a metre. A σ² that comes out at
//! or below zero is below what the three trajectories resolve and is reported as `None`.

use crate::eval::{StampedPose, Stats, find_stamp, relations_k_apart};
use serde::Serialize;

/// The three trajectories' own noise on the length of the k-pose displacement, m.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HatEstimate {
    /// Pose gap, in the reference's poses.
    pub k: usize,
    /// Displacements found in all three trajectories.
    pub triples: usize,
    /// σ from plain variances, in the order the trajectories were given.
    pub sigma_m: [Option<f64>; 3],
    /// σ from robust variances (1.4826 · median absolute deviation, squared).
    pub robust_sigma_m: [Option<f64>; 3],
}

/// Population variance (0 when empty).
fn variance(v: &[f64]) -> f64 {
    Stats::of(v).std.powi(2)
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// (1.4826 · MAD)²: the variance of Gaussian data, robust to outliers.
fn robust_variance(v: &[f64]) -> f64 {
    let m = median(v.to_vec());
    let mad = median(v.iter().map(|x| (x - m).abs()).collect());
    (1.4826 * mad).powi(2)
}

/// σ of each of three trajectories from the variances of their pairwise differences
/// `[ab, ac, bc]`.
fn split(v: [f64; 3]) -> [Option<f64>; 3] {
    let [ab, ac, bc] = v;
    [ab + ac - bc, ab + bc - ac, ac + bc - ab].map(|s2| (s2 > 0.0).then(|| (s2 / 2.0).sqrt()))
}

/// The three-cornered hat on `trajectories` (e.g. the estimate, the reference, the
/// odometry): displacements between the reference's (the second's) poses `k` apart, their
/// stamps matched within `tolerance_s` in the other two. All must be sorted by stamp.
pub fn three_cornered_hat(
    trajectories: [&[StampedPose]; 3],
    k: usize,
    tolerance_s: f64,
) -> HatEstimate {
    let mut lengths: [Vec<f64>; 3] = Default::default();
    for r in relations_k_apart(trajectories[1], k) {
        let found = trajectories.map(|t| {
            let i = find_stamp(t, r.t1_s, tolerance_s)?;
            let j = find_stamp(t, r.t2_s, tolerance_s)?;
            Some(t[i].pose.distance_m(&t[j].pose))
        });
        if let [Some(a), Some(b), Some(c)] = found {
            for (l, v) in lengths.iter_mut().zip([a, b, c]) {
                l.push(v);
            }
        }
    }
    let diff = |x: usize, y: usize| -> Vec<f64> {
        lengths[x]
            .iter()
            .zip(&lengths[y])
            .map(|(a, b)| a - b)
            .collect()
    };
    let pairs = [diff(0, 1), diff(0, 2), diff(1, 2)];
    HatEstimate {
        k,
        triples: lengths[0].len(),
        sigma_m: split([0, 1, 2].map(|i| variance(&pairs[i]))),
        robust_sigma_m: split([0, 1, 2].map(|i| robust_variance(&pairs[i]))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use odoless_robot::Pose2;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// A straight path of `n` poses 1 m apart along x, each moved along x by `offset(i)`.
    fn line(n: usize, offset: impl Fn(usize) -> f64) -> Vec<StampedPose> {
        (0..n)
            .map(|i| StampedPose {
                stamp_s: i as f64,
                pose: Pose2::new(i as f64 + offset(i), 0.0, 0.0),
            })
            .collect()
    }

    /// Errors with a known answer: a is exact; b is off by ±e at alternate poses; c by +f,
    /// +f, −f, −f in turn (uncorrelated with b's over every 4 poses). Step lengths then
    /// err by ∓2e for b (variance 4e²) and by 0, −2f, 0, 2f for c (variance 2f²).
    #[test]
    fn known_errors_come_back_exactly() {
        let (e, f) = (0.03, 0.05);
        let n = 401; // 400 steps: whole periods of both patterns
        let a = line(n, |_| 0.0);
        let b = line(n, |i| if i % 2 == 0 { e } else { -e });
        let c = line(n, |i| if i % 4 < 2 { f } else { -f });
        let h = three_cornered_hat([&a, &b, &c], 1, 1e-6);
        assert_eq!(h.triples, 400);
        assert_eq!(h.sigma_m[0], None, "a has no error: {h:?}");
        assert!((h.sigma_m[1].unwrap() - 2.0 * e).abs() < 1e-9, "{h:?}");
        assert!(
            (h.sigma_m[2].unwrap() - 2f64.sqrt() * f).abs() < 1e-9,
            "{h:?}"
        );
    }

    /// Independent Gaussian noise of σ per pose along the path puts √2 σ on every
    /// displacement length; both estimates find it for each trajectory, whichever is the
    /// reference, and the robust one is not moved by a few metre-sized slips.
    #[test]
    fn gaussian_noise_is_recovered_and_slips_are_ignored_by_the_robust_estimate() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let sigmas = [0.01, 0.02, 0.03];
        let n = 20_000;
        let mut noisy: Vec<Vec<StampedPose>> = sigmas
            .iter()
            .map(|&s| {
                let normal = Normal::new(0.0, s).unwrap();
                let noise: Vec<f64> = (0..n).map(|_| normal.sample(&mut rng)).collect();
                line(n, |i| noise[i])
            })
            .collect();
        for k in [1, 10] {
            let h = three_cornered_hat([&noisy[0], &noisy[1], &noisy[2]], k, 1e-6);
            assert_eq!(h.triples, n - k);
            for (i, s) in sigmas.iter().enumerate() {
                let want = 2f64.sqrt() * s;
                for got in [h.sigma_m[i], h.robust_sigma_m[i]] {
                    let got = got.unwrap_or(0.0);
                    assert!((got - want).abs() < 0.1 * want, "k={k} {i}: {h:?}");
                }
            }
            // The same three in another order give the same σ in that order.
            let r = three_cornered_hat([&noisy[2], &noisy[0], &noisy[1]], k, 1e-6);
            for (got, want) in r.sigma_m.iter().zip([2, 0, 1].map(|i| h.sigma_m[i])) {
                assert!((got.unwrap() - want.unwrap()).abs() < 1e-9);
            }
        }
        // Fifty 1 m slips in the first trajectory (one pose in 400): its plain σ more than
        // doubles, its robust σ stays.
        for i in (200..n).step_by(400) {
            let p = noisy[0][i].pose;
            noisy[0][i].pose = Pose2::new(p.x() + 1.0, p.y(), p.theta());
        }
        let h = three_cornered_hat([&noisy[0], &noisy[1], &noisy[2]], 1, 1e-6);
        let want = 2f64.sqrt() * sigmas[0];
        assert!(h.sigma_m[0].unwrap() > 2.0 * want, "{h:?}");
        let robust = h.robust_sigma_m[0].unwrap();
        assert!((robust - want).abs() < 0.1 * want, "{h:?}");
    }

    /// Poses missing from one trajectory leave their displacements out.
    #[test]
    fn unmatched_stamps_are_left_out() {
        let a = line(10, |_| 0.0);
        let mut b = a.clone();
        b.remove(4);
        let h = three_cornered_hat([&a, &a, &b], 1, 1e-6);
        assert_eq!(h.triples, 7, "the steps 3→4 and 4→5 have no pose 4 in b");
    }
}
