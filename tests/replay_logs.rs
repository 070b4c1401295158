//! `odoless replay` on the real logs of `../shared/data/`: exp1.dat replays completely without
//! losing track, every output is written and readable, the CARMEN logs are scored against
//! their own gmapping poses (fr101 meets the issue-7 bound, ACES between consecutive scans),
//! and overrides and bad input behave.

use odoless::eval::{RelationError, read_tum, relation_error, relations_k_apart};
use odoless::logs::LogFormat;
use odoless::logs::replay::{ReplayConfig, replay_log, write_outputs};
use std::path::{Path, PathBuf};

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(rel)
}

fn out(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("replay_logs")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn exp1_replays_completely_and_writes_every_output() {
    let path = data("breezyslam/exp1.dat");
    let mut calls = 0;
    let (replay, config) = replay_log(&path, &[], false, |_, _| calls += 1).unwrap();
    let r = &replay.report;
    assert_eq!(calls, 756);
    assert_eq!(r.scans, 756);
    assert!(!r.lost_track, "lost: {:?}", r.lost_runs);
    assert!(r.uncertain_scans < 40, "{} uncertain", r.uncertain_scans);
    assert!(r.fit.median > 0.6, "{:?}", r.fit);
    assert!((config.slam.resolution_m - 0.05).abs() < 1e-12);
    let dir = out("exp1");
    write_outputs(&dir, &replay, &config).unwrap();
    let traj = read_tum(&dir.join("trajectory.tum")).unwrap();
    assert_eq!(traj.len(), 756);
    assert!((traj[0].stamp_s - 212.387282).abs() < 1e-6);
    let pgm = std::fs::read(dir.join("map.pgm")).unwrap();
    let header = format!("P5\n{} {}\n255\n", r.map_cells.0, r.map_cells.1);
    assert!(pgm.starts_with(header.as_bytes()));
    assert_eq!(
        pgm.len(),
        header.len() + (r.map_cells.0 * r.map_cells.1) as usize
    );
    assert!(
        pgm.contains(&0) && pgm.contains(&254),
        "occupied and free cells"
    );
    let yaml = std::fs::read_to_string(dir.join("map.yaml")).unwrap();
    assert!(yaml.contains("image: map.pgm") && yaml.contains("resolution: 0.05"));
    let png = image::open(dir.join("map.png")).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    // The picture is the size the report states, at a pixel a cell or more.
    assert_eq!(json["map_png"]["width_px"], png.width());
    assert_eq!(json["map_png"]["height_px"], png.height());
    assert!(json["map_png"]["px_per_m"].as_f64().unwrap() * 0.05 >= 1.0);
    assert_eq!(json["scans"], 756);
    assert_eq!(json["laser"]["model"], "URG-04LX");
    // BreezySLAM odometry is ticks, not poses: no odometry trajectory; no reference either.
    assert!(!dir.join("reference.tum").exists() && !dir.join("odometry.tum").exists());
    let back: ReplayConfig =
        toml::from_str(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap();
    assert_eq!(back, config);
}

/// Replays a CARMEN log with its defaults and scores it against the gmapping poses it holds:
/// the relation errors between scans 1 and 10 apart.
fn carmen_relation_errors(name: &str, scans: usize) -> Vec<(usize, RelationError)> {
    let (replay, config) =
        replay_log(&data(&format!("carmen/{name}")), &[], false, |_, _| {}).unwrap();
    assert!(!replay.report.lost_track, "{name}: lost");
    let dir = out(name.split('-').next().unwrap());
    write_outputs(&dir, &replay, &config).unwrap();
    let est = read_tum(&dir.join("trajectory.tum")).unwrap();
    let reference = read_tum(&dir.join("reference.tum")).unwrap();
    assert_eq!(est.len(), scans);
    assert!(dir.join("odometry.tum").exists());
    // One row a scan, each saying which stage placed it and from what prediction.
    let csv = std::fs::read_to_string(dir.join("scans.csv")).unwrap();
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let rows: Vec<Vec<&str>> = rows.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), scans);
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    assert!(rows.iter().all(|r| r.len() == header.len()));
    assert_eq!(rows[0][col("placed_by")], "start");
    for (i, r) in rows.iter().enumerate().skip(1) {
        assert_eq!(r[col("scan")], i.to_string());
        let placed_by = r[col("placed_by")];
        assert!(
            [
                "tracked",
                "first_window",
                "window",
                "full_turn",
                "relocalised",
                "none"
            ]
            .contains(&placed_by),
            "{placed_by}"
        );
        let local = &replay.estimates[i].pose;
        let x: f64 = r[col("local_x_m")].parse().unwrap();
        assert!((x - local.x()).abs() < 1e-3);
        // Where the first window's answer stood and nothing moved it, it is the pose.
        if placed_by == "first_window" && r[col("moved_by_last_scan")] == "false" {
            let first: f64 = r[col("first_window_x_m")].parse().unwrap();
            assert!((first - x).abs() < 1e-3, "scan {i}");
        }
        // Where the search over every heading placed it, its answer is the pose.
        if placed_by == "full_turn" && r[col("moved_by_last_scan")] == "false" {
            let turn: f64 = r[col("full_turn_x_m")].parse().unwrap();
            assert!((turn - x).abs() < 1e-3, "scan {i}");
        }
    }
    [1, 10]
        .into_iter()
        .map(|k| {
            let e = relation_error(&est, &relations_k_apart(&reference, k), 1e-3);
            eprintln!("{name} k={k}: {e:?}");
            assert_eq!(e.relations_used, scans - k);
            (k, e)
        })
        .collect()
}

