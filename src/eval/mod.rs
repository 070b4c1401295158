//! Scoring a trajectory the way SLAM papers do: the relative-pose metric of Kümmerle et al.
//! 2009 ("On measuring the accuracy of SLAM algorithms") and the absolute trajectory error.
//!
//! A relation (t1, t2, δ*) is the reference pose at t2 expressed in the reference robot frame at
//! t1. For the estimate, δ = x(t1)⁻¹ ∘ x(t2) and the error is ε = δ*⁻¹ ∘ δ; its translational part
//! |ε.t| (m) and rotational part |ε.θ| (deg) are averaged over the relations whose two stamps
//! are both found in the trajectory (within a tolerance). Relations are planar here: z, roll
//! and pitch of a relations file are read and ignored. This module knows trajectories and
//! relations, nothing of scans or maps.
//!
//! Poses are paired by stamp, or by order when both files come from the same log with one
//! pose per scan (`--match order`). Pairing by stamp is refused, not attempted, when a file's
//! stamps do not increase by more than twice the tolerance from each pose to the next: then a
//! stamp of the other file could pair with either of two poses (infinite-corridor prints 5
//! distinct stamps for 1941 scans), or the stamps' order is not the poses' and "k poses apart"
//! would mean something else by stamp than by scan. A score over nothing is an error, never 0.
//!
//! The ATE is given twice: after moving the trajectory so that its first paired pose lies on
//! the reference's (what a map started at the first scan assumes), and after the best rigid
//! transform in the least-squares sense (Umeyama 1991 without the scale, as `evo_ape -a`), which
//! does not charge the whole trajectory for an error in its first pose.

pub mod consistency;
pub mod noise;

use odoless_robot::Pose2;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A pose with its time stamp, s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StampedPose {
    /// Time, s.
    pub stamp_s: f64,
    /// Pose.
    pub pose: Pose2,
}

/// One relation: the pose at `t2_s` in the frame of the pose at `t1_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relation {
    /// Earlier stamp, s.
    pub t1_s: f64,
    /// Later stamp, s.
    pub t2_s: f64,
    /// The reference relative pose.
    pub delta: Pose2,
}

/// Why a trajectory or relations file could not be read, or scored without risking a wrong
/// or an empty score.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Could not read the file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A line that is not what the format says.
    #[error("{path}:{line}: {message}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A trajectory file with no pose in it.
    #[error("{path}: no pose in it: nothing to score")]
    NoPoses {
        /// The file.
        path: PathBuf,
    },
    /// A relations file with no relation in it.
    #[error("{path}: no relation in it: nothing to score")]
    NoRelations {
        /// The file.
        path: PathBuf,
    },
    /// Stamps that cannot pair poses by time without risking the wrong pose.
    #[error("{path}: cannot pair its poses by time: {}; {remedy}", .faults.describe(*.poses, *.tolerance_s))]
    AmbiguousStamps {
        /// The file.
        path: PathBuf,
        /// Its poses.
        poses: usize,
        /// What is wrong with its stamps.
        faults: StampFaults,
        /// The tolerance the stamps were checked with, s.
        tolerance_s: f64,
        /// What to do instead.
        remedy: Remedy,
    },
    /// `--match order` on two files that are not one pose per scan of the same log.
    #[error(
        "--match order pairs the i-th pose of {first} with the i-th of {second}, but the first has {first_poses} poses and the second {second_poses}: they are not one pose per scan of the same log"
    )]
    PoseCountsDiffer {
        /// The trajectory.
        first: PathBuf,
        /// Its poses.
        first_poses: usize,
        /// The file it was paired with.
        second: PathBuf,
        /// Its poses.
        second_poses: usize,
    },
    /// No pose of the trajectory has a reference pose at its stamp.
    #[error(
        "no pose of {trajectory} has a stamp within {tolerance_s} s of one of {reference}: nothing to score (are they from the same log?)"
    )]
    NothingPaired {
        /// The trajectory.
        trajectory: PathBuf,
        /// The reference.
        reference: PathBuf,
        /// The tolerance, s.
        tolerance_s: f64,
    },
    /// A reference too short for a pose gap.
    #[error(
        "k={k}: {reference} has {poses} poses, so none are {k} apart: nothing to score (lower --k)"
    )]
    TooFewPoses {
        /// The reference.
        reference: PathBuf,
        /// Its poses.
        poses: usize,
        /// The pose gap.
        k: usize,
    },
    /// Relations none of which has both its stamps in the trajectory.
    #[error(
        "{set}: none of its {relations} relations has both stamps within {tolerance_s} s of poses of {trajectory}: nothing to score"
    )]
    NoRelationMatched {
        /// The relation set (a file, or `k=N`).
        set: String,
        /// Its relations.
        relations: usize,
        /// The trajectory.
        trajectory: PathBuf,
        /// The tolerance, s.
        tolerance_s: f64,
    },
}

