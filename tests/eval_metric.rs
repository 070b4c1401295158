//! The Kümmerle et al. 2009 relative-pose metric and the ATE on hand-made cases with known
//! answers, TUM and relations files round trip, and `odoless eval` end to end, including its
//! refusals (repeated stamps, nothing paired).

use odoless::eval::{
    Relation, StampedPose, absolute_error, read_relations, read_tum, relation_error,
    relations_k_apart, write_relations, write_tum, yaw_of_quaternion,
};
use odoless_robot::Pose2;
use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};

fn sp(t: f64, x: f64, y: f64, th: f64) -> StampedPose {
    StampedPose {
        stamp_s: t,
        pose: Pose2::new(x, y, th),
    }
}

fn tmp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("eval_metric");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn a_perfect_trajectory_scores_zero_in_any_frame() {
    let reference: Vec<_> = (0..20)
        .map(|i| {
            let t = f64::from(i);
            sp(t, t.cos() * 3.0, t.sin(), 0.3 * t)
        })
        .collect();
    // The same trajectory seen from another map frame.
    let frame = Pose2::new(5.0, -2.0, 1.1);
    let est: Vec<_> = reference
        .iter()
        .map(|p| StampedPose {
            stamp_s: p.stamp_s,
            pose: frame.compose(&p.pose),
        })
        .collect();
    for k in [1, 10] {
        let rel = relations_k_apart(&reference, k);
        assert_eq!(rel.len(), 20 - k);
        let e = relation_error(&est, &rel, 1e-6);
        assert_eq!(e.relations_used, 20 - k);
        assert!(
            e.translation_m.max < 1e-9 && e.rotation_deg.max < 1e-9,
            "{e:?}"
        );
    }
    let a = absolute_error(&est, &reference, 1e-6);
    assert_eq!(a.poses_used, 20);
    assert!(a.translation_m.max < 1e-9, "{a:?}");
}

#[test]
fn known_translational_and_rotational_errors() {
    // Reference: straight along x, 1 m per step, no turning.
    let reference: Vec<_> = (0..5)
        .map(|i| sp(f64::from(i), f64::from(i), 0.0, 0.0))
        .collect();
    // Estimate: 1.1 m per step → every consecutive relation is 0.1 m off, no rotation error.
    let est: Vec<_> = (0..5)
        .map(|i| sp(f64::from(i), 1.1 * f64::from(i), 0.0, 0.0))
        .collect();
    let e = relation_error(&est, &relations_k_apart(&reference, 1), 1e-6);
    assert_eq!(e.relations_used, 4);
    assert!((e.translation_m.mean - 0.1).abs() < 1e-12);
    assert!(e.translation_m.std < 1e-12);
    assert!(e.rotation_deg.mean < 1e-12);
    // k = 2: 0.2 m each.
    let e = relation_error(&est, &relations_k_apart(&reference, 2), 1e-6);
    assert!((e.translation_m.mean - 0.2).abs() < 1e-12);
    // ATE after aligning the first pose: errors 0, 0.1, 0.2, 0.3, 0.4 → mean 0.2, max 0.4,
    // RMS sqrt(0.3/5 · …) = sqrt((0+0.01+0.04+0.09+0.16)/5).
    let a = absolute_error(&est, &reference, 1e-6);
    assert!((a.translation_m.mean - 0.2).abs() < 1e-12);
    assert!((a.translation_m.max - 0.4).abs() < 1e-12);
    assert!((a.translation_m.rms - (0.3f64 / 5.0).sqrt()).abs() < 1e-12);
    // Two relations with heading errors of 2° and 4°: mean 3°, std 1°. The rotated
    // estimate moves the end point: the relation's translation error is |ε.t| in the
    // reference frame at t2, here 0 because the motion is pure rotation.
    let rel = vec![
        Relation {
            t1_s: 0.0,
            t2_s: 1.0,
            delta: Pose2::new(0.0, 0.0, FRAC_PI_2),
        },
        Relation {
            t1_s: 1.0,
            t2_s: 2.0,
            delta: Pose2::new(0.0, 0.0, 0.0),
        },
    ];
    let est = vec![
        sp(0.0, 0.0, 0.0, 0.0),
        sp(1.0, 0.0, 0.0, FRAC_PI_2 + 2f64.to_radians()),
        sp(2.0, 0.0, 0.0, FRAC_PI_2 + 6f64.to_radians()),
    ];
    let e = relation_error(&est, &rel, 1e-6);
    assert!((e.rotation_deg.mean - 3.0).abs() < 1e-9, "{e:?}");
    assert!((e.rotation_deg.std - 1.0).abs() < 1e-9, "{e:?}");
    assert!(e.translation_m.max < 1e-12);
}

