//! The replay behind `odoless replay FILE`: the SLAM run offline on a recorded log (CARMEN, BreezySLAM), and
//! what it leaves behind: `map.png`, `map.pgm` + `map.yaml` (ROS map_server), the trajectory in
//! TUM format, `report.json` and the effective `config.toml`; for an odoless recording of a
//! simulated run, the simulator's truth as `truth.tum`.
//!
//! Only the ranges and their stamps reach the SLAM. The poses and odometry a log carries are
//! written beside the result (`reference.tum`, `odometry.tum`) for `odoless eval`, never fed
//! to the SLAM. Tracking counts as lost over a run of `lost_after_uncertain_scans` or more
//! consecutive uncertain estimates; the report lists every such run.

use crate::eval::{StampedPose, write_tum_file};
use crate::logs::{Log, LogError, LogFormat, Odometry, ReadOptions, SkippedLine, read_log};
use crate::picture::{self, Canvas, Figure, Swatch, colour};
use odoless_robot::nalgebra::Point2;
use odoless_robot::{LaserSpec, Pose2};
use odoless_slam::loop_closure::LoopClosureParams;
use odoless_slam::{Estimate, Slam, SlamParams};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How the log is read.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReaderConfig {
    /// CARMEN FLASER ranges at or above this are "no return", m. Default 50 (SICK: 81.91,
    /// ACES: 50).
    pub no_return_m: f64,
    /// ROS 2 bags: the LaserScan topic. Default: the first topic carrying LaserScans.
    pub ros2_topic: Option<String>,
}

impl Default for ReaderConfig {
    fn default() -> Self {
        Self {
            no_return_m: ReadOptions::default().carmen_no_return_m,
            ros2_topic: None,
        }
    }
}

/// Everything a replay can be told.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayConfig {
    /// The SLAM parameters (default: [`ReplayConfig::for_format`]).
    pub slam: SlamParams,
    /// The reader.
    pub reader: ReaderConfig,
    /// Tracking is lost over this many consecutive uncertain scans. Default 10.
    pub lost_after_uncertain_scans: usize,
    /// When set, the SLAM sees the scans on a uniform clock of this period, s, instead of the
    /// log's stamps (the outputs keep the log's stamps). For logs thinned by distance (CARMEN
    /// "corrected" logs keep a scan per ~1 m, one to forty seconds apart) this lets the
    /// constant-velocity prior predict the motion per scan rather than per second, and the
    /// slam's reset of the velocity after a gap of a second or more does not fire. It is a
    /// motion model, not odometry: nothing of the log but ranges reaches the SLAM.
    /// 0 or unset: the log's stamps. Default unset.
    pub uniform_period_s: Option<f64>,
    /// The sensor pose given to the first scan, `[x_m, y_m, heading_deg]` in the map frame.
    /// Default: an odoless recording's own start (the scenario's `robot.start`, the drive's
    /// `--start`), else the origin. `config.toml` holds the one used.
    pub start: Option<[f64; 3]>,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            slam: SlamParams::default(),
            reader: ReaderConfig::default(),
            lost_after_uncertain_scans: 10,
            uniform_period_s: None,
            start: None,
        }
    }
}

