//! `odoless eval TRAJ`: a trajectory scored against relations, a reference (plus ATE), a
//! third trajectory (the three-cornered hat) or its own scans (laser consistency), printed
//! and, with `--json`, written as one object. The scoring itself is [`crate::eval`].

use crate::eval::consistency::{ConsistencyReport, ScanCorrection};
use crate::eval::*;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `[(key, value), …]` as a JSON object, its keys in the list's order.
fn ordered_map<S: serde::Serializer, T: Serialize>(
    pairs: &[(String, T)],
    s: S,
) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeMap;
    let mut map = s.serialize_map(Some(pairs.len()))?;
    for (k, v) in pairs {
        map.serialize_entry(k, v)?;
    }
    map.end()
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
    /// How to pair the trajectory's poses with the reference's: `time` by stamp, within
    /// `--tolerance-s` (refused when a stamp could pair with two poses, or stamps go back);
    /// `order` the i-th pose with the i-th, for two files of one pose per scan of the same log
    /// (a replay's trajectory.tum and reference.tum). A relations file and `--scans` pair by
    /// stamp only.
    #[arg(long = "match", value_enum, default_value_t = MatchBy::Time)]
    pub match_by: MatchBy,
    /// Two stamps match when they differ by at most this, s.
    #[arg(long, default_value_t = 1e-3)]
    pub tolerance_s: f64,
    /// With `--reference`: a step between consecutive poses is catastrophic when its
    /// translational error is over this, m.
    #[arg(long, default_value_t = 0.5)]
    pub catastrophic_m: f64,
    /// With `--reference`: … or its rotational error is over this, deg.
    #[arg(long, default_value_t = 10.0)]
    pub catastrophic_deg: f64,
    /// Write the figures as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// How the poses of two trajectories are paired.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MatchBy {
    /// By stamp, within the tolerance.
    Time,
    /// The i-th pose of one file with the i-th of the other.
    Order,
}

/// The figures `odoless eval` prints.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// The scored trajectory.
    pub trajectory: PathBuf,
    /// How its poses were paired with the reference's.
    pub matching: MatchBy,
    /// Per relation set (the file, or `k=N` for generated ones); in JSON an object keyed by
    /// the set, in this order.
    #[serde(serialize_with = "ordered_map")]
    pub relations: Vec<(String, RelationError)>,
    /// ATE against the reference after aligning the first paired pose, when one was given.
    pub absolute: Option<AbsoluteError>,
    /// ATE against the reference after the best rigid alignment.
    pub absolute_aligned: Option<AbsoluteError>,
    /// The steps between consecutive reference poses with an error over the thresholds.
    pub catastrophic: Option<CatastrophicSteps>,
    /// With `--third`: the three trajectories' own noise, per `--k` (trajectory, reference,
    /// third, in that order).
    pub noise: Vec<crate::eval::noise::HatEstimate>,
    /// With `--scans`: the trajectory's laser consistency.
    pub consistency: Option<crate::eval::consistency::ConsistencyReport>,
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

/// `poses` stamped with their rank in the file. Pairing two such lists by stamp, exactly,
/// pairs the i-th pose of one file with the i-th of the other, so every metric serves both
/// ways of pairing.
pub(crate) fn by_rank(poses: &[StampedPose]) -> Vec<StampedPose> {
    poses
        .iter()
        .enumerate()
        .map(|(i, p)| StampedPose {
            stamp_s: i as f64,
            pose: p.pose,
        })
        .collect()
}

/// Ranks are integers, exact in f64: they pair with no tolerance.
pub(crate) const RANK_TOLERANCE_S: f64 = 0.0;

fn read_poses(path: &Path) -> Result<Vec<StampedPose>, EvalError> {
    let poses = read_tum_in_file_order(path)?;
    if poses.is_empty() {
        return Err(EvalError::NoPoses {
            path: path.to_path_buf(),
        });
    }
    Ok(poses)
}

