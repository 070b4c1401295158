//! The scenario suite with its expectations, a determinism check, and the `run` / `sweep`
//! command lines. Each scenario is one test; a scenario marked `known_failure` is reported and
//! does not fail the suite (but its report must still be produced).

use odoless::scenario::run::{load_with_overrides, run_scenario};
use std::path::Path;
use std::process::Command;

fn run(name: &str) -> odoless::scenario::report::RunReport {
    let file = format!("scenarios/{name}.toml");
    let scenario = load_with_overrides(Path::new(&file), &[]).unwrap();
    let (report, _) = run_scenario(&scenario, Path::new(&file), &mut |_| {}).unwrap();
    eprint!("{}", report.summary());
    report
}

macro_rules! scenario_test {
    ($test:ident, $name:literal) => {
        #[test]
        fn $test() {
            let r = run($name);
            assert_eq!(r.scenario, $name);
            assert!(r.scans > 0);
            assert!(!r.fails_suite(), "{}", r.summary());
        }
    };
}

scenario_test!(paper_arena, "paper-arena");
scenario_test!(hidden_obstacle, "hidden-obstacle");
scenario_test!(narrow_passage, "narrow-passage");
scenario_test!(cluttered, "cluttered");
scenario_test!(multi_goal, "multi-goal");
scenario_test!(fast_turns, "fast-turns");
scenario_test!(noisy_sensor, "noisy-sensor");
scenario_test!(moving_obstacle, "moving-obstacle");
scenario_test!(corridor, "corridor");
scenario_test!(unreachable, "unreachable");
scenario_test!(loop_building, "loop-building");
scenario_test!(close_start, "close-start");
scenario_test!(crossing_mover, "crossing-mover");
scenario_test!(head_on_mover, "head-on-mover");
scenario_test!(crossing_movers, "crossing-movers");
scenario_test!(doorway_mover, "doorway-mover");
scenario_test!(building_30m, "building-30m");

/// Runs that once failed in a 20-seed sweep (`odoless sweep scenarios/ --seeds 20`), kept as
/// regressions: a speculative physics contact counted as a collision with 1.4–1.7 cm of
/// clearance (paper-arena seeds 7 and 20, noisy-sensor seed 12), and in the corridor a jump
/// of 0.31 m back to the wide window's best pose along the walls (seed 21), after which the
/// SLAM never caught up. Over 50 seeds: noisy-sensor seeds 20 and 26 stood for the rest of
/// the run before a safety zone's edge whose noisy returns dipped into the box ahead of the
/// front, and hidden-obstacle seed 17 found its goal blocked by one stray cell (a speck).
#[test]
fn runs_that_once_failed_in_a_sweep_pass() {
    for (name, seed) in [
        ("paper-arena", 7),
        ("paper-arena", 20),
        ("noisy-sensor", 12),
        ("corridor", 21),
        ("noisy-sensor", 20),
        ("noisy-sensor", 26),
        ("hidden-obstacle", 17),
    ] {
        let file = format!("scenarios/{name}.toml");
        let s = load_with_overrides(Path::new(&file), &[format!("seed={seed}")]).unwrap();
        let (r, _) = run_scenario(&s, Path::new(&file), &mut |_| {}).unwrap();
        assert!(r.passed, "{name} seed {seed}: {}", r.summary());
        assert_eq!(r.collisions, 0, "{name} seed {seed}");
    }
}

#[test]
fn every_scenario_file_has_a_test() {
    let mut names: Vec<String> = std::fs::read_dir("scenarios")
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().to_string())
        .collect();
    names.sort();
    let source = include_str!("suite.rs");
    for n in &names {
        assert!(
            source.contains(&format!("\"{n}\")")),
            "scenario {n} has no test"
        );
    }
    assert!(names.len() >= 10, "{names:?}");
}

#[test]
fn same_scenario_and_seed_give_the_same_report() {
    let a = run("unreachable").without_wall_time();
    let b = run("unreachable").without_wall_time();
    assert_eq!(a, b);
    let file = Path::new("scenarios/hidden-obstacle.toml");
    let s = load_with_overrides(file, &["time_limit_s=4".into()]).unwrap();
    let (a, art_a) = run_scenario(&s, file, &mut |_| {}).unwrap();
    let (b, art_b) = run_scenario(&s, file, &mut |_| {}).unwrap();
    assert_eq!(a.without_wall_time(), b.without_wall_time());
    assert_eq!(art_a.estimate, art_b.estimate);
    assert_eq!(art_a.truth, art_b.truth);
}