impl ReplayConfig {
    /// The defaults for a log format. Both are buildings, mapped at 5 cm; the score's reach
    /// and σ scale with the cell. BreezySLAM (URG-04LX, 10 Hz, 5.6 m range): the normal
    /// window. CARMEN corrected logs keep only some scans (about 1 m and up to 80° apart, one
    /// to forty seconds apart): a window that holds every step, around the last pose.
    pub fn for_format(format: LogFormat) -> Self {
        // The surface settings are the ones the logs were measured with (the robot's defaults
        // join only near-exact 1 cm-cell surfaces).
        let building = SlamParams {
            resolution_m: 0.05,
            score_radius_m: 0.15,
            likelihood_sigma_m: 0.05,
            surface_max_gap_m: 0.0,
            surface_max_residual_m: 0.05,
            ..SlamParams::default()
        };
        let slam = match format {
            // The project's own recordings: the robot's laser and the SLAM's own defaults.
            LogFormat::Mcap | LogFormat::Ros2 => return Self::default(),
            LogFormat::Breezy => SlamParams {
                window_linear_m: 0.15,
                window_angular_rad: 8f64.to_radians(),
                wide_window_linear_m: 0.5,
                wide_window_angular_rad: 25f64.to_radians(),
                ..building
            },
            // Measured on the five shared CARMEN logs against their gmapping poses (k = 1 and
            // 10 relations, aligned ATE), no odometry:
            // - the window holds every step of the logs (±1.6 m, ±80°) around the
            //   constant-velocity prediction per scan (`uniform_period_s`; the velocity over the
            //   last 2 steps), and the prediction is a cost on the match, not a hard centre
            //   (`prior_*_weight`): a window that wide holds the wrong answers a corridor or a
            //   rectilinear room makes near-equal (a pose 1.5 m along the corridor, a turn of
            //   90°), and the cost lets them win only when the scan clearly prefers them. The
            //   previous defaults (the last pose as the centre, no cost) flipped or slipped on
            //   every log but freiburg-101. A small window first and the wide one on failure
            //   was measured too and lost track at corners (the constant velocity predicts
            //   badly where a robot stops to turn);
            // - loop closure over a pose graph (Cartographer's design, `loop_closure`): every
            //   inserted scan is a node, each 10 are a finished submap, and each second scan is
            //   searched (±3 m, ±30°) against the submaps within 8 m that the local matching
            //   no longer sees;
            // - sparse 1° returns along corridor walls are joined into continuous walls
            //   (`surface_max_gap_m`), else the matcher holds the last pose in a corridor;
            // - scans are matched against a submap of the last 10–20 inserted scans: coming
            //   back to a corridor mapped long before, the drift since makes a match to it a
            //   jump;
            // - the full 49 m range: corridor ends 30–40 m away pin the position along them;
            // - the single-direction gate is off (in a corridor it stopped the map from
            //   growing), and so is the mixed-pixel filter (tuned for the UTM-30LX's 0.25°
            //   beams, it drops good points of 1° beams).
            LogFormat::Carmen => SlamParams {
                mixed_pixel_filter: false,
                max_range_m: 49.0,
                motion_prior: true,
                velocity_window_scans: 2,
                prior_translation_weight: 0.01,
                prior_rotation_weight: 0.01,
                // The robots of these logs drive along their heading: a step sideways out of
                // the headings it turned through, beyond 0.2 m (the gmapping poses' and the
                // odometry's steps stay within 0.1–0.2 m of that cone), loses 1 fit per m².
                // Twelve perturbed starts: catastrophic steps 23.0 → 17.9 per five logs
                // (intel 6.3 → 2.7), the rest below.
                nonholonomic_weight: 1.0,
                nonholonomic_tolerance_m: 0.2,
                // A robot coming back along a corridor after a loop that no closure reached
                // can be metres off (a few degrees of heading over 50 m): the search window
                // is Cartographer's ±7 m, and a closure may move a keyframe up to 6 σ of the
                // chain's translation drift (3 σ leaves out what a heading error adds).
                // Twelve perturbed starts: infinite-corridor's aligned ATE 2.20 → 1.55 m
                // (mean; largest 4.55 → 2.40 m), the four other logs within 5 mm of mean.
                loop_closure: LoopClosureParams {
                    enabled: true,
                    search_radius_m: 8.0,
                    search_every_keyframes: 2,
                    optimise_every_keyframes: 30,
                    window_linear_m: 7.0,
                    max_correction_sigmas: 6.0,
                    ..LoopClosureParams::default()
                },
                first_window_linear_m: 0.4,
                first_window_angular_rad: 20f64.to_radians(),
                first_window_verify_ridge_ratio: 0.7,
                last_scan_check_margin: 0.03,
                // A second place along the match's heading that fits within 0.07 of it is
                // followed for 3 scans more, and kept when it scores better over them (its
                // fits, less 0.05 per m² of the changes between consecutive steps): ACES's
                // corridor slips and the wrong places after its turns. Twelve perturbed
                // starts: catastrophic steps 16.3 → 11.7 per five logs (ACES 3.2 → 1.6,
                // Intel 2.7 → 1.2, the corridor 10.4 → 8.8; its mean aligned ATE 1.63 →
                // 2.59 m); twelve other starts 20.3 → 15.4.
                lookahead_scans: 3,
                // A match that fits below 0.7 of the recent ones, where the robot was not
                // driving on, is searched over every heading round the last position: logs
                // that keep one scan in a metre hold turns in place of 80–150° between two
                // scans (FLIRT's decimation of the Intel lab: 9 catastrophic steps and an
                // aligned ATE of 17 m before, none and 0.19 m after). The five shared logs'
                // sixty perturbed starts come out the same to the bit.
                full_turn_fit_ratio: 0.7,
                // A poor fit whose points on observed ground (a quarter of them at least)
                // fit as the recent matches did is a scan of new ground, and is written: a
                // campus's streets and halls otherwise stay out of the map for good
                // (freiburg-campus: 372 catastrophic steps → 23). Only two of the thirteen
                // logs tried ever fit that poorly.
                new_ground_min_known: 0.25,
                window_linear_m: 1.6,
                window_angular_rad: 1.4,
                angular_step_rad: 0.25f64.to_radians(),
                wide_window_linear_m: 3.0,
                wide_window_angular_rad: 1.6,
                min_constraint_ratio: 0.0,
                deskew: false,
                surface_max_gap_m: 2.0,
                submap_scans: 10,
                score_radius_m: 0.2,
                likelihood_sigma_m: 0.07,
                // The roots of the relocalising window (±3 m: 32-cell blocks) need 5 levels;
                // the grids keep no more (the same optima, a third less pooling; the loop
                // closure's ±7 m window starts from more roots of that size).
                pyramid_levels: 5,
                ..building
            },
        };
        Self {
            slam,
            // The CARMEN logs keep a scan per metre at uneven times: the motion prior predicts
            // per scan, on a uniform clock (nothing but the ranges reaches the SLAM).
            uniform_period_s: (format == LogFormat::Carmen).then_some(0.1),
            ..Self::default()
        }
    }