fn same_count(
    first: &Path,
    first_poses: &[StampedPose],
    second: &Path,
    second_poses: &[StampedPose],
) -> Result<(), EvalError> {
    if first_poses.len() == second_poses.len() {
        return Ok(());
    }
    Err(EvalError::PoseCountsDiffer {
        first: first.to_path_buf(),
        first_poses: first_poses.len(),
        second: second.to_path_buf(),
        second_poses: second_poses.len(),
    })
}

/// The error of `traj` on the relation set `name`, refused when it compares nothing.
fn score_relations(
    name: &str,
    traj: (&Path, &[StampedPose]),
    relations: &[Relation],
    tolerance_s: f64,
) -> Result<RelationError, EvalError> {
    let e = relation_error(traj.1, relations, tolerance_s);
    if e.relations_used == 0 {
        return Err(EvalError::NoRelationMatched {
            set: name.to_string(),
            relations: relations.len(),
            trajectory: traj.0.to_path_buf(),
            tolerance_s,
        });
    }
    Ok(e)
}

/// Refuses options that cannot make sense together, before reading anything.
fn check_args(args: &EvalArgs) -> anyhow::Result<()> {
    if args.third.is_some() && args.reference.is_none() {
        anyhow::bail!(
            "--third needs --reference: the three-cornered hat compares the trajectory, the reference and the third"
        );
    }
    if args.match_by == MatchBy::Order {
        if args.relations.is_some() {
            anyhow::bail!(
                "--match order does not apply to --relations: it pairs two trajectories pose by pose, and a relations file names its poses by stamp; to score by order, give the reference trajectory instead (--reference REF --match order)"
            );
        }
        if args.scans.is_some() {
            anyhow::bail!(
                "--match order does not apply to --scans: it pairs the log's scans with the trajectory's poses by stamp; run it without --match order"
            );
        }
    }
    for (name, value) in [
        ("--tolerance-s", args.tolerance_s),
        ("--catastrophic-m", args.catastrophic_m),
        ("--catastrophic-deg", args.catastrophic_deg),
    ] {
        anyhow::ensure!(value >= 0.0, "{name} must be 0 or more (got {value})");
    }
    anyhow::ensure!(
        !args.k.contains(&0),
        "--k 0: a relation joins two different poses; give gaps of 1 or more"
    );
    Ok(())
}

/// What `odoless eval --reference` finds, before it is printed.
struct ReferenceScores {
    relations: Vec<(String, RelationError)>,
    absolute: AbsoluteError,
    absolute_aligned: AbsoluteError,
    catastrophic: CatastrophicSteps,
    noise: Vec<crate::eval::noise::HatEstimate>,
}

