//! ROS 2 bags in MCAP: `sensor_msgs/msg/LaserScan` messages in CDR on one topic.
//!
//! The CDR (XCDR1) layout of a LaserScan: the 4-byte encapsulation header (`00 01` little
//! endian, `00 00` big endian, two option bytes), then `std_msgs/Header` (`int32 sec`,
//! `uint32 nanosec`, `string frame_id` as a u32 length with the NUL included, then the bytes),
//! seven `float32` (angle_min, angle_max, angle_increment, time_increment, scan_time,
//! range_min, range_max) and two `sequence<float32>` (ranges, intensities), each primitive
//! aligned to its size from the first byte after the encapsulation header.

use super::{LogError, LogFormat, LogRecord};
use odoless_robot::{LaserSpec, Scan};
use std::path::Path;

/// The ROS 2 type name of the messages read.
pub const LASER_SCAN: &str = "sensor_msgs/msg/LaserScan";

/// One decoded LaserScan.
#[derive(Clone, Debug, PartialEq)]
pub struct LaserScanMsg {
    /// Header stamp, seconds.
    pub stamp_s: f64,
    /// Frame of the scan.
    pub frame_id: String,
    /// First beam angle, rad.
    pub angle_min: f32,
    /// Last beam angle, rad.
    pub angle_max: f32,
    /// Beam spacing, rad.
    pub angle_increment: f32,
    /// Time between beams, s.
    pub time_increment: f32,
    /// Time between scans, s.
    pub scan_time: f32,
    /// Shortest valid range, m.
    pub range_min: f32,
    /// Longest valid range, m.
    pub range_max: f32,
    /// Ranges, m.
    pub ranges: Vec<f32>,
    /// Intensities (may be empty).
    pub intensities: Vec<f32>,
}

