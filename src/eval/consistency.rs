//! A trajectory's laser consistency, with no reference (`odoless eval TRAJ --scans LOG`). Each
//! scan of the log is matched again against its neighbours placed at the trajectory's poses
//! (`odoless_slam::consistency`), and the corrections the matches ask for are summarised. Run on
//! a replay's `trajectory.tum` and on the log's own `reference.tum`, it says which of the two
//! the scans agree with, which a relative-pose figure between them cannot.

use crate::eval::{StampedPose, find_stamp, write_tum};
use crate::logs::replay::{ReplayError, Summary, load_log};
use crate::picture::{Canvas, Figure, Swatch, colour};
use image::Rgb;
use odoless_robot::Pose2;
use odoless_slam::{Consistency, Correction, Map, SearchWindow};
use rayon::prelude::*;
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;

/// What to re-match, and how.
#[derive(Clone, Debug)]
pub struct ConsistencyOptions {
    /// The log the trajectory's scans come from.
    pub log: PathBuf,
    /// Configuration overrides, as for `odoless replay --set`.
    pub sets: Vec<String>,
    /// Scans on each side of a scan that make its map.
    pub neighbours: usize,
    /// Half-width of the re-match window, m.
    pub window_m: f64,
    /// Half-width of the re-match window, deg.
    pub window_deg: f64,
    /// Two stamps match when they differ by at most this, s.
    pub tolerance_s: f64,
    /// Write the re-matched trajectory (TUM) here: each pose moved to where its scan matched,
    /// one Jacobi pass towards a trajectory the scans agree with.
    pub write_rematched: Option<PathBuf>,
    /// Draw the corrections here (PNG): see [`picture`].
    pub picture: Option<PathBuf>,
}

/// One scan's correction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ScanCorrection {
    /// Index of the scan in the log.
    pub scan: usize,
    /// 1-based line of the scan in a text log; its 1-based message number in an MCAP file.
    pub line: usize,
    /// Its stamp, s.
    pub stamp_s: f64,
    /// How far the re-match moved the pose, m.
    pub translation_m: f64,
    /// How far it turned the pose, deg.
    pub rotation_deg: f64,
    /// The re-match's fit.
    pub fit: f64,
    /// Whether the correction reached the window's border.
    pub on_border: bool,
}

/// The figures of `--scans`.
#[derive(Clone, Debug, Serialize)]
pub struct ConsistencyReport {
    /// The log.
    pub log: PathBuf,
    /// Scans in the log.
    pub scans: usize,
    /// Malformed lines of the log that were skipped.
    pub skipped_lines: Vec<crate::logs::SkippedLine>,
    /// Scans with no pose in the trajectory (stamps unmatched).
    pub without_pose: usize,
    /// Scans with a pose but nothing to match (too few points, or no neighbour with any).
    pub without_match: usize,
    /// Neighbours on each side.
    pub neighbours: usize,
    /// Half-width of the re-match window, m.
    pub window_m: f64,
    /// Half-width of the re-match window, deg.
    pub window_deg: f64,
    /// Corrections that reached the window's border.
    pub on_border: usize,
    /// Translation of the corrections, m.
    pub translation_m: Summary,
    /// Rotation of the corrections, deg.
    pub rotation_deg: Summary,
    /// Every correction, in scan order.
    pub corrections: Vec<ScanCorrection>,
}

