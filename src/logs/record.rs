//! Recordings in MCAP (the ROS 2 bag format): raw scans with their `LaserSpec`, wheel commands,
//! poses and the SLAM's map, so that a run on the robot can be replayed at a desk, bit for bit,
//! and watched in Foxglove.
//!
//! Every scan is written losslessly as `odoless.Scan` (the device's millimetres and error codes,
//! packed: [`super::packed`], on `/odoless/scan`), and ten a second as the well-known
//! `foxglove.LaserScan` (metres, in frame `laser`, on `/scan`; [`DISPLAY_SCAN_PERIOD_S`]). The
//! laser spec is written once as `odoless.LaserSpec`. Poses are `foxglove.PoseInFrame` in frame `map` (`/odoless/pose_estimate`, `/odoless/pose_true`), and
//! each is also a `foxglove.FrameTransform` on `/tf`: `map` → `laser` for the estimate,
//! `map` → `laser_truth` for the simulator's truth, so that Foxglove draws each scan at the pose
//! the SLAM estimated. The map is a `foxglove.Grid` on `/map` in frame `map`, one byte per cell
//! (field `occupancy`: 255 occupied, 0 free or unknown, so Foxglove's colour map shows the
//! obstacles at its hot end), written with the first scan of each [`GRID_PERIOD_S`] of scan
//! time and once at the end of a run. All messages are JSON with a JSON schema, in zstd-compressed
//! chunks; [`read_scans`] reads back the lossless scans and ignores every other topic, from a
//! compressed recording or an uncompressed one (as written before issue 17).
//!
//! With `--ros2` ([`Recorder::create_ros2`]), `/scan` (every scan), `/tf` and `/map` are ROS 2
//! messages in CDR instead (`sensor_msgs/msg/LaserScan`, `tf2_msgs/msg/TFMessage`,
//! `nav_msgs/msg/OccupancyGrid`, [`super::ros2_write`]), so that `ros2 bag play` publishes
//! them; everything [`read_scans`] reads is unchanged.

use super::packed::{unpack, varints};
use super::sink::RunSink;
use odoless_robot::{LaserSpec, Pose2, Scan, WheelCmd};
use odoless_slam::{Map, SlamParams};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

/// The topic of the lossless scans.
pub const SCAN_TOPIC: &str = "/odoless/scan";
/// The topic of the laser spec.
pub const SPEC_TOPIC: &str = "/odoless/laser_spec";
/// The topic of the SLAM's estimated poses (`foxglove.PoseInFrame`).
pub const POSE_ESTIMATE_TOPIC: &str = "/odoless/pose_estimate";
/// The topic of the simulator's true poses (`foxglove.PoseInFrame`).
pub const POSE_TRUE_TOPIC: &str = "/odoless/pose_true";
/// The topic of the run's setup (`odoless.Setup`, once, before the first scan): the SLAM's
/// start pose and parameters, so that a replay starts where the run did.
pub const SETUP_TOPIC: &str = "/odoless/setup";
/// The topic of the frame transforms (`foxglove.FrameTransform`).
pub const TF_TOPIC: &str = "/tf";
/// The topic of the SLAM's map (`foxglove.Grid`).
pub const MAP_TOPIC: &str = "/map";
/// The fixed frame: the map's (in simulation, the world's).
pub const MAP_FRAME: &str = "map";
/// The laser at its estimated pose; the scans on `/scan` are in it.
pub const LASER_FRAME: &str = "laser";
/// The laser at its true pose (simulation only).
pub const LASER_TRUTH_FRAME: &str = "laser_truth";
/// In a `--ros2` recording: the robot at the SLAM's estimate (the laser sits at its centre).
pub const ROS2_BASE_FRAME: &str = "base_link";
/// In a `--ros2` recording: the robot at the simulator's true pose.
pub const ROS2_TRUTH_FRAME: &str = "truth";
/// Scan time between two scans written for display on `/scan`, s: 10 Hz, a quarter of the
/// UTM-30LX's 40 Hz, and without their intensities (Foxglove draws them in one colour). Every
/// scan is on `/odoless/scan` with its intensities. A second copy of each at full rate in
/// Foxglove's format would take paper-arena's recording from 2.6 to 5.5 MB (3.3 MB compressed,
/// half of it the intensities, noisy in their last digits), and 10 Hz is what a person watching
/// the playback sees.
pub const DISPLAY_SCAN_PERIOD_S: f64 = 0.1;
/// Scan time between two maps written by [`Recorder::grid_if_due`], s.
pub const GRID_PERIOD_S: f64 = 1.0;
/// The value of an occupied cell in the `/map` grid (every other cell is 0).
pub const GRID_OCCUPIED: u8 = 255;

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP layer failed (a corrupt or truncated file when reading).
    #[error("{path}: {message}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The file has no laser spec or a malformed message.
    #[error("{path}: {message}")]
    Content {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// What a run was set up with, recorded on [`SETUP_TOPIC`]: a replay of the recording starts
/// from it unless told otherwise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Setup {
    /// The SLAM's pose for the first scan, `[x_m, y_m, heading_deg]` in the map frame.
    pub start: [f64; 3],
    /// The SLAM's parameters.
    pub slam: SlamParams,
}

/// What [`read_scans`] reads back from a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Recorded {
    /// The laser.
    pub spec: LaserSpec,
    /// The lossless scans, in order.
    pub scans: Vec<Scan>,
    /// The run's setup, when the recording holds one.
    pub setup: Option<Setup>,
    /// The simulator's true poses, `(stamp_s, pose)` (empty for a recording on the robot).
    pub truth: Vec<(f64, Pose2)>,
}

