//! Recordings: a simulated run recorded to MCAP reads back bit for bit and replays through the
//! SLAM to the identical trajectory, and carries what Foxglove needs to play it: `/tf` and the
//! map on `/map`.

use odoless::logs::packed::unpack;
use odoless::logs::record::{
    DISPLAY_SCAN_PERIOD_S, GRID_OCCUPIED, GRID_PERIOD_S, Recorder, read_scans,
};
use odoless::scenario::report::RunReport;
use odoless::scenario::run::{
    RunArtifacts, load_with_overrides, nav_config, run_scenario_recorded,
};
use odoless_robot::{Cell, Pose2};
use odoless_slam::Slam;
use serde_json::Value;
use std::path::{Path, PathBuf};

mod mcap_copy;
use mcap_copy::{chunk_compressions, copy_compressed, copy_rewritten};

/// A recorded message: its topic, schema (name, encoding, title in the schema), message
/// encoding, log time and JSON body.
struct Msg {
    topic: String,
    schema: (String, String, String),
    encoding: String,
    log_time: u64,
    body: Value,
}

/// A fresh folder `tag` under the tests' scratch space.
fn scratch(tag: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(tag);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs the first `seconds` of scenario `file` recorded into `path`; the recorder comes back
/// unfinished (the caller finishes or drops it) with the run's report and artifacts.
fn record_run(file: &str, seconds: f64, path: &Path) -> (Recorder, RunReport, RunArtifacts) {
    let file = Path::new(file);
    let scenario = load_with_overrides(file, &[format!("time_limit_s={seconds}")]).unwrap();
    let mut rec = Recorder::create(path).unwrap();
    let (report, art) =
        run_scenario_recorded(&scenario, file, &mut |_| {}, Some(&mut rec)).unwrap();
    (rec, report, art)
}

/// The JSON messages of a recording (the scene topics are protobuf: see
/// `a_recording_holds_the_scene_of_the_loop`).
fn messages(path: &Path) -> Vec<Msg> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.message_encoding == "json")
        .map(|m| {
            let s = m
                .channel
                .schema
                .as_ref()
                .expect("every channel has a schema");
            let schema: Value = serde_json::from_slice(&s.data).unwrap();
            Msg {
                topic: m.channel.topic.clone(),
                schema: (
                    s.name.clone(),
                    s.encoding.clone(),
                    schema["title"].as_str().unwrap_or_default().to_string(),
                ),
                encoding: m.channel.message_encoding.clone(),
                log_time: m.log_time,
                body: serde_json::from_slice(&m.data).unwrap(),
            }
        })
        .collect()
}

/// Standard base64 with padding, decoded (written here, apart from the recorder's encoder).
fn unbase64(text: &str) -> Vec<u8> {
    let sextet = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("{:?} is not base64", char::from(c)),
    };
    assert_eq!(text.len() % 4, 0, "base64 comes in groups of 4");
    let mut out = Vec::new();
    for group in text.as_bytes().chunks(4) {
        let pad = group.iter().filter(|&&c| c == b'=').count();
        let n = group[..4 - pad]
            .iter()
            .enumerate()
            .fold(0u32, |n, (k, &c)| n | u32::from(sextet(c)) << (18 - 6 * k));
        out.extend_from_slice(&n.to_be_bytes()[1..4 - pad]);
    }
    out
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

fn stamp_s(v: &Value) -> f64 {
    f(&v["sec"]) + 1e-9 * f(&v["nsec"])
}