/// What to do when pairing by time is refused; it depends on what was being paired.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Remedy {
    /// Two trajectories: pair them by order if they are one pose per scan of the same log.
    MatchOrder,
    /// A trajectory and a relations file: relations name their poses by stamp only.
    Relations,
    /// A trajectory and the scans of its log (`--scans`), paired by stamp only.
    Scans,
}

impl std::fmt::Display for Remedy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Remedy::MatchOrder => {
                "if both files come from the same log with one pose per scan (as a replay's trajectory.tum and reference.tum), pair them by order with --match order"
            }
            Remedy::Relations => {
                "a relations file names its poses by stamp, so --match order does not apply to it; score against the reference trajectory instead (--reference REF --match order)"
            }
            Remedy::Scans => {
                "--scans pairs the log's scans with the trajectory's poses by stamp, and --match order does not apply to it"
            }
        })
    }
}

/// What keeps a file's stamps from pairing its poses by time. Each stamp must be later than
/// the one before it by more than twice the tolerance: two poses closer than that could both
/// be within the tolerance of one stamp of the other file, and a file whose stamps go back
/// has them in another order than its poses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StampFaults {
    /// Poses stamped within twice the tolerance of the pose before them.
    pub repeats: usize,
    /// 0-based index of the first of them.
    pub first_repeat: Option<usize>,
    /// Poses stamped earlier than the pose before them, by more than twice the tolerance.
    pub backwards: usize,
    /// 0-based index of the first of them.
    pub first_backwards: Option<usize>,
}

impl StampFaults {
    /// The faults of `poses` (in file order) for pairing within `tolerance_s`.
    pub fn of(poses: &[StampedPose], tolerance_s: f64) -> Self {
        let mut faults = Self::default();
        for (i, w) in poses.windows(2).enumerate() {
            let gap_s = w[1].stamp_s - w[0].stamp_s;
            if gap_s.abs() <= 2.0 * tolerance_s {
                faults.repeats += 1;
                faults.first_repeat.get_or_insert(i + 1);
            } else if gap_s < 0.0 {
                faults.backwards += 1;
                faults.first_backwards.get_or_insert(i + 1);
            }
        }
        faults
    }

    /// Whether the stamps pair by time.
    pub fn is_empty(&self) -> bool {
        self.repeats == 0 && self.backwards == 0
    }

    /// The faults in words, for a file of `poses` poses checked with `tolerance_s`.
    fn describe(&self, poses: usize, tolerance_s: f64) -> String {
        let at = |i: Option<usize>| {
            i.map_or(String::new(), |i| {
                format!(" (the first at pose {i}, counted from 0)")
            })
        };
        let mut parts = Vec::new();
        if self.repeats > 0 {
            parts.push(format!(
                "{} of its {poses} stamps repeat the one before within 2 × {tolerance_s} s{}, so one stamp of the other file could pair with either pose",
                self.repeats,
                at(self.first_repeat)
            ));
        }
        if self.backwards > 0 {
            parts.push(format!(
                "{} of its {poses} stamps go back in time{}, so their order is not the poses'",
                self.backwards,
                at(self.first_backwards)
            ));
        }
        parts.join("; ")
    }
}

/// Refuses to pair `poses` (read from `path`, in file order) by time when [`StampFaults`]
/// finds any fault.
pub fn check_stamps(
    path: &Path,
    poses: &[StampedPose],
    tolerance_s: f64,
    remedy: Remedy,
) -> Result<(), EvalError> {
    let faults = StampFaults::of(poses, tolerance_s);
    if faults.is_empty() {
        return Ok(());
    }
    Err(EvalError::AmbiguousStamps {
        path: path.to_path_buf(),
        poses: poses.len(),
        faults,
        tolerance_s,
        remedy,
    })
}

/// Mean, standard deviation, RMS and maximum of a set of errors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Stats {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Root mean square.
    pub rms: f64,
    /// Maximum.
    pub max: f64,
}

