//! Scoring a trajectory the way SLAM papers do: the relative-pose metric of Kümmerle et al.
//! 2009 ("On measuring the accuracy of SLAM algorithms") and the absolute trajectory error.
//!
//! A relation (t1, t2, δ*) is the reference pose at t2 expressed in the reference robot frame at
//! t1. For the estimate, δ = x(t1)⁻¹ ∘ x(t2) and the error is ε = δ*⁻¹ ∘ δ; its translational part
//! |ε.t| (m) and rotational part |ε.θ| (deg) are averaged over the relations whose two stamps
//! are both found in the trajectory (within a tolerance). Relations are planar here: z, roll
//! and pitch of a relations file are read and ignored. This module knows trajectories and
//! relations, nothing of scans or maps.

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

/// Why a trajectory or relations file could not be read.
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

/// The absolute trajectory error after aligning the first matched pose.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AbsoluteError {
    /// Poses matched between the two trajectories.
    pub poses_used: usize,
    /// Position error, m.
    pub translation_m: Stats,
    /// Heading error, deg.
    pub rotation_deg: Stats,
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

/// Kümmerle et al. 2009: the error of `traj` on `relations`; stamps matched within
/// `tolerance_s`. `traj` must be sorted by stamp.
pub fn relation_error(
    traj: &[StampedPose],
    relations: &[Relation],
    tolerance_s: f64,
) -> RelationError {
    let mut trans = Vec::new();
    let mut rot = Vec::new();
    let mut unmatched = 0;
    for r in relations {
        let (Some(i), Some(j)) = (
            find_stamp(traj, r.t1_s, tolerance_s),
            find_stamp(traj, r.t2_s, tolerance_s),
        ) else {
            unmatched += 1;
            continue;
        };
        let delta = traj[i].pose.between(&traj[j].pose);
        let e = r.delta.between(&delta);
        trans.push(e.position().coords.norm());
        rot.push(e.theta().abs().to_degrees());
    }
    RelationError {
        relations_used: trans.len(),
        relations_unmatched: unmatched,
        translation_m: Stats::of(&trans),
        rotation_deg: Stats::of(&rot),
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

/// Absolute trajectory error of `traj` against `reference` after moving `traj` so that its
/// first pose matched in time coincides with the reference's.
pub fn absolute_error(
    traj: &[StampedPose],
    reference: &[StampedPose],
    tolerance_s: f64,
) -> AbsoluteError {
    let pairs: Vec<(Pose2, Pose2)> = traj
        .iter()
        .filter_map(|p| {
            find_stamp(reference, p.stamp_s, tolerance_s).map(|j| (p.pose, reference[j].pose))
        })
        .collect();
    let Some((e0, r0)) = pairs.first().copied() else {
        return AbsoluteError::default();
    };
    let align = r0.compose(&e0.inverse());
    let (trans, rot): (Vec<f64>, Vec<f64>) = pairs
        .iter()
        .map(|(e, r)| {
            let a = align.compose(e);
            (a.distance_m(r), a.heading_error_rad(r).to_degrees())
        })
        .unzip();
    AbsoluteError {
        poses_used: pairs.len(),
        translation_m: Stats::of(&trans),
        rotation_deg: Stats::of(&rot),
    }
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
    let mut out = lines_of(path)?
        .into_iter()
        .map(|(line, text)| {
            let v = numbers(path, line, &text, 8)?;
            Ok(StampedPose {
                stamp_s: v[0],
                pose: Pose2::new(v[1], v[2], yaw_of_quaternion(v[4], v[5], v[6], v[7])),
            })
        })
        .collect::<Result<Vec<_>, EvalError>>()?;
    out.sort_by(|a, b| a.stamp_s.total_cmp(&b.stamp_s));
    Ok(out)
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

/// `odoless eval …`
#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// The trajectory to score (TUM format, e.g. a replay's `trajectory.tum`).
    pub trajectory: PathBuf,
    /// A relations file (`t1 t2 x y z roll pitch yaw`).
    #[arg(
        long,
        required_unless_present_any = ["reference", "scans"],
        conflicts_with = "reference"
    )]
    pub relations: Option<PathBuf>,
    /// A reference trajectory (TUM): relations between poses 1 and `--k` apart, plus ATE.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// With `--reference`: the pose gaps of the relations, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,10")]
    pub k: Vec<usize>,
    /// With `--reference`: a third trajectory with errors of its own (e.g. a replay's
    /// `odometry.tum`, the log's raw odometry): prints each of the three trajectories' own noise
    /// on the displacement lengths (three-cornered hat), to tell the estimate's error from the
    /// reference's.
    #[arg(long)]
    pub third: Option<PathBuf>,
    /// With `--reference`: also write the relations generated from it to this file.
    #[arg(long)]
    pub write_relations: Option<PathBuf>,
    /// The log the trajectory was made from: re-match each of its scans against its
    /// neighbours placed at the trajectory's poses and report the corrections asked for (laser
    /// consistency; needs no reference, and scores a reference trajectory as well as an
    /// estimate).
    #[arg(long, value_name = "LOG")]
    pub scans: Option<PathBuf>,
    /// With `--scans`: the scans on each side of a scan that make its map.
    #[arg(long, default_value_t = 5, requires = "scans")]
    pub neighbours: usize,
    /// With `--scans`: half-width of the re-match window, m.
    #[arg(long, default_value_t = 0.2, requires = "scans")]
    pub window_m: f64,
    /// With `--scans`: half-width of the re-match window, deg.
    #[arg(long, default_value_t = 2.0, requires = "scans")]
    pub window_deg: f64,
    /// With `--scans`: override a configuration key of the log's replay, as for
    /// `odoless replay --set` (e.g. `slam.resolution_m=0.03`).
    #[arg(long = "set", value_name = "KEY=VALUE", requires = "scans")]
    pub sets: Vec<String>,
    /// With `--scans`: write the re-matched trajectory (TUM) to this file, each pose moved to
    /// where its scan matched. Feeding it back in is one more pass; two or three remove a
    /// trajectory's jitter, more let it drift.
    #[arg(long, value_name = "FILE", requires = "scans")]
    pub write_rematched: Option<PathBuf>,
    /// With `--scans`: draw the map the scans make at the trajectory's poses, and the
    /// trajectory coloured by each scan's correction (green none, yellow 2.5 cm, red 5 cm or
    /// more, black nothing to match), as PNG.
    #[arg(long, value_name = "FILE", requires = "scans")]
    pub picture: Option<PathBuf>,
    /// Two stamps match when they differ by at most this, s.
    #[arg(long, default_value_t = 1e-3)]
    pub tolerance_s: f64,
    /// Write the figures as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// The figures `odoless eval` prints.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// The scored trajectory.
    pub trajectory: PathBuf,
    /// Per relation set (the file, or `k=N` for generated ones).
    pub relations: Vec<(String, RelationError)>,
    /// ATE against the reference, when one was given.
    pub absolute: Option<AbsoluteError>,
    /// With `--third`: the three trajectories' own noise, per `--k` (trajectory, reference,
    /// third, in that order).
    pub noise: Vec<crate::noise::HatEstimate>,
    /// With `--scans`: the trajectory's laser consistency.
    pub consistency: Option<crate::consistency::ConsistencyReport>,
}