    /// The defaults for a log: its format's, or for an odoless recording, the SLAM
    /// parameters and start pose of the run it recorded.
    pub fn for_log(log: &Log) -> Self {
        let base = Self::for_format(log.format);
        match &log.setup {
            Some(setup) => Self {
                slam: setup.slam.clone(),
                start: Some(setup.start),
                ..base
            },
            None => base,
        }
    }

    /// The defaults for `format` with the `key=value` overrides applied in order.
    pub fn with_overrides(format: LogFormat, sets: &[String]) -> Result<Self, String> {
        Self::for_format(format).overridden(sets)
    }

    /// This configuration with the `key=value` overrides applied in order.
    pub fn overridden(self, sets: &[String]) -> Result<Self, String> {
        let base = self;
        if sets.is_empty() {
            return Ok(base);
        }
        let mut doc = toml::Table::try_from(&base).map_err(|e| e.to_string())?;
        for set in sets {
            crate::scenario::run::apply_override(&mut doc, set)?;
        }
        let text = toml::to_string(&doc).map_err(|e| e.to_string())?;
        let config: Self = toml::from_str(&text).map_err(|e| format!("--set: {e}"))?;
        config
            .slam
            .validate()
            .map_err(|e| format!("--set: slam.{e}"))?;
        if config
            .start
            .is_some_and(|p| p.iter().any(|v| !v.is_finite()))
        {
            return Err("--set: start must be [x_m, y_m, heading_deg], finite".into());
        }
        Ok(config)
    }
}

/// Statistics of per-scan values.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Summary {
    /// Mean.
    pub mean: f64,
    /// Smallest.
    pub min: f64,
    /// 5th percentile.
    pub p5: f64,
    /// Median.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest.
    pub max: f64,
}

impl Summary {
    /// The summary of `values` (zeros when empty).
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
        Self {
            mean: v.iter().sum::<f64>() / v.len() as f64,
            min: v[0],
            p5: q(0.05),
            median: q(0.5),
            p95: q(0.95),
            max: v[v.len() - 1],
        }
    }
}

/// A run of consecutive uncertain scans long enough to count as lost tracking.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LostRun {
    /// Index of the first uncertain scan.
    pub first_scan: usize,
    /// Index of the last uncertain scan.
    pub last_scan: usize,
    /// Its stamp, s.
    pub first_stamp_s: f64,
    /// Its stamp, s.
    pub last_stamp_s: f64,
}

