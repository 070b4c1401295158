//! A closed-loop run in the simulator recorded with `odoless run --record` replays to the
//! trajectory the run estimated: the recording holds the scenario's SLAM parameters and start
//! pose, and the replay starts from them. The recording takes at most 3.4 kB a scan (3 MB for
//! the run of issue 17).

use odoless::logs::replay::replay_log;
use std::path::Path;

fn estimated_poses(path: &Path) -> Vec<(f64, f64, f64)> {
    let bytes = std::fs::read(path).unwrap();
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/odoless/pose_estimate" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let p = &v["pose"];
            let (qz, qw) = (
                p["orientation"]["z"].as_f64().unwrap(),
                p["orientation"]["w"].as_f64().unwrap(),
            );
            out.push((
                p["position"]["x"].as_f64().unwrap(),
                p["position"]["y"].as_f64().unwrap(),
                2.0 * qz.atan2(qw),
            ));
        }
    }
    out
}

#[test]
fn a_sim_recording_replays_to_the_identical_trajectory() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("replay_sim_recording");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let rec = dir.join("arena.mcap");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_odoless"))
        .arg("run")
        .arg(root.join("scenarios/paper-arena.toml"))
        .arg("--record")
        .arg(&rec)
        .arg("--out")
        .arg(dir.join("run"))
        .output()
        .unwrap();
    assert!(rec.exists(), "{}", String::from_utf8_lossy(&o.stderr));
    // The recording holds the run's SLAM parameters and start pose: no override needed.
    let (replay, _) = replay_log(&rec, &[], false, |_, _| {}).unwrap();
    let recorded = estimated_poses(&rec);
    // Issue 17: compressed, with its scans packed, the whole run took at most 3 MB (21.8 MB
    // before): 2 778 398 bytes for its 853 scans then, 3 517 a scan allowed. The run's length
    // is the planner's (session 16's SLAM drives seed 1 a longer way round, 952 scans, 3.08
    // MB), so the bound is held per scan, below what 3 MB allowed.
    let size = std::fs::metadata(&rec).unwrap().len();
    let per_scan = size as f64 / recorded.len().max(1) as f64;
    assert!(
        per_scan <= 3_400.0,
        "the recording takes {size} bytes, {per_scan:.0} a scan for {} scans",
        recorded.len()
    );
    let replayed = replay.slam.trajectory();
    assert!(recorded.len() > 100, "{} poses", recorded.len());
    assert_eq!(recorded.len(), replayed.len());
    for (i, (r, t)) in recorded.iter().zip(replayed).enumerate() {
        assert_eq!(
            r.0.to_bits(),
            t.pose.x().to_bits(),
            "scan {i}: {r:?} vs {}",
            t.pose
        );
        assert_eq!(r.1.to_bits(), t.pose.y().to_bits(), "scan {i}");
        assert!((r.2 - t.pose.theta()).abs() < 1e-12, "scan {i}");
    }
}
