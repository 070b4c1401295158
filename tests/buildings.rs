//! Maps that hold in a real building (issue 14), on the Seattle CARMEN log of `../shared/data/`:
//! a corridor that the previous front end turned into an L with one 90° heading flip, and a
//! building whose drift the loop closure takes out. Scored against the log's gmapping poses,
//! paired by scan order, with the trajectory aligned by the best rigid 2D transform.

use odoless::eval::{StampedPose, aligned_absolute_error, catastrophic_steps};
use odoless::logs::replay::{Replay, estimated, estimated_local, logged_poses, replay_log};
use odoless_slam::Uncertainty;
use std::path::{Path, PathBuf};

fn seattle() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/carmen/seattle-corrected.log.gz")
}

/// `traj` re-stamped with its scan index, so that it pairs with the reference by order.
fn by_order(traj: &[StampedPose]) -> Vec<StampedPose> {
    traj.iter()
        .enumerate()
        .map(|(i, p)| StampedPose {
            stamp_s: i as f64,
            pose: p.pose,
        })
        .collect()
}

/// (catastrophic steps, aligned ATE RMSE in m) of `traj` against the log's poses.
fn score(replay: &Replay, traj: &[StampedPose]) -> (Vec<usize>, f64) {
    let reference = by_order(&logged_poses(&replay.log));
    let traj = by_order(traj);
    assert_eq!(traj.len(), reference.len());
    let steps = catastrophic_steps(&traj, &reference, 1e-3, 0.5, 10.0);
    let ate = aligned_absolute_error(&traj, &reference, 1e-3);
    (
        steps.steps.iter().map(|s| s.step).collect(),
        ate.translation_m.rms,
    )
}

fn replay(sets: &[&str]) -> Replay {
    replay_of(&seattle(), sets)
}

fn replay_of(log: &Path, sets: &[&str]) -> Replay {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    replay_log(log, &sets, false, |_, _| {}).unwrap().0
}

fn carmen(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../shared/data/carmen/{name}-corrected.log.gz"))
}

/// The previous CARMEN front end: the window (±1.6 m, ±80°) around the last pose, the best
/// score wins, no loop closure.
const OLD_FRONT_END: [&str; 5] = [
    "uniform_period_s=0",
    "slam.motion_prior=false",
    "slam.prior_translation_weight=0",
    "slam.prior_rotation_weight=0",
    "slam.loop_closure.enabled=false",
];

#[test]
fn seattle_keeps_its_heading_where_the_old_front_end_flipped_and_its_loop_closes() {
    let old = replay(&OLD_FRONT_END);
    let (old_steps, old_ate) = score(&old, &estimated(&old));
    eprintln!("old front end: catastrophic steps {old_steps:?}, aligned ATE {old_ate:.3} m");
    // Step 96 turns 25° right; the old front end turned 69° left: a 94° flip.
    assert!(old_steps.contains(&96), "{old_steps:?}");
    assert!(old_ate > 5.0, "{old_ate}");

    let new = replay(&[]);
    let stats = new
        .report
        .loop_closure
        .expect("loop closure is on for CARMEN logs");
    let (steps, ate) = score(&new, &estimated(&new));
    let (local_steps, local_ate) = score(&new, &estimated_local(&new));
    eprintln!(
        "defaults: catastrophic {steps:?}, aligned ATE {ate:.3} m; before optimisation \
         {local_steps:?}, {local_ate:.3} m; {stats:?}"
    );
    assert!(steps.is_empty() && local_steps.is_empty(), "{steps:?}");
    assert!(ate <= 0.25, "aligned ATE {ate}");
    // The closures, not the front end alone, bring it within the bound.
    assert!(stats.accepted > 0 && stats.optimisations > 0, "{stats:?}");
    assert!(local_ate > 2.0 * ate, "before {local_ate}, after {ate}");
    assert!(!new.slam.closures().is_empty());
}