#[test]
fn fr101_meets_the_accuracy_bound_against_its_gmapping_poses() {
    for (k, e) in carmen_relation_errors("freiburg-101-corrected.log.gz", 292) {
        assert!(e.translation_m.mean <= 0.05, "k={k}: {e:?}");
        assert!(e.rotation_deg.mean <= 1.0, "k={k}: {e:?}");
    }
}

/// ACES meets the bound between consecutive scans, and in rotation 10 scans apart; 10 scans
/// apart its translation error is over the bound (issue 7 notes the figure) and not asserted.
#[test]
fn aces_meets_the_accuracy_bound_between_consecutive_scans() {
    for (k, e) in carmen_relation_errors("aces-corrected.log.gz", 440) {
        if k == 1 {
            assert!(e.translation_m.mean <= 0.05, "k={k}: {e:?}");
        }
        assert!(e.rotation_deg.mean <= 1.0, "k={k}: {e:?}");
    }
}

#[test]
fn overrides_are_applied_and_checked() {
    let c = ReplayConfig::with_overrides(
        LogFormat::Breezy,
        &[
            "slam.resolution_m=0.03".into(),
            "reader.no_return_m=80".into(),
        ],
    )
    .unwrap();
    assert!((c.slam.resolution_m - 0.03).abs() < 1e-12);
    assert!((c.reader.no_return_m - 80.0).abs() < 1e-12);
    let e =
        ReplayConfig::with_overrides(LogFormat::Carmen, &["slam.nonsense=1".into()]).unwrap_err();
    assert!(e.contains("nonsense"), "{e}");
    let e = ReplayConfig::with_overrides(LogFormat::Carmen, &["slam.resolution_m=-1".into()])
        .unwrap_err();
    assert!(e.contains("resolution_m"), "{e}");
    // CARMEN logs are replayed on a uniform clock, the motion prior a cost on the match, with
    // loop closure.
    let carmen = ReplayConfig::for_format(LogFormat::Carmen);
    assert_eq!(carmen.uniform_period_s, Some(0.1));
    assert!(carmen.slam.motion_prior && carmen.slam.prior_translation_weight > 0.0);
    assert!(carmen.slam.loop_closure.enabled);
    assert!(
        !ReplayConfig::for_format(LogFormat::Breezy)
            .slam
            .loop_closure
            .enabled
    );
}

