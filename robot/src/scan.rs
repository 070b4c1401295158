//! One sweep of the laser, as the device reports it.

use crate::LaserSpec;
use serde::{Deserialize, Serialize};

/// The UTM-30LX's error codes: range values below `DMIN` are not distances but one of these.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum RangeCode {
    /// 1: no object in range (no return).
    NoObject,
    /// 2: object too near.
    TooNear,
    /// 3: measurement error (e.g. a mixed reflection the device rejected).
    MeasurementError,
    /// 4: out of range at the near end.
    OutOfRangeNear,
    /// 5 and other values below DMIN: other errors.
    Other,
}

impl RangeCode {
    /// The code the UTM-30LX sends for this condition.
    pub fn value_mm(self) -> u32 {
        match self {
            RangeCode::NoObject => 1,
            RangeCode::TooNear => 2,
            RangeCode::MeasurementError => 3,
            RangeCode::OutOfRangeNear => 4,
            RangeCode::Other => 5,
        }
    }

    /// Classifies a raw range value; `None` when it is a distance (≥ `dmin_mm`).
    pub fn classify(range_mm: u32, dmin_mm: u32) -> Option<RangeCode> {
        if range_mm >= dmin_mm {
            return None;
        }
        Some(match range_mm {
            1 => RangeCode::NoObject,
            2 => RangeCode::TooNear,
            3 => RangeCode::MeasurementError,
            4 => RangeCode::OutOfRangeNear,
            _ => RangeCode::Other,
        })
    }
}

/// One sweep. `ranges_mm[i]` is the range of step `first_step + i` in millimetres exactly as the
/// UTM-30LX encodes it: values below the spec's `dmin_mm` are [`RangeCode`]s.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scan {
    /// Sensor time of the scan's first step, seconds. On hardware this is the device's
    /// millisecond clock (wrap-around removed); in simulation, simulated time.
    pub stamp_s: f64,
    /// The step of `ranges_mm[0]` (`AMIN` for a full scan).
    pub first_step: u32,
    /// Per-step range, millimetres, error codes below `DMIN`.
    pub ranges_mm: Vec<u32>,
    /// Per-step intensity, when the scan was requested with intensities (`ME`).
    pub intensities: Option<Vec<u32>>,
}

impl Scan {
    /// The step of `ranges_mm[index]`.
    pub fn step(&self, index: usize) -> u32 {
        self.first_step + index as u32
    }

    /// Iterates over the steps that carry a distance (not an error code), yielding
    /// `(step, angle_rad, range_m)` in the sensor frame.
    pub fn returns<'a>(
        &'a self,
        spec: &'a LaserSpec,
    ) -> impl Iterator<Item = (u32, f64, f64)> + 'a {
        self.ranges_mm
            .iter()
            .enumerate()
            .filter(move |(_, r)| **r >= spec.dmin_mm)
            .map(move |(i, r)| {
                let step = self.step(i);
                (step, spec.angle_rad(step), f64::from(*r) / 1000.0)
            })
    }

    /// The ranges of [`Self::returns`], m, without their steps and angles.
    pub fn return_ranges_m<'a>(&'a self, spec: &'a LaserSpec) -> impl Iterator<Item = f64> + 'a {
        self.ranges_mm
            .iter()
            .filter(move |r| **r >= spec.dmin_mm)
            .map(|r| f64::from(*r) / 1000.0)
    }

    /// The sensor time at which step `step` was measured, seconds.
    pub fn step_stamp_s(&self, spec: &LaserSpec, step: u32) -> f64 {
        self.stamp_s + f64::from(step.saturating_sub(self.first_step)) * spec.step_time_s()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_codes_are_not_returns() {
        let spec = LaserSpec::default();
        let scan = Scan {
            stamp_s: 0.0,
            first_step: 539,
            ranges_mm: vec![1, 1000, 22, 23],
            intensities: None,
        };
        let r: Vec<_> = scan.returns(&spec).collect();
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].0, 540);
        assert!(r[0].1.abs() < 1e-12);
        assert!((r[0].2 - 1.0).abs() < 1e-12);
        assert_eq!(RangeCode::classify(1, 23), Some(RangeCode::NoObject));
        assert_eq!(RangeCode::classify(17, 23), Some(RangeCode::Other));
        assert_eq!(RangeCode::classify(23, 23), None);
    }
}