/// Scores `traj` against the reference at `path`: every figure is computed (and any refusal
/// made) before anything is printed.
fn score_reference(
    args: &EvalArgs,
    path: &Path,
    traj: &[StampedPose],
) -> anyhow::Result<ReferenceScores> {
    let reference = read_poses(path)?;
    let third = match &args.third {
        Some(p) => Some((p.as_path(), read_poses(p)?)),
        None => None,
    };
    // The trajectories as the metrics pair them: by stamp, or by rank in their files.
    let (t, r, h, tolerance_s) = match args.match_by {
        MatchBy::Time => {
            let tol = args.tolerance_s;
            check_stamps(&args.trajectory, traj, tol, Remedy::MatchOrder)?;
            check_stamps(path, &reference, tol, Remedy::MatchOrder)?;
            if let Some((p, h)) = &third {
                check_stamps(p, h, tol, Remedy::MatchOrder)?;
            }
            // Stamps that increase are sorted, as the metrics need.
            (traj.to_vec(), reference.clone(), third.map(|(_, h)| h), tol)
        }
        MatchBy::Order => {
            same_count(&args.trajectory, traj, path, &reference)?;
            if let Some((p, h)) = &third {
                same_count(&args.trajectory, traj, p, h)?;
            }
            let h = third.map(|(_, h)| by_rank(&h));
            (by_rank(traj), by_rank(&reference), h, RANK_TOLERANCE_S)
        }
    };
    let absolute = absolute_error(&t, &r, tolerance_s);
    if absolute.poses_used == 0 {
        return Err(EvalError::NothingPaired {
            trajectory: args.trajectory.clone(),
            reference: path.to_path_buf(),
            tolerance_s,
        }
        .into());
    }
    let absolute_aligned = aligned_absolute_error(&t, &r, tolerance_s);
    let mut relations = Vec::new();
    for &k in &args.k {
        let rel = relations_k_apart(&r, k);
        if rel.is_empty() {
            return Err(EvalError::TooFewPoses {
                reference: path.to_path_buf(),
                poses: r.len(),
                k,
            }
            .into());
        }
        let name = format!("k={k}");
        let e = score_relations(&name, (&args.trajectory, &t), &rel, tolerance_s)?;
        relations.push((name, e));
    }
    let mut catastrophic = catastrophic_steps(
        &t,
        &r,
        tolerance_s,
        args.catastrophic_m,
        args.catastrophic_deg,
    );
    // The file's own stamps: paired by order, the metrics saw ranks (paired by time, `r` is
    // `reference` and this changes nothing).
    for s in &mut catastrophic.steps {
        s.t1_s = reference[s.step].stamp_s;
        s.t2_s = reference[s.step + 1].stamp_s;
    }
    let mut noise = Vec::new();
    if let (Some(h), Some(third_path)) = (&h, &args.third) {
        for &k in &args.k {
            let hat = crate::eval::noise::three_cornered_hat([&t, &r, h], k, tolerance_s);
            anyhow::ensure!(
                hat.triples > 0,
                "k={k}: no displacement of {} is found in both {} and {} (stamps matched within {tolerance_s} s): the three-cornered hat has nothing to compare",
                path.display(),
                args.trajectory.display(),
                third_path.display()
            );
            noise.push(hat);
        }
    }
    if let Some(out) = &args.write_relations {
        // With their stamps, from the file's order: the relations scored above.
        let all: Vec<Relation> = args
            .k
            .iter()
            .flat_map(|&k| relations_k_apart(&reference, k))
            .collect();
        let mut f =
            std::io::BufWriter::new(std::fs::File::create(out).map_err(crate::output::at(out))?);
        write_relations(&mut f, &all)
            .and_then(|()| f.flush())
            .map_err(crate::output::at(out))?;
        if !StampFaults::of(&reference, args.tolerance_s).is_empty() {
            errln!(
                "warning: the stamps of {} cannot pair poses by time, so the relations written to {} cannot be scored",
                path.display(),
                out.display()
            );
        }
    }
    Ok(ReferenceScores {
        relations,
        absolute,
        absolute_aligned,
        catastrophic,
        noise,
    })
}

fn print_absolute(name: &str, a: &AbsoluteError) -> std::io::Result<()> {
    outln!(
        "ATE ({name}): {} poses ({} unmatched); translation {:.4} m RMS, {:.4} mean, {:.4} max; rotation {:.3}° mean, {:.3}° max; trajectory moved by x {:.3} m, y {:.3} m, θ {:.3}°",
        a.poses_used,
        a.poses_unmatched,
        a.translation_m.rms,
        a.translation_m.mean,
        a.translation_m.max,
        a.rotation_deg.mean,
        a.rotation_deg.max,
        a.alignment.x_m,
        a.alignment.y_m,
        a.alignment.theta_deg
    )
}

/// How many catastrophic steps the text output names; `--json` holds them all.
const CATASTROPHIC_LISTED: usize = 10;

fn print_catastrophic(c: &CatastrophicSteps) -> std::io::Result<()> {
    let head = format!(
        "Catastrophic steps (k = 1, error over {} m or {}°)",
        c.threshold_m, c.threshold_deg
    );
    if c.steps.is_empty() {
        return outln!("{head}: none of {}", c.steps_scored);
    }
    let listed: Vec<String> = c
        .steps
        .iter()
        .take(CATASTROPHIC_LISTED)
        .map(|s| s.step.to_string())
        .collect();
    let more = c.steps.len().saturating_sub(CATASTROPHIC_LISTED);
    let more = if more > 0 {
        format!(" and {more} more (all in --json)")
    } else {
        String::new()
    };
    outln!(
        "{head}: {} of {}: steps {}{more} (step i is from reference pose i to i + 1, counted from 0)",
        c.steps.len(),
        c.steps_scored,
        listed.join(", ")
    )
}

