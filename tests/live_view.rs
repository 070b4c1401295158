//! The live view (issue 17): `odoless run --live` serves the run over the Foxglove WebSocket
//! protocol. A plain WebSocket client (the `foxglove.sdk.v1` subprotocol) connects, reads the
//! server's `serverInfo` and `advertise`, subscribes, and decodes the scans and the map from
//! the binary message frames with the SDK's own message types.

use foxglove::Decode;
use foxglove::messages::{FrameTransforms, Grid, LaserScan};
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Instant;
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `odoless run SCENARIO --live --port 0 …`, and the port it says it serves on.
fn start_live_run(scenario: &Path, out: &Path, extra: &[&str]) -> (Child, u16) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_odoless"))
        .arg("run")
        .arg(scenario)
        .args(["--live", "--port", "0", "--json", "--out"])
        .arg(out)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start odoless");
    let stderr = child.stderr.take().unwrap();
    let mut lines = BufReader::new(stderr).lines();
    let port = loop {
        let line = lines
            .next()
            .expect("odoless ended before it printed the live view's address")
            .unwrap();
        if let Some(rest) = line.strip_prefix("live view: ws://127.0.0.1:") {
            let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
            break digits.parse::<u16>().expect("a port");
        }
    };
    // Keep draining stderr so that the child never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    (child, port)
}

fn connect(port: u16) -> WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>> {
    let mut request = format!("ws://127.0.0.1:{port}/")
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
    let (socket, response) = tungstenite::connect(request).expect("connect to the live view");
    assert_eq!(
        response
            .headers()
            .get("sec-websocket-protocol")
            .map(|v| v.to_str().unwrap().to_string()),
        Some("foxglove.sdk.v1".to_string())
    );
    socket
}

/// One binary message-data frame: opcode 1, subscription id (u32 LE), log time (u64 LE, ns),
/// the message.
fn message_data(frame: &[u8]) -> Option<(u32, u64, &[u8])> {
    if frame.len() < 13 || frame[0] != 1 {
        return None;
    }
    let id = u32::from_le_bytes(frame[1..5].try_into().ok()?);
    let t = u64::from_le_bytes(frame[5..13].try_into().ok()?);
    Some((id, t, &frame[13..]))
}

/// What a client received over a whole run.
struct Received {
    server_name: String,
    schemas: HashMap<String, String>,
    scans: Vec<(u64, LaserScan)>,
    grids: Vec<Grid>,
    transforms: Vec<FrameTransforms>,
}

/// Reads serverInfo and advertise, subscribes to `/scan`, `/map` and `/tf`, and reads until the
/// server closes the connection at the end of the run.
fn watch(port: u16) -> Received {
    watch_topics(port, &["/scan", "/map", "/tf"])
}

/// [`watch`], subscribed to `topics` (all of them when empty).
fn watch_topics(port: u16, topics: &[&str]) -> Received {
    let mut ws = connect(port);
    let mut received = Received {
        server_name: String::new(),
        schemas: HashMap::new(),
        scans: Vec::new(),
        grids: Vec::new(),
        transforms: Vec::new(),
    };
    // subscription id → topic
    let mut subscribed: HashMap<u32, String> = HashMap::new();
    loop {
        let msg = match ws.read() {
            Ok(m) => m,
            Err(_) => break, // the run ended and the server went away
        };
        match msg {
            Message::Text(text) => {
                let v: serde_json::Value = serde_json::from_str(&text).unwrap();
                match v["op"].as_str() {
                    Some("serverInfo") => {
                        received.server_name = v["name"].as_str().unwrap_or("").to_string();
                    }
                    Some("advertise") => {
                        let mut subs = Vec::new();
                        for c in v["channels"].as_array().unwrap() {
                            let topic = c["topic"].as_str().unwrap().to_string();
                            received.schemas.insert(
                                topic.clone(),
                                c["schemaName"].as_str().unwrap_or("").to_string(),
                            );
                            if topics.is_empty() || topics.contains(&topic.as_str()) {
                                let id = subscribed.len() as u32 + 1;
                                subs.push(serde_json::json!({
                                    "id": id,
                                    "channelId": c["id"],
                                }));
                                subscribed.insert(id, topic);
                            }
                        }
                        if !subs.is_empty() {
                            let sub =
                                serde_json::json!({ "op": "subscribe", "subscriptions": subs });
                            ws.send(Message::Text(sub.to_string().into())).unwrap();
                        }
                    }
                    _ => {}
                }
            }
            Message::Binary(bytes) => {
                let Some((id, t, data)) = message_data(&bytes) else {
                    continue;
                };
                match subscribed.get(&id).map(String::as_str) {
                    Some("/scan") => received
                        .scans
                        .push((t, LaserScan::decode(data).expect("a LaserScan"))),
                    Some("/map") => received.grids.push(Grid::decode(data).expect("a Grid")),
                    Some("/tf") => received
                        .transforms
                        .push(FrameTransforms::decode(data).expect("FrameTransforms")),
                    _ => {}
                }
            }
            Message::Close(_) => break,
            _ => {}
        }
    }
    received
}

