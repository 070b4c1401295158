//! ROS 2 bags: LaserScans in CDR inside MCAP, on a chosen topic, replay like any other log.

use odoless::logs::{LogFormat, ReadOptions, read_log};
use odoless::scenario::load_sim;
use odoless_robot::{Drive, Laser, WheelCmd};
use std::collections::BTreeMap;
use std::path::Path;

mod mcap_copy;
mod ros2_common;
use mcap_copy::{chunk_compressions, copy_compressed};
use odoless::logs::replay::replay_log;
use odoless_robot::{LaserSpec, Scan};
use ros2_common::{bag_writer, cdr, write_message};

/// A scan's ranges as a ROS 2 driver publishes them: metres, `inf` for no return.
fn ros2_ranges(spec: &LaserSpec, s: &Scan) -> Vec<f32> {
    s.ranges_mm
        .iter()
        .map(|r| {
            if *r >= spec.dmin_mm {
                *r as f32 / 1000.0
            } else {
                f32::INFINITY
            }
        })
        .collect()
}

#[test]
fn a_ros2_bag_of_laser_scans_reads_and_replays() {
    let (_, mut sim) = load_sim(Path::new("scenarios/paper-arena.toml"), None).unwrap();
    sim.command(WheelCmd::new(-0.05, 0.05)).unwrap();
    let spec = sim.spec().clone();
    let scans: Vec<_> = (0..60).map(|_| sim.next_scan().unwrap()).collect();

    let dir = std::env::temp_dir().join(format!("odoless-ros2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bag = dir.join("bag.mcap");
    let (mut w, schema) = bag_writer(&bag);
    let scan_ch = w
        .add_channel(schema, "/scan", "cdr", &BTreeMap::new())
        .unwrap();
    let other = w
        .add_channel(schema, "/scan_rear", "cdr", &BTreeMap::new())
        .unwrap();
    let amin = spec.angle_rad(spec.amin) as f32;
    let inc = spec.angle_increment_rad() as f32;
    for (k, s) in scans.iter().enumerate() {
        let ranges = ros2_ranges(&spec, s);
        let t = (s.stamp_s * 1e9) as u64;
        for (ch, data) in [
            (scan_ch, cdr(s.stamp_s, amin, inc, &ranges)),
            (other, cdr(s.stamp_s, 0.0, 0.01, &[1.0; 10])),
        ] {
            write_message(&mut w, ch, k as u32, t, &data);
        }
    }
    w.finish().unwrap();

    let opts = ReadOptions {
        ros2_topic: Some("/scan".into()),
        ..ReadOptions::default()
    };
    let log = read_log(&bag, &opts).unwrap();
    assert_eq!(log.format, LogFormat::Ros2);
    assert_eq!(log.records.len(), scans.len());
    assert_eq!(log.spec.step_count(), 1081);
    for (r, s) in log.records.iter().zip(&scans) {
        // Error codes come back as "no return"; every distance comes back to the millimetre.
        for (a, b) in r.scan.ranges_mm.iter().zip(&s.ranges_mm) {
            if *b >= spec.dmin_mm {
                assert_eq!(a, b);
            } else {
                assert_eq!(*a, 1);
            }
        }
        assert!((r.scan.stamp_s - s.stamp_s).abs() < 1e-6);
    }
    // The other topic holds a different laser; choosing it reads that one.
    let rear = read_log(
        &bag,
        &ReadOptions {
            ros2_topic: Some("/scan_rear".into()),
            ..ReadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(rear.spec.step_count(), 10);

    // The CLI replays the bag on the chosen topic.
    let out = dir.join("out");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_odoless"))
        .args(["replay"])
        .arg(&bag)
        .args([
            "--topic",
            "/scan",
            "--set",
            "slam.resolution_m=0.01",
            "--set",
            "start=[1.0, 0.2, 90.0]",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("trajectory.tum").exists());
    let tum = std::fs::read_to_string(out.join("trajectory.tum")).unwrap();
    assert_eq!(
        tum.lines().filter(|l| !l.starts_with('#')).count(),
        scans.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 17: `ros2 bag record -s mcap` and the official writers compress their chunks (zstd by
/// default, lz4 on request); such a bag replays to the very trajectory of the same bag stored
/// uncompressed.
#[test]
fn zstd_and_lz4_bags_replay_to_the_trajectory_of_the_uncompressed_bag() {
    let (_, mut sim) = load_sim(Path::new("scenarios/paper-arena.toml"), None).unwrap();
    sim.command(WheelCmd::new(-0.05, 0.05)).unwrap();
    let spec = sim.spec().clone();
    let scans: Vec<_> = (0..40).map(|_| sim.next_scan().unwrap()).collect();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("replay_ros2_compressed");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let plain = dir.join("plain.mcap");
    let (mut w, schema) = bag_writer(&plain);
    let ch = w
        .add_channel(schema, "/scan", "cdr", &BTreeMap::new())
        .unwrap();
    let amin = spec.angle_rad(spec.amin) as f32;
    let inc = spec.angle_increment_rad() as f32;
    for (k, s) in scans.iter().enumerate() {
        let data = cdr(s.stamp_s, amin, inc, &ros2_ranges(&spec, s));
        write_message(&mut w, ch, k as u32, (s.stamp_s * 1e9) as u64, &data);
    }
    w.finish().unwrap();
    assert!(chunk_compressions(&plain).iter().all(String::is_empty));

    let sets = [
        "slam.resolution_m=0.01".to_string(),
        "start=[1.0, 0.2, 90.0]".into(),
    ];
    let trajectory = |bag: &Path| {
        let (replay, _) = replay_log(bag, &sets, false, |_, _| {}).unwrap();
        replay.slam.trajectory().to_vec()
    };
    let expected = trajectory(&plain);
    assert_eq!(expected.len(), scans.len());
    for (name, compression) in [
        ("zstd", mcap::Compression::Zstd),
        ("lz4", mcap::Compression::Lz4),
    ] {
        let bag = dir.join(format!("{name}.mcap"));
        copy_compressed(&plain, &bag, Some(compression));
        let chunks = chunk_compressions(&bag);
        assert!(
            !chunks.is_empty() && chunks.iter().all(|c| c == name),
            "{chunks:?}"
        );
        let got = trajectory(&bag);
        assert_eq!(got.len(), expected.len(), "{name}");
        for (a, b) in got.iter().zip(&expected) {
            assert!(
                a.stamp_s == b.stamp_s && a.pose == b.pose,
                "{name}: at {} s {} against {} uncompressed",
                b.stamp_s,
                a.pose,
                b.pose
            );
        }
    }
}
