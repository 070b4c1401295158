//! Data_valid of paper eq. 2: which beams of a scan may be used at all (paper §3, Fig. 12–13).
//!
//! Knows the device's error codes, the range limits and the geometry of mixed pixels; does not
//! know the pose or the map.

use crate::SlamParams;
use odoless_robot::nalgebra::Point2;
use odoless_robot::{LaserSpec, Scan};

/// Why a beam was kept or dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BeamClass {
    /// A usable point.
    Valid,
    /// The device sent an error code (a value below DMIN) instead of a distance.
    ErrorCode,
    /// Nearer than `min_range_m` (paper: 15 cm).
    TooNear,
    /// Farther than `max_range_m`.
    TooFar,
    /// A mixed pixel: the point lies between its two neighbours across a depth jump, i.e. the
    /// beam straddled an edge and the device averaged the foreground and the background.
    MixedPixel,
}

/// One valid point of a scan, in the sensor frame at the time of its own step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScanPoint {
    /// Position in the sensor frame, m (x ahead, y left).
    pub local: Point2<f64>,
    /// The laser step that measured it.
    pub step: u32,
    /// Time of the step after the scan's first step, s (0 to 18.8 ms on the UTM-30LX).
    pub dt_s: f64,
    /// Measured range, m.
    pub range_m: f64,
}

/// The valid points of one scan and what became of every beam.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FilteredScan {
    /// The valid points, in step order.
    pub points: Vec<ScanPoint>,
    /// One class per beam of the scan (`classes[i]` for `ranges_mm[i]`).
    pub classes: Vec<BeamClass>,
}

impl FilteredScan {
    /// How many beams got class `class`.
    pub fn count(&self, class: BeamClass) -> usize {
        self.classes.iter().filter(|c| **c == class).count()
    }
}