/// The lossless scan message. Recordings since issue 17 pack the ranges and intensities
/// ([`super::packed`]); earlier ones hold them as JSON arrays, and both read back.
#[derive(Default, Serialize, Deserialize)]
struct ScanMsg {
    stamp_s: f64,
    first_step: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    ranges_mm: Option<Vec<u32>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    intensities: Option<Vec<u32>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    ranges_mm_packed: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    intensities_packed: Option<String>,
}

impl ScanMsg {
    /// The scan, from either form (a message with both or neither is malformed).
    fn into_scan(self) -> Result<Scan, String> {
        let ranges_mm = match (self.ranges_mm, self.ranges_mm_packed) {
            (Some(r), None) => r,
            (None, Some(p)) => unpack(&p).map_err(|e| format!("ranges_mm_packed: {e}"))?,
            _ => return Err("needs one of ranges_mm and ranges_mm_packed".into()),
        };
        let intensities = match (self.intensities, self.intensities_packed) {
            (i, None) => i,
            (None, Some(p)) => Some(unpack(&p).map_err(|e| format!("intensities_packed: {e}"))?),
            (Some(_), Some(_)) => {
                return Err("holds both intensities and intensities_packed".into());
            }
        };
        Ok(Scan {
            stamp_s: self.stamp_s,
            first_step: self.first_step,
            ranges_mm,
            intensities,
        })
    }
}

const LASER_SCAN_SCHEMA: &str = r#"{"title":"foxglove.LaserScan","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"pose":{"type":"object"},"start_angle":{"type":"number"},"end_angle":{"type":"number"},"ranges":{"type":"array","items":{"type":"number"}},"intensities":{"type":"array","items":{"type":"number"}}}}"#;
const POSE_IN_FRAME_SCHEMA: &str = r#"{"title":"foxglove.PoseInFrame","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"pose":{"type":"object","properties":{"position":{"type":"object"},"orientation":{"type":"object"}}}}}"#;
const ODOLESS_SCAN_SCHEMA: &str = r#"{"title":"odoless.Scan","type":"object","properties":{"stamp_s":{"type":"number"},"first_step":{"type":"integer"},"ranges_mm_packed":{"type":"string","description":"the ranges, mm: differences to the previous range (the first to 0), zigzag, LEB128 varints, base64"},"intensities_packed":{"type":"string","description":"the intensities, packed as the ranges"},"ranges_mm":{"type":"array","items":{"type":"integer"},"description":"unpacked ranges, in recordings before issue 17"},"intensities":{"type":["array","null"],"items":{"type":"integer"}}}}"#;
const ODOLESS_SPEC_SCHEMA: &str = r#"{"title":"odoless.LaserSpec","type":"object"}"#;
const FRAME_TRANSFORM_SCHEMA: &str = r#"{"title":"foxglove.FrameTransform","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"parent_frame_id":{"type":"string"},"child_frame_id":{"type":"string"},"translation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"rotation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}"#;
const GRID_SCHEMA: &str = r#"{"title":"foxglove.Grid","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"pose":{"type":"object","properties":{"position":{"type":"object"},"orientation":{"type":"object"}}},"column_count":{"type":"integer"},"cell_size":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"}}},"row_stride":{"type":"integer"},"cell_stride":{"type":"integer"},"fields":{"type":"array","items":{"type":"object","properties":{"name":{"type":"string"},"offset":{"type":"integer"},"type":{"type":"integer"}}}},"data":{"type":"string","contentEncoding":"base64"}}}"#;
const SETUP_SCHEMA: &str = r#"{"title":"odoless.Setup","type":"object","properties":{"start":{"type":"array","items":{"type":"number"},"description":"[x_m, y_m, heading_deg] of the first scan, map frame"},"slam":{"type":"object"}}}"#;
const WHEEL_SCHEMA: &str = r#"{"title":"odoless.WheelCmd","type":"object","properties":{"stamp_s":{"type":"number"},"left_mps":{"type":"number"},"right_mps":{"type":"number"}}}"#;

/// A scan's ranges in metres as `foxglove.LaserScan` takes them: the device's error codes
/// (below `dmin_mm`) as 0, which Foxglove does not draw. The live view sends the same.
pub fn ranges_m(spec: &LaserSpec, scan: &Scan) -> Vec<f64> {
    scan.ranges_mm
        .iter()
        .map(|r| {
            if *r >= spec.dmin_mm {
                f64::from(*r) / 1000.0
            } else {
                0.0
            }
        })
        .collect()
}

/// The angles of a scan's first and last beam, rad.
pub fn scan_angles_rad(spec: &LaserSpec, scan: &Scan) -> (f64, f64) {
    let n = scan.ranges_mm.len().max(1) as u32;
    (
        spec.angle_rad(scan.first_step),
        spec.angle_rad(scan.first_step + n - 1),
    )
}