/// Why the consistency could not be measured.
#[derive(Debug, thiserror::Error)]
pub enum ConsistencyError {
    /// The options or the inputs cannot be scored (the message says which).
    #[error("{0}")]
    Invalid(String),
    /// The log could not be read or its configuration is wrong.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// The SLAM refused its parameters, the laser or the scans.
    #[error(transparent)]
    Slam(#[from] odoless_slam::SlamError),
    /// An output file could not be written.
    #[error("cannot {action} {path}: {source}")]
    Write {
        /// `create` or `write`.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The picture could not be written.
    #[error("cannot write {path}: {source}")]
    Picture {
        /// The file.
        path: PathBuf,
        /// What the encoder said.
        #[source]
        source: image::ImageError,
    },
}

/// Re-matches every scan of `options.log` that has a pose in `trajectory`.
pub fn consistency(
    trajectory: &[StampedPose],
    options: &ConsistencyOptions,
) -> Result<ConsistencyReport, ConsistencyError> {
    if !(options.window_m > 0.0 && options.window_deg > 0.0) {
        return Err(ConsistencyError::Invalid(format!(
            "--window-m and --window-deg must be positive (got {} m, {}°)",
            options.window_m, options.window_deg
        )));
    }
    let (log, config) = load_log(&options.log, &options.sets, false)?;
    // Only the scans with a pose take part, and they are each other's neighbours.
    let paired: Vec<(usize, &crate::logs::LogRecord, StampedPose)> = log
        .records
        .iter()
        .enumerate()
        .filter_map(|(i, r)| {
            find_stamp(trajectory, r.scan.stamp_s, options.tolerance_s)
                .map(|j| (i, r, trajectory[j]))
        })
        .collect();
    if paired.is_empty() {
        return Err(ConsistencyError::Invalid(format!(
            "no scan of {} has a pose in the trajectory (stamps matched within {} s): is it the trajectory of this log?",
            options.log.display(),
            options.tolerance_s
        )));
    }
    let scans: Vec<_> = paired.iter().map(|(_, r, _)| r.scan.clone()).collect();
    let poses: Vec<_> = paired.iter().map(|(_, _, p)| p.pose).collect();
    let params = config.slam.clone();
    let window = SearchWindow::new(
        options.window_m,
        options.window_deg.to_radians(),
        params.angular_step_rad,
        params.resolution_m,
    );
    let c = Consistency::new(params, &log.spec, &scans, &poses)?;
    let bar = indicatif::ProgressBar::new(c.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} re-match [{bar:40}] {pos}/{len} scans {elapsed_precise} (eta {eta})",
        )
        .map_err(|e| ConsistencyError::Invalid(e.to_string()))?,
    );
    let found: Vec<_> = (0..c.len())
        .into_par_iter()
        .map(|k| {
            let m = c.correction(k, options.neighbours, &window);
            bar.inc(1);
            m
        })
        .collect();
    bar.finish_and_clear();
    let corrections: Vec<ScanCorrection> = paired
        .iter()
        .zip(&found)
        .filter_map(|((i, r, p), m)| {
            m.map(|m| ScanCorrection {
                scan: *i,
                line: r.line,
                stamp_s: p.stamp_s,
                translation_m: m.translation_m,
                rotation_deg: m.rotation_rad.to_degrees(),
                fit: m.fit,
                on_border: m.on_border,
            })
        })
        .collect();
    if let Some(path) = &options.write_rematched {
        // Scans with nothing to match keep their pose; scans without one stay absent.
        let rematched: Vec<StampedPose> = paired
            .iter()
            .zip(&found)
            .map(|((_, _, p), m)| StampedPose {
                stamp_s: p.stamp_s,
                pose: m.map_or(p.pose, |m| m.pose),
            })
            .collect();
        let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(|source| {
            ConsistencyError::Write {
                action: "create",
                path: path.clone(),
                source,
            }
        })?);
        write_tum(&mut f, &rematched)
            .and_then(|()| f.flush())
            .map_err(|source| ConsistencyError::Write {
                action: "write",
                path: path.clone(),
                source,
            })?;
    }
    if let Some(path) = &options.picture {
        picture(&c.map(), &poses, &found, &options.log)
            .save(path)
            .map_err(|source| ConsistencyError::Picture {
                path: path.clone(),
                source,
            })?;
    }
    let t: Vec<f64> = corrections.iter().map(|c| c.translation_m).collect();
    let r: Vec<f64> = corrections.iter().map(|c| c.rotation_deg).collect();
    Ok(ConsistencyReport {
        log: options.log.clone(),
        scans: log.records.len(),
        skipped_lines: log.skipped.clone(),
        without_pose: log.records.len() - paired.len(),
        without_match: paired.len() - corrections.len(),
        neighbours: options.neighbours,
        window_m: options.window_m,
        window_deg: options.window_deg,
        on_border: corrections.iter().filter(|c| c.on_border).count(),
        translation_m: Summary::of(&t),
        rotation_deg: Summary::of(&r),
        corrections,
    })
}

/// The correction at which the picture's colour turns fully red, m.
pub const PICTURE_RED_M: f64 = 0.05;

/// The map the scans make at the trajectory's poses (gray), and the trajectory coloured by the
/// correction each scan asks for: green for none, through yellow, to red at
/// [`PICTURE_RED_M`] and beyond; scans with nothing to match are black. Cropped to the map and
/// the trajectory, one pixel a cell or more.
pub fn picture(
    map: &Map,
    poses: &[Pose2],
    corrections: &[Option<Correction>],
    log: &std::path::Path,
) -> Figure {
    let g = *map.geometry();
    let mut bounds = crate::picture::slam_map_bounds(map);
    bounds.include_all(poses.iter().map(|p| p.position()));
    let bounds = bounds.padded(0.15);
    let mut c = Canvas::of(&bounds, bounds.map_px_per_m(g.resolution_m));
    for p in map.obstacle_points_m() {
        c.cell(p, g.resolution_m, colour::TREE);
    }
    let shade = |k: &Option<Correction>| match k {
        None => colour::BLACK,
        Some(k) => ramp(k.translation_m / PICTURE_RED_M),
    };
    for (i, pair) in poses.windows(2).enumerate() {
        let colour = shade(&corrections[i + 1]);
        c.thick_line(pair[0].position(), pair[1].position(), 1, colour);
    }
    for (p, k) in poses.iter().zip(corrections) {
        c.dot(p.position(), 1, shade(k));
    }
    let found: Vec<f64> = corrections
        .iter()
        .flatten()
        .map(|k| k.translation_m)
        .collect();
    let mean = found.iter().sum::<f64>() / (found.len().max(1) as f64);
    let name = log.file_name().map_or_else(
        || log.display().to_string(),
        |n| n.to_string_lossy().to_string(),
    );
    let mut f = Figure::new(c, format!("consistency of {name}"));
    f.subtitle = format!(
        "{} poses · {} matched · mean correction {:.1} mm",
        poses.len(),
        found.len(),
        mean * 1000.0
    );
    let red_mm = PICTURE_RED_M * 1000.0;
    f.legend = vec![
        (
            Swatch::Fill(colour::TREE),
            "map made at the given poses".into(),
        ),
        (Swatch::Line(ramp(0.0)), "correction 0 mm".into()),
        (
            Swatch::Line(ramp(0.5)),
            format!("correction {:.0} mm", red_mm / 2.0),
        ),
        (
            Swatch::Line(ramp(1.0)),
            format!("correction ≥ {red_mm:.0} mm"),
        ),
        (Swatch::Line(colour::BLACK), "nothing to match".into()),
    ];
    f
}

/// The correction colour ramp: green at 0, yellow at 0.5, red at 1 and beyond.
fn ramp(t: f64) -> Rgb<u8> {
    let t = t.clamp(0.0, 1.0);
    let (r, g) = if t < 0.5 {
        (2.0 * t, 1.0)
    } else {
        (1.0, 2.0 - 2.0 * t)
    };
    Rgb([(230.0 * r) as u8, (190.0 * g) as u8, 30])
}