#[test]
fn the_translational_error_is_measured_in_the_reference_frame() {
    // Reference: from the origin facing +y, move 1 m forward (+x of the robot frame).
    let rel = [Relation {
        t1_s: 0.0,
        t2_s: 1.0,
        delta: Pose2::new(1.0, 0.0, 0.0),
    }];
    // Estimate: facing +y, moved 1 m along world +y, i.e. exactly 1 m forward: no error.
    let est = vec![sp(0.0, 0.0, 0.0, FRAC_PI_2), sp(1.0, 0.0, 1.0, FRAC_PI_2)];
    assert!(relation_error(&est, &rel, 1e-6).translation_m.max < 1e-12);
    // Estimate moved along world +x instead: sideways by 1 m in the robot frame → √2 off.
    let est = vec![sp(0.0, 0.0, 0.0, FRAC_PI_2), sp(1.0, 1.0, 0.0, FRAC_PI_2)];
    let e = relation_error(&est, &rel, 1e-6);
    assert!((e.translation_m.mean - 2f64.sqrt()).abs() < 1e-12, "{e:?}");
}

#[test]
fn stamps_are_matched_within_the_tolerance_only() {
    let reference = vec![
        sp(0.0, 0.0, 0.0, 0.0),
        sp(1.0, 1.0, 0.0, 0.0),
        sp(2.0, 2.0, 0.0, 0.0),
    ];
    let est = vec![
        sp(0.0004, 0.0, 0.0, 0.0),
        sp(1.0003, 1.0, 0.0, 0.0),
        sp(2.5, 2.0, 0.0, 0.0),
    ];
    let e = relation_error(&est, &relations_k_apart(&reference, 1), 1e-3);
    assert_eq!(e.relations_used, 1);
    assert_eq!(e.relations_unmatched, 1);
}

#[test]
fn files_round_trip() {
    let traj = vec![sp(12.5, 1.0, -2.0, 3.0), sp(13.25, 0.5, 0.25, -3.0)];
    let p = tmp("t.tum");
    let mut f = std::fs::File::create(&p).unwrap();
    write_tum(&mut f, &traj).unwrap();
    drop(f);
    let back = read_tum(&p).unwrap();
    assert_eq!(back.len(), 2);
    for (a, b) in traj.iter().zip(&back) {
        assert!((a.stamp_s - b.stamp_s).abs() < 1e-6);
        assert!(a.pose.distance_m(&b.pose) < 1e-6);
        assert!(a.pose.heading_error_rad(&b.pose) < 1e-8);
    }
    let rel = relations_k_apart(&traj, 1);
    let p = tmp("r.txt");
    let mut f = std::fs::File::create(&p).unwrap();
    write_relations(&mut f, &rel).unwrap();
    drop(f);
    let back = read_relations(&p).unwrap();
    assert_eq!(back.len(), 1);
    assert!(back[0].delta.distance_m(&rel[0].delta) < 1e-8);
    assert!((yaw_of_quaternion(0.0, 0.0, (0.4f64).sin(), (0.4f64).cos()) - 0.8).abs() < 1e-12);
    std::fs::write(&p, "0 1 2 3\n").unwrap();
    let e = read_relations(&p).unwrap_err().to_string();
    assert!(e.contains(":1:") && e.contains("expected 8"), "{e}");
}

#[test]
fn odoless_eval_end_to_end() {
    let reference: Vec<_> = (0..12)
        .map(|i| sp(f64::from(i), f64::from(i), 0.0, 0.0))
        .collect();
    let est: Vec<_> = (0..12)
        .map(|i| sp(f64::from(i), 1.05 * f64::from(i), 0.0, 0.0))
        .collect();
    let (rp, ep, rel, json) = (
        tmp("ref.tum"),
        tmp("est.tum"),
        tmp("rel.txt"),
        tmp("e.json"),
    );
    write_tum(&mut std::fs::File::create(&rp).unwrap(), &reference).unwrap();
    write_tum(&mut std::fs::File::create(&ep).unwrap(), &est).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_odoless"))
        .args(["eval"])
        .arg(&ep)
        .arg("--reference")
        .arg(&rp)
        .arg("--write-relations")
        .arg(&rel)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    // An object keyed by the relation set (issue 18.9: it was a list of [label, object]).
    let k1 = &v["relations"]["k=1"];
    assert_eq!(k1["relations_used"], 11);
    assert!((k1["translation_m"]["mean"].as_f64().unwrap() - 0.05).abs() < 1e-6);
    let k10 = &v["relations"]["k=10"];
    assert_eq!(k10["relations_used"], 2);
    assert!((k10["translation_m"]["mean"].as_f64().unwrap() - 0.5).abs() < 1e-6);
    // The written relations score the same through --relations.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_odoless"))
        .args(["eval"])
        .arg(&ep)
        .arg("--relations")
        .arg(&rel)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let sets = v["relations"].as_object().unwrap();
    assert_eq!(sets.len(), 1, "{sets:?}");
    assert_eq!(sets.values().next().unwrap()["relations_used"], 13);
}