/// Classifies every beam of `scan` (the Data_valid test of paper eq. 2).
///
/// Mixed pixels: beam i with neighbours a = r(i−1), b = r(i+1) is a mixed pixel when the
/// neighbours are separated by a depth jump, |a − b| > `mixed_pixel_jump_m` +
/// `mixed_pixel_jump_ratio`·r(i), and either
/// - r(i) lies off both surfaces by more than a margin (inside the jump: a blend of the two;
///   beyond both: the footprint's edge reached a third surface). The margin is
///   `mixed_pixel_margin_m` plus the range slope of that side's surface (|r(i−1) − r(i−2)|,
///   |r(i+2) − r(i+1)|; 0 when that beam lies across another jump), so that a surface seen at
///   grazing incidence, whose range changes steadily from beam to beam, is not mistaken for one;
/// - or r(i) lies on one surface but its intensity (that of the centre-line hit) continues the
///   other's (see `mixed_pixel_intensity_ratio`): the range is a blend near one end.
///
/// A beam with a distance on one side only (error codes on the other, e.g. a surface beyond
/// the edge seen at grazing incidence) is a mixed pixel when it is off its side's surface by
/// more than `mixed_pixel_edge_m` plus the slope. A neighbour that sent an error code (a
/// dropout) is skipped for the next beam on that side. What remains undetected is mostly a
/// blend within the range noise of one surface, which is as good as a point of it.
pub fn classify(scan: &Scan, spec: &LaserSpec, params: &SlamParams) -> Vec<BeamClass> {
    let min_mm = params.min_range_m * 1000.0;
    let max_mm = params.max_range_m * 1000.0;
    let ranged = |r: u32| r >= spec.dmin_mm;
    let mut classes: Vec<BeamClass> = scan
        .ranges_mm
        .iter()
        .map(|&r| {
            let rf = f64::from(r);
            if !ranged(r) {
                BeamClass::ErrorCode
            } else if rf < min_mm {
                BeamClass::TooNear
            } else if rf > max_mm {
                BeamClass::TooFar
            } else {
                BeamClass::Valid
            }
        })
        .collect();
    if !params.mixed_pixel_filter {
        return classes;
    }
    let r = &scan.ranges_mm;
    let intensities = scan
        .intensities
        .as_deref()
        .filter(|v| v.len() == r.len() && params.mixed_pixel_intensity_ratio > 0.0);
    // A neighbour's range in metres, if it is a distance at all.
    let at = |i: isize| -> Option<f64> {
        usize::try_from(i)
            .ok()
            .and_then(|i| r.get(i))
            .filter(|v| ranged(**v))
            .map(|v| f64::from(*v) / 1000.0)
    };
    let mut mixed = Vec::new();
    for (i, class) in classes.iter().enumerate() {
        if *class != BeamClass::Valid {
            continue;
        }
        let i = i as isize;
        let Some(ri) = at(i) else { continue };
        let jump = params.mixed_pixel_jump_m + params.mixed_pixel_jump_ratio * ri;
        // The nearest distance on each side within two steps (a dropout may sit between), its
        // step, and the surface's range slope from the one beyond it (none: the beam cannot be
        // judged; 0 when that one lies across another, much larger jump: a surface one beam
        // wide).
        let side = |dir: isize| {
            let (k, a) = (1..=2).find_map(|k| at(i + dir * k).map(|a| (k, a)))?;
            let slope = at(i + dir * (k + 1)).map(|a2| {
                let d = (a2 - a).abs();
                if d > jump && d > 3.0 * (a - ri).abs() {
                    0.0
                } else {
                    d / k as f64
                }
            });
            Some((i + dir * k, a, slope))
        };
        let (left, right) = (side(-1), side(1));
        let (Some((ia, a, sa)), Some((ib, b, sb))) = (left, right) else {
            // No distance on one side (error codes: the beams beyond an edge saw nothing, e.g.
            // a surface at grazing incidence): a beam at the edge that left its own surface by
            // more than `mixed_pixel_edge_m` blended it with what lies beyond.
            let inside_scan = i > 0 && (i as usize) + 1 < r.len();
            if let (true, Some((_, a, Some(slope)))) = (inside_scan, left.or(right))
                && (ri - a).abs() > params.mixed_pixel_edge_m + slope
            {
                mixed.push(i as usize);
            }
            continue;
        };
        let (Some(slope_a), Some(slope_b)) = (sa, sb) else {
            continue;
        };
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        if hi - lo <= jump {
            continue;
        }
        // Off both surfaces: between them (a blend), or beyond them (the footprint's edge
        // reached a third surface).
        let (margin_a, margin_b) = (
            params.mixed_pixel_margin_m + slope_a,
            params.mixed_pixel_margin_m + slope_b,
        );
        if (ri - a).abs() > margin_a && (ri - b).abs() > margin_b {
            mixed.push(i as usize);
            continue;
        }
        // The range says one surface; the intensity (which comes from the beam's centre-line
        // hit) may say the other: then the range is a blend and the beam a mixed pixel.
        if let Some(v) = intensities {
            let range_side_a = (ri - a).abs() < (ri - b).abs();
            if intensity_side(v, i, ia, ib, params).is_some_and(|side_a| side_a != range_side_a) {
                mixed.push(i as usize);
            }
        }
    }
    for i in mixed {
        classes[i] = BeamClass::MixedPixel;
    }
    classes
}

