//! Recordings in MCAP (the ROS 2 bag format): raw scans with their `LaserSpec`, wheel commands
//! and poses, so that a run on the robot can be replayed at a desk, bit for bit.
//!
//! Every scan is written twice: once losslessly as `odoless.Scan` (the device's millimetres and
//! error codes, on `/odoless/scan`), and once as the well-known `foxglove.LaserScan` (metres, on
//! `/scan`) so that the file opens and plays in Foxglove. Poses are `foxglove.PoseInFrame`; the
//! laser spec is written once as `odoless.LaserSpec`. All messages are JSON with a JSON schema.

use odoless_robot::{LaserSpec, Pose2, Scan, WheelCmd};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// The topic of the lossless scans.
pub const SCAN_TOPIC: &str = "/odoless/scan";
/// The topic of the laser spec.
pub const SPEC_TOPIC: &str = "/odoless/laser_spec";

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

/// The lossless scan message.
#[derive(Serialize, Deserialize)]
struct ScanMsg {
    stamp_s: f64,
    first_step: u32,
    ranges_mm: Vec<u32>,
    intensities: Option<Vec<u32>>,
}

/// An MCAP file being written.
pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<&'static str, u16>,
    sequence: u32,
    spec: Option<LaserSpec>,
}

const LASER_SCAN_SCHEMA: &str = r#"{"title":"foxglove.LaserScan","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"pose":{"type":"object"},"start_angle":{"type":"number"},"end_angle":{"type":"number"},"ranges":{"type":"array","items":{"type":"number"}},"intensities":{"type":"array","items":{"type":"number"}}}}"#;
const POSE_IN_FRAME_SCHEMA: &str = r#"{"title":"foxglove.PoseInFrame","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"pose":{"type":"object","properties":{"position":{"type":"object"},"orientation":{"type":"object"}}}}}"#;
const ODOLESS_SCAN_SCHEMA: &str = r#"{"title":"odoless.Scan","type":"object","properties":{"stamp_s":{"type":"number"},"first_step":{"type":"integer"},"ranges_mm":{"type":"array","items":{"type":"integer"}},"intensities":{"type":["array","null"],"items":{"type":"integer"}}}}"#;
const ODOLESS_SPEC_SCHEMA: &str = r#"{"title":"odoless.LaserSpec","type":"object"}"#;
const WHEEL_SCHEMA: &str = r#"{"title":"odoless.WheelCmd","type":"object","properties":{"stamp_s":{"type":"number"},"left_mps":{"type":"number"},"right_mps":{"type":"number"}}}"#;