#[test]
fn overrides_reach_the_parameters_and_bad_ones_are_errors() {
    let file = Path::new("scenarios/paper-arena.toml");
    let s = load_with_overrides(
        file,
        &["slam.window_linear_m=0.08".into(), "seed=42".into()],
    )
    .unwrap();
    assert_eq!(s.slam.window_linear_m, 0.08);
    assert_eq!(s.seed, 42);
    let err = load_with_overrides(file, &["slam.no_such_key=1".into()]).unwrap_err();
    assert!(err.to_string().contains("no_such_key"), "{err}");
    let err = load_with_overrides(file, &["slam.window_linear_m=\"wide\"".into()]).unwrap_err();
    assert!(err.to_string().contains("window_linear_m"), "{err}");
}

fn odoless() -> Command {
    Command::new(env!("CARGO_BIN_EXE_odoless"))
}

#[test]
fn cli_run_writes_the_outputs_and_the_exit_code_follows_the_expectations() {
    let out = std::env::temp_dir().join(format!("odoless-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = odoless()
        .args(["run", "scenarios/unreachable.toml", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("unreachable: PASS"), "{text}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    for key in [
        "collisions",
        "ate_rmse_m",
        "realtime_factor",
        "outcome",
        "seed",
        "replans",
    ] {
        assert!(report.get(key).is_some(), "report.json lacks {key}");
    }
    assert_eq!(report["outcome"], "unreachable");
    for f in ["config.toml", "map.png", "map.pgm", "map.yaml"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    // The effective config is itself a valid scenario.
    odoless::scenario::Scenario::from_file(&out.join("config.toml")).unwrap();
    // A failed expectation exits non-zero.
    let o = odoless()
        .args([
            "run",
            "scenarios/unreachable.toml",
            "--set",
            "expect.outcome=reached",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    // JUnit.
    let junit = out.join("junit.xml");
    let o = odoless()
        .args(["run", "scenarios/unreachable.toml", "--junit"])
        .arg(&junit)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success());
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(
        xml.contains("<testcase classname=\"scenarios\" name=\"unreachable\""),
        "{xml}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn cli_sweep_runs_the_grid_and_shards_it() {
    let out = std::env::temp_dir().join(format!("odoless-sweep-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let sweep = |shard: Option<&str>, dir: &str| {
        let mut c = odoless();
        c.args([
            "sweep",
            "scenarios/unreachable.toml",
            "--param",
            "planner.safety_margin_m=0.02,0.03",
            "--param",
            "slam.localisation_stride=1,2",
            "--seeds",
            "2",
            "--out",
        ])
        .arg(out.join(dir));
        if let Some(s) = shard {
            c.args(["--shard", s]);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        let lines = std::fs::read_to_string(out.join(dir).join("runs.jsonl")).unwrap();
        (text, lines)
    };
    let (text, all) = sweep(None, "all");
    assert_eq!(all.lines().count(), 8);
    assert!(text.contains("rank"), "{text}");
    assert!(
        text.contains("planner.safety_margin_m=0.02 slam.localisation_stride=1"),
        "{text}"
    );
    let (_, a) = sweep(Some("1/2"), "a");
    let (_, b) = sweep(Some("2/2"), "b");
    assert_eq!(a.lines().count() + b.lines().count(), 8);
    let index = |l: &str| {
        serde_json::from_str::<serde_json::Value>(l).unwrap()["index"]
            .as_u64()
            .unwrap()
    };
    let mut idx: Vec<u64> = a.lines().chain(b.lines()).map(index).collect();
    idx.sort();
    assert_eq!(idx, (0..8).collect::<Vec<_>>());
    assert!(csv_has_header(&out.join("all").join("runs.csv")));
    let _ = std::fs::remove_dir_all(&out);
}

fn csv_has_header(p: &Path) -> bool {
    std::fs::read_to_string(p)
        .map(|s| s.starts_with("index,scenario,params,seed,outcome"))
        .unwrap_or(false)
}

/// loop-building matched against submaps (`slam.submap_scans = 10`) with loop closure on: the
/// matches that meet the start area again at the end of the lap find, along the featureless
/// south corridor, a place 2.3–2.9 m from the truth that overlaps the old submap better than
/// the truth does. Each such match once went into the graph as a closure and the optimised
/// trajectory came out 1.5 m off (the robust loss cannot refuse a closure that a chain of 150
/// keyframes bends to meet); the consistency test (`loop_closure.max_correction_sigmas`) and
/// the second-optimum test (`loop_closure.ambiguity_elsewhere_m`) now refuse them, and the
/// optimised trajectory is no worse than the local one.
#[test]
fn false_corridor_closures_are_refused() {
    let file = "scenarios/loop-building.toml";
    let sets = [
        "slam.submap_scans=10".to_string(),
        "slam.loop_closure.enabled=true".to_string(),
    ];
    let s = load_with_overrides(Path::new(file), &sets).unwrap();
    let (r, _) = run_scenario(&s, Path::new(file), &mut |_| {}).unwrap();
    let stats = r.loop_closure.expect("loop closure is on");
    eprintln!(
        "{stats:?}, ATE {} m, optimised {:?} m",
        r.ate_rmse_m, r.optimised_ate_rmse_m
    );
    assert!(r.passed, "{}", r.summary());
    assert!(
        stats.searches > 0 && stats.too_far + stats.ambiguous > 0,
        "{stats:?}"
    );
    let optimised = r.optimised_ate_rmse_m.expect("an optimised trajectory");
    assert!(
        optimised <= r.ate_rmse_m + 0.005,
        "{optimised} against {}",
        r.ate_rmse_m
    );
}

/// multi-goal matched against submaps with loop closure on: the robot moves into each
/// optimisation `loop_closure.apply_lag_keyframes` keyframes after it (its pose, map and
/// occupancy matrix corrected, the path planned again), reaches every goal, and does so the
/// same way with the loop closure on its thread and inline. The optimised trajectory is no
/// worse than the local one by more than 5 mm (as on loop-building above): multi-goal's local
/// ATE is about 5 mm, with no drift for closures to take out, and over seeds 1-8 the optimised
/// one came out better in 5 and worse by at most 2.8 mm (the same split before and after the
/// intensity model and the median box ahead moved its trajectory). Before closures had to fit
/// 85 % as well as the keyframe's own match, matches at 0.6 fit moved the map 11 cm in one
/// correction and the robot following it hit a wall.
#[test]
fn the_closed_loop_follows_the_corrected_map() {
    let file = "scenarios/multi-goal.toml";
    let run_with = |worker: bool| {
        let sets = [
            "slam.submap_scans=10".to_string(),
            "slam.loop_closure.enabled=true".to_string(),
            format!("slam.loop_closure.worker_thread={worker}"),
        ];
        let s = load_with_overrides(Path::new(file), &sets).unwrap();
        run_scenario(&s, Path::new(file), &mut |_| {}).unwrap().0
    };
    let threaded = run_with(true);
    let inline = run_with(false);
    for r in [&threaded, &inline] {
        eprint!("{}", r.summary());
        assert!(r.passed, "{}", r.summary());
        assert!(r.map_corrections >= 1, "{}", r.map_corrections);
        let optimised = r.optimised_ate_rmse_m.expect("an optimised trajectory");
        assert!(
            optimised <= r.ate_rmse_m + 0.005,
            "optimised {optimised} m against local {} m",
            r.ate_rmse_m
        );
    }
    assert_eq!(threaded.map_corrections, inline.map_corrections);
    assert_eq!(threaded.sim_time_s, inline.sim_time_s);
    assert_eq!(threaded.plans, inline.plans);
    assert_eq!(threaded.ate_rmse_m, inline.ate_rmse_m);
    assert_eq!(threaded.optimised_ate_rmse_m, inline.optimised_ate_rmse_m);
    assert_eq!(threaded.path_length_m, inline.path_length_m);
}

/// A mover walking head-on at the robot: the robot steps out of its way (before, it waited and
/// was struck 3–4 times a run), and the report holds the mover's track as the loop saw it,
/// along the mover's lane (y = 1.25 m) and nowhere else.
#[test]
fn the_robot_steps_out_of_a_head_on_movers_way_and_reports_its_track() {
    let r = run("head-on-mover");
    assert!(r.evasions >= 1, "{}", r.summary());
    assert_eq!(r.struck_while_still, 0, "{}", r.summary());
    assert_eq!(r.collisions, 0);
    let points: Vec<[f64; 3]> = r
        .mover_tracks
        .iter()
        .flat_map(|t| t.points.clone())
        .collect();
    assert!(points.len() >= 20, "{:?}", r.mover_tracks);
    for p in &points {
        assert!(
            (p[2] - 1.25).abs() < 0.25,
            "a track point off the lane: {p:?}"
        );
    }
    // The mover walks 4.6 m along its lane: the loop saw it over metres of it, not at one spot.
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[1]), hi.max(p[1]))
        });
    assert!(hi - lo > 1.5, "tracked along x from {lo} to {hi} only");
}

/// Mover settings that cannot be meant are refused before the run, naming the key: a horizon
/// of a billion seconds would never finish its checks.
#[test]
fn mover_settings_that_cannot_be_meant_are_refused() {
    for set in [
        "nav.mover_evade_horizon_s=1e9",
        "nav.mover_horizon_s=-1",
        "nav.mover_give_up_s=nan",
    ] {
        let key = set.split('=').next().unwrap();
        let err = load_with_overrides(Path::new("scenarios/head-on-mover.toml"), &[set.into()])
            .err()
            .unwrap_or_else(|| panic!("{set} was accepted"));
        assert!(err.to_string().contains(key), "{set}: {err}");
    }
}

/// The suite table and the JUnit report tell the movers apart: the table has columns for the
/// robot moving into something, a mover striking it standing still and the tracks the loop
/// confirmed; the JUnit test case carries the movers line and where the tracks are drawn.
#[test]
fn the_table_and_junit_list_the_movers() {
    let out = std::env::temp_dir().join(format!("odoless-movers-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let junit = out.join("junit.xml");
    std::fs::create_dir_all(&out).unwrap();
    let o = odoless()
        .args([
            "run",
            "scenarios/head-on-mover.toml",
            "scenarios/unreachable.toml",
            "--junit",
        ])
        .arg(&junit)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let header = text
        .lines()
        .find(|l| l.starts_with("scenario"))
        .unwrap_or_else(|| panic!("no table: {text}"));
    // Columns counted from the right: some headers ("ATE cm") are two words.
    let columns: Vec<&str> = header.split_whitespace().rev().collect();
    let col = |name: &str| columns.iter().position(|c| *c == name).unwrap();
    let row = |scenario: &str| -> Vec<String> {
        let line = text
            .lines()
            .find(|l| l.starts_with(scenario))
            .unwrap_or_else(|| panic!("no row for {scenario}: {text}"));
        line.split_whitespace().rev().map(str::to_owned).collect()
    };
    let head_on = row("head-on-mover");
    let movers: u64 = head_on[col("movers")].parse().unwrap();
    assert!(movers >= 1, "{text}");
    assert_eq!(head_on[col("struck")], "0", "{text}");
    assert_eq!(row("unreachable")[col("movers")], "0", "{text}");
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(xml.contains("movers tracked"), "{xml}");
    assert!(xml.contains("tracks in map.png"), "{xml}");
    let _ = std::fs::remove_dir_all(&out);
}

/// Scenarios run at once give each the run it gets alone: the same trajectories to the bit,
/// the same figures, the table and the JSON lines in the files' order, whatever order the
/// runs end in.
#[test]
fn a_suite_run_in_parallel_is_the_suite_run_one_by_one() {
    let base = std::env::temp_dir().join(format!("odoless-jobs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let files = [
        "scenarios/paper-arena.toml",
        "scenarios/moving-obstacle.toml",
        "scenarios/unreachable.toml",
    ];
    let run = |jobs: &str| {
        let out = base.join(format!("jobs-{jobs}"));
        let o = odoless()
            .arg("run")
            .args(files)
            .args(["--jobs", jobs, "--json", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let reports: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        (out, reports)
    };
    let (one_dir, one) = run("1");
    let (two_dir, two) = run("2");
    let names = |r: &[serde_json::Value]| -> Vec<String> {
        r.iter()
            .map(|v| v["scenario"].as_str().unwrap().to_owned())
            .collect()
    };
    assert_eq!(
        names(&one),
        ["paper-arena", "moving-obstacle", "unreachable"],
        "file order"
    );
    assert_eq!(names(&one), names(&two));
    for (a, b) in one.iter().zip(&two) {
        for key in [
            "outcome",
            "ate_rmse_m",
            "sim_time_s",
            "replans",
            "goals_reached",
        ] {
            assert_eq!(a[key], b[key], "{key} of {}", a["scenario"]);
        }
    }
    for stem in ["paper-arena", "moving-obstacle", "unreachable"] {
        let read = |d: &Path| std::fs::read(d.join(stem).join("trajectory.tum")).unwrap();
        assert!(
            read(&one_dir) == read(&two_dir),
            "{stem}'s trajectory differs"
        );
    }
    let _ = std::fs::remove_dir_all(&base);
}
