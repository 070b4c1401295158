//! The simulated Hokuyo UTM-30LX: ray casts, range noise, mixed pixels, dropouts, intensities.
//!
//! What it knows: the geometry of the world (through rapier's query pipeline) and the robot's
//! pose at each beam's time. What it produces: exactly what the real device reports — ranges in
//! mm with the device's error codes — plus, through the simulator's own API only, the truth:
//! a label and the noise-free range per beam.

use crate::config::LaserConfig;
use crate::raycast::{RayHit as Hit, SweepScene};
use odoless_robot::{Pose2, RangeCode, Scan};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rapier2d::prelude::Vector;
use serde::Serialize;

/// What happened to one beam (ground truth, simulator only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BeamLabel {
    /// A return with the ordinary range noise.
    Clean,
    /// A return at oblique incidence (above `noisy_incidence_deg`), with widened noise.
    Noisy,
    /// The footprint straddled a depth discontinuity: the range lies between the two surfaces.
    MixedPixel,
    /// A random dropout: the device reports a measurement error (code 3).
    Dropout,
    /// Nothing in range, grazing incidence or too near: the device reports an error code.
    NoReturn,
}

impl BeamLabel {
    /// The label's name as written in CSV files.
    pub fn as_str(self) -> &'static str {
        match self {
            BeamLabel::Clean => "clean",
            BeamLabel::Noisy => "noisy",
            BeamLabel::MixedPixel => "mixed_pixel",
            BeamLabel::Dropout => "dropout",
            BeamLabel::NoReturn => "no_return",
        }
    }
}

/// The truth behind one simulated scan.
#[derive(Clone, Debug, Default)]
pub struct ScanTruth {
    /// Sensor time of the first step, seconds (equals the scan's `stamp_s`).
    pub stamp_s: f64,
    /// The true laser pose at each physics step spanning the sweep, `(time_s, pose)`.
    pub keyframes: Vec<(f64, Pose2)>,
    /// Per-step label, same indexing as `Scan::ranges_mm`.
    pub labels: Vec<BeamLabel>,
    /// Per-step noise-free range along the beam's centre line, mm; 0 where nothing was hit.
    pub true_ranges_mm: Vec<u32>,
}

impl ScanTruth {
    /// The true laser pose at the scan's first step.
    pub fn pose_at_start(&self) -> Pose2 {
        self.keyframes.first().map(|k| k.1).unwrap_or_default()
    }

    /// The true laser pose at time `t_s` (linear interpolation between physics steps).
    pub fn pose_at(&self, t_s: f64) -> Pose2 {
        let k = &self.keyframes;
        if k.is_empty() {
            return Pose2::identity();
        }
        let i = k.partition_point(|(t, _)| *t <= t_s);
        if i == 0 {
            return k[0].1;
        }
        if i == k.len() {
            return k[k.len() - 1].1;
        }
        let (ta, a) = k[i - 1];
        let (tb, b) = k[i];
        interpolate(&a, &b, (t_s - ta) / (tb - ta))
    }
}

/// Pose between `a` (u = 0) and `b` (u = 1): position linear, heading along the shorter arc.
pub(crate) fn interpolate(a: &Pose2, b: &Pose2, u: f64) -> Pose2 {
    let dth = a.between(b).theta();
    Pose2::new(
        a.x() + (b.x() - a.x()) * u,
        a.y() + (b.y() - a.y()) * u,
        a.theta() + dth * u,
    )
}

/// The laser model with its own seeded random streams and scratch buffers.
pub struct SimLaser {
    cfg: LaserConfig,
    rng: ChaCha8Rng,
    /// The intensity noise: stream 1 of the range noise's seed, so that intensities never
    /// shift the range noise (which the SLAM's results depend on).
    intensity_rng: ChaCha8Rng,
    origins: Vec<Vector>,
    angles: Vec<f32>,
    hits: Vec<Option<Hit>>,
}

impl SimLaser {
    /// A laser with the given model, drawing its range noise from `rng` and its intensity
    /// noise from another stream of the same seed.
    pub fn new(cfg: &LaserConfig, rng: ChaCha8Rng) -> Self {
        let n = cfg.spec.step_count();
        let mut intensity_rng = rng.clone();
        intensity_rng.set_stream(rng.get_stream().wrapping_add(1));
        Self {
            cfg: cfg.clone(),
            rng,
            intensity_rng,
            origins: Vec::with_capacity(n),
            angles: Vec::with_capacity(n),
            hits: Vec::with_capacity(n),
        }
    }

    /// The model.
    pub fn config(&self) -> &LaserConfig {
        &self.cfg
    }