/// A stamp in nanoseconds (negative stamps as 0), as MCAP and Foxglove take it.
pub fn nanos(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

/// The map as `foxglove.Grid` cells: one byte per cell, rows of increasing y, each row of
/// increasing x; [`GRID_OCCUPIED`] where the map holds an obstacle, 0 elsewhere. The live view
/// sends the same cells.
pub fn grid_bytes(map: &Map) -> Vec<u8> {
    let g = map.geometry();
    let mut data = vec![0u8; g.len()];
    for cell in map.occupied_cells() {
        if let Some(i) = g.index_of(cell) {
            data[i] = GRID_OCCUPIED;
        }
    }
    data
}

/// An MCAP file being written. Its messages are serialised, compressed and written by a
/// thread of the recorder's own ([`Writer`]): the run only hands its data over (a copy of
/// each scan, of each pose, and once a second of the map's cells), where writing inline put
/// zstd's compression and the JSON on the run's own core. The file is the one the same calls
/// wrote inline, byte for byte: one thread writes it, in the order of the calls. The run waits
/// only when the writer is [`QUEUE_BATCHES`] batches behind, and an error of the writer is returned by
/// the next call (or by [`Recorder::finish`]).
pub struct Recorder {
    path: PathBuf,
    /// To the writer, in batches; `None` once it has been joined.
    tx: Option<SyncSender<Vec<Entry>>>,
    /// The entries not yet handed over.
    batch: Vec<Entry>,
    writer: Option<JoinHandle<Result<(), RecordError>>>,
    spec: Option<LaserSpec>,
    /// The stamp of the last map written, s.
    last_grid_s: Option<f64>,
    /// When [`Recorder::scan`] writes the next `/scan` for display: the next whole multiple of
    /// [`DISPLAY_SCAN_PERIOD_S`] after the last one, s.
    next_display_s: Option<f64>,
    /// When [`Recorder::grid_if_due`] writes the next map: the next whole multiple of
    /// [`GRID_PERIOD_S`] after the last map, s.
    next_grid_s: Option<f64>,
    /// Whether `/scan`, `/tf` and `/map` are ROS 2 messages ([`Recorder::create_ros2`]).
    ros2: bool,
    /// What of the loop's scene was written last ([`Recorder::navigation`]).
    scene: crate::live::messages::SceneChanges,
}

/// The topics of the loop's state, as the live view's ([`crate::live`]): the path, the last
/// plan's tree, the goals and the footprint, written when they change (the path, the tree
/// and the goals also with each map, for a player that starts in the middle), and the movers
/// with every scan while the loop tracks any.
pub const SCENE_TOPICS: [&str; 5] = [
    "/odoless/path",
    "/odoless/tree",
    "/odoless/goals",
    "/odoless/footprint",
    "/odoless/movers",
];

/// Entries handed to the writer at once: about 16 scans' worth (a scan, a wheel command, an
/// estimate and a true pose each), so that the writer wakes a few times a second of scans
/// rather than at every message.
pub const BATCH_ENTRIES: usize = 64;
/// Batches queued for the writer before the run waits for it: about 2.5 s of scans at 40 Hz.
pub const QUEUE_BATCHES: usize = 6;

/// What the run hands the writer: owned copies, serialised on the writer's thread.
enum Entry {
    Setup(Box<Setup>),
    Spec(f64, LaserSpec),
    /// A scan, and whether it is also written for display on `/scan` (with `--ros2`, every
    /// scan is).
    Scan {
        scan: Scan,
        display: bool,
    },
    Estimate(f64, Pose2),
    Truth(f64, Pose2),
    /// A copy of the map: its tiles are copied on the run's thread, its cells read on the
    /// writer's.
    Grid(f64, Box<Map>),
    Wheels(f64, WheelCmd),
    /// A `foxglove.SceneUpdate` of the loop's state on one of [`SCENE_TOPICS`], as the live
    /// view sends it.
    Scene(&'static str, f64, Box<foxglove::messages::SceneUpdate>),
}

/// A JSON object written by hand, for the large messages (the lossless scans, the map):
/// serde_json would build a tree of values first and scan each base64 string for characters
/// to escape, where base64 has none. The bytes are those serde_json writes for the same keys
/// in the same order.
struct JsonObject {
    out: Vec<u8>,
}

impl JsonObject {
    fn new(capacity: usize) -> Self {
        let mut out = Vec::with_capacity(capacity + 2);
        out.push(b'{');
        Self { out }
    }

    fn key(&mut self, key: &str) {
        if self.out.len() > 1 {
            self.out.push(b',');
        }
        self.out.push(b'"');
        self.out.extend_from_slice(key.as_bytes());
        self.out.extend_from_slice(b"\":");
    }

    /// A value as serde_json writes it (numbers, short strings, small objects).
    fn value<T: Serialize + ?Sized>(&mut self, key: &str, value: &T) -> &mut Self {
        self.key(key);
        // Writing into a Vec does not fail, and these values all serialise.
        let _ = serde_json::to_writer(&mut self.out, value);
        self
    }

    /// Bytes as a standard base64 string.
    fn base64(&mut self, key: &str, bytes: &[u8]) -> &mut Self {
        use base64::Engine;
        self.key(key);
        self.out.push(b'"');
        let at = self.out.len();
        self.out
            .resize(at + base64::encoded_len(bytes.len(), true).unwrap_or(0), 0);
        let written = base64::engine::general_purpose::STANDARD
            .encode_slice(bytes, &mut self.out[at..])
            .unwrap_or(0);
        self.out.truncate(at + written);
        self.out.push(b'"');
        self
    }

    /// A value already written as JSON (a nested object of this writer's).
    fn raw(&mut self, key: &str, json: &[u8]) -> &mut Self {
        self.key(key);
        self.out.extend_from_slice(json);
        self
    }

    fn finish(mut self) -> Vec<u8> {
        self.out.push(b'}');
        self.out
    }
}

/// `{"nsec":…,"sec":…}`: a stamp as Foxglove's JSON takes it.
fn stamp_json(t_s: f64) -> Vec<u8> {
    let ns = nanos(t_s);
    let mut o = JsonObject::new(32);
    o.value("nsec", &(ns % 1_000_000_000))
        .value("sec", &(ns / 1_000_000_000));
    o.finish()
}

/// `{"x":…,"y":…,"z":…}`.
fn xyz_json(x: f64, y: f64, z: f64) -> Vec<u8> {
    let mut o = JsonObject::new(64);
    o.value("x", &x).value("y", &y).value("z", &z);
    o.finish()
}

/// The rotation by `theta` about z as a unit quaternion `{"w":…,"x":…,"y":…,"z":…}`.
fn rotation_json(theta: f64) -> Vec<u8> {
    let half = 0.5 * theta;
    let mut o = JsonObject::new(80);
    o.value("w", &half.cos())
        .value("x", &0.0)
        .value("y", &0.0)
        .value("z", &half.sin());
    o.finish()
}

/// A pose in the plane as `foxglove.Pose`: `{"orientation":…,"position":…}`.
fn pose_json(x: f64, y: f64, theta: f64) -> Vec<u8> {
    let mut o = JsonObject::new(160);
    o.raw("orientation", &rotation_json(theta))
        .raw("position", &xyz_json(x, y, 0.0));
    o.finish()
}

/// The writer's side: the MCAP file, its channels, and the serialisation of each entry.
struct Writer {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<&'static str, u16>,
    sequence: u32,
    spec: Option<LaserSpec>,
    ros2: bool,
}

/// How a recording is written: in chunks of about 1 MiB of messages, each zstd-compressed, as
/// `ros2 bag record -s mcap` writes by default, so that Foxglove and the `mcap` tools read it as
/// they read a bag. zstd's level 2: on paper-arena's messages it takes 12 % less of the
/// writer's CPU than the default level 3 for a file 0.8 % larger (level 1: 2 % larger and no
/// faster; level 9 took 6× as long for 14 % less). No compression thread beyond the writer's
/// own: a chunk compresses in a few milliseconds, and a run's other threads (the loop
/// closure's worker, a sweep's runs) have the cores.
fn write_options() -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(2)
        .compression_threads(0)
}

fn mcap_error(path: &Path, e: impl std::fmt::Display) -> RecordError {
    RecordError::Mcap {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

impl Writer {
    fn err(&self, e: impl std::fmt::Display) -> RecordError {
        mcap_error(&self.path, e)
    }

    /// Takes entries until the run lets go of the queue, then closes the file.
    fn run(mut self, rx: Receiver<Vec<Entry>>) -> Result<(), RecordError> {
        for batch in rx {
            for entry in batch {
                self.take(entry)?;
            }
        }
        self.writer.finish().map_err(|e| self.err(e))?;
        // The file's last bytes are in the buffer: a failure to write them is the run's too
        // (a buffer dropped unflushed would lose it).
        let path = self.path;
        self.writer
            .into_inner()
            .flush()
            .map_err(|source| RecordError::Io { path, source })
    }

    fn take(&mut self, entry: Entry) -> Result<(), RecordError> {
        match entry {
            Entry::Setup(setup) => {
                let v = serde_json::to_value(*setup).map_err(|e| self.err(e))?;
                self.write(SETUP_TOPIC, ("odoless.Setup", SETUP_SCHEMA), 0.0, &v)
            }
            Entry::Spec(t_s, spec) => {
                let v = serde_json::to_value(&spec).map_err(|e| self.err(e))?;
                self.write(
                    SPEC_TOPIC,
                    ("odoless.LaserSpec", ODOLESS_SPEC_SCHEMA),
                    t_s,
                    &v,
                )?;
                self.spec = Some(spec);
                Ok(())
            }
            Entry::Scan { scan, display } => self.scan(&scan, display),
            Entry::Estimate(t_s, pose) => self.estimate(t_s, &pose),
            Entry::Truth(t_s, pose) => self.truth(t_s, &pose),
            Entry::Grid(t_s, map) => self.grid(t_s, &map),
            Entry::Scene(topic, t_s, update) => self.scene(topic, t_s, &update),
            Entry::Wheels(t_s, cmd) => {
                let msg = serde_json::json!({ "stamp_s": t_s, "left_mps": cmd.left_mps, "right_mps": cmd.right_mps });
                self.write(
                    "/odoless/wheel_cmd",
                    ("odoless.WheelCmd", WHEEL_SCHEMA),
                    t_s,
                    &msg,
                )
            }
        }
    }

    fn channel(
        &mut self,
        topic: &'static str,
        schema: (&str, &str, &[u8]),
        encoding: &str,
    ) -> Result<u16, RecordError> {
        if let Some(c) = self.channels.get(topic) {
            return Ok(*c);
        }
        let (name, schema_encoding, data) = schema;
        let s = self
            .writer
            .add_schema(name, schema_encoding, data)
            .map_err(|e| self.err(e))?;
        let c = self
            .writer
            .add_channel(s, topic, encoding, &BTreeMap::new())
            .map_err(|e| self.err(e))?;
        self.channels.insert(topic, c);
        Ok(c)
    }

    fn write_bytes(&mut self, channel: u16, t_s: f64, data: &[u8]) -> Result<(), RecordError> {
        self.sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: nanos(t_s),
            publish_time: nanos(t_s),
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| self.err(e))
    }

    /// Writes a JSON message on a topic (schema `jsonschema`, encoding `json`).
    fn write(
        &mut self,
        topic: &'static str,
        schema: (&str, &str),
        t_s: f64,
        msg: &serde_json::Value,
    ) -> Result<(), RecordError> {
        let channel = self.channel(topic, (schema.0, "jsonschema", schema.1.as_bytes()), "json")?;
        let data = serde_json::to_vec(msg).map_err(|e| self.err(e))?;
        self.write_bytes(channel, t_s, &data)
    }

    /// Writes a CDR message on a ROS 2 topic (schema `ros2msg`, encoding `cdr`).
    fn write_ros2(
        &mut self,
        topic: &'static str,
        schema: (&str, String),
        t_s: f64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let channel = self.channel(topic, (schema.0, "ros2msg", schema.1.as_bytes()), "cdr")?;
        self.write_bytes(channel, t_s, data)
    }

    fn scan(&mut self, scan: &Scan, display: bool) -> Result<(), RecordError> {
        // `odoless.Scan` with its packed fields, the keys sorted as in serde_json's maps.
        let mut raw = JsonObject::new(2 * scan.ranges_mm.len());
        raw.value("first_step", &scan.first_step);
        if let Some(i) = &scan.intensities {
            raw.base64("intensities_packed", &varints(i));
        }
        raw.base64("ranges_mm_packed", &varints(&scan.ranges_mm))
            .value("stamp_s", &scan.stamp_s);
        let channel = self.channel(
            SCAN_TOPIC,
            ("odoless.Scan", "jsonschema", ODOLESS_SCAN_SCHEMA.as_bytes()),
            "json",
        )?;
        self.write_bytes(channel, scan.stamp_s, &raw.finish())?;
        if !display {
            return Ok(());
        }
        let spec = self
            .spec
            .clone()
            .ok_or_else(|| self.err("a scan before the laser's spec"))?;
        if self.ros2 {
            let msg = super::ros2_write::laser_scan_msg(&spec, scan, LASER_FRAME);
            let data = super::ros2_write::encode_laser_scan(&msg);
            return self.write_ros2(
                "/scan",
                super::ros2_write::laser_scan_schema(),
                scan.stamp_s,
                &data,
            );
        }
        // `foxglove.LaserScan` by hand, the keys sorted as serde_json's maps keep them.
        let (start_angle, end_angle) = scan_angles_rad(&spec, scan);
        let mut fox = JsonObject::new(8 * scan.ranges_mm.len() + 256);
        fox.value("end_angle", &end_angle)
            .value("frame_id", LASER_FRAME)
            .raw("intensities", b"[]")
            .raw("pose", &pose_json(0.0, 0.0, 0.0))
            .value("ranges", &ranges_m(&spec, scan))
            .value("start_angle", &start_angle)
            .raw("timestamp", &stamp_json(scan.stamp_s));
        let channel = self.channel(
            "/scan",
            (
                "foxglove.LaserScan",
                "jsonschema",
                LASER_SCAN_SCHEMA.as_bytes(),
            ),
            "json",
        )?;
        self.write_bytes(channel, scan.stamp_s, &fox.finish())
    }

    /// Writes a pose on `topic` as `foxglove.PoseInFrame` in frame `map` (by hand, the keys
    /// sorted as serde_json's maps keep them).
    fn pose(&mut self, topic: &'static str, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        let mut msg = JsonObject::new(256);
        msg.value("frame_id", MAP_FRAME)
            .raw("pose", &pose_json(pose.x(), pose.y(), pose.theta()))
            .raw("timestamp", &stamp_json(t_s));
        let channel = self.channel(
            topic,
            (
                "foxglove.PoseInFrame",
                "jsonschema",
                POSE_IN_FRAME_SCHEMA.as_bytes(),
            ),
            "json",
        )?;
        self.write_bytes(channel, t_s, &msg.finish())
    }

    /// Writes `pose` as the transform `map` → `child_frame` on `/tf` (by hand, as
    /// [`Writer::pose`]).
    fn transform(&mut self, child_frame: &str, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        let mut msg = JsonObject::new(256);
        msg.value("child_frame_id", child_frame)
            .value("parent_frame_id", MAP_FRAME)
            .raw("rotation", &rotation_json(pose.theta()))
            .raw("timestamp", &stamp_json(t_s))
            .raw("translation", &xyz_json(pose.x(), pose.y(), 0.0));
        let channel = self.channel(
            TF_TOPIC,
            (
                "foxglove.FrameTransform",
                "jsonschema",
                FRAME_TRANSFORM_SCHEMA.as_bytes(),
            ),
            "json",
        )?;
        self.write_bytes(channel, t_s, &msg.finish())
    }

    fn estimate(&mut self, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        self.pose(POSE_ESTIMATE_TOPIC, t_s, pose)?;
        if self.ros2 {
            let data = super::ros2_write::encode_tf_message(
                t_s,
                &[
                    (MAP_FRAME, ROS2_BASE_FRAME, *pose),
                    (ROS2_BASE_FRAME, LASER_FRAME, Pose2::identity()),
                ],
            );
            return self.write_ros2(TF_TOPIC, super::ros2_write::tf_message_schema(), t_s, &data);
        }
        self.transform(LASER_FRAME, t_s, pose)
    }

    fn truth(&mut self, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        self.pose(POSE_TRUE_TOPIC, t_s, pose)?;
        if self.ros2 {
            let data =
                super::ros2_write::encode_tf_message(t_s, &[(MAP_FRAME, ROS2_TRUTH_FRAME, *pose)]);
            return self.write_ros2(TF_TOPIC, super::ros2_write::tf_message_schema(), t_s, &data);
        }
        self.transform(LASER_TRUTH_FRAME, t_s, pose)
    }

    /// Writes a scene update in the Foxglove SDK's own encoding (protobuf, its schema's file
    /// descriptors), the bytes the live view sends.
    fn scene(
        &mut self,
        topic: &'static str,
        t_s: f64,
        update: &foxglove::messages::SceneUpdate,
    ) -> Result<(), RecordError> {
        use foxglove::Encode;
        type Scene = foxglove::messages::SceneUpdate;
        let schema = Scene::get_schema().ok_or_else(|| self.err("SceneUpdate has no schema"))?;
        let channel = self.channel(
            topic,
            (&schema.name, &schema.encoding, &schema.data),
            &Scene::get_message_encoding(),
        )?;
        let mut data = Vec::with_capacity(update.encoded_len().unwrap_or(256));
        update.encode(&mut data).map_err(|e| self.err(e))?;
        self.write_bytes(channel, t_s, &data)
    }

    fn grid(&mut self, t_s: f64, map: &Map) -> Result<(), RecordError> {
        let g = map.geometry();
        if self.ros2 {
            let values = super::ros2_write::occupancy_values(map);
            let data = super::ros2_write::encode_occupancy_grid(t_s, MAP_FRAME, g, &values);
            return self.write_ros2(
                MAP_TOPIC,
                super::ros2_write::occupancy_grid_schema(),
                t_s,
                &data,
            );
        }
        let bytes = &grid_bytes(map);
        // `foxglove.Grid`, its keys in the order serde_json's maps keep (sorted).
        let mut msg = JsonObject::new(bytes.len() * 4 / 3 + 512);
        msg.value(
            "cell_size",
            &serde_json::json!({ "x": g.resolution_m, "y": g.resolution_m }),
        )
        .value("cell_stride", &1)
        .value("column_count", &g.width)
        .base64("data", bytes)
        .value(
            "fields",
            &serde_json::json!([{ "name": "occupancy", "offset": 0, "type": 1 }]),
        )
        .value("frame_id", MAP_FRAME)
        .raw("pose", &pose_json(g.origin_m[0], g.origin_m[1], 0.0))
        .value("row_stride", &g.width)
        .raw("timestamp", &stamp_json(t_s));
        let channel = self.channel(
            MAP_TOPIC,
            ("foxglove.Grid", "jsonschema", GRID_SCHEMA.as_bytes()),
            "json",
        )?;
        self.write_bytes(channel, t_s, &msg.finish())
    }
}

impl Recorder {
    /// Creates `path` (overwriting it).
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        Self::create_with(path, false)
    }

    /// [`Recorder::create`] for a recording that `ros2 bag play` publishes: `/scan` (every
    /// scan, `sensor_msgs/msg/LaserScan`), `/tf` (`tf2_msgs/msg/TFMessage`: `map` →
    /// `base_link` the estimate, `base_link` → `laser`, `map` → `truth` in simulation) and
    /// `/map` (`nav_msgs/msg/OccupancyGrid`) are ROS 2 messages in CDR instead of Foxglove's
    /// JSON ([`super::ros2_write`]); the lossless scans, the spec, the setup and the poses stay
    /// as they are, so the recording replays as any other.
    pub fn create_ros2(path: &Path) -> Result<Self, RecordError> {
        Self::create_with(path, true)
    }

    fn create_with(path: &Path, ros2: bool) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let writer = write_options()
            .create(BufWriter::new(file))
            .map_err(|e| mcap_error(path, e))?;
        let writer = Writer {
            path: path.to_path_buf(),
            writer,
            channels: HashMap::new(),
            sequence: 0,
            spec: None,
            ros2,
        };
        let (tx, rx) = sync_channel(QUEUE_BATCHES);
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || writer.run(rx))
            .map_err(|source| RecordError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Self {
            path: path.to_path_buf(),
            tx: Some(tx),
            batch: Vec::with_capacity(BATCH_ENTRIES),
            writer: Some(thread),
            spec: None,
            last_grid_s: None,
            next_display_s: None,
            next_grid_s: None,
            ros2,
            scene: crate::live::messages::SceneChanges::default(),
        })
    }

    /// Queues an entry for the writer, and hands the batch over when it is full; when the
    /// writer has stopped, its error.
    fn send(&mut self, entry: Entry) -> Result<(), RecordError> {
        self.batch.push(entry);
        if self.batch.len() < BATCH_ENTRIES {
            return Ok(());
        }
        self.flush()
    }

    fn flush(&mut self) -> Result<(), RecordError> {
        let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(BATCH_ENTRIES));
        if self.tx.as_ref().is_some_and(|tx| tx.send(batch).is_ok()) {
            return Ok(());
        }
        match self.join() {
            Err(e) => Err(e),
            Ok(()) => Err(mcap_error(&self.path, "the recording is closed")),
        }
    }

    /// Hands over what is queued, lets go of the queue and waits for the writer to close the
    /// file.
    fn join(&mut self) -> Result<(), RecordError> {
        if !self.batch.is_empty()
            && let Some(tx) = &self.tx
        {
            // A writer that has stopped has its error to tell, below.
            let _ = tx.send(std::mem::take(&mut self.batch));
        }
        self.tx = None;
        match self.writer.take() {
            Some(t) => t
                .join()
                .unwrap_or_else(|_| Err(mcap_error(&self.path, "the writer thread panicked"))),
            None => Ok(()),
        }
    }

    /// Records the run's setup: call it before the first scan.
    pub fn setup(&mut self, setup: &Setup) -> Result<(), RecordError> {
        self.send(Entry::Setup(Box::new(setup.clone())))
    }

    /// Records a scan losslessly, and the first scan of each [`DISPLAY_SCAN_PERIOD_S`] of scan
    /// time also as `foxglove.LaserScan` on `/scan` (with `--ros2` every scan, as
    /// `sensor_msgs/msg/LaserScan`); the spec is written with the first scan.
    pub fn scan(&mut self, spec: &LaserSpec, scan: &Scan) -> Result<(), RecordError> {
        if self.spec.as_ref() != Some(spec) {
            self.send(Entry::Spec(scan.stamp_s, spec.clone()))?;
            self.spec = Some(spec.clone());
        }
        let display = self.ros2 || self.next_display_s.is_none_or(|next| scan.stamp_s >= next);
        if display && !self.ros2 {
            self.next_display_s = Some(
                ((scan.stamp_s / DISPLAY_SCAN_PERIOD_S).floor() + 1.0) * DISPLAY_SCAN_PERIOD_S,
            );
        }
        self.send(Entry::Scan {
            scan: scan.clone(),
            display,
        })
    }

    /// Records the SLAM's estimate of a scan's pose: on `/odoless/pose_estimate` and as
    /// `map` → `laser` on `/tf`.
    pub fn estimate(&mut self, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        self.send(Entry::Estimate(t_s, *pose))
    }

    /// Records the simulator's true pose of a scan: on `/odoless/pose_true` and as
    /// `map` → `laser_truth` on `/tf`.
    pub fn truth(&mut self, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        self.send(Entry::Truth(t_s, *pose))
    }

    /// Records the map as a `foxglove.Grid` on `/map`, stamped `t_s`. An empty map (no cells
    /// yet) writes nothing, and neither does a second call at the stamp of the last map (the
    /// map changes only with a scan, which brings a new stamp). The run's thread only copies
    /// the map's tiles (once a second); its cells are read and encoded on the writer's (with
    /// `--ros2`, a pass over every cell took 4 % of paper-arena's run).
    pub fn grid(&mut self, t_s: f64, map: &Map) -> Result<(), RecordError> {
        if map.geometry().is_empty() || self.last_grid_s == Some(t_s) {
            return Ok(());
        }
        self.send(Entry::Grid(t_s, Box::new(map.clone())))?;
        self.last_grid_s = Some(t_s);
        self.next_grid_s = Some(((t_s / GRID_PERIOD_S).floor() + 1.0) * GRID_PERIOD_S);
        Ok(())
    }

    /// [`Recorder::grid`] for the first scan of each [`GRID_PERIOD_S`] of scan time (the first
    /// call always writes): call it after every scan.
    pub fn grid_if_due(&mut self, t_s: f64, map: &Map) -> Result<(), RecordError> {
        if self.next_grid_s.is_some_and(|next| t_s < next) {
            return Ok(());
        }
        self.grid(t_s, map)
    }

    /// Records the loop's state after a scan on [`SCENE_TOPICS`], as the live view serves it
    /// (the same messages, [`crate::live::messages`]).
    pub fn navigation(&mut self, t_s: f64, nav: &crate::nav::Navigator) -> Result<(), RecordError> {
        use crate::live::messages;
        let scene = |topic: &'static str, entity| {
            Entry::Scene(
                topic,
                t_s,
                Box::new(foxglove::messages::SceneUpdate {
                    deletions: Vec::new(),
                    entities: vec![entity],
                }),
            )
        };
        let movers = nav.movers_at(t_s);
        if self.scene.movers_due(movers.is_empty()) {
            self.send(scene(SCENE_TOPICS[4], messages::movers(t_s, &movers)))?;
        }
        let Some(due) = self.scene.due(t_s, nav, GRID_PERIOD_S) else {
            return Ok(());
        };
        self.send(scene(
            SCENE_TOPICS[3],
            messages::footprint(t_s, nav.footprint_m()),
        ))?;
        self.send(scene(
            SCENE_TOPICS[2],
            messages::goals(t_s, nav.goals(), nav.goal_index()),
        ))?;
        self.send(scene(SCENE_TOPICS[0], messages::path(t_s, nav.path())))?;
        if due.new_plan {
            self.send(scene(SCENE_TOPICS[1], messages::tree(t_s, nav.last_plan())))?;
        }
        Ok(())
    }

    /// Records a wheel command.
    pub fn wheels(&mut self, t_s: f64, cmd: &WheelCmd) -> Result<(), RecordError> {
        self.send(Entry::Wheels(t_s, *cmd))
    }

    /// Waits for the writer to write what it was handed, the summary, and to close the file.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.join()
    }
}

