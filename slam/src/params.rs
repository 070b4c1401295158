//! The crate's one parameter struct, [`SlamParams`].
//!
//! [`SlamParams::paper`] reproduces the paper's method exactly (§3, §7): binary score, every 20th
//! point for localisation, the ±5 cm / 1 cm, ±5° / 0.2° window, no motion prior, no deskewing, no
//! sub-cell refinement, the bag-of-hits map. [`SlamParams::default`] keeps the paper's window and
//! filter values but switches on the improvements whose benefit was measured in the simulator
//! (see the crate README figures in the issue report).

use crate::SlamError;
use serde::{Deserialize, Serialize};

/// Which map the scans are written into.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MapKind {
    /// The paper's map: the set of cells that ever received a hit.
    Hits,
    /// Log-odds occupancy with free-space updates along each beam (Hector SLAM, Cartographer).
    LogOdds,
}

/// Which per-cell value g(i) the matcher sums (paper eq. 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScoreKind {
    /// The paper's g(i): 1 on an occupied cell, 0 elsewhere.
    Binary,
    /// 1 within `score_radius_m` of an occupied cell, 0 elsewhere (a dilated map).
    Dilated,
    /// A distance-transform likelihood: `round(255·exp(−d²/2σ²))` for d ≤ `score_radius_m`.
    Likelihood,
}

/// Which search finds the minimum of f(z) (paper eq. 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MatcherKind {
    /// The paper's exhaustive search over every pose of the window (Fig. 5).
    BruteForce,
    /// Branch and bound over a max-pooled grid pyramid: the same optimum, far fewer lookups.
    Fast,
}