/// Runs `odoless eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<EvalReport> {
    check_args(args)?;
    // Before the work: every file to write can be written.
    for out in [
        &args.json,
        &args.write_relations,
        &args.write_rematched,
        &args.picture,
    ]
    .into_iter()
    .flatten()
    {
        crate::output::check_file(out)?;
    }
    let traj = read_poses(&args.trajectory)?;
    let mut report = EvalReport {
        trajectory: args.trajectory.clone(),
        matching: args.match_by,
        relations: Vec::new(),
        absolute: None,
        absolute_aligned: None,
        catastrophic: None,
        noise: Vec::new(),
        consistency: None,
    };
    if let Some(path) = &args.relations {
        check_stamps(&args.trajectory, &traj, args.tolerance_s, Remedy::Relations)?;
        let rel = read_relations(path)?;
        if rel.is_empty() {
            return Err(EvalError::NoRelations { path: path.clone() }.into());
        }
        let name = path.display().to_string();
        let e = score_relations(&name, (&args.trajectory, &traj), &rel, args.tolerance_s)?;
        print_relation(&name, &e)?;
        report.relations.push((name, e));
    }
    if let Some(path) = &args.reference {
        let s = score_reference(args, path, &traj)?;
        for (name, e) in &s.relations {
            print_relation(name, e)?;
        }
        print_absolute("first pose aligned", &s.absolute)?;
        print_absolute("best rigid alignment", &s.absolute_aligned)?;
        print_catastrophic(&s.catastrophic)?;
        if !s.noise.is_empty() {
            outln!(
                "Own noise of each, on the length of the k-pose displacement (three-cornered hat; robust σ, plain σ in brackets; \"-\" is below what the three resolve):"
            )?;
        }
        for h in &s.noise {
            let f = |s: Option<f64>| s.map_or("-".to_string(), |s| format!("{s:.4}"));
            let each = |i: usize| format!("{} m ({})", f(h.robust_sigma_m[i]), f(h.sigma_m[i]));
            outln!(
                "  k={}: {} displacements; trajectory {}, reference {}, third {}",
                h.k,
                h.triples,
                each(0),
                each(1),
                each(2)
            )?;
        }
        report.relations.extend(s.relations);
        report.absolute = Some(s.absolute);
        report.absolute_aligned = Some(s.absolute_aligned);
        report.catastrophic = Some(s.catastrophic);
        report.noise = s.noise;
    }
    if let Some(log) = &args.scans {
        // Scans pair with poses by stamp. Stamps that go back are the log's own order and
        // harmless here; stamps that repeat would give a scan another scan's pose.
        let faults = StampFaults::of(&traj, args.tolerance_s);
        if faults.repeats > 0 {
            return Err(EvalError::AmbiguousStamps {
                path: args.trajectory.clone(),
                poses: traj.len(),
                faults: StampFaults {
                    backwards: 0,
                    first_backwards: None,
                    ..faults
                },
                tolerance_s: args.tolerance_s,
                remedy: Remedy::Scans,
            }
            .into());
        }
        let mut sorted = traj.clone();
        sorted.sort_by(|a, b| a.stamp_s.total_cmp(&b.stamp_s));
        let options = crate::eval::consistency::ConsistencyOptions {
            log: log.clone(),
            sets: args.sets.clone(),
            neighbours: args.neighbours,
            window_m: args.window_m,
            window_deg: args.window_deg,
            tolerance_s: args.tolerance_s,
            write_rematched: args.write_rematched.clone(),
            picture: args.picture.clone(),
        };
        let c = crate::eval::consistency::consistency(&sorted, &options)?;
        print_consistency(&c, &args.trajectory)?;
        report.consistency = Some(c);
    }
    if let Some(out) = &args.json {
        crate::output::write_json(out, &report)?;
    }
    Ok(report)
}