/// What `report.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayReport {
    /// The log.
    pub file: PathBuf,
    /// Its format.
    pub format: LogFormat,
    /// The laser the log describes.
    pub laser: LaserSpec,
    /// Scans replayed.
    pub scans: usize,
    /// Malformed lines skipped.
    pub skipped_lines: Vec<SkippedLine>,
    /// Log time from the first to the last scan, s.
    pub log_duration_s: f64,
    /// Wall time of the SLAM updates, s.
    pub slam_wall_s: f64,
    /// Wall time per scan, ms.
    pub time_per_scan_ms: Summary,
    /// The match's normalised fit (1 − f(z)) of the scans after the first.
    pub fit: Summary,
    /// Scans flagged uncertain.
    pub uncertain_scans: usize,
    /// Uncertain scans by reason.
    pub uncertain_by_reason: std::collections::BTreeMap<String, usize>,
    /// Stamps of the uncertain scans, s.
    pub uncertain_stamps_s: Vec<f64>,
    /// Scans whose normal window was searched again past its border (the motion outran the
    /// prediction; `slam.border_searches`).
    pub border_searched_scans: usize,
    /// Scans that needed the wide window.
    pub relocalised_scans: usize,
    /// Scans that fitted so poorly against the recent ones that every heading was searched
    /// (`slam.full_turn_fit_ratio`), and of those, the ones placed by that search.
    pub full_turn_searched_scans: usize,
    /// See `full_turn_searched_scans`.
    pub full_turn_scans: usize,
    /// Scans whose first (small) window's answer stood, without the normal window.
    pub first_window_scans: usize,
    /// Scans whose first window's answer fitted as well as the recent matches but gave way to
    /// a place along the normal window that pins the scan (`slam.first_window_verify_ridge_ratio`).
    pub first_window_overruled_scans: usize,
    /// Scans moved to where the last inserted scan pointed (`slam.last_scan_check_margin`).
    pub moved_by_last_scan: usize,
    /// Scans where a second place, away from the match, fitted about as well and both were
    /// followed for a few scans (`slam.lookahead_scans`).
    pub second_places_followed: usize,
    /// Of those, the ones whose next scans fitted the second place better: it was kept.
    pub second_places_kept: usize,
    /// Scans placed by refining the prediction alone, before any window (40 Hz logs).
    pub tracked_scans: usize,
    /// Scans written into the map.
    pub inserted_scans: usize,
    /// Longest run of consecutive uncertain scans.
    pub longest_uncertain_run: usize,
    /// Whether tracking was lost (a run of at least `lost_after_uncertain_scans`).
    pub lost_track: bool,
    /// The runs that count as lost tracking.
    pub lost_runs: Vec<LostRun>,
    /// Path length of the estimated trajectory, m.
    pub trajectory_length_m: f64,
    /// Map grid size, cells (width, height), and its side lengths, m.
    pub map_cells: (u32, u32),
    /// Map extent, m.
    pub map_size_m: (f64, f64),
    /// Occupied cells.
    pub occupied_cells: usize,
    /// Memory held by the map (its allocated tiles and their index), MiB. It grows with the
    /// area observed rather than with `map_cells`, over which a dense grid would take 8 bytes
    /// a cell.
    pub map_memory_mib: f64,
    /// Tiles of the map written (64 × 64 cells each).
    pub map_tiles: usize,
    /// Memory held by the SLAM's map and score grids, those of its local submaps included
    /// ([`Slam::memory_bytes`]), MiB: the score grids' pyramids take some 40 bytes a cell
    /// where they are allocated, so they, not the map, decide how large a building fits.
    pub slam_memory_mib: f64,
    /// Peak resident memory of the process (Linux `VmHWM`), MiB, when known.
    pub peak_rss_mib: Option<f64>,
    /// What the loop closure did (`slam.loop_closure.enabled`): keyframes, submaps, searches
    /// tried, closures accepted and those the robust loss rejected.
    pub loop_closure: Option<odoless_slam::loop_closure::LoopClosureStats>,
    /// The scale and size `map.png` was drawn at (set when it is written).
    pub map_png: Option<crate::output::PictureSize>,
}

/// What a replay leaves in memory besides its report.
pub struct Replay {
    /// The SLAM at the end (map, trajectory).
    pub slam: Slam,
    /// The log as read.
    pub log: Log,
    /// The report.
    pub report: ReplayReport,
    /// What each scan's update concluded, in order.
    pub estimates: Vec<Estimate>,
    /// Each scan's update time, ms (the last one with the loop closure's end).
    pub times_ms: Vec<f64>,
}

/// Why a log could not be replayed (each an input error: the log, the overrides, or a
/// configuration the SLAM refuses).
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A `--set` override, or the configuration it makes, is wrong (the key is named).
    #[error("{0}")]
    Config(String),
    /// The log could not be read.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The SLAM refused its parameters or the log's laser.
    #[error(transparent)]
    Slam(#[from] odoless_slam::SlamError),
    /// A sink the replay fed (the live view) failed.
    #[error("{0}")]
    Sink(String),
}

/// Reads `path` with the configuration of its format and the overrides `sets` (the format
/// decides the defaults; the reader options come from the overrides).
pub fn load_log(
    path: &Path,
    sets: &[String],
    strict: bool,
) -> Result<(Log, ReplayConfig), ReplayError> {
    let probe =
        ReplayConfig::with_overrides(LogFormat::Carmen, sets).map_err(ReplayError::Config)?;
    let options = ReadOptions {
        strict,
        carmen_no_return_m: probe.reader.no_return_m,
        ros2_topic: probe.reader.ros2_topic.clone(),
    };
    let log = read_log(path, &options)?;
    let mut config = ReplayConfig::for_log(&log)
        .overridden(sets)
        .map_err(ReplayError::Config)?;
    // The start used, so that config.toml holds it.
    config.start.get_or_insert([0.0; 3]);
    Ok((log, config))
}