/// Which neighbour's surface the intensity of beam `i` continues: `Some(true)` for the one at
/// step `ia`, `Some(false)` for `ib`, `None` when it does not clearly tell. Each side's
/// intensity is extrapolated to beam i from its two nearest beams (intensity changes steadily
/// along a surface with range and incidence); the beam belongs to a side when its intensity
/// misses that side's prediction by less than `mixed_pixel_intensity_ratio` times its miss of
/// the other's, and the two predictions differ by more than 5 %.
fn intensity_side(v: &[u32], i: isize, ia: isize, ib: isize, params: &SlamParams) -> Option<bool> {
    let get = |j: isize| {
        usize::try_from(j)
            .ok()
            .and_then(|j| v.get(j))
            .filter(|x| **x > 0)
            .map(|x| f64::from(*x))
    };
    let predict = |near: isize, dir: isize| {
        let n1 = get(near)?;
        let steps = (near - i).abs() as f64;
        Some(match get(near + dir) {
            Some(n2) => n1 + (n1 - n2) * steps,
            None => n1,
        })
    };
    let (vi, pa, pb) = (get(i)?, predict(ia, -1)?, predict(ib, 1)?);
    if (pa - pb).abs() <= 0.05 * pa.max(pb) {
        return None;
    }
    let (ea, eb) = ((vi - pa).abs(), (vi - pb).abs());
    let k = params.mixed_pixel_intensity_ratio;
    if ea < k * eb {
        Some(true)
    } else if eb < k * ea {
        Some(false)
    } else {
        None
    }
}

/// The valid points of `scan` in the sensor frame, with their step times.
pub fn filter_scan(scan: &Scan, spec: &LaserSpec, params: &SlamParams) -> FilteredScan {
    filter_scan_with(scan, spec, params, &BeamDirections::new(spec))
}

/// The direction (sine, cosine) of each step of a laser, worked out once: what
/// [`filter_scan_with`] (and the loop's passes over each scan for movers) place the points
/// with instead of a `sin_cos` per beam (a tenth of a 40 Hz update). The same numbers as
/// computing them, to the bit.
#[derive(Clone, Debug)]
pub struct BeamDirections {
    sin_cos: Vec<(f64, f64)>,
}

impl BeamDirections {
    /// The directions of steps 0 to `spec.amax`.
    pub fn new(spec: &LaserSpec) -> Self {
        Self {
            sin_cos: (0..=spec.amax)
                .map(|s| spec.angle_rad(s).sin_cos())
                .collect(),
        }
    }

    /// (sin, cos) of `step`'s angle; steps beyond the table are worked out.
    #[inline]
    pub fn of(&self, spec: &LaserSpec, step: u32) -> (f64, f64) {
        match self.sin_cos.get(step as usize) {
            Some(sc) => *sc,
            None => spec.angle_rad(step).sin_cos(),
        }
    }
}