/// A little CDR reader over one message.
struct Cdr<'a> {
    data: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    fn new(msg: &'a [u8]) -> Result<Self, String> {
        if msg.len() < 4 {
            return Err("message shorter than its CDR header".into());
        }
        let little = match (msg[0], msg[1]) {
            (0, 1) => true,
            (0, 0) => false,
            other => return Err(format!("unsupported CDR encapsulation {other:?}")),
        };
        Ok(Self {
            data: &msg[4..],
            pos: 0,
            little,
        })
    }

    fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8], String> {
        self.pos = self.pos.div_ceil(align) * align;
        let end = self.pos.checked_add(n).filter(|e| *e <= self.data.len());
        let end = end.ok_or_else(|| format!("message truncated at byte {}", self.pos + 4))?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u32(&mut self) -> Result<u32, String> {
        let b: [u8; 4] = self.take(4, 4)?.try_into().map_err(|_| "short u32")?;
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    fn i32(&mut self) -> Result<i32, String> {
        Ok(self.u32()? as i32)
    }

    fn f32(&mut self) -> Result<f32, String> {
        Ok(f32::from_bits(self.u32()?))
    }

    fn string(&mut self) -> Result<String, String> {
        let n = self.u32()? as usize;
        let bytes = self.take(n, 1)?;
        let bytes = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        Ok(String::from_utf8_lossy(bytes).into_owned())
    }

    fn f32_seq(&mut self) -> Result<Vec<f32>, String> {
        let n = self.u32()? as usize;
        if n > self.data.len() / 4 + 1 {
            return Err(format!(
                "sequence of {n} floats in a {}-byte message",
                self.data.len()
            ));
        }
        (0..n).map(|_| self.f32()).collect()
    }
}

/// Decodes one CDR `sensor_msgs/msg/LaserScan`.
pub fn decode_laser_scan(msg: &[u8]) -> Result<LaserScanMsg, String> {
    let mut c = Cdr::new(msg)?;
    let sec = c.i32()?;
    let nanosec = c.u32()?;
    let frame_id = c.string()?;
    Ok(LaserScanMsg {
        stamp_s: f64::from(sec) + f64::from(nanosec) * 1e-9,
        frame_id,
        angle_min: c.f32()?,
        angle_max: c.f32()?,
        angle_increment: c.f32()?,
        time_increment: c.f32()?,
        scan_time: c.f32()?,
        range_min: c.f32()?,
        range_max: c.f32()?,
        ranges: c.f32_seq()?,
        intensities: c.f32_seq()?,
    })
}

/// Reads the LaserScans of `topic` (default: the first topic carrying them) from a ROS 2 bag in
/// MCAP. The laser spec comes from the first message; a message whose beam count or angles
/// differ, or that does not decode, is skipped and reported (or, `strict`, an error).
pub fn read_ros2_bag(
    path: &Path,
    topic: Option<&str>,
    strict: bool,
) -> Result<super::Log, LogError> {
    let bytes = std::fs::read(path).map_err(|source| LogError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |line: usize, message: String| LogError::Malformed {
        path: path.to_path_buf(),
        line,
        message,
    };
    super::mcap_chunks::check_records(&bytes).map_err(|e| bad(0, e))?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| bad(0, e.to_string()))?;
    let mut spec: Option<(LaserSpec, LaserScanMsg)> = None;
    let mut chosen: Option<String> = None;
    let mut records = Vec::new();
    let mut skipped = Vec::new();
    for (i, m) in stream.enumerate() {
        let n = i + 1;
        let m = m.map_err(|e| bad(n, e.to_string()))?;
        let is_scan = m.channel.message_encoding == "cdr"
            && m.channel
                .schema
                .as_ref()
                .is_some_and(|s| s.name == LASER_SCAN);
        let on_topic = match (topic, &chosen) {
            (Some(t), _) => m.channel.topic == t,
            (None, Some(t)) => m.channel.topic == *t,
            (None, None) => is_scan,
        };
        if !on_topic {
            continue;
        }
        if !is_scan {
            return Err(bad(
                n,
                format!(
                    "topic {} does not carry {LASER_SCAN} in CDR",
                    m.channel.topic
                ),
            ));
        }
        chosen.get_or_insert_with(|| m.channel.topic.clone());
        let decoded = decode_laser_scan(&m.data).and_then(|s| {
            let (spec, first) = spec.get_or_insert_with(|| (spec_of(&s), s.clone()));
            if s.ranges.len() != first.ranges.len()
                || s.angle_min != first.angle_min
                || s.angle_increment != first.angle_increment
            {
                return Err(format!(
                    "{} beams from {} rad every {} rad, the first scan had {} from {} every {}",
                    s.ranges.len(),
                    s.angle_min,
                    s.angle_increment,
                    first.ranges.len(),
                    first.angle_min,
                    first.angle_increment
                ));
            }
            Ok(scan_of(spec, &s))
        });
        match decoded {
            Ok(scan) => records.push(LogRecord {
                line: n,
                scan,
                laser_pose: None,
                odometry: None,
            }),
            Err(e) if strict => return Err(bad(n, e)),
            Err(e) => skipped.push(super::SkippedLine {
                line: n,
                message: e,
            }),
        }
    }
    let Some((spec, _)) = spec else {
        return Err(LogError::Empty {
            path: path.to_path_buf(),
        });
    };
    Ok(super::Log {
        format: LogFormat::Ros2,
        spec,
        records,
        skipped,
        setup: None,
        truth: Vec::new(),
    })
}

/// The laser a LaserScan describes.
pub fn spec_of(s: &LaserScanMsg) -> LaserSpec {
    let period = (s.scan_time > 0.0).then_some(f64::from(s.scan_time));
    LaserSpec::from_angles(
        &format!("ROS 2 LaserScan ({})", s.frame_id),
        f64::from(s.angle_min),
        f64::from(s.angle_increment),
        s.ranges.len() as u32,
        (
            (f64::from(s.range_min) * 1000.0).round().max(1.0) as u32,
            (f64::from(s.range_max) * 1000.0).round().max(2.0) as u32,
        ),
        period,
    )
}

/// A LaserScan in the seam's encoding (mm, error codes for no return and too near).
fn scan_of(spec: &LaserSpec, s: &LaserScanMsg) -> Scan {
    Scan {
        stamp_s: s.stamp_s,
        first_step: spec.amin,
        ranges_mm: s
            .ranges
            .iter()
            .map(|r| spec.range_mm_from_m(f64::from(*r)))
            .collect(),
        intensities: (!s.intensities.is_empty()).then(|| {
            s.intensities
                .iter()
                .map(|v| v.max(0.0).round() as u32)
                .collect()
        }),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn sample(k: u32) -> LaserScanMsg {
        LaserScanMsg {
            stamp_s: 100.0 + f64::from(k) * 0.1,
            frame_id: "laser".into(),
            angle_min: -1.5,
            angle_max: 1.5,
            angle_increment: 0.01,
            time_increment: 0.0,
            scan_time: 0.1,
            range_min: 0.05,
            range_max: 20.0,
            ranges: (0..301)
                .map(|i| {
                    if i % 50 == 0 {
                        f32::INFINITY
                    } else {
                        1.0 + (i + k) as f32 * 0.01
                    }
                })
                .collect(),
            intensities: vec![],
        }
    }

    #[test]
    fn cdr_round_trip_and_truncation() {
        let s = sample(3);
        let bytes = crate::logs::ros2_write::encode_laser_scan(&s);
        assert_eq!(decode_laser_scan(&bytes).unwrap().ranges, s.ranges);
        assert_eq!(decode_laser_scan(&bytes).unwrap().frame_id, "laser");
        for cut in [0, 3, 10, 40, bytes.len() - 1] {
            assert!(decode_laser_scan(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        let mut huge = bytes.clone();
        // A sequence length far beyond the message is an error, not an allocation.
        let at = 4 + 8 + 4 + 8 + 28;
        huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_laser_scan(&huge).is_err());
    }

    #[test]
    fn spec_and_ranges_follow_the_message() {
        let s = sample(0);
        let spec = spec_of(&s);
        assert_eq!(spec.step_count(), 301);
        assert!((spec.angle_rad(spec.amin) - -1.5).abs() < 1e-6);
        assert!((spec.angle_rad(spec.amin + 300) - 1.5).abs() < 1e-4);
        let scan = scan_of(&spec, &s);
        assert_eq!(scan.ranges_mm[0], 1, "inf is no return");
        assert_eq!(scan.ranges_mm[1], 1010);
    }
}