/// The loop closure on its worker thread (the default) ends with exactly the graph, the
/// closures and the optimised trajectory of the same log run inline: the local SLAM never
/// reads it back, so the threads' timing cannot change what it computes.
#[test]
fn the_loop_closure_worker_ends_where_the_inline_loop_closure_does() {
    let threaded = replay(&[]);
    let inline = replay(&["slam.loop_closure.worker_thread=false"]);
    assert_eq!(threaded.report.loop_closure, inline.report.loop_closure);
    let stats = threaded.report.loop_closure.expect("loop closure is on");
    assert!(stats.accepted > 0, "{stats:?}");
    assert_eq!(threaded.slam.closures(), inline.slam.closures());
    let (a, b) = (estimated(&threaded), estimated(&inline));
    assert_eq!(a.len(), b.len());
    for (i, (p, q)) in a.iter().zip(&b).enumerate() {
        assert_eq!(p.pose, q.pose, "scan {i}");
    }
}

/// The front end without the lookahead (session 21): the tests of the rules before it look at
/// the steps those rules were made for, which the lookahead's decisions move (every decision
/// after a different one is another draw).
const NO_LOOKAHEAD: &str = "slam.lookahead_scans=0";

/// The local trajectory's catastrophic steps of CARMEN log `name` with `base` and `off` set and
/// with `base` alone, and the latter's replay.
fn steps_without_and_with(
    name: &str,
    base: &[&str],
    off: &str,
) -> (Vec<usize>, Vec<usize>, Replay) {
    let log = carmen(name);
    let before = replay_of(&log, &[base, &[off]].concat());
    let (old_steps, _) = score(&before, &estimated_local(&before));
    let new = replay_of(&log, base);
    let (steps, _) = score(&new, &estimated_local(&new));
    eprintln!(
        "{name}: catastrophic steps with {off}: {old_steps:?}; without: {steps:?} ({base:?})"
    );
    (old_steps, steps, new)
}

/// Intel: where the robot starts off after turning in place (scans 107 and 108), the small
/// window around the prediction (no motion) held a local optimum a step short of the truth
/// that fitted as well as the recent matches, and it stood. Verified along the normal
/// window's translations, a place that pins the scan (no ridge) is found a step on and taken.
#[test]
fn intel_starts_off_after_its_turns_where_the_first_window_stopped_a_step_short() {
    let (old_steps, steps, new) = steps_without_and_with(
        "intel",
        &[NO_LOOKAHEAD],
        "slam.first_window_verify_ridge_ratio=0",
    );
    for s in [107, 108] {
        assert!(old_steps.contains(&s), "{s} in {old_steps:?}");
        assert!(!steps.contains(&s), "{s} in {steps:?}");
    }
    assert!(new.report.first_window_overruled_scans > 0);
}

/// The infinite corridor: at scan 298–299 the submap match slipped along the corridor to a
/// place that the last inserted scan, matched alone, does not share; the submap fits the last
/// scan's place clearly better (a local optimum the small window held on to), and the match
/// moves there. (The slip at 697–698, which the last scan also pointed back from, no longer
/// happens without it: the nonholonomic cost holds it.)
#[test]
fn infinite_corridor_slips_that_the_last_scan_points_back_from() {
    let (old_steps, steps, new) = steps_without_and_with(
        "infinite-corridor",
        &[NO_LOOKAHEAD],
        "slam.last_scan_check_margin=0",
    );
    assert!(old_steps.contains(&298), "298 in {old_steps:?}");
    for s in [298, 299, 697, 698] {
        assert!(!steps.contains(&s), "{s} in {steps:?}");
    }
    assert!(new.report.moved_by_last_scan > 0);
    // A move only to where the submap, searched round it, has its optimum inside that search:
    // at scan 46 the last scan pointed 0.75 m back to a place on the submap's slope (its
    // local search's border), the match went there and steps 45–49 slipped.
    for (i, e) in new.estimates.iter().enumerate() {
        if e.moved_by_last_scan {
            assert_ne!(e.reason, Some(Uncertainty::OnBorder), "scan {i}");
        }
    }
    assert!(!new.estimates[46].moved_by_last_scan);
    for s in 46..=49 {
        assert!(!steps.contains(&s), "{s} in {steps:?}");
    }
}