/// A recorder dropped without [`Recorder::finish`] (a run that failed) still closes its file.
impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.join();
    }
}
impl RunSink for Recorder {
    fn setup(&mut self, setup: &Setup) -> Result<(), RecordError> {
        Recorder::setup(self, setup)
    }
    fn scan(&mut self, spec: &LaserSpec, scan: &Scan) -> Result<(), RecordError> {
        Recorder::scan(self, spec, scan)
    }
    fn wheels(&mut self, t_s: f64, cmd: &WheelCmd) -> Result<(), RecordError> {
        Recorder::wheels(self, t_s, cmd)
    }
    fn estimate(&mut self, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        Recorder::estimate(self, t_s, pose)
    }
    fn truth(&mut self, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        Recorder::truth(self, t_s, pose)
    }
    fn map_if_due(&mut self, t_s: f64, map: &Map) -> Result<(), RecordError> {
        self.grid_if_due(t_s, map)
    }
    fn final_map(&mut self, t_s: f64, map: &Map) -> Result<(), RecordError> {
        self.grid(t_s, map)
    }
    fn navigation(&mut self, t_s: f64, nav: &crate::nav::Navigator) -> Result<(), RecordError> {
        Recorder::navigation(self, t_s, nav)
    }
}

/// Reads the laser spec, the lossless scans, the setup and the true poses of a recording, in
/// order.
pub fn read_scans(path: &Path) -> Result<Recorded, RecordError> {
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut spec = None;
    let mut scans = Vec::new();
    let mut setup = None;
    let mut truth = Vec::new();
    super::mcap_chunks::check_records(&bytes).map_err(|message| RecordError::Mcap {
        path: path.to_path_buf(),
        message,
    })?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| RecordError::Mcap {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    for m in stream {
        let m = m.map_err(|e| RecordError::Mcap {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let bad = |e: serde_json::Error| RecordError::Content {
            path: path.to_path_buf(),
            message: format!("message {} on {}: {e}", m.sequence, m.channel.topic),
        };
        match m.channel.topic.as_str() {
            SPEC_TOPIC => spec = Some(serde_json::from_slice::<LaserSpec>(&m.data).map_err(bad)?),
            SETUP_TOPIC => setup = Some(serde_json::from_slice::<Setup>(&m.data).map_err(bad)?),
            POSE_TRUE_TOPIC => {
                let p: PoseMsg = serde_json::from_slice(&m.data).map_err(bad)?;
                let (q, t) = (&p.pose.orientation, &p.pose.position);
                let stamp_s = p.timestamp.sec as f64 + p.timestamp.nsec as f64 * 1e-9;
                truth.push((stamp_s, Pose2::new(t.x, t.y, 2.0 * q.z.atan2(q.w))));
            }
            SCAN_TOPIC => {
                let s: ScanMsg = serde_json::from_slice(&m.data).map_err(bad)?;
                scans.push(s.into_scan().map_err(|e| RecordError::Content {
                    path: path.to_path_buf(),
                    message: format!("message {} on {}: {e}", m.sequence, m.channel.topic),
                })?);
            }
            _ => {}
        }
    }
    let spec = spec.ok_or_else(|| RecordError::Content {
        path: path.to_path_buf(),
        message: format!("no {SPEC_TOPIC} message: not an odoless recording"),
    })?;
    Ok(Recorded {
        spec,
        scans,
        setup,
        truth,
    })
}

/// `foxglove.PoseInFrame` as the recorder writes it, the parts read back.
#[derive(Deserialize)]
struct PoseMsg {
    timestamp: StampMsg,
    pose: PoseBody,
}

#[derive(Deserialize)]
struct StampMsg {
    sec: u64,
    nsec: u64,
}

#[derive(Deserialize)]
struct PoseBody {
    position: Xyz,
    orientation: Quaternion,
}

#[derive(Deserialize)]
struct Xyz {
    x: f64,
    y: f64,
}

#[derive(Deserialize)]
struct Quaternion {
    z: f64,
    w: f64,
}

/// A laser + drive that records every scan and wheel command passing through it: the same
/// loop runs on it unchanged, in simulation or on the robot.
pub struct Recording<'a, R> {
    inner: &'a mut R,
    recorder: &'a mut dyn RunSink,
    last_stamp_s: f64,
}

impl<'a, R> Recording<'a, R> {
    /// Hands what passes between the loop and `inner` to `recorder` (a [`Recorder`], the live
    /// view, or both: [`super::sink::Sinks`]).
    pub fn new(inner: &'a mut R, recorder: &'a mut dyn RunSink) -> Self {
        Self {
            inner,
            recorder,
            last_stamp_s: 0.0,
        }
    }
}

fn device_error(e: RecordError) -> odoless_robot::DeviceError {
    odoless_robot::DeviceError::Io {
        device: "recorder".into(),
        source: std::io::Error::other(e.to_string()),
    }
}

impl<R: odoless_robot::Laser> odoless_robot::Laser for Recording<'_, R> {
    fn spec(&self) -> &LaserSpec {
        self.inner.spec()
    }

    fn next_scan(&mut self) -> Result<Scan, odoless_robot::DeviceError> {
        let scan = self.inner.next_scan()?;
        self.last_stamp_s = scan.stamp_s;
        let spec = self.inner.spec().clone();
        self.recorder.scan(&spec, &scan).map_err(device_error)?;
        Ok(scan)
    }
}

impl<R: odoless_robot::Drive> odoless_robot::Drive for Recording<'_, R> {
    fn command(&mut self, cmd: WheelCmd) -> Result<(), odoless_robot::DeviceError> {
        self.inner.command(cmd)?;
        self.recorder
            .wheels(self.last_stamp_s, &cmd)
            .map_err(device_error)
    }

    fn stop(&mut self) -> Result<(), odoless_robot::DeviceError> {
        let stopped = self.inner.stop();
        let _ = self.recorder.wheels(self.last_stamp_s, &WheelCmd::STOP);
        stopped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scans_round_trip_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("odoless-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.mcap");
        let spec = LaserSpec::default();
        let scans: Vec<Scan> = (0..5)
            .map(|k| Scan {
                stamp_s: 0.025 * f64::from(k) + 1e-7,
                first_step: 0,
                ranges_mm: (0..1081).map(|i| (i * 7 + k) % 6000).collect(),
                intensities: (k % 2 == 0).then(|| (0..1081).map(|i| i * 3).collect()),
            })
            .collect();
        let mut r = Recorder::create(&path).unwrap();
        for s in &scans {
            r.scan(&spec, s).unwrap();
            r.estimate(s.stamp_s, &Pose2::new(1.0, 2.0, 0.5)).unwrap();
            r.truth(s.stamp_s, &Pose2::new(1.0, 2.0, 0.4)).unwrap();
            r.wheels(s.stamp_s, &WheelCmd::new(0.1, 0.2)).unwrap();
        }
        r.finish().unwrap();
        let back = read_scans(&path).unwrap();
        let (spec2, scans2) = (back.spec, back.scans);
        assert_eq!(back.truth.len(), scans.len());
        assert!((back.truth[1].0 - scans[1].stamp_s).abs() < 1e-9);
        assert!((back.truth[1].1.theta() - 0.4).abs() < 1e-12);
        assert_eq!(back.setup, None);
        assert_eq!(spec2, spec);
        assert_eq!(scans2.len(), scans.len());
        for (a, b) in scans2.iter().zip(&scans) {
            assert!(
                a == b,
                "scan at {} s differs after the round trip",
                b.stamp_s
            );
        }
        // A truncated file is an error, not a panic.
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        assert!(read_scans(&path).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