impl Stats {
    /// Statistics of `values` (all zero when empty).
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let rms = (values.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
        let max = values.iter().copied().fold(0.0, f64::max);
        Self {
            mean,
            std: var.sqrt(),
            rms,
            max,
        }
    }
}

/// The relative-pose error over a set of relations.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RelationError {
    /// Relations whose two stamps were both found in the trajectory.
    pub relations_used: usize,
    /// Relations left out because a stamp was not found.
    pub relations_unmatched: usize,
    /// Translational error, m.
    pub translation_m: Stats,
    /// Rotational error, deg.
    pub rotation_deg: Stats,
}

/// A rigid 2D transform applied to a trajectory before its ATE, in user units.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Alignment {
    /// Translation along x, m.
    pub x_m: f64,
    /// Translation along y, m.
    pub y_m: f64,
    /// Rotation, deg.
    pub theta_deg: f64,
}

impl From<Pose2> for Alignment {
    fn from(p: Pose2) -> Self {
        Self {
            x_m: p.x(),
            y_m: p.y(),
            theta_deg: p.theta().to_degrees(),
        }
    }
}

/// The absolute trajectory error after moving the trajectory by `alignment`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AbsoluteError {
    /// Poses matched between the two trajectories.
    pub poses_used: usize,
    /// Poses of the trajectory with no reference pose at their stamp.
    pub poses_unmatched: usize,
    /// The transform applied to the trajectory before comparing.
    pub alignment: Alignment,
    /// Position error, m.
    pub translation_m: Stats,
    /// Heading error, deg.
    pub rotation_deg: Stats,
}

/// One relation's error.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Difference {
    /// |ε.t|, m.
    pub translation_m: f64,
    /// |ε.θ|, deg.
    pub rotation_deg: f64,
}

/// A step between consecutive reference poses (a k = 1 relation) that the trajectory gets
/// badly wrong.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StepError {
    /// The step from reference pose `step` to `step + 1`, counted from 0 (in a replay's
    /// output, the scan index).
    pub step: usize,
    /// Stamp of its first pose, s.
    pub t1_s: f64,
    /// Stamp of its second pose, s.
    pub t2_s: f64,
    /// Its error.
    #[serde(flatten)]
    pub error: Difference,
}

/// The steps whose error passes a threshold: a mean over hundreds of steps hides the few
/// where the estimate jumped (a slip along a corridor, a heading flip), which are the
/// failures to look at.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CatastrophicSteps {
    /// A step is catastrophic when its translational error is over this, m…
    pub threshold_m: f64,
    /// …or its rotational error over this, deg.
    pub threshold_deg: f64,
    /// Steps scored (both poses paired).
    pub steps_scored: usize,
    /// The catastrophic ones, in order.
    pub steps: Vec<StepError>,
}

/// The index of the pose stamped within `tolerance_s` of `t` (the nearest), if any.
/// `traj` must be sorted by stamp.
pub fn find_stamp(traj: &[StampedPose], t: f64, tolerance_s: f64) -> Option<usize> {
    let i = traj.partition_point(|p| p.stamp_s < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter(|&j| j < traj.len())
        .map(|j| (j, (traj[j].stamp_s - t).abs()))
        .filter(|(_, d)| *d <= tolerance_s)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(j, _)| j)
}

/// Kümmerle et al. 2009: the error of each of `relations` on `traj`, `None` where a stamp is
/// not found; stamps matched within `tolerance_s`. `traj` must be sorted by stamp.
pub fn relation_errors(
    traj: &[StampedPose],
    relations: &[Relation],
    tolerance_s: f64,
) -> Vec<Option<Difference>> {
    relations
        .iter()
        .map(|r| {
            let i = find_stamp(traj, r.t1_s, tolerance_s)?;
            let j = find_stamp(traj, r.t2_s, tolerance_s)?;
            let delta = traj[i].pose.between(&traj[j].pose);
            let e = r.delta.between(&delta);
            Some(Difference {
                translation_m: e.position().coords.norm(),
                rotation_deg: e.theta().abs().to_degrees(),
            })
        })
        .collect()
}