/// Every tunable of the SLAM. Lengths in metres, angles in radians, unit in each name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlamParams {
    /// Points nearer than this are dropped (paper §3), m. Default 0.15.
    pub min_range_m: f64,
    /// Points farther than this are dropped (the UTM-30LX's usable range), m. Default 30.
    pub max_range_m: f64,
    /// Whether to drop mixed pixels (paper §3, Fig. 12–13). Default true.
    pub mixed_pixel_filter: bool,
    /// A point is a mixed-pixel candidate only when its two neighbours differ in range by more
    /// than this plus `mixed_pixel_jump_ratio`·range, m. Default 0.045 (with 1 cm range noise,
    /// two neighbours on one surface differ by more than 3 cm too often; measured on the paper
    /// arena survey, tests/slam_filter.rs).
    pub mixed_pixel_jump_m: f64,
    /// Range-proportional part of the depth-jump threshold, dimensionless. Default 0.01.
    pub mixed_pixel_jump_ratio: f64,
    /// A candidate is a mixed pixel when it lies off both neighbours' surfaces by more than
    /// this (plus each surface's own range slope), m. Default 0.01.
    pub mixed_pixel_margin_m: f64,
    /// A candidate whose range lies on one side of the jump is still a mixed pixel when its
    /// intensity (that of the beam's centre-line hit) continues the other side's: its miss of
    /// that side's extrapolated intensity is below this fraction of its miss of the range
    /// side's. 0 turns the test off (and scans without intensities skip it). Default 0.25.
    pub mixed_pixel_intensity_ratio: f64,
    /// A beam with a distance on one side only (error codes on the other) is a mixed pixel
    /// when it is off its side's surface by more than this plus that surface's slope, m.
    /// Default 0.03.
    pub mixed_pixel_edge_m: f64,

    /// Map cell side, m (paper: 1 cm). Default 0.01. The linear search step equals it.
    pub resolution_m: f64,
    /// The map. Default `log_odds` (paper: `hits`).
    pub map_kind: MapKind,
    /// Log-odds added to a cell hit by a beam end. Default 0.85.
    pub log_odds_hit: f32,
    /// Log-odds added (negative) to a cell a beam passed through. Default −0.4.
    pub log_odds_miss: f32,
    /// Log-odds clamp, both signs. Default 3.5.
    pub log_odds_clamp: f32,
    /// Free space along a beam ends this far short of its hit, divided by the sine of the
    /// angle between the beam and the surface (at most 0.3 m short), m. A beam at a shallow
    /// angle to a wall otherwise carves the wall away (holes in a corridor's walls let the
    /// matcher slide along it). Default 0.02.
    pub log_odds_free_margin_m: f64,
    /// A log-odds cell counts as occupied above this value. Default 0.5.
    pub log_odds_occupied: f32,
    /// Write the surface between two neighbouring returns into the map when they lie on one
    /// straight surface with their outer neighbours and are at most this far apart, m; 0 never
    /// (see [`crate::surface`]: sparse returns along a grazing wall otherwise make a dotted
    /// wall that holds the matcher at the pose that wrote it: a 6 m corridor scanned from its
    /// start pulled a later scan 0.15–0.3 m back towards where the map's scans were taken, and
    /// the robot was lost in 3 of 50 seeds). Default 0.1 (paper: 0).
    pub surface_max_gap_m: f64,
    /// The largest distance of a joined pair and its outer neighbours from one line, m: low
    /// enough that noisy returns (the 25 mm of `noisy-sensor`) are not joined into thick
    /// bands that close passages. Default 0.02.
    pub surface_max_residual_m: f64,
    /// Match against a local submap — the last `submap_scans` to 2·`submap_scans` inserted
    /// scans — instead of the whole map; 0 matches against the whole map (the paper). Without
    /// loop closure a robot that comes back to a place mapped long ago meets that place where
    /// the drift since has put it, and a match to it is a jump; a local submap (Hess et al.
    /// 2016) keeps each match consistent with the scans just before it. The whole map is still
    /// built for the outputs. Default 0.
    pub submap_scans: usize,
    /// Insert a scan only when the pose moved at least this far since the last insertion, m
    /// (Fig. 3: "if the location has changed"; the paper inserts on any change, 0). Inserting
    /// every scan lets each scan's small pose error thicken the walls and accumulate into
    /// drift; measured on the paper arena survey, 0.2 m / 20° gave the lowest error. Default 0.2.
    pub insert_min_translation_m: f64,
    /// Insert also when the heading changed at least this much since the last insertion, rad
    /// (paper: 0, any change). Default 0.35 (20°).
    pub insert_min_rotation_rad: f64,

    /// Use every N-th valid point for localisation, all of them for mapping (paper §7: 20).
    /// Default 1.
    pub localisation_stride: usize,
    /// Thin the localisation points to one per square of this side in the sensor frame, m;
    /// 0 keeps them all. Near surfaces are sampled every few millimetres, far ones every few
    /// centimetres: thinning by distance keeps every far point (unlike a stride) and drops only
    /// near points that land in the same square. Default 0.015 (paper: 0).
    pub localisation_voxel_m: f64,
    /// Half-width of a small window searched first around the prediction, m; 0 searches the
    /// normal window straight away (the paper). Default 0.02: at 40 Hz the constant-velocity
    /// prediction is millimetres off, and a window of ±2 cm and ±1° holds 11 rotations where
    /// the normal one holds 51, which is most of a closed-loop update's cost. Where
    /// consecutive poses are far apart (a log that keeps a scan per metre) the normal window
    /// must hold every step, and a window that wide costs most of the update and holds the wrong answers of a corridor or a
    /// rectilinear room; most steps are predicted to within a few decimetres, and the small
    /// window finds them at a fraction of the cost. Its answer stands when its optimum lies
    /// inside it and its fit is at least `first_window_fit_ratio` of the recent fits; otherwise
    /// the normal window is searched as without it.
    pub first_window_linear_m: f64,
    /// Before any window, polish the prediction directly with the sub-cell refinement (Gauss–
    /// Newton on the score grid, as Hector SLAM tracks), bounded by the first window, when the
    /// scan comes at most this long after the last one, s; 0 never (the paper). Its answer
    /// stands when the refinement settled inside those bounds and its fit is at least
    /// `first_window_fit_ratio` of the recent fits, and the first window is searched
    /// otherwise. The constant-velocity prediction is off by what the robot accelerated
    /// since the last scan, ½·a·dt²: 1 mm at 2 m/s² after 25 ms (40 Hz), inside the basin of
    /// the right pose, where a refinement costs a third of the first window's search with its
    /// refinement; after a second (the CARMEN logs keep a scan every 20 cm) it is decimetres,
    /// and a basin next to the right one fits nearly as well (tried with no limit: Intel's
    /// catastrophic steps 6 → 10, infinite-corridor's aligned error 0.93 → 2.67 m). A scan
    /// due to be written into the map (moved `insert_min_*` since the last one) is matched in
    /// the windows: the map is built from their answers only (tracked poses written into it
    /// too made the drift of loop-building seed 32 twice as large, 3.8 → 7.1 cm, and failed
    /// 3 of 50 noisy-sensor seeds; Levenberg–Marquardt retries where a step fails, which
    /// let more noisy scans settle, failed 8 of 50). Needs `refine` and a first window.
    /// Default 0.05 (two periods at 40 Hz).
    pub tracking_max_interval_s: f64,
    /// Half-width of the first window's rotation, rad. Default 1° (paper: 0, no first window).
    pub first_window_angular_rad: f64,
    /// The first window's answer stands when its fit is at least this fraction of the median
    /// fit of the last 5 trusted matches. Default 0.9.
    pub first_window_fit_ratio: f64,
    /// Below `first_window_fit_ratio` but at least this fraction of the recent fits, the first
    /// window's answer stands when a check confirms it: the normal window's translations at
    /// the answer's heading (±2°), searched with the same prior, have their optimum at the
    /// answer. A scan that fits less well than the last few (a room seen from its doorway) is
    /// not a wrong answer as long as no other place along the normal window beats it, and most
    /// of those scans' normal windows found the same pose at twenty times the cost. ≥
    /// `first_window_fit_ratio` turns the check off. Default 0.7.
    pub first_window_check_ratio: f64,
    /// A first-window answer that stands is verified when this is above 0: the normal
    /// window's translations at its heading (±2°) are searched with the same prior, and where
    /// their optimum lies elsewhere (over 3 cells away) and the scan is pinned there (moved
    /// 0.3 m along either axis or a diagonal it scores below this fraction of that optimum),
    /// the normal window's answer is taken. Where the scan is not pinned (a corridor, a ridge
    /// of the score along it) the first window's answer, nearer the prediction, stands: the
    /// prediction keeps what the scan cannot fix. At 40 Hz nothing is a step away; on logs that
    /// keep a scan per metre, a small window's local optimum a step short of the truth (a
    /// robot starting off after a turn in place) otherwise stands whenever it fits as well as
    /// the recent matches. Default 0 (off).
    pub first_window_verify_ridge_ratio: f64,
    /// A second opinion from the last inserted scan alone when above 0 (see
    /// `last_scan.rs`): the scan's best place against that one scan, over the normal window's
    /// translations at the match's heading, is taken when it lies elsewhere, the last scan
    /// prefers it to the match by this much of fit, and the submap fits it (searched within
    /// ±0.1 m, ±1°) at least `last_scan_check_gain` times as well as the match. Default 0
    /// (off).
    pub last_scan_check_margin: f64,
    /// See `last_scan_check_margin`. Default 1.02.
    pub last_scan_check_gain: f64,
    /// A search over the full turn when above 0: a match that fits below this fraction of
    /// the recent matches' median fit is searched again over every heading (±180°) within
    /// `full_turn_linear_m` of the last position, and that search's answer is taken when it fits
    /// better by `full_turn_min_gain` and no longer below that fraction. A log that keeps a scan per metre holds turns in place
    /// of 90–150° between two scans (a robot that stopped and turned), outside any window
    /// around the prediction; the normal window's answer there is a poor fit at a wrong
    /// heading. Default 0 (off; paper: 0).
    pub full_turn_fit_ratio: f64,
    /// Half-width of the full-turn search's translation, m (a turn in place moves little).
    /// Default 0.5.
    pub full_turn_linear_m: f64,
    /// The quality gate on new ground when above 0: a match below `min_fit` is trusted (and
    /// written into the map) when at least this fraction of its points lie on cells the
    /// matched map has observed, free or occupied, and those points fit at least
    /// `new_ground_fit_ratio` of the recent matches' median fit. A robot that turns into
    /// ground it has not seen (a street, a hall) fits poorly only because most of its returns
    /// lie where the map knows nothing; without this the map never grows there and tracking
    /// is lost for good. Default 0 (off; paper: 0).
    pub new_ground_min_known: f64,
    /// See `new_ground_min_known`. Default 0.7.
    pub new_ground_fit_ratio: f64,
    /// See `full_turn_fit_ratio`: how much better (a fraction, as `fit`) the full turn's
    /// answer must fit to replace the match. Default 0.02 (as `relocalise_min_gain`).
    pub full_turn_min_gain: f64,
    /// A delayed decision when above 0 (see `lookahead.rs`): where the normal window's
    /// translations at the match's heading (±2°) hold a second place, more than
    /// `lookahead_exclusion_m` from the match, whose fit less its prior and nonholonomic costs
    /// comes within `lookahead_margin` of the match's fit, the SLAM follows both places for
    /// this many more scans and keeps the one that scores better over them (fits, less
    /// `lookahead_step_change_weight` for a trajectory that jumps): the scan alone cannot tell
    /// them apart, the next few can. Not while a closed loop follows the loop closure's
    /// corrections. Default 0 (off).
    pub lookahead_scans: usize,
    /// See `lookahead_scans`, fit. Default 0.07.
    pub lookahead_margin: f64,
    /// See `lookahead_scans`, m. Default 0.5.
    pub lookahead_exclusion_m: f64,
    /// The cost, in fit per m², of the changes between consecutive steps that a side of a
    /// lookahead pays (see `lookahead.rs`). Default 0.05.
    pub lookahead_step_change_weight: f64,
    /// Half-width of the translational search window, m (paper: 0.05). Default 0.05.
    pub window_linear_m: f64,
    /// Half-width of the rotational search window, rad (paper: 5°). Default 5°.
    pub window_angular_rad: f64,
    /// Rotational search step, rad (paper: 0.2°). Default 0.2°.
    pub angular_step_rad: f64,
    /// The search algorithm. Default `fast` (same optimum as `brute_force`).
    pub matcher: MatcherKind,
    /// The per-cell score g(i). Default `likelihood` (paper: `binary`).
    pub score: ScoreKind,
    /// Reach of the dilated or likelihood score, m. Default 0.03.
    pub score_radius_m: f64,
    /// σ of the likelihood score, m. Default 0.012.
    pub likelihood_sigma_m: f64,
    /// Levels of the max-pooled pyramid of the fast matcher above the map itself (7: blocks of
    /// 128 cells, enough for the wide window in one node). Default 7.
    pub pyramid_levels: u32,
    /// Refine the best window pose below one cell / one angle step (Gauss–Newton on the
    /// interpolated likelihood). Default true (paper: false).
    pub refine: bool,
    /// Centre the search on the constant-velocity prediction from the last two poses.
    /// Default true (paper: false, the previous pose).
    pub motion_prior: bool,
    /// The velocity estimate is the motion over the last this many scans (paper: none; 1 is
    /// the plain "last two poses"). Default 4.
    pub velocity_window_scans: usize,
    /// Correct every point for the motion during the sweep, using the velocity estimate.
    /// Default true (paper: false).
    pub deskew: bool,

    /// Quality gate: a match whose normalised fit Data_fit/(Data_valid·g_max) is below this is
    /// uncertain and not inserted. Default 0.3 (paper: 0, no gate).
    pub min_fit: f64,
    /// Quality gate: an optimum on the window's border is uncertain and not inserted.
    /// Default true (paper: false).
    pub reject_on_border: bool,
    /// Quality gate: smallest ratio of the weakest to the strongest direction constrained by
    /// the scan's surface normals; below it (e.g. a single wall) the pose is uncertain and the
    /// scan not inserted. Default 0.02 (paper: 0).
    pub min_constraint_ratio: f64,
    /// Quality gate: fewer valid points than this make the estimate uncertain. Default 10.
    pub min_points: usize,
    /// An optimum on the window's border with a good fit means the motion outran the prediction
    /// (a robot speeding up, a log's uneven steps): search the window again centred on it, up
    /// to this many times, before the border gate sends the scan to the wide window. Moving on
    /// from the last optimum finds the pose the motion continued to; a jump to the wide
    /// window's best can land anywhere along a corridor's near-equal poses. Default 2 (paper: 0).
    pub border_searches: u32,
    /// The motion prior as a cost on the match, in units of the normalised fit per m² of
    /// distance from the prediction: a candidate d m from it loses `weight·d²` of fit. Where
    /// the scan pins the pose (a corner, a room) the score's peak outweighs it; where it does
    /// not (along a corridor, between symmetric headings) the prior decides, instead of the
    /// best score by a hair metres away. Default 0 (paper: 0).
    pub prior_translation_weight: f64,
    /// The motion prior's cost per rad² of heading away from the prediction, in fit units.
    /// Default 0 (paper: 0).
    pub prior_rotation_weight: f64,
    /// The cost of a step a wheeled robot cannot make, in units of the normalised fit per m²
    /// of displacement sideways out of the cone of headings the step turned through (beyond
    /// `nonholonomic_tolerance_m`; see [`crate::Nonholonomic`]): a robot that drives along its
    /// heading does not move a metre sideways between two scans, though a corridor or a
    /// rectilinear room can make such a place score as well as the truth. Default 0: off
    /// (paper: 0).
    pub nonholonomic_weight: f64,
    /// How far a step may leave the cone of its headings before it costs anything, m: slip,
    /// a laser mounted off the turning axis, a heading that turns back within a step.
    /// Default 0.2.
    pub nonholonomic_tolerance_m: f64,
    /// Loop closure over a pose graph (`slam.loop_closure.*`; off by default, and in the
    /// paper).
    pub loop_closure: crate::loop_closure::LoopClosureParams,
    /// When the normal window fails the gate, search the wide window around the last pose.
    /// Default true (paper: false).
    pub relocalise: bool,
    /// When the normal window's optimum failed the gate only by lying on its border, the wide
    /// window's replaces it only if its fit is higher by at least this (a fraction, as `fit`).
    /// Default 0.02.
    pub relocalise_min_gain: f64,
    /// Half-width of the wide (relocalisation) window, m. Default 0.5.
    pub wide_window_linear_m: f64,
    /// Half-width of the wide window's rotation, rad. Default 20°.
    pub wide_window_angular_rad: f64,
}