fn print_relation(name: &str, e: &RelationError) -> std::io::Result<()> {
    outln!(
        "{name}: {} relations used ({} unmatched); translation {:.4} ± {:.4} m (max {:.4}); rotation {:.3} ± {:.3}° (max {:.3})",
        e.relations_used,
        e.relations_unmatched,
        e.translation_m.mean,
        e.translation_m.std,
        e.translation_m.max,
        e.rotation_deg.mean,
        e.rotation_deg.std,
        e.rotation_deg.max
    )
}

/// Runs `odoless eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<EvalReport> {
    if args.third.is_some() && args.reference.is_none() {
        anyhow::bail!(
            "--third needs --reference: the three-cornered hat compares the trajectory, the reference and the third"
        );
    }
    let traj = read_tum(&args.trajectory)?;
    let mut report = EvalReport {
        trajectory: args.trajectory.clone(),
        relations: Vec::new(),
        absolute: None,
        noise: Vec::new(),
        consistency: None,
    };
    if let Some(path) = &args.relations {
        let rel = read_relations(path)?;
        let e = relation_error(&traj, &rel, args.tolerance_s);
        print_relation(&path.display().to_string(), &e)?;
        report.relations.push((path.display().to_string(), e));
    }
    if let Some(path) = &args.reference {
        let reference = read_tum(path)?;
        let mut all = Vec::new();
        for &k in &args.k {
            let rel = relations_k_apart(&reference, k);
            let e = relation_error(&traj, &rel, args.tolerance_s);
            print_relation(&format!("k={k}"), &e)?;
            report.relations.push((format!("k={k}"), e));
            all.extend(rel);
        }
        if let Some(out) = &args.write_relations {
            let mut f = std::io::BufWriter::new(std::fs::File::create(out)?);
            write_relations(&mut f, &all)?;
            f.flush()?;
        }
        let a = absolute_error(&traj, &reference, args.tolerance_s);
        outln!(
            "ATE (first pose aligned): {} poses; translation {:.4} m RMS, {:.4} mean, {:.4} max; rotation {:.3}° mean, {:.3}° max",
            a.poses_used,
            a.translation_m.rms,
            a.translation_m.mean,
            a.translation_m.max,
            a.rotation_deg.mean,
            a.rotation_deg.max
        )?;
        report.absolute = Some(a);
        if let Some(third_path) = &args.third {
            let third = read_tum(third_path)?;
            outln!(
                "Own noise of each, on the length of the k-pose displacement (three-cornered hat; robust σ, plain σ in brackets; \"-\" is below what the three resolve):"
            )?;
            for &k in &args.k {
                let h = crate::noise::three_cornered_hat(
                    [&traj, &reference, &third],
                    k,
                    args.tolerance_s,
                );
                let f = |s: Option<f64>| s.map_or("-".to_string(), |s| format!("{s:.4}"));
                let each = |i: usize| format!("{} m ({})", f(h.robust_sigma_m[i]), f(h.sigma_m[i]));
                outln!(
                    "  k={k}: {} displacements; trajectory {}, reference {}, third {}",
                    h.triples,
                    each(0),
                    each(1),
                    each(2)
                )?;
                report.noise.push(h);
            }
        }
    }
    if let Some(log) = &args.scans {
        let options = crate::consistency::ConsistencyOptions {
            log: log.clone(),
            sets: args.sets.clone(),
            neighbours: args.neighbours,
            window_m: args.window_m,
            window_deg: args.window_deg,
            tolerance_s: args.tolerance_s,
            write_rematched: args.write_rematched.clone(),
            picture: args.picture.clone(),
        };
        let c = crate::consistency::consistency(&traj, &options)?;
        crate::consistency::print(&c, &args.trajectory)?;
        report.consistency = Some(c);
    }
    if let Some(out) = &args.json {
        std::fs::write(out, serde_json::to_string_pretty(&report)?)?;
    }
    Ok(report)
}