/// Kümmerle et al. 2009: the error of `traj` on `relations`; stamps matched within
/// `tolerance_s`. `traj` must be sorted by stamp.
pub fn relation_error(
    traj: &[StampedPose],
    relations: &[Relation],
    tolerance_s: f64,
) -> RelationError {
    let found: Vec<Difference> = relation_errors(traj, relations, tolerance_s)
        .into_iter()
        .flatten()
        .collect();
    let trans: Vec<f64> = found.iter().map(|d| d.translation_m).collect();
    let rot: Vec<f64> = found.iter().map(|d| d.rotation_deg).collect();
    RelationError {
        relations_used: found.len(),
        relations_unmatched: relations.len() - found.len(),
        translation_m: Stats::of(&trans),
        rotation_deg: Stats::of(&rot),
    }
}

/// The steps between consecutive poses of `reference` whose error on `traj` is over
/// `threshold_m` or `threshold_deg`. `traj` must be sorted by stamp.
pub fn catastrophic_steps(
    traj: &[StampedPose],
    reference: &[StampedPose],
    tolerance_s: f64,
    threshold_m: f64,
    threshold_deg: f64,
) -> CatastrophicSteps {
    let relations = relations_k_apart(reference, 1);
    let errors = relation_errors(traj, &relations, tolerance_s);
    CatastrophicSteps {
        threshold_m,
        threshold_deg,
        steps_scored: errors.iter().flatten().count(),
        steps: relations
            .iter()
            .zip(&errors)
            .enumerate()
            .filter_map(|(step, (r, e))| {
                let e = (*e)?;
                (e.translation_m > threshold_m || e.rotation_deg > threshold_deg).then_some(
                    StepError {
                        step,
                        t1_s: r.t1_s,
                        t2_s: r.t2_s,
                        error: e,
                    },
                )
            })
            .collect(),
    }
}

/// Relations of `reference` between each pose and the one `k` poses later.
pub fn relations_k_apart(reference: &[StampedPose], k: usize) -> Vec<Relation> {
    if k == 0 {
        return Vec::new();
    }
    reference
        .windows(k + 1)
        .map(|w| Relation {
            t1_s: w[0].stamp_s,
            t2_s: w[k].stamp_s,
            delta: w[0].pose.between(&w[k].pose),
        })
        .collect()
}

/// The pairs (trajectory pose, reference pose) whose stamps match within `tolerance_s`, in
/// the trajectory's order. `reference` must be sorted by stamp.
pub fn paired_poses(
    traj: &[StampedPose],
    reference: &[StampedPose],
    tolerance_s: f64,
) -> Vec<(Pose2, Pose2)> {
    traj.iter()
        .filter_map(|p| {
            find_stamp(reference, p.stamp_s, tolerance_s).map(|j| (p.pose, reference[j].pose))
        })
        .collect()
}

/// The ATE of `pairs` (trajectory, reference) after moving the trajectory's poses by `align`;
/// `poses` is how many the trajectory has.
fn absolute_error_after(align: Pose2, pairs: &[(Pose2, Pose2)], poses: usize) -> AbsoluteError {
    let (trans, rot): (Vec<f64>, Vec<f64>) = pairs
        .iter()
        .map(|(e, r)| {
            let a = align.compose(e);
            (a.distance_m(r), a.heading_error_rad(r).to_degrees())
        })
        .unzip();
    AbsoluteError {
        poses_used: pairs.len(),
        poses_unmatched: poses - pairs.len(),
        alignment: align.into(),
        translation_m: Stats::of(&trans),
        rotation_deg: Stats::of(&rot),
    }
}

/// Absolute trajectory error of `traj` against `reference` after moving `traj` so that its
/// first pose matched in time coincides with the reference's. `reference` must be sorted by
/// stamp.
pub fn absolute_error(
    traj: &[StampedPose],
    reference: &[StampedPose],
    tolerance_s: f64,
) -> AbsoluteError {
    let pairs = paired_poses(traj, reference, tolerance_s);
    let Some((e0, r0)) = pairs.first().copied() else {
        return AbsoluteError {
            poses_unmatched: traj.len(),
            ..AbsoluteError::default()
        };
    };
    absolute_error_after(r0.compose(&e0.inverse()), &pairs, traj.len())
}

/// Absolute trajectory error of `traj` against `reference` after the rigid transform that
/// brings the matched positions closest ([`best_rigid_alignment`]), as `evo_ape -a` does.
/// `reference` must be sorted by stamp.
pub fn aligned_absolute_error(
    traj: &[StampedPose],
    reference: &[StampedPose],
    tolerance_s: f64,
) -> AbsoluteError {
    let pairs = paired_poses(traj, reference, tolerance_s);
    if pairs.is_empty() {
        return AbsoluteError {
            poses_unmatched: traj.len(),
            ..AbsoluteError::default()
        };
    }
    absolute_error_after(best_rigid_alignment(&pairs), &pairs, traj.len())
}