/// Reads `path` and runs the SLAM over every scan; `progress` is told after each scan.
pub fn replay_log(
    path: &Path,
    sets: &[String],
    strict: bool,
    progress: impl FnMut(usize, usize),
) -> Result<(Replay, ReplayConfig), ReplayError> {
    let (log, config) = load_log(path, sets, strict)?;
    replay_loaded(path, log, config, progress)
}

/// Runs the SLAM over every scan of a log read by [`load_log`] from `path`.
pub fn replay_loaded(
    path: &Path,
    log: Log,
    config: ReplayConfig,
    progress: impl FnMut(usize, usize),
) -> Result<(Replay, ReplayConfig), ReplayError> {
    replay_into(path, log, config, progress, None)
}

/// [`replay_loaded`], handing each scan, its estimate and the map (when the sink finds it due,
/// and at the end) to `sink` when one is given: the live view of `odoless replay --live`.
pub fn replay_into(
    path: &Path,
    log: Log,
    config: ReplayConfig,
    mut progress: impl FnMut(usize, usize),
    mut sink: Option<&mut dyn crate::logs::sink::RunSink>,
) -> Result<(Replay, ReplayConfig), ReplayError> {
    let [x, y, heading_deg] = config.start.unwrap_or_default();
    let mut slam = Slam::new(
        config.slam.clone(),
        log.spec.clone(),
        Pose2::new(x, y, heading_deg.to_radians()),
    )?;
    let n = log.records.len();
    let mut times_ms = Vec::with_capacity(n);
    let mut estimates = Vec::with_capacity(n);
    for (i, record) in log.records.iter().enumerate() {
        let uniform;
        let scan = match config.uniform_period_s {
            Some(period_s) if period_s > 0.0 => {
                uniform = odoless_robot::Scan {
                    stamp_s: i as f64 * period_s,
                    ..record.scan.clone()
                };
                &uniform
            }
            _ => &record.scan,
        };
        let t0 = Instant::now();
        let e = slam.update(scan);
        times_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        if e.switched {
            revise(&mut estimates, slam.revised());
        }
        estimates.push(e);
        if let Some(sink) = sink.as_deref_mut() {
            sink.scan(&log.spec, scan)
                .and_then(|()| sink.estimate(e.stamp_s, &e.pose))
                .and_then(|()| sink.map_if_due(e.stamp_s, slam.map()))
                .map_err(|e| ReplayError::Sink(e.to_string()))?;
        }
        progress(i + 1, n);
    }
    if slam.finish_lookahead() {
        revise(&mut estimates, slam.revised());
    }
    // Counted on the estimates kept, once every lookahead is decided.
    let fits: Vec<f64> = estimates.iter().skip(1).map(|e| e.fit).collect();
    let count = |f: fn(&Estimate) -> bool| estimates.iter().filter(|e| f(e)).count();
    let mut by_reason = std::collections::BTreeMap::new();
    let mut uncertain_stamps_s = Vec::new();
    let mut runs = Vec::new();
    let (mut run_len, mut longest) = (0usize, 0usize);
    for (i, (e, record)) in estimates.iter().zip(&log.records).enumerate() {
        if e.uncertain {
            uncertain_stamps_s.push(record.scan.stamp_s);
            let reason = e.reason.map_or("unknown", |r| r.as_str()).to_string();
            *by_reason.entry(reason).or_insert(0) += 1;
            run_len += 1;
            longest = longest.max(run_len);
        } else {
            if run_len >= config.lost_after_uncertain_scans.max(1) {
                runs.push((i - run_len, i - 1));
            }
            run_len = 0;
        }
    }
    if run_len >= config.lost_after_uncertain_scans.max(1) {
        runs.push((n - run_len, n - 1));
    }
    let t0 = Instant::now();
    // Waiting for the loop closure's worker and its last optimisation counts in the total
    // (with the last scan), not as a scan.
    slam.finish_loop_closure();
    if let Some(t) = times_ms.last_mut() {
        *t += t0.elapsed().as_secs_f64() * 1e3;
    }
    if let (Some(sink), Some(last)) = (sink, slam.trajectory().last()) {
        sink.final_map(last.stamp_s, slam.map())
            .map_err(|e| ReplayError::Sink(e.to_string()))?;
    }
    let traj = slam.trajectory();
    let stamp = |i: usize| log.records[i].scan.stamp_s;
    let g = *slam.map().geometry();
    let report = ReplayReport {
        file: path.to_path_buf(),
        format: log.format,
        laser: log.spec.clone(),
        scans: n,
        skipped_lines: log.skipped.clone(),
        log_duration_s: stamp(n - 1) - stamp(0),
        slam_wall_s: times_ms.iter().sum::<f64>() / 1e3,
        time_per_scan_ms: Summary::of(&times_ms),
        fit: Summary::of(&fits),
        uncertain_scans: uncertain_stamps_s.len(),
        uncertain_by_reason: by_reason,
        uncertain_stamps_s,
        border_searched_scans: count(|e| e.border_searches > 0),
        relocalised_scans: count(|e| e.relocalised),
        full_turn_searched_scans: count(|e| e.full_turn_answer.is_some()),
        full_turn_scans: count(|e| e.full_turn),
        first_window_scans: count(|e| e.first_window),
        first_window_overruled_scans: count(|e| e.first_window_overruled),
        moved_by_last_scan: count(|e| e.moved_by_last_scan),
        second_places_followed: count(|e| e.second_place.is_some()),
        second_places_kept: count(|e| e.switched),
        tracked_scans: count(|e| e.tracked),
        inserted_scans: count(|e| e.inserted),
        longest_uncertain_run: longest,
        lost_track: !runs.is_empty(),
        lost_runs: runs
            .iter()
            .map(|&(a, b)| LostRun {
                first_scan: a,
                last_scan: b,
                first_stamp_s: stamp(a),
                last_stamp_s: stamp(b),
            })
            .collect(),
        trajectory_length_m: traj
            .windows(2)
            .map(|w| w[0].pose.distance_m(&w[1].pose))
            .sum(),
        map_cells: (g.width, g.height),
        map_size_m: (
            f64::from(g.width) * g.resolution_m,
            f64::from(g.height) * g.resolution_m,
        ),
        occupied_cells: slam.map().occupied_cells().count(),
        map_memory_mib: slam.map().memory_bytes() as f64 / (1024.0 * 1024.0),
        map_tiles: slam.map().allocated_tiles(),
        slam_memory_mib: slam.memory_bytes() as f64 / (1024.0 * 1024.0),
        peak_rss_mib: peak_rss_mib(),
        loop_closure: slam.loop_closure_stats(),
        map_png: None,
    };
    Ok((
        Replay {
            slam,
            log,
            report,
            estimates,
            times_ms,
        },
        config,
    ))
}

