//! `odoless run --record FILE --ros2` (issue 17): the scan, the frames and the map are also ROS 2
//! messages in CDR with `ros2msg` schemas on /scan, /tf and /map, and the official Python
//! decoder (`mcap-ros2-support` from PyPI, in a venv under the target directory) reads them
//! back to our values; the recording still replays bit for bit.

use odoless::logs::record::read_scans;
use odoless::logs::replay::replay_log;
use serde_json::Value;
use std::path::Path;
use std::process::Command;

mod py_common;

const PACKAGES: &[&str] = &["mcap==1.6.0", "mcap-ros2-support==0.6.0"];

/// Decodes /scan, /tf and /map with mcap-ros2-support and prints what the test compares.
const DECODE: &str = r#"
import json, sys
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

picks = [int(i) for i in sys.argv[2].split(",")]
out = {"scans": 0, "picked": {}, "scan_frames": [], "stamps_ns": [], "tf": [], "maps": [],
       "schemas": {}}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, m in reader.iter_decoded_messages(topics=["/scan", "/tf", "/map"]):
        out["schemas"][channel.topic] = [schema.name, schema.encoding, channel.message_encoding]
        if channel.topic == "/scan":
            i = out["scans"]
            out["scans"] += 1
            out["stamps_ns"].append(m.header.stamp.sec * 1000000000 + m.header.stamp.nanosec)
            if m.header.frame_id not in out["scan_frames"]:
                out["scan_frames"].append(m.header.frame_id)
            if i in picks:
                out["picked"][str(i)] = {
                    "ranges": list(m.ranges), "intensities": list(m.intensities),
                    "angle_min": m.angle_min, "angle_max": m.angle_max,
                    "angle_increment": m.angle_increment, "range_min": m.range_min,
                    "range_max": m.range_max, "scan_time": m.scan_time}
        elif channel.topic == "/tf":
            for t in m.transforms:
                pair = [t.header.frame_id, t.child_frame_id]
                if pair not in out["tf"]:
                    out["tf"].append(pair)
        else:
            data = list(m.data)
            out["maps"].append({
                "frame_id": m.header.frame_id, "width": m.info.width, "height": m.info.height,
                "resolution": m.info.resolution,
                "origin": [m.info.origin.position.x, m.info.origin.position.y],
                "cells": len(data), "occupied": data.count(100), "free": data.count(0),
                "unknown": data.count(-1)})
print(json.dumps(out))
"#;

/// The estimated poses the run recorded.
fn estimated_poses(path: &Path) -> Vec<(f64, f64)> {
    let bytes = std::fs::read(path).unwrap();
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/odoless/pose_estimate" {
            let v: Value = serde_json::from_slice(&m.data).unwrap();
            let p = &v["pose"]["position"];
            out.push((p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap()));
        }
    }
    out
}

/// `(width, height, occupied)` of a binary PGM as `odoless run` writes `map.pgm` (occupied 0).
fn pgm(path: &Path) -> (u64, u64, usize) {
    let bytes = std::fs::read(path).unwrap();
    let head = String::from_utf8_lossy(&bytes[..32]).to_string();
    let f: Vec<&str> = head.split_whitespace().take(4).collect();
    let (w, h): (u64, u64) = (f[1].parse().unwrap(), f[2].parse().unwrap());
    let pixels = &bytes[bytes.len() - (w * h) as usize..];
    (w, h, pixels.iter().filter(|p| **p == 0).count())
}