/// [`filter_scan`] with the step directions of `spec` worked out before (by the caller that
/// filters every scan of one laser).
pub fn filter_scan_with(
    scan: &Scan,
    spec: &LaserSpec,
    params: &SlamParams,
    directions: &BeamDirections,
) -> FilteredScan {
    let classes = classify(scan, spec, params);
    let points = classes
        .iter()
        .enumerate()
        .filter(|(_, c)| **c == BeamClass::Valid)
        .map(|(i, _)| {
            let step = scan.step(i);
            let range_m = f64::from(scan.ranges_mm[i]) / 1000.0;
            let (s, c) = directions.of(spec, step);
            ScanPoint {
                local: Point2::new(range_m * c, range_m * s),
                step,
                dt_s: scan.step_stamp_s(spec, step) - scan.stamp_s,
                range_m,
            }
        })
        .collect();
    FilteredScan { points, classes }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan(ranges_mm: Vec<u32>) -> Scan {
        Scan {
            stamp_s: 1.0,
            first_step: 0,
            ranges_mm,
            intensities: None,
        }
    }

    #[test]
    fn error_codes_and_range_limits() {
        let spec = LaserSpec::default();
        let p = SlamParams::default();
        let s = scan(vec![1, 3, 22, 100, 149, 150, 2000, 30_001, 2000]);
        let f = filter_scan(&s, &spec, &p);
        use BeamClass::*;
        assert_eq!(
            f.classes,
            vec![
                ErrorCode, ErrorCode, ErrorCode, TooNear, TooNear, Valid, Valid, TooFar, Valid
            ]
        );
        assert_eq!(f.points.len(), 3);
        assert_eq!(f.points[0].step, 5);
        assert!((f.points[1].dt_s - 6.0 * spec.step_time_s()).abs() < 1e-12);
        // Step 6 points at (6 − 540)·0.25° in the sensor frame.
        let a = spec.angle_rad(6);
        assert!((f.points[1].local.x - 2.0 * a.cos()).abs() < 1e-12);
        assert!((f.points[1].local.y - 2.0 * a.sin()).abs() < 1e-12);
    }

    #[test]
    fn mixed_pixels_between_an_edge_and_the_background_are_dropped() {
        let spec = LaserSpec::default();
        let p = SlamParams::default();
        // Foreground at 1.0 m, background at 1.6 m; beam 5 averaged them (1.3 m), beam 11 is
        // closer to the background (1.5 m). Beam 8 is a clean foreground point of a second edge.
        let mut r = vec![
            1000, 1003, 998, 1001, 999, 1300, 1600, 1602, 1000, 1001, 999, 1500, 1600,
        ];
        r.extend([1598, 1601]);
        let f = filter_scan(&scan(r), &spec, &p);
        let mixed: Vec<usize> = (0..f.classes.len())
            .filter(|i| f.classes[*i] == BeamClass::MixedPixel)
            .collect();
        assert_eq!(mixed, vec![5, 11]);
    }

    #[test]
    fn blends_beside_a_sliver_an_unseen_surface_or_with_the_wrong_intensity() {
        let spec = LaserSpec::default();
        let p = SlamParams::default();
        let mixed = |s: Scan| -> Vec<usize> {
            let f = filter_scan(&s, &spec, &p);
            (0..f.classes.len())
                .filter(|i| f.classes[*i] == BeamClass::MixedPixel)
                .collect()
        };
        // Beam 3 blends 1.25 m and 1.84 m, where the far surface is one beam wide (beam 4).
        assert_eq!(
            mixed(scan(vec![1210, 1250, 1248, 1602, 1844, 614, 633, 620])),
            vec![3]
        );
        // Beyond beam 3 the beams saw nothing (error code 1); beam 3 left its surface.
        assert_eq!(mixed(scan(vec![1784, 1785, 1785, 1690, 1, 1, 1])), vec![3]);
        assert!(mixed(scan(vec![1784, 1785, 1785, 1790, 1, 1, 1])).is_empty());
        // Beam 3's range is the far surface's, its intensity continues the near one's.
        let r = vec![1211, 1205, 1208, 1696, 1713, 1734, 1692];
        let mut s = scan(r.clone());
        s.intensities = Some(vec![8864, 8860, 8856, 8852, 5061, 5096, 5131]);
        assert_eq!(mixed(s.clone()), vec![3]);
        // The same intensity as the far side: a clean first point of the far surface.
        s.intensities = Some(vec![8864, 8860, 8856, 5026, 5061, 5096, 5131]);
        assert!(mixed(s).is_empty());
    }

    #[test]
    fn a_wall_at_grazing_incidence_is_not_a_mixed_pixel() {
        let spec = LaserSpec::default();
        let p = SlamParams::default();
        // A wall 0.3 m to the side seen at a grazing angle: the range grows steadily.
        let d = 0.3;
        let r: Vec<u32> = (0..40)
            .map(|i| {
                let a = 0.05 + 0.25f64.to_radians() * f64::from(i);
                (d / a.sin() * 1000.0).round() as u32
            })
            .collect();
        let f = filter_scan(&scan(r), &spec, &p);
        assert_eq!(f.count(BeamClass::MixedPixel), 0, "{:?}", f.classes);
    }

    #[test]
    fn degenerate_scans() {
        let spec = LaserSpec::default();
        let p = SlamParams::default();
        assert!(filter_scan(&scan(vec![]), &spec, &p).points.is_empty());
        let f = filter_scan(&scan(vec![1; 1081]), &spec, &p);
        assert!(f.points.is_empty());
        assert_eq!(f.count(BeamClass::ErrorCode), 1081);
    }
}
