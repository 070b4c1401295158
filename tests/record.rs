//! Recordings: a simulated run recorded to MCAP reads back bit for bit and replays through the
//! SLAM to the identical trajectory.

use odoless::record::{Recorder, read_scans};
use odoless::run::{load_with_overrides, nav_config, run_scenario_recorded};
use odoless_slam::Slam;
use std::path::Path;

#[test]
fn a_recorded_run_replays_to_the_identical_trajectory() {
    let file = Path::new("scenarios/hidden-obstacle.toml");
    let scenario = load_with_overrides(file, &["time_limit_s=3".into()]).unwrap();
    let dir = std::env::temp_dir().join(format!("odoless-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mcap = dir.join("run.mcap");
    let mut rec = Recorder::create(&mcap).unwrap();
    let (report, art) =
        run_scenario_recorded(&scenario, file, &mut |_| {}, Some(&mut rec)).unwrap();
    rec.finish().unwrap();

    let (spec, scans) = read_scans(&mcap).unwrap();
    assert_eq!(spec, odoless_robot::LaserSpec::default());
    assert_eq!(scans.len() as u64, report.scans);
    // Bit for bit: the scans the run's SLAM saw are the recorded ones.
    let cfg = nav_config(&scenario);
    let mut slam = Slam::new(cfg.slam.clone(), spec, cfg.start).unwrap();
    let replayed: Vec<_> = scans.iter().map(|s| slam.update(s)).collect();
    let live: Vec<_> = art.navigator.slam().trajectory().to_vec();
    assert_eq!(replayed.len(), live.len());
    for (r, l) in replayed.iter().zip(&live) {
        assert_eq!(r.stamp_s, l.stamp_s);
        assert!(
            r.pose == l.pose,
            "at {} s: replayed {} vs live {}",
            l.stamp_s,
            r.pose,
            l.pose
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