/// The `width height` of a binary PGM.
fn pgm_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    let text = String::from_utf8_lossy(&bytes[..bytes.len().min(64)]).to_string();
    let mut fields = text.split_whitespace().skip(1);
    let w = fields.next().unwrap().parse().unwrap();
    let h = fields.next().unwrap().parse().unwrap();
    (w, h)
}

#[test]
fn a_client_decodes_the_scans_and_the_map_of_a_live_run() {
    let out = std::env::temp_dir().join(format!("odoless-live-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let scenario = repo().join("scenarios/close-start.toml");
    // Four times real time: long enough to connect before the first scans, short for a test.
    let (mut child, port) = start_live_run(&scenario, &out, &["--speed", "4"]);
    let received = watch(port);
    let status = child.wait().unwrap();
    let mut report = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut report).unwrap();
    assert!(status.code().is_some_and(|c| c <= 1), "odoless: {status}");
    let report: serde_json::Value = serde_json::from_str(report.lines().next().unwrap()).unwrap();

    assert_eq!(received.server_name, "odoless");
    assert_eq!(received.schemas["/scan"], "foxglove.LaserScan");
    assert_eq!(received.schemas["/map"], "foxglove.Grid");
    assert_eq!(received.schemas["/tf"], "foxglove.FrameTransforms");
    assert_eq!(received.schemas["/odoless/movers"], "foxglove.SceneUpdate");
    assert_eq!(
        received.schemas["/odoless/footprint"],
        "foxglove.SceneUpdate"
    );

    // The scans: the UTM-30LX's 1081 beams over 270°, ranges within its reach, in stamp order.
    let scans = report["scans"].as_u64().unwrap() as usize;
    assert!(
        received.scans.len() >= scans / 2,
        "{} of {scans} scans received",
        received.scans.len()
    );
    for (t, scan) in &received.scans {
        assert_eq!(scan.frame_id, "laser");
        assert_eq!(scan.ranges.len(), 1081);
        let span = (scan.end_angle - scan.start_angle).to_degrees();
        assert!((span - 270.0).abs() < 0.5, "span {span}°");
        assert!(scan.ranges.iter().all(|r| (0.0..=30.0).contains(r)));
        let seen = scan.ranges.iter().filter(|r| **r > 0.0).count();
        assert!(seen > 500, "only {seen} returns in a closed arena");
        let stamp = scan.timestamp.unwrap();
        assert_eq!(
            *t,
            u64::from(stamp.sec()) * 1_000_000_000 + u64::from(stamp.nsec())
        );
    }
    assert!(received.scans.windows(2).all(|w| w[0].0 < w[1].0));

    // The frames: the estimate map → base_link, the laser on it, and the truth.
    let children: std::collections::BTreeSet<&str> = received
        .transforms
        .iter()
        .flat_map(|f| f.transforms.iter().map(|t| t.child_frame_id.as_str()))
        .collect();
    assert!(children.contains("base_link") && children.contains("laser"));
    assert!(children.contains("truth"), "{children:?}");

    // The map: a grid at the run's resolution, the last one the size of the map.pgm the run
    // wrote, with obstacles in it.
    assert!(received.grids.len() >= 2, "{} grids", received.grids.len());
    let resolution_m = 0.01; // slam.resolution_m's default, close-start does not change it
    let yaml = std::fs::read_to_string(out.join("map.yaml")).unwrap();
    assert!(
        yaml.contains(&format!("resolution: {resolution_m}")),
        "{yaml}"
    );
    let last = received.grids.last().unwrap();
    let cell = last.cell_size.unwrap();
    assert!((cell.x - resolution_m).abs() < 1e-12 && (cell.y - resolution_m).abs() < 1e-12);
    assert_eq!(last.frame_id, "map");
    assert_eq!(last.cell_stride, 1);
    assert_eq!(last.row_stride, last.column_count);
    assert_eq!(last.fields[0].name, "occupancy");
    let (w, h) = pgm_size(&out.join("map.pgm"));
    assert_eq!(last.column_count, w);
    assert_eq!(last.data.len() as u32, w * h);
    let occupied = last.data.iter().filter(|v| **v == 255).count();
    assert!(occupied > 100, "{occupied} occupied cells");
    assert!(last.data.iter().all(|v| *v == 0 || *v == 255));
    let _ = std::fs::remove_dir_all(&out);
}

/// The figures of issue 17's target (not a test: timings depend on the machine): a client
/// watches `run --live` at real time for 30 s and counts the scans that reach it and their
/// rate. `cargo test --release --test live_view -- --ignored --nocapture`.
#[test]
#[ignore]
fn measure_scan_rate_at_real_time() {
    let out = std::env::temp_dir().join(format!("odoless-live-rate-{}", std::process::id()));
    let scenario = repo().join("scenarios/loop-building.toml");
    let (mut child, port) = start_live_run(&scenario, &out, &["--set", "time_limit_s=30"]);
    let t0 = Instant::now();
    let received = watch(port);
    let wall_s = t0.elapsed().as_secs_f64();
    let _ = child.wait();
    let mut report = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut report).unwrap();
    let report: serde_json::Value = serde_json::from_str(report.lines().next().unwrap()).unwrap();
    let n = received.scans.len();
    let span_s = (received.scans[n - 1].0 - received.scans[0].0) as f64 * 1e-9;
    let gaps = received
        .scans
        .windows(2)
        .filter(|w| w[1].0 - w[0].0 > 30_000_000)
        .count();
    println!(
        "scans run {} received {n} ({} missing, {gaps} gaps > 30 ms); {span_s:.2} s of scan time in {wall_s:.2} s wall: {:.1} Hz received",
        report["scans"],
        report["scans"].as_u64().unwrap() as i64 - n as i64,
        n as f64 / wall_s.max(1e-9)
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// The figures of issue 17's overhead target (not a test: timings depend on the machine):
/// paper-arena at full speed (`--speed max`), its own `wall_time_s` without `--live` and with a
/// client subscribed to every topic from the first scan (`--wait-for-client`), 7 rounds
/// interleaved. `cargo test --release --test live_view -- --ignored --nocapture`.
#[test]
#[ignore]
fn measure_overhead_at_full_speed() {
    let scenario = repo().join("scenarios/paper-arena.toml");
    let out = std::env::temp_dir().join(format!("odoless-live-cost-{}", std::process::id()));
    let wall_s = |report: &str| -> f64 {
        let v: serde_json::Value = serde_json::from_str(report.lines().next().unwrap()).unwrap();
        v["wall_time_s"].as_f64().unwrap()
    };
    let (mut without, mut with) = (Vec::new(), Vec::new());
    for _ in 0..7 {
        let alone = Command::new(env!("CARGO_BIN_EXE_odoless"))
            .arg("run")
            .arg(&scenario)
            .args(["--json", "--no-gif", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        without.push(wall_s(&String::from_utf8_lossy(&alone.stdout)));
        let (mut child, port) = start_live_run(
            &scenario,
            &out,
            &["--speed", "max", "--no-gif", "--wait-for-client"],
        );
        let received = watch_topics(port, &[]);
        let _ = child.wait();
        let mut report = String::new();
        std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut report).unwrap();
        with.push(wall_s(&report));
        assert!(!received.scans.is_empty());
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (a, b) = (median(&mut without), median(&mut with));
    println!(
        "paper-arena wall_time_s, median of 7: {a:.3} s without --live, {b:.3} s with a client on every topic ({:+.1} %)",
        100.0 * (b / a - 1.0)
    );
    let _ = std::fs::remove_dir_all(&out);
}