/// Peak resident set size of this process, MiB (Linux only).
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// The estimated trajectory, stamped with the log's stamps: the loop closure's optimised one
/// when it is on.
pub fn estimated(replay: &Replay) -> Vec<StampedPose> {
    stamped(&replay.slam.global_trajectory(), &replay.log)
}

/// The local SLAM's trajectory before any loop closure, stamped with the log's stamps.
pub fn estimated_local(replay: &Replay) -> Vec<StampedPose> {
    stamped(replay.slam.trajectory(), &replay.log)
}

fn stamped(traj: &[odoless_slam::TrajectoryPoint], log: &Log) -> Vec<StampedPose> {
    traj.iter()
        .zip(&log.records)
        .map(|(t, r)| StampedPose {
            stamp_s: r.scan.stamp_s,
            pose: t.pose,
        })
        .collect()
}

/// The poses the log gives (its own SLAM's laser poses), for comparison.
pub fn logged_poses(log: &Log) -> Vec<StampedPose> {
    log.records
        .iter()
        .filter_map(|r| {
            r.laser_pose.map(|pose| StampedPose {
                stamp_s: r.scan.stamp_s,
                pose,
            })
        })
        .collect()
}

/// The simulator's true poses an odoless recording of a simulated run holds.
pub fn truth(log: &Log) -> Vec<StampedPose> {
    log.truth
        .iter()
        .map(|&(stamp_s, pose)| StampedPose { stamp_s, pose })
        .collect()
}

/// The odometry poses the log gives, for comparison.
pub fn logged_odometry(log: &Log) -> Vec<StampedPose> {
    log.records
        .iter()
        .filter_map(|r| match r.odometry {
            Some(Odometry::Pose(pose)) => Some(StampedPose {
                stamp_s: r.scan.stamp_s,
                pose,
            }),
            _ => None,
        })
        .collect()
}

