//! What a scanning laser says about itself (the UTM-30LX's `PP` parameters), and how other
//! planar scanners (URG-04LX, SICK LMS) are described in the same terms.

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
///
/// **Other scanners.** A device whose beams are not spaced by a whole fraction of a turn (the
/// URG-04LX of the BreezySLAM logs: 682 beams over 240°) or whose logs give the geometry in
/// radians (CARMEN) sets `first_angle_rad` and `angle_increment_rad`; step `s` then points at
/// `first_angle_rad + (s − AMIN)·angle_increment_rad`. `scan_period_s`, when set, replaces
/// `60 / SCAN`. Left unset (the default), the `PP` formulas above apply unchanged.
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
    /// Direction of step `AMIN`, rad; when set (with or without `angle_increment_rad`) it
    /// replaces `(AMIN − AFRT)·2π/ARES`. Default unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_angle_rad: Option<f64>,
    /// Angle between consecutive steps, rad; when set it replaces `2π/ARES` in the beam angles.
    /// Default unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angle_increment_rad: Option<f64>,
    /// Time between two scans, s; when set it replaces `60 / SCAN`. Default unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scan_period_s: Option<f64>,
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
            first_angle_rad: None,
            angle_increment_rad: None,
            scan_period_s: None,
        }
    }

    /// The Hokuyo URG-04LX as the BreezySLAM logs use it: 682 beams (`PP` AMIN 44 … AMAX 725,
    /// AFRT 384, ARES 1024, 600 rpm → 100 ms), beam 0 at −120° and a spacing of 240°/681 (the
    /// logs' convention, not 360°/1024), DMIN 20 mm, DMAX 5600 mm.
    pub fn urg_04lx() -> Self {
        Self {
            model: "URG-04LX".to_string(),
            amin: 44,
            amax: 725,
            afrt: 384,
            ares: 1024,
            dmin_mm: 20,
            dmax_mm: 5600,
            scan_rpm: 600,
            first_angle_rad: Some((-120f64).to_radians()),
            angle_increment_rad: Some(240f64.to_radians() / 681.0),
            scan_period_s: None,
        }
    }

    /// A SICK LMS over 180° as CARMEN logs it: `n_beams` beams from −90° counter-clockwise;
    /// 181 or 361 beams span −90° … +90° inclusive, 180 or 360 (or any other count) are
    /// 180°/`n_beams` apart starting at −90°. Ranges up to `max_range_mm` (the device's
    /// "no return" value or above it is not a distance). Steps are 0 … n−1 on a nominal turn
    /// of 360°/spacing; the mirror turns at 75 Hz (4500 rpm).
    pub fn sick_180(n_beams: u32, max_range_mm: u32) -> Self {
        let n = n_beams.max(2);
        let gaps = if n % 2 == 1 { n - 1 } else { n };
        let increment = std::f64::consts::PI / f64::from(gaps);
        Self {
            model: format!("SICK LMS {n}"),
            amin: 0,
            amax: n - 1,
            afrt: gaps / 2,
            ares: 2 * gaps,
            dmin_mm: 10,
            dmax_mm: max_range_mm,
            scan_rpm: 4500,
            first_angle_rad: Some(-std::f64::consts::FRAC_PI_2),
            angle_increment_rad: Some(increment),
            scan_period_s: None,
        }
    }

    /// A scanner given by its first angle, spacing and beam count (ROS `LaserScan`, CARMEN
    /// `ROBOTLASER1`): steps 0 … n−1, AFRT the step nearest straight ahead, ARES the nearest
    /// whole number of steps per turn (timing only), `scan_period_s` as given (when positive).
    pub fn from_angles(
        model: &str,
        first_angle_rad: f64,
        angle_increment_rad: f64,
        n_beams: u32,
        range_mm: (u32, u32),
        scan_period_s: Option<f64>,
    ) -> Self {
        let n = n_beams.max(1);
        let inc = angle_increment_rad.abs().max(1e-9);
        let ares = ((TAU / inc).round() as u32).max(n + 1);
        let afrt = (-first_angle_rad / angle_increment_rad).round();
        Self {
            model: model.to_string(),
            amin: 0,
            amax: n - 1,
            afrt: if afrt.is_finite() && afrt >= 0.0 {
                (afrt as u32).min(n - 1)
            } else {
                0
            },
            ares,
            dmin_mm: range_mm.0,
            dmax_mm: range_mm.1,
            scan_rpm: scan_period_s
                .filter(|p| *p > 0.0)
                .map_or(2400, |p| ((60.0 / p).round() as u32).max(1)),
            first_angle_rad: Some(first_angle_rad),
            angle_increment_rad: Some(angle_increment_rad),
            scan_period_s: scan_period_s.filter(|p| *p > 0.0),
        }
    }

    /// The device encoding of a range given in metres (CARMEN, ROS): millimetres, rounded;
    /// a non-finite, non-positive or ≥ `dmax_mm` range is code 1 (no return), one below
    /// `dmin_mm` is code 2 (too near).
    pub fn range_mm_from_m(&self, range_m: f64) -> u32 {
        if !(range_m.is_finite() && range_m > 0.0) {
            return 1;
        }
        let mm = (range_m * 1000.0).round();
        if mm >= f64::from(self.dmax_mm) {
            1
        } else if mm < f64::from(self.dmin_mm) {
            2
        } else {
            mm as u32
        }
    }

    /// Number of measurable steps, `AMAX − AMIN + 1` (1081 on the UTM-30LX).
    pub fn step_count(&self) -> usize {
        (self.amax - self.amin + 1) as usize
    }

    /// Angular spacing between steps, radians (`2π / ARES`, or the `angle_increment_rad`
    /// field when set).
    pub fn angle_increment_rad(&self) -> f64 {
        self.angle_increment_rad
            .unwrap_or_else(|| TAU / f64::from(self.ares))
    }

    /// Direction of step `step` in the sensor frame, radians: `(step − AFRT)·2π/ARES`, or
    /// `first_angle_rad + (step − AMIN)·angle_increment_rad` when either field is set.
    pub fn angle_rad(&self, step: u32) -> f64 {
        if self.first_angle_rad.is_none() && self.angle_increment_rad.is_none() {
            return (f64::from(step) - f64::from(self.afrt)) * self.angle_increment_rad();
        }
        let inc = self.angle_increment_rad();
        let first = self
            .first_angle_rad
            .unwrap_or((f64::from(self.amin) - f64::from(self.afrt)) * inc);
        first + (f64::from(step) - f64::from(self.amin)) * inc
    }

    /// Time between two scans, seconds (`60 / SCAN`: 25 ms on the UTM-30LX; or the
    /// `scan_period_s` field when set).
    pub fn period_s(&self) -> f64 {
        self.scan_period_s
            .unwrap_or_else(|| 60.0 / f64::from(self.scan_rpm))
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
        if let Some(a) = self.first_angle_rad
            && !(a.is_finite() && a.abs() <= TAU)
        {
            return Err(format!("laser.first_angle_rad must be within ±2π, got {a}"));
        }
        if let Some(inc) = self.angle_increment_rad {
            let span = inc.abs() * f64::from(self.amax - self.amin);
            if !(inc.is_finite() && inc != 0.0 && span < TAU) {
                return Err(format!(
                    "laser.angle_increment_rad must be non-zero and span less than a turn, got {inc}"
                ));
            }
        }
        if let Some(p) = self.scan_period_s
            && !(p.is_finite() && p > 0.0)
        {
            return Err(format!("laser.scan_period_s must be positive, got {p}"));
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

    #[test]
    fn urg_04lx_spans_240_degrees_in_681_gaps() {
        let s = LaserSpec::urg_04lx();
        assert!(s.validate().is_ok());
        assert_eq!(s.step_count(), 682);
        assert!((s.angle_rad(s.amin).to_degrees() + 120.0).abs() < 1e-9);
        assert!((s.angle_rad(s.amax).to_degrees() - 120.0).abs() < 1e-9);
        assert!((s.angle_increment_rad().to_degrees() - 240.0 / 681.0).abs() < 1e-12);
        assert!((s.period_s() - 0.1).abs() < 1e-12);
    }

    #[test]
    fn sick_beam_counts() {
        for (n, last_deg, step_deg) in [
            (180, 89.0, 1.0),
            (181, 90.0, 1.0),
            (360, 89.5, 0.5),
            (361, 90.0, 0.5),
        ] {
            let s = LaserSpec::sick_180(n, 81_900);
            assert!(s.validate().is_ok(), "{n}");
            assert_eq!(s.step_count(), n as usize);
            assert!((s.angle_rad(0).to_degrees() + 90.0).abs() < 1e-9, "{n}");
            assert!(
                (s.angle_rad(n - 1).to_degrees() - last_deg).abs() < 1e-9,
                "{n}"
            );
            assert!((s.angle_increment_rad().to_degrees() - step_deg).abs() < 1e-12);
            assert!(
                s.angle_rad(s.afrt).abs() < 1e-9,
                "{n}: AFRT is straight ahead"
            );
        }
    }

    #[test]
    fn metres_to_device_codes() {
        let s = LaserSpec::sick_180(180, 81_900);
        assert_eq!(s.range_mm_from_m(1.2345), 1235);
        assert_eq!(s.range_mm_from_m(81.91), 1);
        assert_eq!(s.range_mm_from_m(0.0), 1);
        assert_eq!(s.range_mm_from_m(f64::NAN), 1);
        assert_eq!(s.range_mm_from_m(0.004), 2);
    }

    #[test]
    fn from_angles_matches_sick() {
        let a = LaserSpec::from_angles(
            "x",
            -std::f64::consts::FRAC_PI_2,
            1f64.to_radians(),
            181,
            (10, 81_900),
            None,
        );
        let b = LaserSpec::sick_180(181, 81_900);
        for step in 0..181 {
            assert!((a.angle_rad(step) - b.angle_rad(step)).abs() < 1e-12);
        }
        assert_eq!(a.afrt, 90);
        assert!(a.validate().is_ok());
    }
}
