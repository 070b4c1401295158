//! The command line as a user runs it.

use std::path::{Path, PathBuf};
use std::process::Command;

fn odoless() -> Command {
    Command::new(env!("CARGO_BIN_EXE_odoless"))
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("odoless-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn sim_scan_writes_csv_and_png() {
    let out = temp_dir("scan");
    let o = odoless()
        .args(["sim", "scan", "scenarios/paper-arena.toml", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("scan.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("step,angle_rad,range_mm,label,true_range_mm")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 1081);
    assert_eq!(rows[540][0], "540");
    assert_eq!(rows[540][1], "0.000000");
    assert!(rows.iter().all(|r| r.len() == 5));
    let png = image::open(out.join("scan.png")).unwrap();
    assert!(png.width() > 500 && png.height() > 500);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn sim_drive_prints_pose_and_contacts() {
    let o = odoless()
        .args([
            "sim",
            "drive",
            "scenarios/paper-arena.toml",
            "--left",
            "-0.2",
            "--right",
            "0.2",
            "--seconds",
            "1",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("final pose: x 1.0000 m, y 0.2000 m"),
        "{text}"
    );
    assert!(text.contains("contacts: 0"), "{text}");
}

#[test]
fn a_bad_scenario_is_a_clear_error_and_a_failing_exit() {
    let dir = temp_dir("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bad.toml");
    std::fs::write(&file, "name = \"x\"\n[world.arena]\nwidth = 2\n").unwrap();
    let o = odoless().args(["sim", "scan"]).arg(&file).output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.toml:3:1"), "{err}");
    assert!(err.contains("width"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// With its stdout and stderr readers gone (`odoless … 2>&1 | head -0`), a failing command
/// still ends with its own exit code (2: a missing input), not a panic's (101).
#[test]
fn a_closed_stderr_is_not_a_panic() {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = odoless()
        .arg("eval")
        .arg(temp_dir("closed-stderr").join("missing.tum"))
        .arg("--reference")
        .arg("x.tum")
        .stdout(writer.try_clone().unwrap())
        .stderr(writer)
        .status()
        .unwrap();
    assert_eq!(o.code(), Some(2), "{o:?}");
}

/// A missing file is named once with the OS's reason once, whichever command reads it.
#[test]
fn a_missing_file_is_named_with_its_reason_once() {
    let missing = temp_dir("missing").join("nowhere.toml");
    for args in [
        vec!["run"],
        vec!["replay"],
        vec!["eval", "--reference", "x.tum"],
    ] {
        let o = odoless().args(&args).arg(&missing).output().unwrap();
        assert!(!o.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.starts_with("error: "), "{args:?}: {err}");
        assert!(err.contains("nowhere.toml"), "{args:?}: {err}");
        assert_eq!(err.matches("No such file").count(), 1, "{args:?}: {err}");
    }
}

#[test]
fn every_subcommand_has_help() {
    for args in [
        vec!["--help"],
        vec!["sim", "--help"],
        vec!["sim", "scan", "--help"],
        vec!["sim", "drive", "--help"],
        vec!["bench", "--help"],
        vec!["bench", "sim", "--help"],
        vec!["bench", "buildings", "--help"],
    ] {
        let o = odoless().args(&args).output().unwrap();
        assert!(o.status.success(), "{args:?}");
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(text.contains("Usage:"), "{args:?}: {text}");
    }
}

/// `odoless bench loop --json` on a scenario file: one object per scenario, the closed loop's
/// and the open loop's real-time factors measured, their ratio, the stages, the run passed;
/// `--set` reaches the scenario as in `run`, and a bad key is a usage error.
#[test]
fn bench_loop_reports_the_ratio_to_the_open_loop() {
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/narrow-passage.toml");
    let o = odoless()
        .args([
            "bench",
            "loop",
            "--runs",
            "1",
            "--drive-seconds",
            "1",
            "--json",
        ])
        .arg(&scenario)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1, "{text}");
    let v: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    assert_eq!(v["scenario"], "narrow-passage");
    assert_eq!(v["passed"], true);
    let closed = v["closed_loop_realtime_factor"].as_f64().unwrap();
    let open = v["open_loop_realtime_factor"].as_f64().unwrap();
    assert!(closed > 0.0 && open > 0.0, "{v}");
    assert!(
        (v["ratio"].as_f64().unwrap() - closed / open).abs() < 1e-9,
        "{v}"
    );
    assert!(
        v["stage_ms_per_scan"]["slam"].as_f64().unwrap() > 0.0,
        "{v}"
    );
    assert!(v["scans"].as_u64().unwrap() > 100, "{v}");
    let bad = odoless()
        .args([
            "bench",
            "loop",
            "--runs",
            "1",
            "--set",
            "slam.no_such_key=1",
        ])
        .arg(&scenario)
        .output()
        .unwrap();
    assert_eq!(
        bad.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
    assert!(String::from_utf8_lossy(&bad.stderr).contains("no_such_key"));
}

/// `odoless eval … | head -1`: a reader that closes the pipe ends the output, not in a panic.
#[test]
fn a_closed_stdout_is_not_a_panic() {
    let dir = temp_dir("pipe");
    std::fs::create_dir_all(&dir).unwrap();
    let traj = dir.join("traj.tum");
    let lines: String = (0..50)
        .map(|i| {
            format!(
                "{:.3} {:.3} 0 0 0 0 0 1\n",
                0.1 * f64::from(i),
                0.01 * f64::from(i)
            )
        })
        .collect();
    std::fs::write(&traj, lines).unwrap();
    let json = dir.join("eval.json");
    // A pipe whose reader is gone before the command starts: its first write fails.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = odoless()
        .arg("eval")
        .arg(&traj)
        .arg("--reference")
        .arg(&traj)
        .arg("--json")
        .arg(&json)
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{:?}: {err}", o.status);
    assert!(err.is_empty(), "{err}");
    // The command still ran to its end.
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["absolute"]["poses_used"], 50);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 16 item 9: `odoless sim calibrate` measures the real recordings and the simulated
/// UTM-30LX the same way and prints them side by side; the simulator's spread along walls
/// lies within what the real scanners show, and its intensity fit gives back the model's
/// constants, which were fitted to the real `ME` scan.
#[test]
fn sim_calibrate_prints_real_and_simulated_figures_side_by_side() {
    let o = odoless()
        .args(["sim", "calibrate", "--scans", "8"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    for want in [
        "UTM-30LX (real, 1 ME scan)",
        "URG-04LX house",
        "SICK Intel lab",
        "sim UTM-30LX (8 scans)",
        "| wall σ, mm, 1–2 m |",
        "| mixed pixels per depth jump, % |",
        "| dropouts on surfaces, ‰ of beams |",
        "| range exponent p (I ∝ r^−p) |",
    ] {
        assert!(text.contains(want), "no {want:?} in\n{text}");
    }
    let o = odoless()
        .args(["sim", "calibrate", "--scans", "8", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let real = c["real"].as_array().unwrap();
    assert_eq!(real.len(), 6);
    let sigma = |s: &serde_json::Value, bin: usize| s["walls"][bin]["median_sigma_mm"].as_f64();
    for bin in [0, 1] {
        let values: Vec<f64> = real.iter().filter_map(|s| sigma(s, bin)).collect();
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(0.0, f64::max);
        let sim = sigma(&c["sim"], bin).unwrap();
        assert!(
            (lo..=hi).contains(&sim),
            "bin {bin}: sim {sim} mm, real {values:?}"
        );
    }
    let fit = |s: &serde_json::Value, key: &str| s["intensity"][key].as_f64().unwrap();
    let (utm, sim) = (&real[0], &c["sim"]);
    for (key, tol) in [
        ("range_exponent", 0.03),
        ("incidence_exponent", 0.03),
        ("noise", 0.001),
    ] {
        let (a, b) = (fit(utm, key), fit(sim, key));
        assert!((a - b).abs() < tol, "{key}: real {a}, sim {b}");
    }
    assert!((fit(utm, "at_1m") / fit(sim, "at_1m") - 1.0).abs() < 0.03);
    assert!(
        real[1]["intensity"].is_null(),
        "the URG-04LX log has no intensities"
    );
}

/// `odoless bench buildings`: a directory of logs is read in name order, each replayed with its
/// defaults and scored against the poses it carries, as `replay` then `eval --match order`
/// score it (freiburg-101: none catastrophic, 4.8 cm aligned; seattle: 4.5 cm); a directory
/// with no logs is a usage error that names it.
#[test]
fn bench_buildings_scores_each_log_against_its_own_poses() {
    let carmen = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/carmen");
    let dir = temp_dir("buildings");
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["seattle", "freiburg-101"] {
        let log = format!("{name}-corrected.log.gz");
        std::fs::copy(carmen.join(&log), dir.join(&log)).unwrap();
    }
    std::fs::write(dir.join("notes.txt"), "not a log").unwrap();
    let o = odoless()
        .args(["bench", "buildings", "--json"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let logs = json["logs"].as_array().unwrap();
    assert_eq!(logs.len(), 2);
    let file = |i: usize| logs[i]["file"].as_str().unwrap().to_string();
    assert!(
        file(0).ends_with("freiburg-101-corrected.log.gz"),
        "{}",
        file(0)
    );
    assert!(file(1).ends_with("seattle-corrected.log.gz"), "{}", file(1));
    for (i, scans, ate_below) in [(0, 292, 0.06), (1, 241, 0.06)] {
        let l = &logs[i];
        assert_eq!(l["scans"], scans);
        assert_eq!(l["catastrophic_steps"], 0);
        let ate = l["ate_aligned_m"].as_f64().unwrap();
        assert!(ate > 0.0 && ate < ate_below, "{l}");
        let (k1, k10) = (l["k1_m"].as_f64().unwrap(), l["k10_m"].as_f64().unwrap());
        assert!(k1 > 0.0 && k1 < 0.045 && k10 < 0.075, "{l}");
    }
    assert_eq!(json["catastrophic_steps"], 0);
    assert_eq!(json["logs_within_0_25_m"], 2);
    let empty = temp_dir("buildings-empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = odoless()
        .args(["bench", "buildings"])
        .arg(&empty)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&*empty.to_string_lossy()) && err.contains("no logs"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&empty);
}