/// The rotation and translation (no scale) that minimise Σ |R·eᵢ + t − rᵢ|² over the
/// positions of `pairs` (estimate, reference): Umeyama 1991 ("Least-squares estimation of
/// transformation parameters between two point patterns"), eqs. 40–42 with c = 1. In 2D the
/// SVD reduces to one angle, θ = atan2(Σ a × b, Σ a · b) over the centred positions a, b,
/// which is a rotation by construction (no reflection to correct), and t = r̄ − R·ē.
///
/// When the positions do not fix a rotation (they all coincide, as for a robot turning on
/// the spot), the circular mean of the heading differences is used; with no pair, the
/// identity.
pub fn best_rigid_alignment(pairs: &[(Pose2, Pose2)]) -> Pose2 {
    if pairs.is_empty() {
        return Pose2::identity();
    }
    let n = pairs.len() as f64;
    let mean = |pick: fn(&(Pose2, Pose2)) -> Pose2| {
        let (x, y) = pairs.iter().fold((0.0, 0.0), |(x, y), p| {
            let q = pick(p);
            (x + q.x(), y + q.y())
        });
        (x / n, y / n)
    };
    let (ex, ey) = mean(|p| p.0);
    let (rx, ry) = mean(|p| p.1);
    let (mut dot, mut cross, mut spread) = (0.0, 0.0, 0.0);
    for (e, r) in pairs {
        let (ax, ay) = (e.x() - ex, e.y() - ey);
        let (bx, by) = (r.x() - rx, r.y() - ry);
        dot += ax * bx + ay * by;
        cross += ax * by - ay * bx;
        spread += ax * ax + ay * ay + bx * bx + by * by;
    }
    // Rounding leaves centred positions of ~1e-16 m where all coincide: no direction in them.
    let theta = if spread > 1e-12 && dot.hypot(cross) > 1e-9 * spread {
        cross.atan2(dot)
    } else {
        let (s, c) = pairs.iter().fold((0.0, 0.0), |(s, c), (e, r)| {
            let d = r.theta() - e.theta();
            (s + d.sin(), c + d.cos())
        });
        s.atan2(c)
    };
    let (sin, cos) = theta.sin_cos();
    Pose2::new(
        rx - (cos * ex - sin * ey),
        ry - (sin * ex + cos * ey),
        theta,
    )
}

/// Heading (yaw) of a unit quaternion.
pub fn yaw_of_quaternion(qx: f64, qy: f64, qz: f64, qw: f64) -> f64 {
    (2.0 * (qw * qz + qx * qy)).atan2(1.0 - 2.0 * (qy * qy + qz * qz))
}

fn lines_of(path: &Path) -> Result<Vec<(usize, String)>, EvalError> {
    let text = std::fs::read_to_string(path).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim().to_string()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
        .collect())
}

fn numbers(path: &Path, line: usize, text: &str, n: usize) -> Result<Vec<f64>, EvalError> {
    let malformed = |message: String| EvalError::Malformed {
        path: path.to_path_buf(),
        line,
        message,
    };
    let v = text
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|f| !f.is_empty())
        .map(|f| {
            f.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| malformed(format!("{f:?} is not a finite number")))
        })
        .collect::<Result<Vec<f64>, _>>()?;
    if v.len() < n {
        return Err(malformed(format!("expected {n} numbers, got {}", v.len())));
    }
    Ok(v)
}

/// Reads a TUM trajectory (`timestamp x y z qx qy qz qw` per line, `#` comments), sorted by
/// stamp; the planar pose is (x, y, yaw).
pub fn read_tum(path: &Path) -> Result<Vec<StampedPose>, EvalError> {
    let mut out = read_tum_in_file_order(path)?;
    out.sort_by(|a, b| a.stamp_s.total_cmp(&b.stamp_s));
    Ok(out)
}

/// Reads a TUM trajectory as [`read_tum`] does, but keeps the file's order: pairing by order
/// needs it, and checking stamps needs to see where they go back.
pub fn read_tum_in_file_order(path: &Path) -> Result<Vec<StampedPose>, EvalError> {
    lines_of(path)?
        .into_iter()
        .map(|(line, text)| {
            let v = numbers(path, line, &text, 8)?;
            Ok(StampedPose {
                stamp_s: v[0],
                pose: Pose2::new(v[1], v[2], yaw_of_quaternion(v[4], v[5], v[6], v[7])),
            })
        })
        .collect()
}