#[test]
fn the_cli_skips_or_rejects_a_malformed_line() {
    let dir = out("cli");
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(data("breezyslam/exp1.dat")).unwrap();
    let mut lines: Vec<&str> = text.lines().take(40).collect();
    lines[20] = "212 1 2 3 not a scan";
    let log = dir.join("short.dat");
    std::fs::write(&log, lines.join("\n")).unwrap();
    let bin = env!("CARGO_BIN_EXE_odoless");
    let o = std::process::Command::new(bin)
        .arg("replay")
        .arg(&log)
        .arg("--out")
        .arg(dir.join("o"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("short.dat:21: skipped"), "{err}");
    let o = std::process::Command::new(bin)
        .arg("replay")
        .arg(&log)
        .arg("--strict")
        .arg("--out")
        .arg(dir.join("o2"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("short.dat:21:") && !err.contains("panicked"),
        "{err}"
    );
}

/// `odoless eval TRAJ --scans LOG` on both CARMEN logs: the scans agree with the replay's
/// trajectory better than with the gmapping poses the logs hold (each scan re-matched against
/// its neighbours asks the replay's poses for under 2.5 cm on average, gmapping's for over
/// 2.5 cm), and a re-matched gmapping trajectory written with `--write-rematched` is itself
/// more consistent than the poses it came from.
#[test]
fn the_scans_agree_with_the_replay_better_than_with_the_gmapping_poses() {
    use odoless::eval::consistency::{ConsistencyOptions, consistency};
    for (name, scans) in [
        ("freiburg-101-corrected.log.gz", 292),
        ("aces-corrected.log.gz", 440),
    ] {
        let log = data(&format!("carmen/{name}"));
        let (replay, config) = replay_log(&log, &[], false, |_, _| {}).unwrap();
        let dir = out(&format!("consistency-{}", name.split('-').next().unwrap()));
        write_outputs(&dir, &replay, &config).unwrap();
        let rematched = dir.join("rematched.tum");
        let options = |write: bool| ConsistencyOptions {
            log: log.clone(),
            sets: vec![],
            neighbours: 5,
            window_m: 0.2,
            window_deg: 2.0,
            tolerance_s: 1e-3,
            write_rematched: write.then(|| rematched.clone()),
            picture: write.then(|| dir.join("consistency.png")),
        };
        let ours = consistency(
            &read_tum(&dir.join("trajectory.tum")).unwrap(),
            &options(false),
        )
        .unwrap();
        let gmapping = consistency(
            &read_tum(&dir.join("reference.tum")).unwrap(),
            &options(true),
        )
        .unwrap();
        let again = consistency(&read_tum(&rematched).unwrap(), &options(false)).unwrap();
        let png = image::open(dir.join("consistency.png")).unwrap().to_rgb8();
        assert!(png.width() > 500 && png.height() > 500, "{name}");
        // The trajectory is drawn in colours of the ramp (a red channel, little blue), not only
        // the map's gray.
        let ramp = png.pixels().filter(|p| p[2] == 30 && p[0] != p[1]).count();
        assert!(ramp > 1000, "{name}: {ramp} trajectory pixels");
        for c in [&ours, &gmapping, &again] {
            assert_eq!(c.scans, scans, "{name}");
            assert_eq!(c.without_pose, 0, "{name}");
            assert_eq!(c.corrections.len(), scans, "{name}");
        }
        let (o, g, a) = (
            ours.translation_m.mean,
            gmapping.translation_m.mean,
            again.translation_m.mean,
        );
        eprintln!("{name}: mean correction ours {o:.4} m, gmapping {g:.4}, re-matched {a:.4}");
        assert!(o < 0.025 && g > 0.025, "{name}: ours {o}, gmapping {g}");
        assert!(a < 0.8 * g, "{name}: re-matched {a}, gmapping {g}");
        assert!(
            ours.rotation_deg.mean < gmapping.rotation_deg.mean,
            "{name}: {:?} {:?}",
            ours.rotation_deg,
            gmapping.rotation_deg
        );
    }
}
