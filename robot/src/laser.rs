//! What a scanning laser says about itself (the UTM-30LX's `PP` parameters).

use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// The geometry and timing of a planar scanning laser, in the terms of the SCIP 2.0 `PP`
/// command. Defaults are the Hokuyo UTM-30LX's.
///
/// **Angle convention.** Step `s` points at `(s − AFRT)·2π/ARES` radians in the sensor frame,
/// counter-clockwise positive, with the sensor's x axis straight ahead: on the UTM-30LX, step 540
/// is straight ahead, step 0 is 135° to the right (−3π/4) and step 1080 is 135° to the left.
/// The sensor frame's y axis points left.
///
/// **Timing.** The mirror turns at `scan_rpm`; one step takes `60 / (scan_rpm · ARES)` seconds
/// (17.4 µs on the UTM-30LX), so a sweep from AMIN to AMAX takes 18.8 ms of the 25 ms period.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LaserSpec {
    /// Model name as the device reports it (`PP` MODL). Default `UTM-30LX`.
    pub model: String,
    /// First measurable step (`AMIN`). Default 0.
    pub amin: u32,
    /// Last measurable step (`AMAX`). Default 1080.
    pub amax: u32,
    /// The step straight ahead (`AFRT`). Default 540.
    pub afrt: u32,
    /// Steps per full revolution (`ARES`). Default 1440 (0.25°).
    pub ares: u32,
    /// Minimum range, mm (`DMIN`); smaller values in a scan are error codes. Default 23.
    pub dmin_mm: u32,
    /// Maximum range, mm (`DMAX`). Default 60000.
    pub dmax_mm: u32,
    /// Mirror speed, revolutions per minute (`SCAN`). Default 2400 (one scan every 25 ms).
    pub scan_rpm: u32,
}

impl Default for LaserSpec {
    fn default() -> Self {
        Self::utm_30lx()
    }
}

impl LaserSpec {
    /// The Hokuyo UTM-30LX, as its `PP` command reports it.
    pub fn utm_30lx() -> Self {
        Self {
            model: "UTM-30LX".to_string(),
            amin: 0,
            amax: 1080,
            afrt: 540,
            ares: 1440,
            dmin_mm: 23,
            dmax_mm: 60000,
            scan_rpm: 2400,
        }
    }

    /// Number of measurable steps, `AMAX − AMIN + 1` (1081 on the UTM-30LX).
    pub fn step_count(&self) -> usize {
        (self.amax - self.amin + 1) as usize
    }

    /// Angular spacing between steps, radians (`2π / ARES`).
    pub fn angle_increment_rad(&self) -> f64 {
        TAU / f64::from(self.ares)
    }

    /// Direction of step `step` in the sensor frame, radians: `(step − AFRT)·2π/ARES`.
    pub fn angle_rad(&self, step: u32) -> f64 {
        (f64::from(step) - f64::from(self.afrt)) * self.angle_increment_rad()
    }

    /// Time between two scans, seconds (`60 / SCAN`: 25 ms on the UTM-30LX).
    pub fn period_s(&self) -> f64 {
        60.0 / f64::from(self.scan_rpm)
    }

    /// Time the mirror takes from one step to the next, seconds (17.4 µs on the UTM-30LX).
    pub fn step_time_s(&self) -> f64 {
        self.period_s() / f64::from(self.ares)
    }

    /// Time from the first to the last measurable step of a sweep, seconds (18.8 ms).
    pub fn sweep_s(&self) -> f64 {
        f64::from(self.amax - self.amin) * self.step_time_s()
    }

    /// Checks that the parameters describe a possible device.
    pub fn validate(&self) -> Result<(), String> {
        if self.ares == 0 {
            return Err("laser.ares must be positive".into());
        }
        if self.amin > self.amax {
            return Err(format!(
                "laser.amin ({}) must not exceed laser.amax ({})",
                self.amin, self.amax
            ));
        }
        if self.amax - self.amin >= self.ares {
            return Err("laser.amax − laser.amin must be less than one revolution (ares)".into());
        }
        if self.dmin_mm >= self.dmax_mm {
            return Err("laser.dmin_mm must be less than laser.dmax_mm".into());
        }
        if self.scan_rpm == 0 {
            return Err("laser.scan_rpm must be positive".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn utm_30lx_angle_convention() {
        let s = LaserSpec::default();
        assert_eq!(s.step_count(), 1081);
        assert!(s.angle_rad(540).abs() < 1e-15);
        assert!((s.angle_rad(0) + 3.0 * PI / 4.0).abs() < 1e-12);
        assert!((s.angle_rad(1080) - 3.0 * PI / 4.0).abs() < 1e-12);
        assert!((s.angle_rad(541) - 0.25f64.to_radians()).abs() < 1e-12);
        assert!((s.angle_rad(900) - PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn utm_30lx_timing() {
        let s = LaserSpec::default();
        assert!((s.period_s() - 0.025).abs() < 1e-12);
        assert!((s.step_time_s() - 17.36e-6).abs() < 0.01e-6);
        assert!((s.sweep_s() - 0.01875).abs() < 1e-6);
        assert!(s.validate().is_ok());
    }
}