#[test]
fn a_ros2_recording_decodes_with_the_official_decoder_and_replays_bit_for_bit() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("record_ros2");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let rec = dir.join("arena.mcap");
    let o = Command::new(env!("CARGO_BIN_EXE_odoless"))
        .arg("run")
        .arg(root.join("scenarios/paper-arena.toml"))
        .args(["--ros2", "--record"])
        .arg(&rec)
        .arg("--out")
        .arg(dir.join("run"))
        .output()
        .unwrap();
    assert!(rec.exists(), "{}", String::from_utf8_lossy(&o.stderr));

    // Bit for bit: the replay of the recording estimates exactly the recorded poses.
    let (replay, _) = replay_log(&rec, &[], false, |_, _| {}).unwrap();
    let recorded = estimated_poses(&rec);
    let replayed = replay.slam.trajectory();
    assert!(recorded.len() > 100, "{} poses", recorded.len());
    assert_eq!(recorded.len(), replayed.len());
    for (i, (r, t)) in recorded.iter().zip(replayed).enumerate() {
        assert_eq!(r.0.to_bits(), t.pose.x().to_bits(), "scan {i}");
        assert_eq!(r.1.to_bits(), t.pose.y().to_bits(), "scan {i}");
    }

    // The official decoder reads the ROS 2 topics.
    let ours = read_scans(&rec).unwrap();
    let n = ours.scans.len();
    let picks = [0, n / 2, n - 1];
    let py = py_common::venv_python("mcap-ros2-support-0.6.0-venv", PACKAGES);
    let out = Command::new(&py)
        .args(["-c", DECODE])
        .arg(&rec)
        .arg(picks.map(|i| i.to_string()).join(","))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "mcap-ros2-support: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    for (topic, name) in [
        ("/scan", "sensor_msgs/msg/LaserScan"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
        ("/map", "nav_msgs/msg/OccupancyGrid"),
    ] {
        assert_eq!(
            v["schemas"][topic],
            serde_json::json!([name, "ros2msg", "cdr"])
        );
    }

    // Every scan, in order, in frame `laser`, stamped as ours; the picked ones hold our ranges
    // (metres as f32, the device's error codes as 0).
    assert_eq!(v["scans"].as_u64().unwrap() as usize, n);
    assert_eq!(v["scan_frames"], serde_json::json!(["laser"]));
    for (stamp, scan) in v["stamps_ns"].as_array().unwrap().iter().zip(&ours.scans) {
        let ns = (scan.stamp_s * 1e9).round() as u64;
        assert_eq!(stamp.as_u64().unwrap(), ns);
    }
    let spec = &ours.spec;
    for i in picks {
        let m = &v["picked"][i.to_string()];
        let scan = &ours.scans[i];
        let ranges: Vec<f64> = m["ranges"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_f64().unwrap())
            .collect();
        assert_eq!(ranges.len(), scan.ranges_mm.len());
        for (k, (r, mm)) in ranges.iter().zip(&scan.ranges_mm).enumerate() {
            let expected = if *mm >= spec.dmin_mm {
                (f64::from(*mm) / 1000.0) as f32
            } else {
                0.0
            };
            assert_eq!(*r, f64::from(expected), "scan {i} beam {k}: {mm} mm");
        }
        // The intensities stay in the lossless copy only.
        assert!(scan.intensities.is_some());
        assert_eq!(m["intensities"], serde_json::json!([]), "scan {i}");
        let first = spec.angle_rad(scan.first_step) as f32;
        assert_eq!(m["angle_min"].as_f64().unwrap(), f64::from(first));
        let span = m["angle_max"].as_f64().unwrap() - m["angle_min"].as_f64().unwrap();
        assert!((span.to_degrees() - 270.0).abs() < 0.5, "{span} rad");
        assert_eq!(
            m["range_min"].as_f64().unwrap(),
            f64::from((f64::from(spec.dmin_mm) / 1000.0) as f32)
        );
        assert_eq!(m["scan_time"].as_f64().unwrap(), f64::from(0.025f32));
    }

    // The frames: the estimate map → base_link, the laser on it, the simulator's truth.
    let tf: Vec<(String, String)> = v["tf"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_str().unwrap().into(), p[1].as_str().unwrap().into()))
        .collect();
    for pair in [
        ("map", "base_link"),
        ("base_link", "laser"),
        ("map", "truth"),
    ] {
        assert!(
            tf.contains(&(pair.0.into(), pair.1.into())),
            "{pair:?} not in {tf:?}"
        );
    }

    // The map: once a second and at the end; the last one is the map.pgm the run wrote (same
    // size, same occupied cells) at the run's resolution and origin.
    let maps = v["maps"].as_array().unwrap();
    assert!(maps.len() >= 10, "{} maps", maps.len());
    let last = maps.last().unwrap();
    let (w, h, occupied) = pgm(&dir.join("run/map.pgm"));
    assert_eq!(last["frame_id"], "map");
    assert_eq!(last["width"].as_u64().unwrap(), w);
    assert_eq!(last["height"].as_u64().unwrap(), h);
    assert_eq!(last["cells"].as_u64().unwrap(), w * h);
    assert_eq!(last["occupied"].as_u64().unwrap() as usize, occupied);
    assert!(occupied > 500, "{occupied} occupied cells");
    assert!(last["free"].as_u64().unwrap() > last["occupied"].as_u64().unwrap());
    assert_eq!(last["resolution"].as_f64().unwrap(), f64::from(0.01f32));
    let yaml = std::fs::read_to_string(dir.join("run/map.yaml")).unwrap();
    let origin = last["origin"].as_array().unwrap();
    let (ox, oy) = (origin[0].as_f64().unwrap(), origin[1].as_f64().unwrap());
    assert!(
        yaml.contains(&format!("origin: [{ox}, {oy}, 0"))
            || yaml.contains(&format!("[{ox}, {oy},")),
        "origin ({ox}, {oy}) vs {yaml}"
    );
}