impl Default for SlamParams {
    fn default() -> Self {
        Self {
            min_range_m: 0.15,
            max_range_m: 30.0,
            mixed_pixel_filter: true,
            mixed_pixel_jump_m: 0.045,
            mixed_pixel_jump_ratio: 0.01,
            mixed_pixel_margin_m: 0.01,
            mixed_pixel_intensity_ratio: 0.25,
            mixed_pixel_edge_m: 0.04,
            resolution_m: 0.01,
            map_kind: MapKind::LogOdds,
            log_odds_hit: 0.85,
            log_odds_miss: -0.4,
            log_odds_clamp: 3.5,
            log_odds_free_margin_m: 0.02,
            log_odds_occupied: 0.5,
            surface_max_gap_m: 0.1,
            submap_scans: 0,
            surface_max_residual_m: 0.02,
            insert_min_translation_m: 0.2,
            insert_min_rotation_rad: 0.35,
            localisation_stride: 1,
            localisation_voxel_m: 0.015,
            first_window_linear_m: 0.02,
            first_window_angular_rad: 1f64.to_radians(),
            first_window_fit_ratio: 0.9,
            first_window_check_ratio: 0.7,
            first_window_verify_ridge_ratio: 0.0,
            last_scan_check_margin: 0.0,
            last_scan_check_gain: 1.02,
            full_turn_fit_ratio: 0.0,
            full_turn_linear_m: 0.5,
            full_turn_min_gain: 0.02,
            new_ground_min_known: 0.0,
            new_ground_fit_ratio: 0.7,
            lookahead_scans: 0,
            lookahead_margin: 0.07,
            lookahead_exclusion_m: 0.5,
            lookahead_step_change_weight: 0.05,
            tracking_max_interval_s: 0.05,
            window_linear_m: 0.05,
            window_angular_rad: 5f64.to_radians(),
            angular_step_rad: 0.2f64.to_radians(),
            matcher: MatcherKind::Fast,
            score: ScoreKind::Likelihood,
            score_radius_m: 0.03,
            likelihood_sigma_m: 0.012,
            pyramid_levels: 7,
            refine: true,
            motion_prior: true,
            velocity_window_scans: 4,
            deskew: true,
            min_fit: 0.3,
            reject_on_border: true,
            min_constraint_ratio: 0.02,
            min_points: 10,
            border_searches: 2,
            prior_translation_weight: 0.0,
            prior_rotation_weight: 0.0,
            nonholonomic_weight: 0.0,
            nonholonomic_tolerance_m: 0.2,
            loop_closure: crate::loop_closure::LoopClosureParams::default(),
            relocalise: true,
            relocalise_min_gain: 0.02,
            wide_window_linear_m: 0.5,
            wide_window_angular_rad: 20f64.to_radians(),
        }
    }
}