/// `odoless eval --third`: each trajectory's own noise from the three pairwise differences.
/// The estimate is exact; the reference errs by ±3 cm at alternate poses (its step lengths by
/// ∓6 cm); the third by +5, +5, −5, −5 cm in turn (steps by 0, −10, 0, +10 cm, σ √2·5 cm).
#[test]
fn odoless_eval_third_tells_each_trajectorys_own_noise() {
    let line = |offset: &dyn Fn(i32) -> f64| -> Vec<StampedPose> {
        (0..401)
            .map(|i| sp(f64::from(i), f64::from(i) + offset(i), 0.0, 0.0))
            .collect()
    };
    let est = line(&|_| 0.0);
    let reference = line(&|i| if i % 2 == 0 { 0.03 } else { -0.03 });
    let third = line(&|i| if i % 4 < 2 { 0.05 } else { -0.05 });
    let (ep, rp, tp, json) = (
        tmp("hat-est.tum"),
        tmp("hat-ref.tum"),
        tmp("hat-third.tum"),
        tmp("hat.json"),
    );
    for (p, t) in [(&ep, &est), (&rp, &reference), (&tp, &third)] {
        write_tum(&mut std::fs::File::create(p).unwrap(), t).unwrap();
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_odoless"))
        .arg("eval")
        .arg(&ep)
        .arg("--reference")
        .arg(&rp)
        .arg("--third")
        .arg(&tp)
        .args(["--k", "1"])
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("three-cornered hat"), "{text}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let hat = &v["noise"][0];
    assert_eq!(hat["k"], 1);
    assert_eq!(hat["triples"], 400);
    let sigma = &hat["sigma_m"];
    assert!(sigma[0].is_null(), "the estimate has no error: {hat}");
    assert!((sigma[1].as_f64().unwrap() - 0.06).abs() < 1e-9, "{hat}");
    assert!(
        (sigma[2].as_f64().unwrap() - 2f64.sqrt() * 0.05).abs() < 1e-9,
        "{hat}"
    );
    // Without --reference there is nothing to compare with.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_odoless"))
        .arg("eval")
        .arg(&ep)
        .arg("--relations")
        .arg(tmp("rel.txt"))
        .arg("--third")
        .arg(&tp)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--reference"));
}

/// `--scans` names what is wrong: options that need it, a trajectory of another log, a window
/// of no size.
#[test]
fn odoless_eval_scans_errors_are_clear() {
    let log = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/breezyslam/exp1.dat");
    let traj = tmp("far-stamps.tum");
    let far: Vec<StampedPose> = (0..5)
        .map(|i| sp(1e6 + f64::from(i), 0.0, 0.0, 0.0))
        .collect();
    write_tum(&mut std::fs::File::create(&traj).unwrap(), &far).unwrap();
    let run = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_odoless"))
            .arg("eval")
            .arg(&traj)
            .args(args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let log = log.to_str().unwrap();
    let err = run(&["--neighbours", "3", "--reference", traj.to_str().unwrap()]);
    assert!(err.contains("--scans"), "{err}");
    let err = run(&["--scans", log]);
    assert!(
        err.contains("no scan of") && err.contains("exp1.dat"),
        "{err}"
    );
    let err = run(&["--scans", log, "--window-m", "0"]);
    assert!(err.contains("--window-m"), "{err}");
}

/// `--scans` on a log with a malformed line skips the line with a warning naming it, and
/// re-matches the rest: here the gmapping poses of the first 20 freiburg-101 scans.
#[test]
fn odoless_eval_scans_warns_of_a_skipped_line() {
    use odoless::logs::{ReadOptions, read_log};
    use std::io::Read;
    let mut text = String::new();
    flate2::read::GzDecoder::new(
        std::fs::File::open(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../shared/data/carmen/freiburg-101-corrected.log.gz"),
        )
        .unwrap(),
    )
    .read_to_string(&mut text)
    .unwrap();
    let mut lines: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("FLASER"))
        .take(20)
        .collect();
    lines.insert(5, "FLASER 3 1 2");
    let log = tmp("short.log");
    std::fs::write(&log, lines.join("\n") + "\n").unwrap();
    let poses: Vec<StampedPose> = read_log(&log, &ReadOptions::default())
        .unwrap()
        .records
        .iter()
        .map(|r| StampedPose {
            stamp_s: r.scan.stamp_s,
            pose: r.laser_pose.unwrap(),
        })
        .collect();
    assert_eq!(poses.len(), 20);
    let traj = tmp("short.tum");
    write_tum(&mut std::fs::File::create(&traj).unwrap(), &poses).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_odoless"))
        .arg("eval")
        .arg(&traj)
        .arg("--scans")
        .arg(&log)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("short.log:6: skipped"), "{stderr}");
    assert!(stdout.contains("20 scans re-matched"), "{stdout}");
}