fn angle_diff(a: f64, b: f64) -> f64 {
    (a - b + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Checks the transforms to `child` against the poses the run recorded, in order.
fn check_transforms(msgs: &[Msg], child: &str, poses: &[(f64, Pose2)]) {
    let tf: Vec<&Value> = msgs
        .iter()
        .filter(|m| m.topic == "/tf" && m.body["child_frame_id"] == child)
        .map(|m| &m.body)
        .collect();
    assert_eq!(tf.len(), poses.len(), "one map → {child} per pose");
    for (t, (stamp, pose)) in tf.iter().zip(poses) {
        assert_eq!(t["parent_frame_id"], "map");
        assert!((stamp_s(&t["timestamp"]) - stamp).abs() < 1e-9, "{t}");
        let (tr, q) = (&t["translation"], &t["rotation"]);
        assert!(
            (f(&tr["x"]) - pose.x()).abs() < 1e-12,
            "{child} at {stamp} s: {t}"
        );
        assert!(
            (f(&tr["y"]) - pose.y()).abs() < 1e-12,
            "{child} at {stamp} s: {t}"
        );
        assert_eq!(f(&tr["z"]), 0.0);
        let (qx, qy, qz, qw) = (f(&q["x"]), f(&q["y"]), f(&q["z"]), f(&q["w"]));
        let norm = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
        assert!(
            (norm - 1.0).abs() < 1e-12,
            "{child} at {stamp} s: |q| = {norm}"
        );
        assert_eq!((qx, qy), (0.0, 0.0), "a planar rotation is about z");
        let yaw = 2.0 * qz.atan2(qw);
        assert!(
            angle_diff(yaw, pose.theta()).abs() < 1e-12,
            "{child} at {stamp} s: yaw {yaw} vs {}",
            pose.theta()
        );
    }
}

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

    let recorded = read_scans(&mcap).unwrap();
    let (spec, scans) = (recorded.spec, recorded.scans);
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

    let msgs = messages(&mcap);
    // Every channel is JSON with a JSON schema named by its title.
    for m in &msgs {
        assert_eq!(m.encoding, "json", "{}", m.topic);
        assert_eq!(m.schema.1, "jsonschema", "{}", m.topic);
        assert_eq!(m.schema.0, m.schema.2, "{}: schema title", m.topic);
    }
    let schema_of = |topic: &str| {
        msgs.iter()
            .find(|m| m.topic == topic)
            .map(|m| m.schema.0.clone())
    };
    assert_eq!(schema_of("/tf").as_deref(), Some("foxglove.FrameTransform"));
    assert_eq!(schema_of("/map").as_deref(), Some("foxglove.Grid"));
    // The scans on /scan are drawn in the laser frame, which /tf places at the estimate.
    assert!(
        msgs.iter()
            .filter(|m| m.topic == "/scan")
            .all(|m| m.body["frame_id"] == "laser")
    );
    assert!(
        msgs.iter()
            .filter(|m| m.topic.starts_with("/odoless/pose_"))
            .all(|m| m.body["frame_id"] == "map")
    );
    assert_eq!(art.estimate.len() as u64, report.scans);
    check_transforms(&msgs, "laser", &art.estimate);
    check_transforms(&msgs, "laser_truth", &art.truth);
    assert_eq!(
        msgs.iter().filter(|m| m.topic == "/tf").count(),
        art.estimate.len() + art.truth.len(),
        "/tf holds the estimate and the truth only"
    );

    // The map: once per simulated second and once at the end.
    let grids: Vec<&Msg> = msgs.iter().filter(|m| m.topic == "/map").collect();
    let stamps: Vec<f64> = grids
        .iter()
        .map(|m| stamp_s(&m.body["timestamp"]))
        .collect();
    assert!(
        grids.len() >= 3,
        "a 3 s run writes maps at 0, 1, 2 s and at its end: {stamps:?}"
    );
    let periods: Vec<f64> = stamps[..stamps.len() - 1]
        .iter()
        .map(|t| (t / GRID_PERIOD_S).floor())
        .collect();
    assert!(
        periods.windows(2).all(|w| w[1] == w[0] + 1.0),
        "one map in each period: {stamps:?}"
    );
    let last_scan_s = art.navigator.slam().trajectory().last().unwrap().stamp_s;
    assert!((stamps[stamps.len() - 1] - last_scan_s).abs() < 1e-9);
    assert_eq!(
        grids[grids.len() - 1].log_time,
        (last_scan_s * 1e9).round() as u64
    );
    for g in &grids {
        let b = &g.body;
        assert_eq!(b["frame_id"], "map");
        assert_eq!(b["cell_stride"], 1);
        assert_eq!(b["row_stride"], b["column_count"]);
        assert_eq!(
            b["fields"],
            serde_json::json!([{ "name": "occupancy", "offset": 0, "type": 1 }])
        );
        let data = unbase64(b["data"].as_str().unwrap());
        let columns = b["column_count"].as_u64().unwrap() as usize;
        assert!(
            columns > 0 && data.len().is_multiple_of(columns),
            "whole rows"
        );
        assert!(data.iter().all(|&v| v == 0 || v == GRID_OCCUPIED));
        assert!(data.contains(&GRID_OCCUPIED), "the map has obstacles");
    }
    // The last map is the run's final map, cell for cell.
    let map = art.navigator.slam().map();
    let geometry = map.geometry();
    let b = &grids[grids.len() - 1].body;
    assert_eq!(b["column_count"], geometry.width);
    assert_eq!(f(&b["cell_size"]["x"]), geometry.resolution_m);
    assert_eq!(f(&b["cell_size"]["y"]), geometry.resolution_m);
    assert_eq!(f(&b["pose"]["position"]["x"]), geometry.origin_m[0]);
    assert_eq!(f(&b["pose"]["position"]["y"]), geometry.origin_m[1]);
    assert_eq!(f(&b["pose"]["orientation"]["w"]), 1.0);
    let data = unbase64(b["data"].as_str().unwrap());
    assert_eq!(
        data.len(),
        geometry.width as usize * geometry.height as usize
    );
    let occupied: Vec<Cell> = map.occupied_cells().collect();
    assert!(!occupied.is_empty());
    for c in &occupied {
        let i = c.iy as usize * geometry.width as usize + c.ix as usize;
        assert_eq!(data[i], GRID_OCCUPIED, "occupied cell {c:?}");
    }
    let marked = data.iter().filter(|&&v| v == GRID_OCCUPIED).count();
    assert_eq!(marked, occupied.len(), "only the occupied cells are marked");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 17: recordings are written in zstd-compressed chunks with their scans packed, and a
/// recording as odoless wrote them before (stored uncompressed, each scan's ranges and
/// intensities as JSON arrays, every scan on `/scan` too) still reads back to the same scans,
/// setup and truth.
#[test]
fn recordings_are_compressed_and_old_uncompressed_ones_still_read() {
    let dir = scratch("record_compressed");
    let new = dir.join("run.mcap");
    let (rec, _, _) = record_run("scenarios/hidden-obstacle.toml", 1.0, &new);
    rec.finish().unwrap();
    let chunks = chunk_compressions(&new);
    assert!(
        !chunks.is_empty() && chunks.iter().all(|c| c == "zstd"),
        "{chunks:?}"
    );
    let scans: Vec<Value> = messages(&new)
        .into_iter()
        .filter(|m| m.topic == "/odoless/scan")
        .map(|m| m.body)
        .collect();
    assert!(
        scans
            .iter()
            .all(|s| s["ranges_mm_packed"].is_string() && s.get("ranges_mm").is_none()),
        "the lossless scans are packed"
    );

    // The same recording in the old form: the scans unpacked into arrays, stored as they are.
    let old = dir.join("old.mcap");
    copy_rewritten(&new, &old, None, |topic, data| {
        if topic != "/odoless/scan" {
            return Some(data.to_vec());
        }
        let mut v: Value = serde_json::from_slice(data).unwrap();
        let o = v.as_object_mut().unwrap();
        for (packed, plain) in [
            ("ranges_mm_packed", "ranges_mm"),
            ("intensities_packed", "intensities"),
        ] {
            let values = o
                .remove(packed)
                .map(|p| unpack(p.as_str().unwrap()).unwrap());
            o.insert(plain.into(), serde_json::json!(values));
        }
        Some(serde_json::to_vec(&v).unwrap())
    });
    assert!(chunk_compressions(&old).iter().all(String::is_empty));
    assert!(
        messages(&old)
            .iter()
            .filter(|m| m.topic == "/odoless/scan")
            .all(|m| m.body["ranges_mm"].is_array() && m.body.get("ranges_mm_packed").is_none())
    );
    let (a, b) = (read_scans(&new).unwrap(), read_scans(&old).unwrap());
    assert!(!a.scans.is_empty() && a.setup.is_some() && !a.truth.is_empty());
    assert!(a == b, "the old form reads back differently");
    // Recompressed by another tool with lz4, it reads the same too.
    let lz4 = dir.join("lz4.mcap");
    copy_compressed(&new, &lz4, Some(mcap::Compression::Lz4));
    assert!(
        read_scans(&lz4).unwrap() == a,
        "the lz4 copy reads back differently"
    );
    // The lossless message holds exactly one form of the ranges.
    let both = dir.join("both.mcap");
    copy_rewritten(&new, &both, None, |topic, data| {
        if topic != "/odoless/scan" {
            return Some(data.to_vec());
        }
        let mut v: Value = serde_json::from_slice(data).unwrap();
        v["ranges_mm"] = serde_json::json!([1, 2, 3]);
        Some(serde_json::to_vec(&v).unwrap())
    });
    let e = read_scans(&both).unwrap_err().to_string();
    assert!(
        e.contains("on /odoless/scan: needs one of ranges_mm"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 17: `/scan`, for Foxglove, holds the first scan of each tenth of a second of scan time,
/// with the scan's ranges in metres (0 for the device's error codes).
#[test]
fn the_display_scans_are_ten_a_second() {
    let dir = scratch("record_display");
    let path = dir.join("run.mcap");
    let (rec, _, _) = record_run("scenarios/paper-arena.toml", 2.0, &path);
    rec.finish().unwrap();
    let recorded = read_scans(&path).unwrap();
    let msgs = messages(&path);
    let shown: Vec<&Msg> = msgs.iter().filter(|m| m.topic == "/scan").collect();
    let stamps: Vec<f64> = shown
        .iter()
        .map(|m| stamp_s(&m.body["timestamp"]))
        .collect();
    // The lossless scans each tenth of a second begins with.
    let expected: Vec<&odoless_robot::Scan> = recorded
        .scans
        .iter()
        .enumerate()
        .filter(|(i, s)| {
            *i == 0
                || (s.stamp_s / DISPLAY_SCAN_PERIOD_S).floor()
                    > (recorded.scans[i - 1].stamp_s / DISPLAY_SCAN_PERIOD_S).floor()
        })
        .map(|(_, s)| s)
        .collect();
    assert_eq!(shown.len(), expected.len(), "{stamps:?}");
    assert!(shown.len() * 3 < recorded.scans.len(), "{stamps:?}");
    for (m, s) in shown.iter().zip(&expected) {
        assert!((stamp_s(&m.body["timestamp"]) - s.stamp_s).abs() < 1e-9);
        let ranges = m.body["ranges"].as_array().unwrap();
        assert_eq!(ranges.len(), s.ranges_mm.len());
        for (r, mm) in ranges.iter().zip(&s.ranges_mm) {
            let want = if *mm >= recorded.spec.dmin_mm {
                f64::from(*mm) / 1000.0
            } else {
                0.0
            };
            assert_eq!(f(r), want);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The recorder writes on a thread of its own: a file that cannot be written is still an
/// error of the run (here the device that is always full), reported by a later call or by
/// `finish`, and naming the file; never a recording silently lost.
#[test]
fn a_recording_that_cannot_be_written_is_an_error() {
    let full = Path::new("/dev/full");
    if !full.exists() {
        return; // not Linux
    }
    let file = Path::new("scenarios/paper-arena.toml");
    let scenario = load_with_overrides(file, &["time_limit_s=2".into()]).unwrap();
    let mut rec = Recorder::create(full).unwrap();
    let run = run_scenario_recorded(&scenario, file, &mut |_| {}, Some(&mut rec));
    // The error reaches the run through the recording laser (the run ends in error) or
    // through a pose, or else `finish` returns it.
    let e = match run {
        Err(e) => e.to_string(),
        Ok((report, _)) if report.outcome.as_str() == "error" => report.message,
        Ok(_) => rec
            .finish()
            .expect_err("/dev/full takes nothing")
            .to_string(),
    };
    assert!(e.contains("/dev/full"), "{e}");
}

/// A recorder dropped without `finish` (a run that failed half way) still closes its file:
/// what was handed over reads back.
#[test]
fn a_recorder_dropped_unfinished_leaves_a_readable_file() {
    let dir = scratch("record_dropped");
    let path = dir.join("run.mcap");
    let (rec, _, _) = record_run("scenarios/paper-arena.toml", 1.0, &path);
    drop(rec);
    let recorded = read_scans(&path).unwrap();
    assert!(recorded.scans.len() >= 39, "{}", recorded.scans.len());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A recording too short to fill a chunk is written whole when it finishes: an error then (the
/// last bytes into a full device) is returned by `finish`, not lost with the file's buffer.
#[test]
fn the_last_bytes_of_a_recording_are_checked() {
    let full = Path::new("/dev/full");
    if !full.exists() {
        return; // not Linux
    }
    let mut rec = Recorder::create(full).unwrap();
    rec.setup(&odoless::logs::record::Setup {
        start: [0.0, 0.0, 0.0],
        slam: odoless_slam::SlamParams::default(),
    })
    .unwrap();
    let e = rec
        .finish()
        .expect_err("/dev/full takes nothing")
        .to_string();
    assert!(e.contains("/dev/full"), "{e}");
}

/// Issue 17: a run's recording holds the live view's topics of the loop's state too (the
/// path, the last plan's tree, the goals, the footprint and the movers), as the SDK's
/// `foxglove.SceneUpdate` in protobuf with its schema, decodable by the SDK's own types: the
/// movers with every scan while there are any, the path whenever it changes.
#[test]
fn a_recording_holds_the_scene_of_the_loop() {
    use foxglove::Decode;
    let dir = scratch("record_scene");
    let path = dir.join("run.mcap");
    let (rec, _, _) = record_run("scenarios/crossing-mover.toml", 8.0, &path);
    rec.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let mut updates: std::collections::BTreeMap<String, Vec<foxglove::messages::SceneUpdate>> =
        Default::default();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if !odoless::logs::record::SCENE_TOPICS.contains(&m.channel.topic.as_str()) {
            continue;
        }
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(
            (schema.name.as_str(), schema.encoding.as_str()),
            ("foxglove.SceneUpdate", "protobuf")
        );
        assert_eq!(m.channel.message_encoding, "protobuf");
        let u = foxglove::messages::SceneUpdate::decode(&m.data[..]).expect("a SceneUpdate");
        updates.entry(m.channel.topic.clone()).or_default().push(u);
    }
    for topic in odoless::logs::record::SCENE_TOPICS {
        assert!(
            updates.contains_key(topic),
            "no {topic}: {:?}",
            updates.keys()
        );
    }
    let with_movers = updates["/odoless/movers"]
        .iter()
        .filter(|u| u.entities.iter().any(|e| !e.cylinders.is_empty()))
        .count();
    assert!(with_movers > 20, "{with_movers} updates with a mover");
    let path_lines = updates["/odoless/path"]
        .iter()
        .filter(|u| u.entities.iter().any(|e| !e.lines.is_empty()))
        .count();
    assert!(path_lines >= 1, "no path drawn");
    let _ = std::fs::remove_dir_all(&dir);
}