    /// Number of beams cast so far in the current sweep.
    pub fn beams_cast(&self) -> usize {
        self.hits.len()
    }

    /// Starts a new sweep.
    pub fn begin_sweep(&mut self) {
        self.origins.clear();
        self.angles.clear();
        self.hits.clear();
    }

    /// Casts the next beam of the sweep from the laser at `(x_m, y_m)` with heading
    /// `heading_rad` (the true pose at that beam's time).
    pub fn cast_next(&mut self, scene: &SweepScene<'_>, x_m: f64, y_m: f64, heading_rad: f64) {
        self.cast_run(scene, 1, [x_m, y_m, heading_rad], [0.0; 3]);
    }

    /// Casts the next `count` beams: the first from the pose `start = [x, y, heading]`, each
    /// following one from the pose advanced by `per_beam` (constant velocity over the run).
    /// The beam direction is advanced by one rotation per beam rather than a sine and cosine.
    pub fn cast_run(
        &mut self,
        scene: &SweepScene<'_>,
        count: usize,
        start: [f64; 3],
        per_beam: [f64; 3],
    ) {
        if count == 0 {
            return;
        }
        let step0 = self.cfg.spec.amin + self.hits.len() as u32;
        let angle0 = start[2] + self.cfg.spec.angle_rad(step0);
        let dangle = per_beam[2] + self.cfg.spec.angle_increment_rad();
        let (mut s, mut c) = angle0.sin_cos();
        let (ds, dc) = dangle.sin_cos();
        let max = self.cfg.max_range_m as f32;
        for k in 0..count {
            let kf = k as f64;
            let origin = Vector::new(
                (start[0] + per_beam[0] * kf) as f32,
                (start[1] + per_beam[1] * kf) as f32,
            );
            let hit = scene.cast(origin, Vector::new(c as f32, s as f32), max);
            self.origins.push(origin);
            self.angles.push((angle0 + dangle * kf) as f32);
            self.hits.push(hit);
            (s, c) = (s * dc + c * ds, c * dc - s * ds);
        }
    }

    fn cast(&self, scene: &SweepScene<'_>, origin: Vector, angle: f32) -> Option<Hit> {
        let (s, c) = angle.sin_cos();
        scene.cast(origin, Vector::new(c, s), self.cfg.max_range_m as f32)
    }

    /// Completes the sweep: applies the error model to the centre-line hits (casting the beam
    /// footprint's edges where a depth jump makes a mixed pixel possible) and returns the scan
    /// and its truth labels and noise-free ranges.
    pub fn finish_sweep(
        &mut self,
        scene: &SweepScene<'_>,
        stamp_s: f64,
    ) -> (Scan, Vec<BeamLabel>, Vec<u32>) {
        let n = self.hits.len();
        let spec = self.cfg.spec.clone();
        let mut ranges = Vec::with_capacity(n);
        let mut intensities = Vec::with_capacity(n);
        let mut labels = Vec::with_capacity(n);
        let mut truth = Vec::with_capacity(n);
        let grazing_cos = (self.cfg.grazing_limit_deg.to_radians().cos()) as f32;
        let noisy_cos = (self.cfg.noisy_incidence_deg.to_radians().cos()) as f32;
        for i in 0..n {
            let Some(hit) = self.hits[i] else {
                ranges.push(RangeCode::NoObject.value_mm());
                intensities.push(0);
                labels.push(BeamLabel::NoReturn);
                truth.push(0);
                continue;
            };
            let r_m = f64::from(hit.range_m);
            let true_mm = (r_m * 1000.0).round() as u32;
            truth.push(true_mm);
            let (range_mm, label) = if self.cfg.noise_free {
                (true_mm, BeamLabel::Clean)
            } else if hit.cos_incidence < grazing_cos {
                (RangeCode::NoObject.value_mm(), BeamLabel::NoReturn)
            } else if self.rng.random::<f64>() < self.cfg.dropout_rate {
                (RangeCode::MeasurementError.value_mm(), BeamLabel::Dropout)
            } else if let Some(mixed_m) = self.mixed_range(scene, i) {
                ((mixed_m * 1000.0).round() as u32, BeamLabel::MixedPixel)
            } else {
                let sigma_mm = self.sigma_mm(r_m, f64::from(hit.cos_incidence));
                let z: f64 = self.rng.sample(StandardNormal);
                let label = if hit.cos_incidence < noisy_cos {
                    BeamLabel::Noisy
                } else {
                    BeamLabel::Clean
                };
                ((r_m * 1000.0 + sigma_mm * z).round().max(0.0) as u32, label)
            };
            let (range_mm, label) = if range_mm < spec.dmin_mm && !is_code(label) {
                (RangeCode::TooNear.value_mm(), BeamLabel::NoReturn)
            } else if range_mm > spec.dmax_mm {
                (RangeCode::NoObject.value_mm(), BeamLabel::NoReturn)
            } else {
                (range_mm, label)
            };
            intensities.push(if range_mm >= spec.dmin_mm {
                self.intensity(&hit)
            } else {
                0
            });
            ranges.push(range_mm);
            labels.push(label);
        }
        let scan = Scan {
            stamp_s,
            first_step: spec.amin,
            ranges_mm: ranges,
            intensities: Some(intensities),
        };
        (scan, labels, truth)
    }

