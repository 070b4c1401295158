//! BreezySLAM / CoreSLAM `.dat` logs (the URG-04LX house of `exp1.dat`).
//!
//! One scan per line, space-separated integers: field 0 the timestamp in µs, field 1 unused,
//! fields 2 and 3 the left and right wheel encoder ticks (exposed as [`Odometry::Ticks`], never
//! used by the SLAM), fields 4–23 unused, fields 24–705 the 682 ranges in mm from −120°
//! counter-clockwise to +120°, and a 683rd value (almost always 0) that is dropped. Range 0 is
//! no return (code 1); 1–19 are URG error codes (code 5, "other").

use super::{LineParser, LogRecord, Odometry, field};
use odoless_robot::{LaserSpec, Scan};

/// Index of the first range.
const FIRST_RANGE: usize = 24;
/// Beams of the URG-04LX in these logs.
const BEAMS: usize = 682;

/// Parses `.dat` lines.
pub struct BreezyParser {
    spec: LaserSpec,
    seen: bool,
}

impl BreezyParser {
    /// A parser for the URG-04LX logs.
    pub fn new() -> Self {
        Self {
            spec: LaserSpec::urg_04lx(),
            seen: false,
        }
    }
}

impl Default for BreezyParser {
    fn default() -> Self {
        Self::new()
    }
}

impl LineParser for BreezyParser {
    fn parse(&mut self, text: &str) -> Result<Option<LogRecord>, String> {
        let fields: Vec<&str> = text.split_whitespace().collect();
        if fields.is_empty() {
            return Ok(None);
        }
        let n = fields.len();
        if n != FIRST_RANGE + BEAMS && n != FIRST_RANGE + BEAMS + 1 {
            return Err(format!(
                "expected {} fields (timestamp, 23 others, {BEAMS} ranges, one trailing), got {n}",
                FIRST_RANGE + BEAMS + 1
            ));
        }
        let stamp_us: u64 = field(&fields, 0, "timestamp_us")?;
        let left: i64 = field(&fields, 2, "left_ticks")?;
        let right: i64 = field(&fields, 3, "right_ticks")?;
        let dmin = self.spec.dmin_mm;
        let ranges_mm = (FIRST_RANGE..FIRST_RANGE + BEAMS)
            .map(|i| {
                let r: u32 = field(&fields, i, "range_mm")?;
                Ok(match r {
                    0 => 1,
                    r if r < dmin => 5,
                    r => r,
                })
            })
            .collect::<Result<Vec<u32>, String>>()?;
        self.seen = true;
        Ok(Some(LogRecord {
            line: 0,
            scan: Scan {
                stamp_s: stamp_us as f64 * 1e-6,
                first_step: self.spec.amin,
                ranges_mm,
                intensities: None,
            },
            laser_pose: None,
            odometry: Some(Odometry::Ticks { left, right }),
        }))
    }

    fn spec(&self) -> Option<LaserSpec> {
        self.seen.then(|| self.spec.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(ranges: &[u32]) -> String {
        let mut f: Vec<String> = vec!["1500000".into(), "7".into(), "10".into(), "-3".into()];
        f.extend((0..20).map(|_| "0".to_string()));
        f.extend(ranges.iter().map(|r| r.to_string()));
        f.push("0".into());
        f.join(" ")
    }

    #[test]
    fn ranges_codes_and_ticks() {
        let mut ranges = vec![1000u32; BEAMS];
        ranges[0] = 0;
        ranges[1] = 7;
        ranges[2] = 20;
        let mut p = BreezyParser::new();
        let r = p.parse(&line(&ranges)).unwrap().unwrap();
        assert_eq!(r.scan.ranges_mm.len(), BEAMS);
        assert_eq!(&r.scan.ranges_mm[..4], &[1, 5, 20, 1000]);
        assert!((r.scan.stamp_s - 1.5).abs() < 1e-12);
        assert_eq!(r.scan.first_step, 44);
        assert_eq!(
            r.odometry,
            Some(Odometry::Ticks {
                left: 10,
                right: -3
            })
        );
        assert!(p.spec().is_some());
    }

    #[test]
    fn short_and_non_numeric_lines_are_errors() {
        let mut p = BreezyParser::new();
        assert!(p.parse("1 2 3").unwrap_err().contains("fields"));
        let bad = line(&vec![1000; BEAMS]).replacen("1000", "x", 1);
        assert!(p.parse(&bad).unwrap_err().contains("range_mm"));
        assert_eq!(p.parse("   ").unwrap(), None);
        assert!(p.spec().is_none());
    }
}