/// Issue 14, "honest scoring": `odoless eval` refuses to pair poses by repeated stamps (as
/// infinite-corridor's, 5 distinct for 1941 scans) rather than score the wrong poses, pairs
/// them by order when asked, and fails when nothing pairs instead of printing a perfect 0.
#[test]
fn odoless_eval_refuses_repeated_stamps_pairs_by_order_and_fails_on_nothing() {
    let stamps: Vec<f64> = [-0.445999, -0.913, -1.343, -1.82]
        .into_iter()
        .chain(std::iter::repeat_n(4294970000.0, 26))
        .collect();
    let reference: Vec<_> = stamps
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            let s = i as f64;
            sp(t, s, (0.4 * s).sin(), 0.1 * s)
        })
        .collect();
    // The estimate: the reference in another map frame, 2 m off at step 20 and after.
    let frame = Pose2::new(4.0, 1.0, -0.5);
    let est: Vec<_> = reference
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let slip = Pose2::new(if i > 20 { 2.0 } else { 0.0 }, 0.0, 0.0);
            StampedPose {
                stamp_s: p.stamp_s,
                pose: frame.compose(&slip).compose(&p.pose),
            }
        })
        .collect();
    let (ep, rp, json) = (
        tmp("repeated-est.tum"),
        tmp("repeated-ref.tum"),
        tmp("repeated.json"),
    );
    write_tum(&mut std::fs::File::create(&ep).unwrap(), &est).unwrap();
    write_tum(&mut std::fs::File::create(&rp).unwrap(), &reference).unwrap();
    let eval = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_odoless"))
            .arg("eval")
            .arg(&ep)
            .arg("--reference")
            .arg(&rp)
            .arg("--json")
            .arg(&json)
            .args(extra)
            .output()
            .unwrap()
    };
    // (a) By time: refused, naming the file, the count and the way out; nothing printed.
    let _ = std::fs::remove_file(&json);
    let out = eval(&[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("{}: cannot pair its poses by time", ep.display())),
        "{stderr}"
    );
    assert!(stderr.contains("25 of its 30 stamps repeat"), "{stderr}");
    assert!(stderr.contains("--match order"), "{stderr}");
    assert!(out.stdout.is_empty() && !json.exists());
    // (b) By order: every figure but the slip's step is zero.
    let out = eval(&["--match", "order"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for text in [
        "k=1: 29 relations used (0 unmatched)",
        "ATE (first pose aligned): 30 poses",
        "ATE (best rigid alignment): 30 poses",
        "Catastrophic steps (k = 1, error over 0.5 m or 10°): 1 of 29: steps 20 ",
    ] {
        assert!(stdout.contains(text), "{text:?} in\n{stdout}");
    }
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["matching"], "order");
    let k1 = &v["relations"]["k=1"]["translation_m"];
    assert!((k1["max"].as_f64().unwrap() - 2.0).abs() < 1e-5, "{k1}");
    let step = &v["catastrophic"]["steps"][0];
    assert_eq!(step["step"], 20);
    assert_eq!(step["t1_s"], 4294970000.0);
    assert!((step["translation_m"].as_f64().unwrap() - 2.0).abs() < 1e-5);
    // The best rigid alignment splits the slip over the whole trajectory; aligning the
    // first pose charges it all to the poses after it.
    let (first, best) = (
        v["absolute"]["translation_m"]["rms"].as_f64().unwrap(),
        v["absolute_aligned"]["translation_m"]["rms"]
            .as_f64()
            .unwrap(),
    );
    assert!(best < first && best > 0.5, "best {best}, first {first}");
    // (c) Nothing pairs: an error, not a score of 0.
    let far: Vec<_> = (0..30)
        .map(|i| sp(1e6 + f64::from(i), 0.0, 0.0, 0.0))
        .collect();
    let near: Vec<_> = (0..30).map(|i| sp(f64::from(i), 0.0, 0.0, 0.0)).collect();
    let (fp, np) = (tmp("repeated-far.tum"), tmp("repeated-near.tum"));
    write_tum(&mut std::fs::File::create(&fp).unwrap(), &far).unwrap();
    write_tum(&mut std::fs::File::create(&np).unwrap(), &near).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_odoless"))
        .arg("eval")
        .arg(&fp)
        .arg("--reference")
        .arg(&np)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "no pose of {} has a stamp within 0.001 s",
            fp.display()
        )),
        "{stderr}"
    );
}