    /// σ of the range noise, mm: `max(σ_min, σ_per_m·r + σ_offset) · (1 + gain·(1/cos θ − 1))`.
    fn sigma_mm(&self, r_m: f64, cos_incidence: f64) -> f64 {
        let c = &self.cfg;
        let base = c
            .sigma_min_mm
            .max(c.sigma_per_m_mm * r_m + c.sigma_offset_mm);
        base * (1.0 + c.incidence_gain * (1.0 / cos_incidence.max(1e-3) - 1.0))
    }

    /// The intensity of a return from `hit` (that of the beam's centre line, mixed pixels
    /// included): `I₁ · ρ · r^−p · cos^q θ · (1 + σ_I·z)`, with r in metres (below 0.1 m taken
    /// as 0.1 m: the near field is not modelled), rounded and clamped to what 3 ME characters
    /// hold. The constants were fitted to the recorded real UTM-30LX scan (README).
    fn intensity(&mut self, hit: &Hit) -> u32 {
        let c = &self.cfg;
        let r_m = f64::from(hit.range_m).max(0.1);
        let cos = f64::from(hit.cos_incidence).clamp(0.0, 1.0);
        let mean = c.intensity_at_1m
            * f64::from(hit.reflectivity)
            * r_m.powf(-c.intensity_range_exponent)
            * cos.powf(c.intensity_incidence_exponent);
        let z: f64 = if c.noise_free {
            0.0
        } else {
            self.intensity_rng.sample(StandardNormal)
        };
        (mean * (1.0 + c.intensity_noise * z))
            .round()
            .clamp(1.0, f64::from(MAX_INTENSITY)) as u32
    }

    /// A mixed range for beam `i`, when its footprint straddles a depth discontinuity and the
    /// mixed-pixel draw says so. Only beams whose neighbours see a depth jump are examined.
    fn mixed_range(&mut self, scene: &SweepScene<'_>, i: usize) -> Option<f64> {
        let jump = self.cfg.mixed_pixel_min_jump_m as f32;
        let r = self.hits[i]?.range_m;
        let far = |h: Option<Hit>| h.map_or(f32::INFINITY, |h| h.range_m);
        let left = i.checked_sub(1).map(|j| far(self.hits[j]));
        let right = self.hits.get(i + 1).map(|h| far(*h));
        let neighbour_jump = [left, right]
            .into_iter()
            .flatten()
            .any(|rj| (rj - r).abs() > jump);
        if !neighbour_jump || self.cfg.mixed_pixel_rate <= 0.0 {
            return None;
        }
        let half = (0.5e-3 * self.cfg.beam_divergence_mrad) as f32;
        let a = self.cast(scene, self.origins[i], self.angles[i] - half)?;
        let b = self.cast(scene, self.origins[i], self.angles[i] + half)?;
        let (near, far) = if a.range_m < b.range_m {
            (a.range_m, b.range_m)
        } else {
            (b.range_m, a.range_m)
        };
        if far - near <= jump || self.rng.random::<f64>() >= self.cfg.mixed_pixel_rate {
            return None;
        }
        let u: f64 = self.rng.random_range(0.05..0.95);
        Some(f64::from(near) + u * f64::from(far - near))
    }
}

/// Whether a label goes with an error code rather than a distance.
fn is_code(label: BeamLabel) -> bool {
    matches!(label, BeamLabel::NoReturn | BeamLabel::Dropout)
}

/// The largest intensity `ME`'s 3-character encoding carries (18 bits).
const MAX_INTENSITY: u32 = (1 << 18) - 1;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_takes_the_short_arc() {
        let a = Pose2::new(0.0, 0.0, 3.1);
        let b = Pose2::new(1.0, 2.0, -3.1);
        let m = interpolate(&a, &b, 0.5);
        assert!((m.x() - 0.5).abs() < 1e-12 && (m.y() - 1.0).abs() < 1e-12);
        assert!(m.theta().abs() > 3.1);
    }
}