/// The infinite corridor: a loop through corridors never seen before (scans 1600–1740), where
/// no closure can be made, leaves the robot metres off when it comes back along corridors it
/// mapped (a few degrees of heading over 50 m). The loop closure's ±3 m window and 3 σ bound
/// (the robot's defaults) find almost nothing there; the CARMEN preset's ±7 m and 6 σ close
/// it. Both run without the nonholonomic cost and the lookahead, from the default start: with
/// the cost the robot
/// comes back near enough for ±3 m to close the return as well, and the case this test is
/// about, a return metres off, is the one without it. Measured (session 20): ±3 m, 3 σ: 7
/// closures after scan 1760, aligned ATE 2.45 m; ±7 m, 6 σ: 67 closures, 1.41 m (session 19,
/// before the last scan's move was held to an optimum: 0 and 73, 2.81 and 0.93 m).
#[test]
fn infinite_corridor_closes_its_return_after_a_loop_no_closure_reached() {
    let log = carmen("infinite-corridor");
    let sideways = "slam.nonholonomic_weight=0";
    let narrow = replay_of(
        &log,
        &[
            sideways,
            NO_LOOKAHEAD,
            "slam.loop_closure.window_linear_m=3",
            "slam.loop_closure.max_correction_sigmas=3",
        ],
    );
    let wide = replay_of(&log, &[sideways, NO_LOOKAHEAD]);
    let late = |r: &Replay| {
        r.slam
            .closures()
            .iter()
            .filter(|c| c.to_scan >= 1760)
            .count()
    };
    let (_, narrow_ate) = score(&narrow, &estimated(&narrow));
    let (_, wide_ate) = score(&wide, &estimated(&wide));
    eprintln!(
        "±3 m, 3 σ: {} closures after scan 1760, aligned ATE {narrow_ate:.3} m; ±7 m, 6 σ: {}, \
         {wide_ate:.3} m",
        late(&narrow),
        late(&wide)
    );
    assert!(late(&narrow) <= 10, "{}", late(&narrow));
    assert!(late(&wide) >= 50, "{}", late(&wide));
    assert!(narrow_ate > 2.0, "{narrow_ate}");
    assert!(
        wide_ate < narrow_ate - 0.8,
        "{wide_ate} against {narrow_ate}"
    );
}

/// Intel: in its rectilinear rooms and doorways the score holds near-equal places a metre to
/// the side of the truth, and without a cost on it the match took them (scans 441–460: steps
/// of 0.7–1.2 m sideways while the robot drove ahead; the log's odometry and gmapping's poses
/// agree on under 0.2 m). A wheeled robot cannot step sideways out of the headings it turned
/// through; with that as a cost on the match (`nonholonomic_weight`) those steps are gone.
#[test]
fn intel_does_not_step_sideways_where_its_doorways_offered_a_place_to_the_side() {
    let (old_steps, steps, _) =
        steps_without_and_with("intel", &[NO_LOOKAHEAD], "slam.nonholonomic_weight=0");
    for s in [441, 450, 452, 459] {
        assert!(old_steps.contains(&s), "{s} in {old_steps:?}");
        assert!(!steps.contains(&s), "{s} in {steps:?}");
    }
    assert!(
        steps.len() * 3 <= old_steps.len(),
        "{steps:?} against {old_steps:?}"
    );
}

/// ACES: at scan 295 the submap fits a place 1 m further along the corridor better than the
/// right one (0.817 against 0.756, the first window's answer), and scans 295–297 slip; scan
/// 252, after a drive and a turn in place, goes 0.9 m off the same way. With the lookahead the
/// SLAM follows both places for three scans and keeps the one that scores better over them:
/// the right one, whose next scans fit better and whose steps do not jump a metre on and
/// back.
#[test]
fn aces_keeps_the_place_its_next_scans_confirm_where_the_scan_alone_slipped() {
    let (old_steps, steps, new) = steps_without_and_with("aces", &[], NO_LOOKAHEAD);
    for s in [251, 252, 294, 297] {
        assert!(old_steps.contains(&s), "{s} in {old_steps:?}");
        assert!(!steps.contains(&s), "{s} in {steps:?}");
    }
    let r = &new.report;
    assert!(r.second_places_kept > 0, "{} kept", r.second_places_kept);
    assert!(r.second_places_followed > 3 * r.second_places_kept);
    // The rows of scans.csv are the poses kept: each estimate is the trajectory's.
    for (e, t) in new.estimates.iter().zip(new.slam.trajectory()) {
        assert_eq!(e.pose, t.pose);
    }
    assert!(new.estimates.iter().any(|e| e.switched));
}