/// The map (walls filled, free cells white), the trajectory, the start; titled with the log
/// and its key figures. With loop closure the map is the one rebuilt from the optimised poses,
/// the trajectory before optimisation is drawn beneath the optimised one, and each accepted
/// closure is a line between its two scans: kept by the optimised graph, or turned down by the
/// robust loss. Cropped to the map's walls and the trajectory; drawn at one pixel a cell or
/// more (the scale is in the report's `map_png`).
pub fn map_picture(slam: &Slam, report: &ReplayReport) -> Figure {
    let global = slam.global_map();
    let map = global.as_ref().unwrap_or(slam.map());
    let g = *map.geometry();
    let global = slam.global_trajectory();
    let path: Vec<Point2<f64>> = global.iter().map(|t| t.pose.position()).collect();
    let mut bounds = picture::slam_map_bounds(map);
    bounds.include_all(path.iter().copied());
    let bounds = bounds.padded(0.15);
    let mut c = Canvas::filled(
        bounds.min_m,
        bounds.max_m,
        bounds.map_px_per_m(g.resolution_m),
        colour::UNKNOWN,
    );
    picture::draw_slam_map(&mut c, map, true);
    let mut legend = vec![
        (Swatch::Fill(colour::WHITE), "free (seen)".to_string()),
        (Swatch::Fill(colour::UNKNOWN), "not seen".to_string()),
        (
            Swatch::Fill(colour::WALL),
            "walls and obstacles (mapped)".to_string(),
        ),
    ];
    if global.as_slice() != slam.trajectory() {
        let local: Vec<Point2<f64>> = slam
            .trajectory()
            .iter()
            .map(|t| t.pose.position())
            .collect();
        c.polyline(&local, 0, colour::LOCAL);
        legend.push((
            Swatch::Line(colour::LOCAL),
            "trajectory before loop closure".into(),
        ));
    }
    let rejected = slam.params().loop_closure.rejected_weight;
    let (mut kept_any, mut rejected_any) = (false, false);
    for closure in slam.closures() {
        let (Some(a), Some(b)) = (path.get(closure.from_scan), path.get(closure.to_scan)) else {
            continue;
        };
        let kept = closure.weight >= rejected;
        kept_any |= kept;
        rejected_any |= !kept;
        c.line(
            *a,
            *b,
            if kept {
                colour::CLOSURE
            } else {
                colour::REJECTED
            },
        );
    }
    if kept_any {
        legend.push((Swatch::Line(colour::CLOSURE), "loop closure kept".into()));
    }
    if rejected_any {
        legend.push((
            Swatch::Line(colour::REJECTED),
            "loop closure turned down".into(),
        ));
    }
    c.polyline(&path, 0, colour::ESTIMATE);
    legend.push((Swatch::Line(colour::ESTIMATE), "SLAM trajectory".into()));
    if let Some(first) = path.first() {
        c.marker(*first, 5, colour::START);
        legend.push((Swatch::Marker(colour::START), "start".into()));
    }
    let name = report.file.file_name().map_or_else(
        || report.file.display().to_string(),
        |n| n.to_string_lossy().to_string(),
    );
    let mut f = Figure::new(
        c,
        format!(
            "replay of {name} — {} — {}",
            format!("{:?}", report.format).to_lowercase(),
            if report.lost_track {
                "LOST TRACK"
            } else {
                "tracked"
            }
        ),
    )
    .subtitle(format!(
        "{} scans over {:.1} s · trajectory {:.1} m · uncertain {} scans · {:.2} ms/scan (median)",
        report.scans,
        report.log_duration_s,
        report.trajectory_length_m,
        report.uncertain_scans,
        report.time_per_scan_ms.median
    ));
    f.legend = legend;
    f
}

/// The files a replay may write (and [`crate::output::prepare_dir`] clears before it).
pub const REPLAY_FILES: [&str; 11] = [
    "map.png",
    "scans.csv",
    "map.pgm",
    "map.yaml",
    "trajectory.tum",
    "trajectory_local.tum",
    "reference.tum",
    "odometry.tum",
    "truth.tum",
    "report.json",
    "config.toml",
];

