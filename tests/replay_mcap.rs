//! `odoless replay` on odoless's own MCAP recordings: scans recorded through
//! `record::Recorder` come back bit for bit and replay to the bit-identical trajectory.

use odoless::logs::record::Recorder;
use odoless::logs::replay::replay_log;
use odoless::logs::{LogFormat, ReadOptions, read_log};
use odoless_slam::Slam;
use std::path::Path;

#[test]
fn a_recording_replays_to_the_identical_trajectory() {
    let dat = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/breezyslam/exp1.dat");
    let log = read_log(&dat, &ReadOptions::default()).unwrap();
    let scans: Vec<_> = log
        .records
        .iter()
        .take(200)
        .map(|r| r.scan.clone())
        .collect();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("replay_mcap");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("exp1.mcap");
    let mut rec = Recorder::create(&path).unwrap();
    for s in &scans {
        rec.scan(&log.spec, s).unwrap();
    }
    rec.finish().unwrap();

    let sets: Vec<String> = [
        "slam.resolution_m=0.05",
        "slam.score_radius_m=0.15",
        "slam.likelihood_sigma_m=0.05",
    ]
    .map(String::from)
    .to_vec();
    let (replay, config) = replay_log(&path, &sets, false, |_, _| {}).unwrap();
    assert_eq!(replay.log.format, LogFormat::Mcap);
    assert_eq!(replay.log.spec, log.spec);
    let back: Vec<_> = replay.log.records.iter().map(|r| r.scan.clone()).collect();
    assert_eq!(back, scans, "scans come back bit for bit");

    // The same SLAM run directly on the original scans.
    let mut slam = Slam::new(
        config.slam.clone(),
        log.spec.clone(),
        odoless_robot::Pose2::identity(),
    )
    .unwrap();
    for s in &scans {
        slam.update(s);
    }
    let a = slam.trajectory();
    let b = replay.slam.trajectory();
    assert_eq!(a.len(), 200);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.stamp_s.to_bits(), y.stamp_s.to_bits());
        assert_eq!(x.pose.x().to_bits(), y.pose.x().to_bits());
        assert_eq!(x.pose.y().to_bits(), y.pose.y().to_bits());
        assert_eq!(x.pose.theta().to_bits(), y.pose.theta().to_bits());
    }
    assert!(!replay.report.lost_track);
}