impl SlamParams {
    /// The paper's exact method: binary score on the bag-of-hits map, N = 20, the previous pose
    /// as the search centre, no deskewing, no refinement, no quality gate, brute force search.
    pub fn paper() -> Self {
        Self {
            map_kind: MapKind::Hits,
            localisation_stride: 20,
            localisation_voxel_m: 0.0,
            matcher: MatcherKind::BruteForce,
            score: ScoreKind::Binary,
            refine: false,
            motion_prior: false,
            deskew: false,
            min_fit: 0.0,
            reject_on_border: false,
            min_constraint_ratio: 0.0,
            min_points: 1,
            border_searches: 0,
            relocalise: false,
            first_window_linear_m: 0.0,
            first_window_angular_rad: 0.0,
            tracking_max_interval_s: 0.0,
            surface_max_gap_m: 0.0,
            insert_min_translation_m: 0.0,
            insert_min_rotation_rad: 0.0,
            ..Self::default()
        }
    }

    /// Rejects nonsense; the error names the field.
    pub fn validate(&self) -> Result<(), SlamError> {
        fn bad(field: &'static str, reason: impl Into<String>) -> Result<(), SlamError> {
            Err(SlamError::InvalidParam {
                field,
                reason: reason.into(),
            })
        }
        let positive = [
            ("resolution_m", self.resolution_m),
            ("max_range_m", self.max_range_m),
            ("angular_step_rad", self.angular_step_rad),
            ("likelihood_sigma_m", self.likelihood_sigma_m),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("must be finite and positive, got {v}"));
            }
        }
        let non_negative = [
            ("min_range_m", self.min_range_m),
            ("mixed_pixel_jump_m", self.mixed_pixel_jump_m),
            ("mixed_pixel_jump_ratio", self.mixed_pixel_jump_ratio),
            ("mixed_pixel_margin_m", self.mixed_pixel_margin_m),
            (
                "mixed_pixel_intensity_ratio",
                self.mixed_pixel_intensity_ratio,
            ),
            ("mixed_pixel_edge_m", self.mixed_pixel_edge_m),
            ("log_odds_free_margin_m", self.log_odds_free_margin_m),
            ("surface_max_gap_m", self.surface_max_gap_m),
            ("surface_max_residual_m", self.surface_max_residual_m),
            ("insert_min_translation_m", self.insert_min_translation_m),
            ("insert_min_rotation_rad", self.insert_min_rotation_rad),
            ("window_linear_m", self.window_linear_m),
            ("window_angular_rad", self.window_angular_rad),
            ("first_window_linear_m", self.first_window_linear_m),
            ("first_window_angular_rad", self.first_window_angular_rad),
            ("first_window_fit_ratio", self.first_window_fit_ratio),
            ("first_window_check_ratio", self.first_window_check_ratio),
            (
                "first_window_verify_ridge_ratio",
                self.first_window_verify_ridge_ratio,
            ),
            ("last_scan_check_margin", self.last_scan_check_margin),
            ("last_scan_check_gain", self.last_scan_check_gain),
            ("full_turn_fit_ratio", self.full_turn_fit_ratio),
            ("full_turn_linear_m", self.full_turn_linear_m),
            ("full_turn_min_gain", self.full_turn_min_gain),
            ("new_ground_min_known", self.new_ground_min_known),
            ("new_ground_fit_ratio", self.new_ground_fit_ratio),
            ("lookahead_margin", self.lookahead_margin),
            ("lookahead_exclusion_m", self.lookahead_exclusion_m),
            (
                "lookahead_step_change_weight",
                self.lookahead_step_change_weight,
            ),
            ("tracking_max_interval_s", self.tracking_max_interval_s),
            ("score_radius_m", self.score_radius_m),
            ("min_fit", self.min_fit),
            ("min_constraint_ratio", self.min_constraint_ratio),
            ("relocalise_min_gain", self.relocalise_min_gain),
            ("wide_window_linear_m", self.wide_window_linear_m),
            ("wide_window_angular_rad", self.wide_window_angular_rad),
            ("prior_translation_weight", self.prior_translation_weight),
            ("prior_rotation_weight", self.prior_rotation_weight),
            ("nonholonomic_weight", self.nonholonomic_weight),
            ("nonholonomic_tolerance_m", self.nonholonomic_tolerance_m),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("must be finite and ≥ 0, got {v}"));
            }
        }
        if let Err((field, reason)) = self.loop_closure.validate() {
            return bad(field, reason);
        }
        if self.min_range_m >= self.max_range_m {
            return bad("min_range_m", "must be less than max_range_m");
        }
        if self.resolution_m < 1e-4 {
            return bad("resolution_m", "must be at least 0.1 mm");
        }
        if self.velocity_window_scans == 0 {
            return bad("velocity_window_scans", "must be at least 1");
        }
        if !(self.localisation_voxel_m >= 0.0 && self.localisation_voxel_m.is_finite()) {
            return bad("localisation_voxel_m", "must be a non-negative number");
        }
        if self.localisation_stride == 0 {
            return bad("localisation_stride", "must be at least 1");
        }
        if self.min_fit > 1.0 {
            return bad("min_fit", "is a fraction, must be ≤ 1");
        }
        if self.min_constraint_ratio > 1.0 {
            return bad("min_constraint_ratio", "is a ratio, must be ≤ 1");
        }
        if self.pyramid_levels > 8 {
            return bad("pyramid_levels", "must be at most 8");
        }
        let cells = |m: f64| m / self.resolution_m;
        for (field, m) in [
            ("window_linear_m", self.window_linear_m),
            ("first_window_linear_m", self.first_window_linear_m),
            ("relocalise_min_gain", self.relocalise_min_gain),
            ("wide_window_linear_m", self.wide_window_linear_m),
        ] {
            if cells(m) > 1000.0 {
                return bad(field, "must span at most 1000 cells");
            }
        }
        for (field, a) in [
            ("window_angular_rad", self.window_angular_rad),
            ("first_window_angular_rad", self.first_window_angular_rad),
            ("wide_window_angular_rad", self.wide_window_angular_rad),
        ] {
            if a > std::f64::consts::PI {
                return bad(field, "must be at most π");
            }
            if a / self.angular_step_rad > 10_000.0 {
                return bad(field, "must span at most 10000 angle steps");
            }
        }
        let finite_f32 = [
            ("log_odds_hit", self.log_odds_hit),
            ("log_odds_miss", self.log_odds_miss),
            ("log_odds_clamp", self.log_odds_clamp),
            ("log_odds_occupied", self.log_odds_occupied),
        ];
        for (field, v) in finite_f32 {
            if !v.is_finite() {
                return bad(field, "must be finite");
            }
        }
        if self.log_odds_hit <= 0.0 {
            return bad("log_odds_hit", "must be positive");
        }
        if self.log_odds_miss > 0.0 {
            return bad("log_odds_miss", "must be ≤ 0");
        }
        if self.log_odds_clamp <= self.log_odds_occupied.abs() {
            return bad("log_odds_clamp", "must exceed |log_odds_occupied|");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_paper_are_valid() {
        assert_eq!(SlamParams::default().validate(), Ok(()));
        assert_eq!(SlamParams::paper().validate(), Ok(()));
    }

    #[test]
    fn paper_keeps_the_papers_numbers() {
        let p = SlamParams::paper();
        assert_eq!(p.localisation_stride, 20);
        assert_eq!(p.score, ScoreKind::Binary);
        assert_eq!(p.map_kind, MapKind::Hits);
        assert!(!p.motion_prior && !p.deskew && !p.refine && !p.relocalise);
        assert_eq!((p.surface_max_gap_m, p.border_searches), (0.0, 0));
        assert!((p.window_linear_m - 0.05).abs() < 1e-12);
        assert!((p.resolution_m - 0.01).abs() < 1e-12);
        assert!((p.window_angular_rad.to_degrees() - 5.0).abs() < 1e-9);
        assert!((p.angular_step_rad.to_degrees() - 0.2).abs() < 1e-9);
        assert!((p.min_range_m - 0.15).abs() < 1e-12);
    }

    #[test]
    fn validate_names_the_field() {
        let p = SlamParams {
            localisation_stride: 0,
            ..SlamParams::default()
        };
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("localisation_stride"), "{e}");
        let p = SlamParams {
            resolution_m: f64::NAN,
            ..SlamParams::default()
        };
        assert!(
            p.validate()
                .unwrap_err()
                .to_string()
                .contains("resolution_m")
        );
    }

    #[test]
    fn unknown_keys_are_rejected_and_missing_keys_default() {
        let p: SlamParams = serde_json::from_str(r#"{"localisation_stride": 20}"#).unwrap();
        assert_eq!(p.localisation_stride, 20);
        assert_eq!(p.score, SlamParams::default().score);
        assert!(serde_json::from_str::<SlamParams>(r#"{"stride": 20}"#).is_err());
    }
}