/// The lines printed for a consistency report.
fn print_consistency(report: &ConsistencyReport, trajectory: &Path) -> std::io::Result<()> {
    for w in crate::logs::skipped_warnings(&report.log, &report.skipped_lines) {
        errln!("{w}");
    }
    outln!(
        "laser consistency of {} with {} (each scan re-matched against {} neighbours a side, window ±{} m ±{}°): {} scans re-matched ({} without a pose, {} without a match, {} on the window's border)",
        trajectory.display(),
        report.log.display(),
        report.neighbours,
        report.window_m,
        report.window_deg,
        report.corrections.len(),
        report.without_pose,
        report.without_match,
        report.on_border
    )?;
    let (t, r) = (&report.translation_m, &report.rotation_deg);
    outln!(
        "  correction: translation {:.4} m mean, {:.4} median, {:.4} p95, {:.4} max; rotation {:.3}° mean, {:.3}° median, {:.3}° p95, {:.3}° max",
        t.mean,
        t.median,
        t.p95,
        t.max,
        r.mean,
        r.median,
        r.p95,
        r.max
    )?;
    let mut worst: Vec<&ScanCorrection> = report.corrections.iter().collect();
    worst.sort_by(|a, b| b.translation_m.total_cmp(&a.translation_m));
    let listed: Vec<String> = worst
        .iter()
        .take(5)
        .map(|c| {
            format!(
                "scan {} (line {}, t={:.3} s) {:.3} m {:.2}°",
                c.scan, c.line, c.stamp_s, c.translation_m, c.rotation_deg
            )
        })
        .collect();
    if !listed.is_empty() {
        outln!("  largest: {}", listed.join("; "))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::tests::{corridor_stamps, sp, stamped};
    use odoless_robot::Pose2;

    /// A fresh directory for one test's files, removed when the test ends.
    struct Dir(PathBuf);

    impl Dir {
        fn join(&self, name: &str) -> PathBuf {
            self.0.join(name)
        }
    }

    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn dir(name: &str) -> Dir {
        let d = std::env::temp_dir().join(format!("odoless-eval-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Dir(d)
    }

    fn write(path: &Path, traj: &[StampedPose]) -> String {
        write_tum(&mut std::fs::File::create(path).unwrap(), traj).unwrap();
        path.to_str().unwrap().to_string()
    }

    /// `odoless eval ARGS…` parsed as the command line would be.
    fn eval(list: &[&str]) -> anyhow::Result<EvalReport> {
        use clap::Parser;
        let cli = crate::cli::Cli::try_parse_from(["odoless", "eval"].iter().chain(list))?;
        match cli.command {
            crate::cli::Command::Eval(a) => run(&a),
            other => panic!("{other:?}"),
        }
    }

    fn error_of(list: &[&str]) -> String {
        crate::cli::error_message(&eval(list).expect_err("should be refused"))
    }

    #[test]
    fn repeated_stamps_are_refused_naming_the_file_and_the_way_out() {
        let d = dir("repeated");
        let good = write(&d.join("good.tum"), &stamped(&[0.0, 1.0, 2.0, 3.0, 4.0]));
        let bad = write(&d.join("bad.tum"), &stamped(&corridor_stamps(6)));
        for (traj, reference) in [(&good, &bad), (&bad, &good)] {
            let e = error_of(&[traj, "--reference", reference]);
            assert!(
                e.contains(&format!("{bad}: cannot pair its poses by time")),
                "{e}"
            );
            assert!(e.contains("1 of its 6 stamps repeat the one before"), "{e}");
            assert!(e.contains("3 of its 6 stamps go back in time"), "{e}");
            assert!(e.contains("--match order"), "{e}");
        }
        // A relations file names poses by stamp: there is no pairing by order to suggest.
        let rel = d.join("rel.txt");
        std::fs::write(&rel, "0 1 1 0 0 0 0 0\n").unwrap();
        let rel = rel.to_str().unwrap();
        let e = error_of(&[&bad, "--relations", rel]);
        assert!(
            e.contains(&bad) && e.contains("a relations file names its poses by stamp"),
            "{e}"
        );
        let e = error_of(&[&good, "--relations", rel, "--match", "order"]);
        assert!(
            e.contains("--match order does not apply to --relations"),
            "{e}"
        );
        // The same trajectory scores when its stamps are fine.
        let r = eval(&[&good, "--relations", rel]).unwrap();
        assert_eq!(r.relations[0].1.relations_used, 1);
    }

    #[test]
    fn order_pairs_the_ith_pose_with_the_ith() {
        let d = dir("order");
        let stamps = corridor_stamps(30);
        let reference: Vec<_> = stamps
            .iter()
            .enumerate()
            .map(|(i, &t)| sp(t, i as f64, (i as f64 * 0.3).sin(), 0.1 * i as f64))
            .collect();
        // The same poses in another map frame: every figure is zero when paired right.
        let frame = Pose2::new(2.0, -1.0, 0.7);
        let traj: Vec<_> = reference
            .iter()
            .map(|p| StampedPose {
                stamp_s: p.stamp_s,
                pose: frame.compose(&p.pose),
            })
            .collect();
        let (t, r) = (
            write(&d.join("traj.tum"), &traj),
            write(&d.join("ref.tum"), &reference),
        );
        let report = eval(&[&t, "--reference", &r, "--match", "order"]).unwrap();
        assert_eq!(report.matching, MatchBy::Order);
        let (k1, k10) = (&report.relations[0].1, &report.relations[1].1);
        assert_eq!((k1.relations_used, k10.relations_used), (29, 20));
        assert!(
            k1.translation_m.max < 1e-5 && k10.rotation_deg.max < 1e-5,
            "{k10:?}"
        );
        let a = report.absolute_aligned.unwrap();
        assert_eq!(a.poses_used, 30);
        assert!(a.translation_m.max < 1e-5, "{a:?}");
        assert!(
            (a.alignment.theta_deg + 0.7f64.to_degrees()).abs() < 1e-3,
            "{a:?}"
        );
        let c = report.catastrophic.unwrap();
        assert_eq!((c.steps_scored, c.steps.len()), (29, 0));
        // Not one pose per scan of the same log.
        let short = write(&d.join("short.tum"), &reference[..29]);
        let e = error_of(&[&t, "--reference", &short, "--match", "order"]);
        assert!(
            e.contains("the first has 30 poses and the second 29") && e.contains(&short),
            "{e}"
        );
    }

    /// Three points, by hand. The estimate lies along x, (1, 0), (−1, 0), (0, 0); the
    /// reference at (5, 6), (5, 4), (5.3, 5). Centred: a = (1, 0), (−1, 0), (0, 0) and
    /// b = (−0.1, 1), (−0.1, −1), (0.2, 0); Σ a·b = 0, Σ a×b = 2, so θ = 90°, and
    /// t = r̄ − R·ē = (5.1, 5). The estimate lands on (5.1, 6), (5.1, 4), (5.1, 5): errors 0.1,
    /// 0.1, 0.2, RMS √0.02. Aligning the first pose instead puts the errors at 0, 0, 0.3.
    #[test]
    fn an_evaluation_that_compares_nothing_is_an_error() {
        let d = dir("nothing");
        let line = |t0: f64, n: usize| -> Vec<StampedPose> {
            (0..n)
                .map(|i| sp(t0 + i as f64, i as f64, 0.0, 0.0))
                .collect()
        };
        let t = write(&d.join("traj.tum"), &line(0.0, 12));
        let far = write(&d.join("far.tum"), &line(100.0, 12));
        let e = error_of(&[&t, "--reference", &far]);
        assert!(
            e.contains(&format!(
                "no pose of {t} has a stamp within 0.001 s of one of {far}"
            )),
            "{e}"
        );
        let empty = d.join("empty.tum");
        std::fs::write(&empty, "# timestamp x y z qx qy qz qw\n").unwrap();
        let empty = empty.to_str().unwrap();
        let e = error_of(&[empty, "--reference", &t]);
        assert!(e.contains(&format!("{empty}: no pose in it")), "{e}");
        let e = error_of(&[&t, "--reference", empty, "--match", "order"]);
        assert!(e.contains(&format!("{empty}: no pose in it")), "{e}");
        let short = write(&d.join("short.tum"), &line(0.0, 5));
        let e = error_of(&[&t, "--reference", &short]);
        assert!(e.contains("k=10") && e.contains("has 5 poses"), "{e}");
        // Poses paired, but never two of one relation: the trajectory has every other stamp.
        let sparse: Vec<_> = line(0.0, 12).into_iter().step_by(2).collect();
        let sparse = write(&d.join("sparse.tum"), &sparse);
        let e = error_of(&[&sparse, "--reference", &t, "--k", "1"]);
        assert!(e.contains("k=1: none of its 11 relations"), "{e}");
        let rel = d.join("rel.txt");
        std::fs::write(&rel, "500 501 1 0 0 0 0 0\n500 502 2 0 0 0 0 0\n").unwrap();
        let rel = rel.to_str().unwrap();
        let e = error_of(&[&t, "--relations", rel]);
        assert!(e.contains("none of its 2 relations has both stamps"), "{e}");
        std::fs::write(rel, "# nothing\n").unwrap();
        let e = error_of(&[&t, "--relations", rel]);
        assert!(e.contains("no relation in it"), "{e}");
        let e = error_of(&[&t, "--reference", &t, "--k", "0"]);
        assert!(e.contains("--k 0"), "{e}");
        let e = error_of(&[&t, "--reference", &t, "--tolerance-s=-1"]);
        assert!(e.contains("--tolerance-s must be 0 or more"), "{e}");
    }

    #[test]
    fn catastrophic_steps_are_counted_with_their_indices() {
        // Reference: 1 m forward per step. The estimate jumps 0.6 m too far at step 4, turns
        // 15° too far at step 11, and goes 0.25 m too far at step 15 (under the threshold).
        let reference: Vec<_> = (0..20)
            .map(|i| sp(f64::from(i), f64::from(i), 0.0, 0.0))
            .collect();
        let mut est = vec![reference[0]];
        for i in 1..20 {
            let step = match i - 1 {
                4 => Pose2::new(1.6, 0.0, 0.0),
                11 => Pose2::new(1.0, 0.0, 15f64.to_radians()),
                15 => Pose2::new(1.25, 0.0, 0.0),
                _ => Pose2::new(1.0, 0.0, 0.0),
            };
            let last = est.last().unwrap().pose;
            est.push(StampedPose {
                stamp_s: f64::from(i),
                pose: last.compose(&step),
            });
        }
        let c = catastrophic_steps(&est, &reference, 1e-6, 0.5, 10.0);
        assert_eq!(c.steps_scored, 19);
        let steps: Vec<usize> = c.steps.iter().map(|s| s.step).collect();
        assert_eq!(steps, [4, 11], "{c:?}");
        assert!((c.steps[0].error.translation_m - 0.6).abs() < 1e-9, "{c:?}");
        assert!((c.steps[1].error.rotation_deg - 15.0).abs() < 1e-9, "{c:?}");
        assert_eq!((c.steps[1].t1_s, c.steps[1].t2_s), (11.0, 12.0));
        let c = catastrophic_steps(&est, &reference, 1e-6, 0.2, 20.0);
        let steps: Vec<usize> = c.steps.iter().map(|s| s.step).collect();
        assert_eq!(steps, [4, 15], "{c:?}");
        // Through the command line, with the options; by order, the stamps are the file's.
        let d = dir("catastrophic");
        let (t, r) = (
            write(&d.join("traj.tum"), &est),
            write(&d.join("ref.tum"), &reference),
        );
        let report = eval(&[&t, "--reference", &r, "--catastrophic-m", "0.2"]).unwrap();
        let steps: Vec<usize> = report
            .catastrophic
            .unwrap()
            .steps
            .iter()
            .map(|s| s.step)
            .collect();
        assert_eq!(steps, [4, 11, 15]);
        let report = eval(&[
            &t,
            "--reference",
            &r,
            "--match",
            "order",
            "--catastrophic-deg",
            "20",
        ])
        .unwrap();
        let c = report.catastrophic.unwrap();
        assert_eq!(c.steps.len(), 1);
        assert_eq!(
            (c.steps[0].step, c.steps[0].t1_s, c.steps[0].t2_s),
            (4, 4.0, 5.0)
        );
    }
}