/// Writes a TUM trajectory file ([`write_tum`]).
pub fn write_tum_file(path: &Path, traj: &[StampedPose]) -> Result<(), crate::output::OutputError> {
    let mut f =
        std::io::BufWriter::new(std::fs::File::create(path).map_err(crate::output::at(path))?);
    write_tum(&mut f, traj)
        .and_then(|()| f.flush())
        .map_err(crate::output::at(path))
}

/// Writes a TUM trajectory: `timestamp x y z qx qy qz qw`, z = 0, rotation about z.
pub fn write_tum(out: &mut impl Write, traj: &[StampedPose]) -> std::io::Result<()> {
    writeln!(out, "# timestamp x y z qx qy qz qw")?;
    for p in traj {
        let half = p.pose.theta() / 2.0;
        writeln!(
            out,
            "{:.6} {:.6} {:.6} 0 0 0 {:.9} {:.9}",
            p.stamp_s,
            p.pose.x(),
            p.pose.y(),
            half.sin(),
            half.cos()
        )?;
    }
    Ok(())
}

/// Reads a relations file (`t1 t2 x y z roll pitch yaw` per line, m and rad).
pub fn read_relations(path: &Path) -> Result<Vec<Relation>, EvalError> {
    lines_of(path)?
        .into_iter()
        .map(|(line, text)| {
            let v = numbers(path, line, &text, 8)?;
            Ok(Relation {
                t1_s: v[0],
                t2_s: v[1],
                delta: Pose2::new(v[2], v[3], v[7]),
            })
        })
        .collect()
}

/// Writes relations as `t1 t2 x y z roll pitch yaw`.
pub fn write_relations(out: &mut impl Write, relations: &[Relation]) -> std::io::Result<()> {
    for r in relations {
        writeln!(
            out,
            "{:.6} {:.6} {:.9} {:.9} 0 0 0 {:.9}",
            r.t1_s,
            r.t2_s,
            r.delta.x(),
            r.delta.y(),
            r.delta.theta()
        )?;
    }
    Ok(())
}

