//! Issue 3 acceptance: the SLAM drives the paper arena's survey route (straight runs at
//! 0.3–0.5 m/s, turns in place at up to 1 rad/s, default noise and mixed pixels) and is compared
//! with the simulator's truth at every scan. The default parameters must reach ATE RMSE ≤ 1 cm,
//! max ≤ 3 cm, heading RMSE ≤ 0.5° with no lost track; the paper's exact settings are run on the
//! same scans and their figures printed beside (run with `--nocapture` to see them).

use odoless::cli::bench::matcher::{Recording, record_scenario_survey};
use odoless::scenario::run::trajectory_errors;
use odoless_slam::{MapKind, ScoreKind, Slam, SlamParams};
use std::path::Path;

/// Trajectory errors of one run.
#[derive(Debug)]
struct Errors {
    rmse_m: f64,
    max_m: f64,
    heading_rmse_deg: f64,
    heading_max_deg: f64,
    uncertain: usize,
    inserted: usize,
    lost: bool,
}

fn run(rec: &Recording, params: &SlamParams) -> Errors {
    let mut slam = Slam::new(params.clone(), rec.spec.clone(), rec.true_pose(0)).expect("params");
    let (mut uncertain, mut inserted) = (0, 0);
    let mut truth = Vec::with_capacity(rec.scans.len());
    let mut estimate = Vec::with_capacity(rec.scans.len());
    for (i, scan) in rec.scans.iter().enumerate() {
        let e = slam.update(scan);
        truth.push((scan.stamp_s, rec.true_pose(i)));
        estimate.push((scan.stamp_s, e.pose));
        uncertain += usize::from(e.uncertain);
        inserted += usize::from(e.inserted);
    }
    let err = trajectory_errors(&truth, &estimate);
    let max = err.ate_max_m;
    Errors {
        rmse_m: err.ate_rmse_m,
        max_m: max,
        heading_rmse_deg: err.heading_rmse_rad.to_degrees(),
        heading_max_deg: err.heading_max_rad.to_degrees(),
        uncertain,
        inserted,
        // Lost: an error beyond the search window, from which the paper's search cannot recover.
        lost: max > 0.05,
    }
}

#[test]
fn slam_meets_the_accuracy_targets_on_the_paper_arena() {
    let rec = record_scenario_survey(Path::new("scenarios/paper-arena.toml"), None).expect("sim");
    let default = run(&rec, &SlamParams::default());
    let paper = run(&rec, &SlamParams::paper());
    let variants = [
        (
            "paper + tolerant score",
            SlamParams {
                score: ScoreKind::Likelihood,
                ..SlamParams::paper()
            },
        ),
        (
            "paper + 20 cm/20° keyframes",
            SlamParams {
                insert_min_translation_m: 0.2,
                insert_min_rotation_rad: 0.35,
                ..SlamParams::paper()
            },
        ),
        (
            "paper + deskew + prior",
            SlamParams {
                deskew: true,
                motion_prior: true,
                ..SlamParams::paper()
            },
        ),
        (
            "default, hits map",
            SlamParams {
                map_kind: MapKind::Hits,
                ..SlamParams::default()
            },
        ),
        (
            "default, binary score",
            SlamParams {
                score: ScoreKind::Binary,
                ..SlamParams::default()
            },
        ),
        (
            "default, no refinement",
            SlamParams {
                refine: false,
                ..SlamParams::default()
            },
        ),
        (
            "default, no deskew",
            SlamParams {
                deskew: false,
                ..SlamParams::default()
            },
        ),
        (
            "default, N = 20",
            SlamParams {
                localisation_stride: 20,
                ..SlamParams::default()
            },
        ),
    ];
    println!(
        "{} scans, {:.1} s of driving",
        rec.scans.len(),
        rec.scans.len() as f64 * rec.spec.period_s()
    );
    println!(
        "{:<26} {:>10} {:>9} {:>13} {:>12} {:>10} {:>9}",
        "settings", "ATE RMSE", "ATE max", "heading RMSE", "heading max", "uncertain", "inserted"
    );
    let row = |name: &str, e: &Errors| {
        println!(
            "{:<26} {:>7.2} cm {:>6.2} cm {:>11.3}° {:>10.3}° {:>10} {:>9}{}",
            name,
            100.0 * e.rmse_m,
            100.0 * e.max_m,
            e.heading_rmse_deg,
            e.heading_max_deg,
            e.uncertain,
            e.inserted,
            if e.lost { "  LOST" } else { "" }
        );
    };
    row("default", &default);
    row("paper (§3, §7)", &paper);
    for (name, p) in &variants {
        row(name, &run(&rec, p));
    }
    assert!(default.rmse_m <= 0.010, "{default:?}");
    assert!(default.max_m <= 0.030, "{default:?}");
    assert!(default.heading_rmse_deg <= 0.5, "{default:?}");
    assert!(!default.lost, "{default:?}");
}