fn nanos(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

fn timestamp(t_s: f64) -> serde_json::Value {
    let ns = nanos(t_s);
    serde_json::json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

fn pose_json(p: &Pose2) -> serde_json::Value {
    let half = 0.5 * p.theta();
    serde_json::json!({
        "position": { "x": p.x(), "y": p.y(), "z": 0.0 },
        "orientation": { "x": 0.0, "y": 0.0, "z": half.sin(), "w": half.cos() },
    })
}

impl Recorder {
    /// Creates `path` (overwriting it).
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let writer = mcap::Writer::new(BufWriter::new(file)).map_err(|e| RecordError::Mcap {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            channels: HashMap::new(),
            sequence: 0,
            spec: None,
        })
    }

    fn err(&self, e: impl std::fmt::Display) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    fn write(
        &mut self,
        topic: &'static str,
        schema: (&str, &str),
        t_s: f64,
        msg: &serde_json::Value,
    ) -> Result<(), RecordError> {
        let channel = match self.channels.get(topic) {
            Some(c) => *c,
            None => {
                let s = self
                    .writer
                    .add_schema(schema.0, "jsonschema", schema.1.as_bytes())
                    .map_err(|e| self.err(e))?;
                let c = self
                    .writer
                    .add_channel(s, topic, "json", &BTreeMap::new())
                    .map_err(|e| self.err(e))?;
                self.channels.insert(topic, c);
                c
            }
        };
        let data = serde_json::to_vec(msg).map_err(|e| self.err(e))?;
        self.sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: nanos(t_s),
            publish_time: nanos(t_s),
        };
        self.writer
            .write_to_known_channel(&header, &data)
            .map_err(|e| self.err(e))
    }

    /// Records a scan (lossless and as `foxglove.LaserScan`); the spec is written with the
    /// first scan.
    pub fn scan(&mut self, spec: &LaserSpec, scan: &Scan) -> Result<(), RecordError> {
        if self.spec.as_ref() != Some(spec) {
            let v = serde_json::to_value(spec).map_err(|e| self.err(e))?;
            self.write(
                SPEC_TOPIC,
                ("odoless.LaserSpec", ODOLESS_SPEC_SCHEMA),
                scan.stamp_s,
                &v,
            )?;
            self.spec = Some(spec.clone());
        }
        let raw = serde_json::to_value(ScanMsg {
            stamp_s: scan.stamp_s,
            first_step: scan.first_step,
            ranges_mm: scan.ranges_mm.clone(),
            intensities: scan.intensities.clone(),
        })
        .map_err(|e| self.err(e))?;
        self.write(
            SCAN_TOPIC,
            ("odoless.Scan", ODOLESS_SCAN_SCHEMA),
            scan.stamp_s,
            &raw,
        )?;
        let n = scan.ranges_mm.len().max(1) as u32;
        let ranges: Vec<f64> = scan
            .ranges_mm
            .iter()
            .map(|r| {
                if *r >= spec.dmin_mm {
                    f64::from(*r) / 1000.0
                } else {
                    0.0
                }
            })
            .collect();
        let fox = serde_json::json!({
            "timestamp": timestamp(scan.stamp_s),
            "frame_id": "laser",
            "pose": pose_json(&Pose2::identity()),
            "start_angle": spec.angle_rad(scan.first_step),
            "end_angle": spec.angle_rad(scan.first_step + n - 1),
            "ranges": ranges,
            "intensities": scan.intensities.clone().unwrap_or_default(),
        });
        self.write(
            "/scan",
            ("foxglove.LaserScan", LASER_SCAN_SCHEMA),
            scan.stamp_s,
            &fox,
        )
    }

    /// Records a pose on `topic` (e.g. `/odoless/pose_estimate`, `/odoless/pose_true`).
    pub fn pose(&mut self, topic: &'static str, t_s: f64, pose: &Pose2) -> Result<(), RecordError> {
        let msg = serde_json::json!({
            "timestamp": timestamp(t_s),
            "frame_id": "map",
            "pose": pose_json(pose),
        });
        self.write(
            topic,
            ("foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA),
            t_s,
            &msg,
        )
    }

    /// Records a wheel command.
    pub fn wheels(&mut self, t_s: f64, cmd: &WheelCmd) -> Result<(), RecordError> {
        let msg = serde_json::json!({ "stamp_s": t_s, "left_mps": cmd.left_mps, "right_mps": cmd.right_mps });
        self.write(
            "/odoless/wheel_cmd",
            ("odoless.WheelCmd", WHEEL_SCHEMA),
            t_s,
            &msg,
        )
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.writer.finish().map_err(|e| self.err(e))?;
        Ok(())
    }
}

/// Reads the laser spec and the lossless scans of a recording, in order.
pub fn read_scans(path: &Path) -> Result<(LaserSpec, Vec<Scan>), RecordError> {
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut spec = None;
    let mut scans = Vec::new();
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
            SCAN_TOPIC => {
                let s: ScanMsg = serde_json::from_slice(&m.data).map_err(bad)?;
                scans.push(Scan {
                    stamp_s: s.stamp_s,
                    first_step: s.first_step,
                    ranges_mm: s.ranges_mm,
                    intensities: s.intensities,
                });
            }
            _ => {}
        }
    }
    let spec = spec.ok_or_else(|| RecordError::Content {
        path: path.to_path_buf(),
        message: format!("no {SPEC_TOPIC} message: not an odoless recording"),
    })?;
    Ok((spec, scans))
}

/// A laser + drive that records every scan and wheel command passing through it: the same
/// loop runs on it unchanged, in simulation or on the robot.
pub struct Recording<'a, R> {
    inner: &'a mut R,
    recorder: &'a mut Recorder,
    last_stamp_s: f64,
}

impl<'a, R> Recording<'a, R> {
    /// Records what passes between the loop and `inner` into `recorder`.
    pub fn new(inner: &'a mut R, recorder: &'a mut Recorder) -> Self {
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
            r.pose(
                "/odoless/pose_estimate",
                s.stamp_s,
                &Pose2::new(1.0, 2.0, 0.5),
            )
            .unwrap();
            r.wheels(s.stamp_s, &WheelCmd::new(0.1, 0.2)).unwrap();
        }
        r.finish().unwrap();
        let (spec2, scans2) = read_scans(&path).unwrap();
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