/// One row per scan: where the front end placed it (before the loop closure's optimisation:
/// `trajectory_local.tum`'s pose), what it predicted, which stage of the
/// front end decided (`placed_by`: `start`, `tracked` by the refined prediction alone, the
/// `first_window`, the normal `window`, `full_turn` by the search over every heading,
/// `relocalised` by the wide one, or `none`), whether
/// the first window's answer was overruled or the last scan moved the match, the fit, the
/// first window's own answer and fit (whether it stood or not; empty where it was not
/// searched), the second place followed from the scan on and its fit (`slam.lookahead_scans`;
/// in a row the lookahead replaced, the match it gave up), whether the scan ended a
/// lookahead that kept the second place (`switched`), the full-turn search's answer and fit
/// (empty where it was not searched), and the time: what a user reads to
/// find why one step of a map went wrong.
pub fn scans_csv(replay: &Replay) -> String {
    let mut out = String::from(
        "scan,stamp_s,local_x_m,local_y_m,local_theta_deg,predicted_x_m,predicted_y_m,predicted_theta_deg,fit,\
         placed_by,first_window_overruled,moved_by_last_scan,border_searches,inserted,\
         uncertain_reason,first_window_x_m,first_window_y_m,first_window_theta_deg,\
         first_window_fit,second_place_x_m,second_place_y_m,second_place_theta_deg,\
         second_place_fit,switched,full_turn_x_m,full_turn_y_m,full_turn_theta_deg,full_turn_fit,\
         time_ms\n",
    );
    for (i, e) in replay.estimates.iter().enumerate() {
        let placed_by = if i == 0 && e.inserted {
            "start"
        } else if e.score == 0 && e.fit == 0.0 {
            "none"
        } else if e.tracked {
            "tracked"
        } else if e.full_turn {
            "full_turn"
        } else if e.relocalised {
            "relocalised"
        } else if e.first_window {
            "first_window"
        } else {
            "window"
        };
        let time_ms = replay.times_ms.get(i).copied().unwrap_or(f64::NAN);
        let pose_and_fit = |answer: Option<(Pose2, f64)>| {
            answer.map_or(",,,".to_string(), |(p, fit)| {
                format!(
                    "{:.4},{:.4},{:.3},{fit:.4}",
                    p.x(),
                    p.y(),
                    p.theta().to_degrees()
                )
            })
        };
        let first = pose_and_fit(e.first_window_answer);
        let second = pose_and_fit(e.second_place);
        let turn = pose_and_fit(e.full_turn_answer);
        out.push_str(&format!(
            "{i},{},{:.4},{:.4},{:.3},{:.4},{:.4},{:.3},{:.4},{placed_by},{},{},{},{},{},{first},{second},{},{turn},{time_ms:.3}\n",
            e.stamp_s,
            e.pose.x(),
            e.pose.y(),
            e.pose.theta().to_degrees(),
            e.prediction.x(),
            e.prediction.y(),
            e.prediction.theta().to_degrees(),
            e.fit,
            e.first_window_overruled,
            e.moved_by_last_scan,
            e.border_searches,
            e.inserted,
            e.reason.map_or("", |r| r.as_str()),
            e.switched,
        ));
    }
    out
}

/// Replaces the last estimates by the ones a lookahead kept instead (oldest first).
fn revise(estimates: &mut [Estimate], revised: &[Estimate]) {
    let at = estimates.len().saturating_sub(revised.len());
    for (e, r) in estimates[at..].iter_mut().zip(revised) {
        *e = *r;
    }
}

/// Writes everything a replay leaves behind into `dir`.
pub fn write_outputs(
    dir: &Path,
    replay: &Replay,
    config: &ReplayConfig,
) -> Result<(), crate::output::OutputError> {
    use crate::output;
    std::fs::create_dir_all(dir).map_err(output::at(dir))?;
    let size = output::save_picture(
        &map_picture(&replay.slam, &replay.report),
        &dir.join("map.png"),
    )?;
    match replay.slam.global_map() {
        Some(map) => {
            crate::scenario::report::write_slam_map(dir, &map)?;
            write_tum_file(&dir.join("trajectory_local.tum"), &estimated_local(replay))?;
        }
        None => crate::scenario::report::write_slam_map(dir, replay.slam.map())?,
    }
    write_tum_file(&dir.join("trajectory.tum"), &estimated(replay))?;
    let reference = logged_poses(&replay.log);
    if !reference.is_empty() {
        write_tum_file(&dir.join("reference.tum"), &reference)?;
    }
    if !replay.log.truth.is_empty() {
        write_tum_file(&dir.join("truth.tum"), &truth(&replay.log))?;
    }
    let odometry = logged_odometry(&replay.log);
    if !odometry.is_empty() {
        write_tum_file(&dir.join("odometry.tum"), &odometry)?;
    }
    output::write(&dir.join("scans.csv"), scans_csv(replay))?;
    let report = ReplayReport {
        map_png: Some(size),
        ..replay.report.clone()
    };
    output::write_json(&dir.join("report.json"), &report)?;
    output::write_toml(&dir.join("config.toml"), config)
}