/// Test helpers the command's tests (`cli/eval.rs`) share.
#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    pub(crate) fn sp(t: f64, x: f64, y: f64, th: f64) -> StampedPose {
        StampedPose {
            stamp_s: t,
            pose: Pose2::new(x, y, th),
        }
    }

    pub(crate) fn stamped(stamps: &[f64]) -> Vec<StampedPose> {
        stamps
            .iter()
            .enumerate()
            .map(|(i, &t)| sp(t, i as f64, 0.0, 0.0))
            .collect()
    }

    /// 1941 scans with 5 distinct stamps, as infinite-corridor prints them: the first four go
    /// back in time, the rest are one stamp.
    pub(crate) fn corridor_stamps(n: usize) -> Vec<f64> {
        let mut s = vec![-0.445999, -0.913, -1.343, -1.82];
        s.resize(n, 4294970000.0);
        s
    }

    #[test]
    fn stamp_faults_count_repeats_and_stamps_that_go_back() {
        let f = StampFaults::of(&stamped(&corridor_stamps(10)), 1e-3);
        assert_eq!((f.repeats, f.first_repeat), (5, Some(5)), "{f:?}");
        assert_eq!((f.backwards, f.first_backwards), (3, Some(1)), "{f:?}");
        // Six digits: two scans 0.5 ms apart (within the tolerance of one stamp), and two
        // 1.5 ms apart (a stamp between them is within 1 ms of both).
        let f = StampFaults::of(&stamped(&[2312.82, 2312.8205, 2313.0, 2313.0015]), 1e-3);
        assert_eq!((f.repeats, f.backwards), (2, 0), "{f:?}");
        // 2.5 ms apart, a second back: no stamp is within 1 ms of two poses.
        assert!(StampFaults::of(&stamped(&[0.0, 0.0025, 1.0, 2.0]), 1e-3).is_empty());
        let f = StampFaults::of(&stamped(&[0.0, 1.0, 2.0, 1.0, 3.0]), 1e-3);
        assert_eq!((f.repeats, f.backwards, f.first_backwards), (0, 1, Some(3)));
        assert!(StampFaults::of(&stamped(&[]), 1e-3).is_empty());
    }

    #[test]
    fn best_rigid_alignment_of_three_points_by_hand() {
        let est = [
            sp(0.0, 1.0, 0.0, 0.0),
            sp(1.0, -1.0, 0.0, 0.0),
            sp(2.0, 0.0, 0.0, 0.0),
        ];
        let q = std::f64::consts::FRAC_PI_2;
        let reference = [
            sp(0.0, 5.0, 6.0, q),
            sp(1.0, 5.0, 4.0, q),
            sp(2.0, 5.3, 5.0, q),
        ];
        let a = aligned_absolute_error(&est, &reference, 1e-6);
        assert!((a.alignment.theta_deg - 90.0).abs() < 1e-9, "{a:?}");
        assert!((a.alignment.x_m - 5.1).abs() < 1e-12 && (a.alignment.y_m - 5.0).abs() < 1e-12);
        assert!(
            (a.translation_m.rms - 0.02f64.sqrt()).abs() < 1e-12,
            "{a:?}"
        );
        assert!((a.translation_m.mean - 0.4 / 3.0).abs() < 1e-12, "{a:?}");
        assert!((a.translation_m.max - 0.2).abs() < 1e-12, "{a:?}");
        assert!(a.rotation_deg.max < 1e-9, "{a:?}");
        let f = absolute_error(&est, &reference, 1e-6);
        assert!(
            (f.translation_m.rms - 0.03f64.sqrt()).abs() < 1e-12,
            "{f:?}"
        );
        assert!((f.translation_m.max - 0.3).abs() < 1e-12, "{f:?}");
    }

    #[test]
    fn best_rigid_alignment_recovers_a_known_transform_under_noise() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(14);
        let (sigma_m, sigma_rad) = (0.02, 0.5f64.to_radians());
        let noise = Normal::new(0.0, 1.0).unwrap();
        let est: Vec<_> = (0..400)
            .map(|i| {
                let s = f64::from(i) * 0.05;
                sp(s, 10.0 * s.cos(), 6.0 * (2.0 * s).sin(), s)
            })
            .collect();
        let frame = Pose2::new(3.0, -7.0, 40f64.to_radians());
        let reference: Vec<_> = est
            .iter()
            .map(|p| {
                let q = frame.compose(&p.pose);
                let mut n = || noise.sample(&mut rng);
                sp(
                    p.stamp_s,
                    q.x() + sigma_m * n(),
                    q.y() + sigma_m * n(),
                    q.theta() + sigma_rad * n(),
                )
            })
            .collect();
        let a = aligned_absolute_error(&est, &reference, 1e-6);
        // Two axes of σ each: the position error's RMS is σ·√2.
        let expected = sigma_m * 2f64.sqrt();
        assert!((a.translation_m.rms / expected - 1.0).abs() < 0.1, "{a:?}");
        assert!((a.alignment.x_m - 3.0).abs() < 0.01, "{a:?}");
        assert!((a.alignment.y_m + 7.0).abs() < 0.01, "{a:?}");
        assert!((a.alignment.theta_deg - 40.0).abs() < 0.05, "{a:?}");
        // The first pose's own noise moves the whole trajectory when it is the one aligned.
        let f = absolute_error(&est, &reference, 1e-6);
        assert!(f.translation_m.rms > a.translation_m.rms, "{f:?} vs {a:?}");
    }

    #[test]
    fn best_rigid_alignment_takes_the_headings_when_positions_coincide() {
        // A robot turning on the spot: its positions say nothing of the frames' rotation.
        let est: Vec<_> = (0..10)
            .map(|i| sp(f64::from(i), 1.0, 1.0, 0.3 * f64::from(i)))
            .collect();
        let frame = Pose2::new(3.0, -7.0, 40f64.to_radians());
        let reference: Vec<_> = est
            .iter()
            .map(|p| StampedPose {
                stamp_s: p.stamp_s,
                pose: frame.compose(&p.pose),
            })
            .collect();
        let a = aligned_absolute_error(&est, &reference, 1e-6);
        assert!((a.alignment.theta_deg - 40.0).abs() < 1e-9, "{a:?}");
        assert!(
            a.translation_m.max < 1e-9 && a.rotation_deg.max < 1e-9,
            "{a:?}"
        );
        assert_eq!(best_rigid_alignment(&[]), Pose2::identity());
    }
}
