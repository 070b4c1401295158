//! Issue 18: outputs a CI job can trust. Each test names the defect of the issue it guards:
//! one bad scenario ended the suite with no table and no JUnit file (1), keys were accepted and
//! ignored (2), a replay did not start where the recording did (3), output problems showed
//! only after the work (4), and the exit codes mixed failed expectations with bad input (5).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn odoless() -> Command {
    Command::new(env!("CARGO_BIN_EXE_odoless"))
}

/// A fresh scratch folder for one test.
fn scratch(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("issue18-{tag}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `odoless run SCENARIO --record DIR/run.mcap --out DIR/run`: the recording and the folder.
fn recorded_run(scenario: &str, dir: &Path) -> (PathBuf, PathBuf) {
    let (rec, run) = (dir.join("run.mcap"), dir.join("run"));
    let o = odoless()
        .args(["run", scenario, "--record"])
        .arg(&rec)
        .arg("--out")
        .arg(&run)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    (rec, run)
}

/// `odoless replay REC --out OUT`, which must succeed.
fn replayed(rec: &Path, out: &Path) {
    let o = odoless()
        .arg("replay")
        .arg(rec)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
}

/// Defect 1: a suite with a malformed file (a type error) and an impossible one (a negative
/// arena) runs its good scenario, lists both bad files as errors in the table and the JUnit
/// report, and exits 2 (input error).
#[test]
fn defect_1_a_bad_scenario_is_an_errored_case_and_the_rest_runs() {
    let dir = scratch("suite");
    let suite = dir.join("suite");
    std::fs::create_dir_all(&suite).unwrap();
    std::fs::copy("scenarios/unreachable.toml", suite.join("a-good.toml")).unwrap();
    std::fs::write(
        suite.join("b-typo.toml"),
        "name = \"typo\"\nseed = \"one\"\n[world.arena]\n",
    )
    .unwrap();
    std::fs::write(
        suite.join("c-negative.toml"),
        "name = \"negative\"\n[world.arena]\nwidth_m = -2.0\n",
    )
    .unwrap();
    let junit = dir.join("junit.xml");
    let out = dir.join("out");
    let o = odoless()
        .arg("run")
        .arg(&suite)
        .arg("--junit")
        .arg(&junit)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let all = text(&o);
    assert_eq!(o.status.code(), Some(2), "{all}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let row = |name: &str| {
        stdout
            .lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no row for {name}: {all}"))
            .to_string()
    };
    assert!(row("unreachable").contains("PASS"), "{all}");
    assert!(row("b-typo ").contains("ERROR"), "{all}");
    assert!(row("c-negative ").contains("ERROR"), "{all}");
    // The errors name the file, the line and the key.
    assert!(stdout.contains("b-typo.toml:2:"), "{all}");
    assert!(stdout.contains("seed"), "{all}");
    assert!(stdout.contains("width_m"), "{all}");
    // The good scenario's outputs are there.
    assert!(out.join("a-good/report.json").exists(), "{all}");
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(xml.contains("tests=\"3\""), "{xml}");
    assert!(xml.contains("errors=\"2\""), "{xml}");
    assert!(xml.contains("name=\"unreachable\""), "{xml}");
    assert_eq!(xml.matches("<error message=").count(), 2, "{xml}");
    assert!(xml.contains("b-typo.toml:2:"), "{xml}");
}

/// One step of a path into a TOML document.
#[derive(Clone, Debug)]
enum Step {
    Key(String),
    Index(usize),
}

fn path_name(path: &[Step]) -> String {
    let mut s = String::new();
    for step in path {
        match step {
            Step::Key(k) if s.is_empty() => s.push_str(k),
            Step::Key(k) => {
                s.push('.');
                s.push_str(k);
            }
            Step::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// Every leaf (a number, a boolean or a string) of `v`, with its path.
fn leaves(v: &toml::Value, path: &mut Vec<Step>, out: &mut Vec<(Vec<Step>, toml::Value)>) {
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                path.push(Step::Key(k.clone()));
                leaves(x, path, out);
                path.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(Step::Index(i));
                leaves(x, path, out);
                path.pop();
            }
        }
        leaf => out.push((path.clone(), leaf.clone())),
    }
}

fn set_at(v: &mut toml::Value, path: &[Step], leaf: toml::Value) {
    match path.split_first() {
        None => *v = leaf,
        Some((Step::Key(k), rest)) => set_at(v.get_mut(k.as_str()).unwrap(), rest, leaf),
        Some((Step::Index(i), rest)) => set_at(v.get_mut(*i).unwrap(), rest, leaf),
    }
}

/// Values other than `v` to try in its place: for strings, every enum variant name the schema
/// uses (the key's own among them).
fn other_values(v: &toml::Value) -> Vec<toml::Value> {
    use toml::Value as V;
    match v {
        V::Float(f) => vec![
            V::Float(f * 1.1 + 0.01),
            V::Float(f * 0.9),
            V::Float(f + 1.0),
        ],
        V::Integer(i) => vec![V::Integer(i + 1), V::Integer(i + 2), V::Integer(i - 1)],
        V::Boolean(b) => vec![V::Boolean(!b)],
        V::String(s) => [
            "other",
            "box",
            "cylinder",
            "polygon",
            "hits",
            "log_odds",
            "binary",
            "dilated",
            "likelihood",
            "brute_force",
            "fast",
            "rrt",
            "rrt_connect",
            "rrt_star",
            "reached",
            "unreachable",
            "timeout",
            "collision",
            "lost",
        ]
        .iter()
        .filter(|x| **x != s.as_str())
        .map(|x| V::String((*x).into()))
        .collect(),
        _ => Vec::new(),
    }
}

/// For each leaf of `base`, each other value either is rejected by `consumed` (None) or changes
/// what it returns. Returns the keys that were accepted with a changed value and changed nothing.
fn ignored_keys(
    base: &toml::Value,
    allowed: &[&str],
    consumed: impl Fn(&str) -> Option<String>,
) -> (Vec<String>, usize) {
    let text = |v: &toml::Value| toml::to_string(v).unwrap();
    let reference = consumed(&text(base)).expect("the base document loads");
    let mut all = Vec::new();
    leaves(base, &mut Vec::new(), &mut all);
    let mut ignored = Vec::new();
    for (path, leaf) in &all {
        let name = path_name(path);
        if allowed.contains(&name.as_str()) {
            continue;
        }
        for other in other_values(leaf).into_iter().filter(|o| o != leaf) {
            let mut doc = base.clone();
            set_at(&mut doc, path, other.clone());
            if consumed(&text(&doc)).is_some_and(|c| c == reference) {
                ignored.push(format!("{name} = {other}"));
            }
        }
    }
    (ignored, all.len())
}

/// A scenario that sets every optional key too: one object of each shape, a mover, clutter,
/// a goal with its tolerance, every expectation.
const EVERY_KEY_SCENARIO: &str = r#"
name = "every-key"
description = "sets every key"
seed = 3
time_limit_s = 50.0

[world.arena]
width_m = 3.0
height_m = 3.0

[[world.objects]]
shape = "box"
center_m = [0.5, 2.5]
size_m = [0.2, 0.2]
angle_deg = 10.0

[[world.objects]]
shape = "cylinder"
center_m = [2.5, 2.5]
radius_m = 0.1

[[world.objects]]
shape = "polygon"
points_m = [[2.0, 0.5], [2.4, 0.5], [2.2, 0.9]]

[[world.movers]]
radius_m = 0.1
waypoints_m = [[0.5, 1.5], [2.5, 1.5]]
speed_mps = 0.3
start_delay_s = 1.0
back_and_forth = true
waits_s = [1.0, 2.0]
appear_s = 0.5
disappear_s = 30.0

[robot]
start = [1.0, 0.3, 90.0]

# Enough clutter that the gaps turn placements down.
[clutter]
count = 12

[planner]
step_m = 0.1
budget_ms = 100.0
sampling_region_m = [0.0, 0.0, 3.0, 3.0]

[nav]
area_m = [0.0, 0.0, 3.0, 3.0]
obstacle_min_log_odds = 2.0

[[goals]]
position_m = [1.5, 2.5]
tolerance_m = 0.1

[expect]
outcome = "reached"
goals_reached = 1
max_collisions = 1
max_ate_rmse_m = 0.05
max_heading_rmse_deg = 2.0
min_clearance_m = 0.01
min_replans = 1
max_sim_time_s = 40.0
known_failure = "a reason"
"#;

/// Defect 2: every key of the scenario schema reaches what a run is given (the simulator's
/// configuration, the loop's, the expectations, the name and the seed) or is rejected.
/// `nav.time_limit_s` and `nav.footprint_m` were accepted and overwritten from the scenario.
#[test]
fn defect_2_every_scenario_key_changes_the_run_or_is_rejected() {
    use odoless::scenario::Scenario;
    let path = Path::new("every-key.toml");
    let scenario = Scenario::from_toml(EVERY_KEY_SCENARIO, path).unwrap();
    // Every key, the defaults included, as config.toml writes them.
    let base = toml::Value::try_from(&scenario).unwrap();
    let consumed = |text: &str| {
        let s = Scenario::from_toml(text, path).ok()?;
        Some(format!(
            "{:?}",
            (
                odoless::scenario::run::nav_config(&s),
                s.sim_config(),
                &s.expect,
                &s.name,
                s.seed
            )
        ))
    };
    // The description is for people, like a comment.
    let (ignored, keys) = ignored_keys(&base, &["description"], consumed);
    assert!(keys > 150, "only {keys} keys");
    assert!(ignored.is_empty(), "accepted and ignored: {ignored:#?}");
    for key in ["nav.time_limit_s", "nav.footprint_m"] {
        let e = Scenario::from_toml(
            &format!("name = \"x\"\n[world.arena]\n[nav]\n{} = 1.0\n", &key[4..]),
            path,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains(&key[4..]) && e.contains("every-key.toml:4:"),
            "{e}"
        );
    }
}

/// Defect 2, `odoless drive`'s configuration: every key reaches the loop or the devices, or is
/// rejected (`nav.footprint_m` was overwritten from `robot.footprint_m`).
#[test]
fn defect_2_every_drive_key_changes_the_run_or_is_rejected() {
    use odoless::scenario::drive_config::DriveConfig;
    let path = Path::new("robot.toml");
    let goals = [[1.0, 1.0]];
    let mut cfg = DriveConfig::default();
    cfg.nav.area_m = Some([-2.0, -2.0, 3.0, 3.0]);
    cfg.nav.obstacle_min_log_odds = Some(2.0);
    cfg.planner.step_m = Some(0.1);
    cfg.planner.budget_ms = Some(100.0);
    cfg.planner.sampling_region_m = Some([-2.0, -2.0, 3.0, 3.0]);
    let base = toml::Value::try_from(&cfg).unwrap();
    let consumed = |text: &str| {
        let c = DriveConfig::from_toml(text, path)
            .ok()?
            .resolve(None, &goals)
            .ok()?;
        Some(format!("{:?}", (c.nav_config(&goals), &c.motors, &c.utm)))
    };
    let (ignored, keys) = ignored_keys(&base, &[], consumed);
    assert!(keys > 100, "only {keys} keys");
    assert!(ignored.is_empty(), "accepted and ignored: {ignored:#?}");
}

/// The poses of a TUM file, `[t, x, y, qz, qw]` per line.
fn tum_rows(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            vec![v[0], v[1], v[2], v[6], v[7]]
        })
        .collect()
}

/// Defect 3: `odoless run --record` writes trajectory.tum and truth.tum, and its recording
/// replays with no option to the same trajectory (the recording holds the start pose and the
/// SLAM parameters; the replay started at the origin), with the truth beside it. The start is
/// given in degrees, and `config.toml` holds the one used.
#[test]
fn defect_3_a_recording_replays_to_the_run_with_its_truth_beside_it() {
    let dir = scratch("replay");
    let (rec, run) = recorded_run("scenarios/paper-arena.toml", &dir);
    let replay = dir.join("replay");
    replayed(&rec, &replay);
    for file in ["trajectory.tum", "truth.tum"] {
        let (a, b) = (tum_rows(&run.join(file)), tum_rows(&replay.join(file)));
        assert!(a.len() > 100, "{file}: {} poses", a.len());
        assert_eq!(a.len(), b.len(), "{file}");
        for (i, (p, q)) in a.iter().zip(&b).enumerate() {
            let d = p
                .iter()
                .zip(q)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(d < 2e-9, "{file} line {i}: {p:?} vs {q:?}");
        }
    }
    // The truth starts at the scenario's start pose, heading 90°.
    let truth = tum_rows(&run.join("truth.tum"));
    assert!((truth[0][1] - 1.0).abs() < 1e-6 && (truth[0][2] - 0.2).abs() < 1e-6);
    assert!((2.0 * truth[0][3].atan2(truth[0][4]) - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
    let config: toml::Table =
        toml::from_str(&std::fs::read_to_string(replay.join("config.toml")).unwrap()).unwrap();
    assert_eq!(
        config["start"],
        toml::Value::try_from([1.0, 0.2, 90.0]).unwrap()
    );
    // The start in degrees by hand; the old radian key is refused by name.
    let o = odoless()
        .arg("replay")
        .arg(&rec)
        .args(["--set", "start=[1.0, 0.2, 90.0]", "--out"])
        .arg(dir.join("by-hand"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        std::fs::read_to_string(dir.join("by-hand/trajectory.tum")).unwrap(),
        std::fs::read_to_string(replay.join("trajectory.tum")).unwrap()
    );
    let o = odoless()
        .arg("replay")
        .arg(&rec)
        .args(["--set", "start_pose=[1.0, 0.2, 1.57]", "--out"])
        .arg(dir.join("old-key"))
        .output()
        .unwrap();
    assert!(!o.status.success(), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("start_pose"),
        "{}",
        text(&o)
    );
}

/// Defect 4: output paths are checked before the work and named in the error: a replay into a
/// folder that cannot be created or onto an existing file, an `eval --json` into a folder that
/// cannot exist, a run's JUnit file under a file. A reused folder keeps no stale file of the
/// command's own (a replay of a recording writes no reference.tum: an old one is removed).
#[test]
fn defect_4_outputs_are_checked_before_the_work_and_named() {
    let dir = scratch("outputs");
    let (rec, run) = recorded_run("scenarios/unreachable.toml", &dir);
    let a_file = dir.join("a-file.txt");
    std::fs::write(&a_file, "x").unwrap();
    let fails_naming = |args: &[&std::ffi::OsStr], named: &Path| {
        let o = odoless().args(args).output().unwrap();
        let all = text(&o);
        assert!(!o.status.success(), "{all}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(&named.display().to_string()), "{all}");
        assert!(!err.contains("panicked"), "{all}");
        // Nothing was computed: no result on stdout.
        assert!(o.stdout.is_empty(), "{all}");
    };
    let os = |p: &Path| p.as_os_str().to_owned();
    let under_file = a_file.join("sub");
    fails_naming(
        &[
            "replay".as_ref(),
            os(&rec).as_ref(),
            "--out".as_ref(),
            os(&under_file).as_ref(),
        ],
        &a_file,
    );
    fails_naming(
        &[
            "replay".as_ref(),
            os(&rec).as_ref(),
            "--out".as_ref(),
            os(&a_file).as_ref(),
        ],
        &a_file,
    );
    let traj = run.join("trajectory.tum");
    let json = a_file.join("eval.json");
    fails_naming(
        &[
            "eval".as_ref(),
            os(&traj).as_ref(),
            "--reference".as_ref(),
            os(&run.join("truth.tum")).as_ref(),
            "--json".as_ref(),
            os(&json).as_ref(),
        ],
        &a_file,
    );
    let junit = a_file.join("junit.xml");
    fails_naming(
        &[
            "run".as_ref(),
            "scenarios/unreachable.toml".as_ref(),
            "--junit".as_ref(),
            os(&junit).as_ref(),
            "--out".as_ref(),
            os(&dir.join("run2")).as_ref(),
        ],
        &a_file,
    );
    // A reused folder: the stale files of an earlier command are gone, another's stay.
    let replay = dir.join("replay");
    std::fs::create_dir_all(&replay).unwrap();
    std::fs::write(replay.join("reference.tum"), "0 9 9 0 0 0 0 1\n").unwrap();
    std::fs::write(replay.join("notes.txt"), "mine").unwrap();
    replayed(&rec, &replay);
    assert!(replay.join("trajectory.tum").exists());
    assert!(
        !replay.join("reference.tum").exists(),
        "a stale reference.tum stayed"
    );
    assert!(replay.join("notes.txt").exists());
}

/// Defect 5: one scheme of exit codes. `run` exited 1 both for a failed expectation and for a
/// bad scenario; now 1 is an expectation not met, 2 an input error (a bad scenario, a bad
/// `--set`, a missing file, an unknown option), 3 an output that cannot be written. `--help`
/// lists the codes, on every command.
#[test]
fn defect_5_exit_codes_tell_failure_from_bad_input_from_io() {
    let dir = scratch("exit");
    let code = |args: &[&str]| {
        let o = odoless().args(args).output().unwrap();
        (o.status.code(), text(&o))
    };
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    let (c, all) = code(&["run", "scenarios/unreachable.toml", "--out", out]);
    assert_eq!(c, Some(0), "{all}");
    let (c, all) = code(&[
        "run",
        "scenarios/unreachable.toml",
        "--set",
        "expect.outcome=reached",
        "--out",
        out,
    ]);
    assert_eq!(c, Some(1), "{all}");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "name = \"bad\"\n[world.arena]\nwidth = 2\n").unwrap();
    for args in [
        vec!["run", bad.to_str().unwrap(), "--out", out],
        vec![
            "run",
            "scenarios/unreachable.toml",
            "--set",
            "slam.nonsense=1",
            "--out",
            out,
        ],
        vec!["run", "no/such/scenario.toml"],
        vec!["eval", "no/such/trajectory.tum", "--reference", "x.tum"],
        vec!["replay", "no/such/log.mcap"],
        vec!["run", "--no-such-option", "x.toml"],
    ] {
        let (c, all) = code(&args);
        assert_eq!(c, Some(2), "{args:?}: {all}");
    }
    let a_file = dir.join("a-file");
    std::fs::write(&a_file, "x").unwrap();
    let (c, all) = code(&[
        "run",
        "scenarios/unreachable.toml",
        "--out",
        a_file.to_str().unwrap(),
    ]);
    assert_eq!(c, Some(3), "{all}");
    for args in [
        vec!["--help"],
        vec!["run", "--help"],
        vec!["sim", "drive", "--help"],
    ] {
        let (c, all) = code(&args);
        assert_eq!(c, Some(0), "{all}");
        assert!(
            all.contains("Exit codes: 0 success; 1 an expectation") && all.contains("130"),
            "{args:?}: {all}"
        );
    }
}

/// Defect 6: off a terminal (stderr piped, as in CI) a suite and a sweep print a line per
/// finished scenario or run; they printed nothing until the end.
#[test]
fn defect_6_a_line_per_finished_scenario_off_a_terminal() {
    let dir = scratch("progress");
    let suite = dir.join("suite");
    std::fs::create_dir_all(&suite).unwrap();
    for name in ["a.toml", "b.toml"] {
        std::fs::copy("scenarios/unreachable.toml", suite.join(name)).unwrap();
    }
    let o = odoless()
        .arg("run")
        .arg(&suite)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{}", text(&o));
    assert!(err.contains("[1/2] unreachable: PASS"), "{}", text(&o));
    assert!(err.contains("[2/2] unreachable: PASS"), "{}", text(&o));
    let o = odoless()
        .args([
            "sweep",
            "scenarios/unreachable.toml",
            "--seeds",
            "2",
            "--jobs",
            "1",
            "--out",
        ])
        .arg(dir.join("sweep"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{}", text(&o));
    assert!(err.contains("[1/2] run 0 ("), "{}", text(&o));
    assert!(err.contains("[2/2] run 1 ("), "{}", text(&o));
}

/// Defect 7: the benchmarks' defaults work from any folder (the default scenario is built
/// in; `scenarios/paper-arena.toml: No such file or directory` elsewhere), and `bench planner`
/// takes any map with its sidecar and prints no OMPL figures from another machine.
#[test]
fn defect_7_bench_defaults_do_not_depend_on_the_working_folder() {
    let dir = scratch("bench");
    let o = odoless()
        .current_dir(&dir)
        .args(["bench", "sim", "--scans", "5", "--drive-seconds", "1"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("paper-arena (built in)"),
        "{}",
        text(&o)
    );
    let maps = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/maps");
    if !maps.join("arena_2m.pgm").exists() {
        return;
    }
    // A map copied under another name: no list of known names.
    std::fs::copy(maps.join("arena_2m.pgm"), dir.join("my-room.pgm")).unwrap();
    std::fs::copy(maps.join("arena_2m.json"), dir.join("my-room.json")).unwrap();
    let o = odoless()
        .current_dir(&dir)
        .args(["bench", "planner", "my-room.pgm", "--seeds", "2"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", text(&o));
    assert!(stdout.contains("my-room"), "{}", text(&o));
    assert!(!stdout.contains("OMPL ms"), "{}", text(&o));
    let o = odoless().args(["bench", "planner"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}

/// Defect 6: `bench matcher` was silent for its whole run; on a terminal (a pty that Python's
/// `pty` module opens, since a test's stderr is a pipe) it draws a bar over its matches.
#[test]
fn defect_6_bench_matcher_draws_a_bar_on_a_terminal() {
    let script = "import os, pty, sys\n\
                  status = pty.spawn(sys.argv[1:])\n\
                  sys.exit(os.waitstatus_to_exitcode(status))\n";
    let o = std::process::Command::new("python3")
        .args(["-c", script, env!("CARGO_BIN_EXE_odoless")])
        .args(["bench", "matcher", "--scans", "2"])
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    let terminal = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", text(&o));
    assert!(terminal.contains("bench matcher ["), "{terminal}");
    assert!(terminal.contains("/16 matches"), "{terminal}");
}

/// Defect 8: what cannot be meant is refused with the key named, before any work: a sweep
/// grid of 2⁶⁴ runs (it aborted allocating), wheel speeds that are not numbers and a drive of
/// 30 years (they ran), a negative goal tolerance, a start outside the arena, an arena whose
/// occupancy matrix would take gigabytes.
#[test]
fn defect_8_inputs_that_cannot_be_meant_are_refused() {
    let refused = |args: &[&str], named: &str| {
        let o = odoless().args(args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(named), "{args:?}: {}", text(&o));
    };
    refused(
        &[
            "sweep",
            "scenarios/unreachable.toml",
            "--seeds",
            "18446744073709551615",
            "--shard",
            "1/1000",
        ],
        "at most 1000000",
    );
    let drive = |left: &str, seconds: &str| {
        vec![
            "sim".to_string(),
            "drive".into(),
            "scenarios/paper-arena.toml".into(),
            "--left".into(),
            left.into(),
            "--right".into(),
            "0.1".into(),
            "--seconds".into(),
            seconds.into(),
        ]
    };
    for (left, seconds, named) in [
        ("nan", "1", "--left"),
        ("inf", "1", "--left"),
        ("0.1", "1e9", "--seconds"),
    ] {
        let args = drive(left, seconds);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        refused(&args, named);
    }
    let run = |set: &str| {
        vec![
            "run".to_string(),
            "scenarios/unreachable.toml".into(),
            "--set".into(),
            set.into(),
        ]
    };
    for (set, named) in [
        ("nav.goal_tolerance_m=-0.1", "nav.goal_tolerance_m"),
        ("robot.start=[5.0, 5.0, 0.0]", "robot.start"),
        (
            "world.arena={ width_m = 110.0, height_m = 110.0 }",
            "nav.area_m",
        ),
        ("laser.spec.ares=0", "laser.spec.ares"),
    ] {
        let args = run(set);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        refused(&args, named);
    }
}

/// Defect 9, the small things: "reached all 1 goals"; `sim_time_s` 14.0750000000008; a
/// folder named like a file said only "no scenario files found".
#[test]
fn defect_9_the_small_things() {
    let dir = scratch("small");
    let o = odoless()
        .args(["run", "scenarios/paper-arena.toml", "--json", "--out"])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["message"], "reached the goal");
    let t = report["sim_time_s"].as_f64().unwrap();
    // A scan every 25 ms: the time is a whole number of milliseconds, printed as such.
    let printed = t.to_string();
    let decimals = printed.split_once('.').map_or(0, |(_, d)| d.len());
    assert!(decimals <= 3 && t > 1.0, "sim_time_s printed as {printed}");
    let folder = dir.join("suite.toml");
    std::fs::create_dir_all(&folder).unwrap();
    let o = odoless().arg("run").arg(&folder).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("suite.toml: a folder with no *.toml scenario file in it"),
        "{}",
        text(&o)
    );
}

/// Defect 9: `sim laser --pty` and `sim robot --motors-pty` removed their links only when
/// their clients left, not on Ctrl-C: the links stayed, pointing at a `/dev/pts/N` that
/// another process would reuse. Now Ctrl-C stops them, removes the links and exits 130.
#[test]
fn defect_9_ctrl_c_removes_the_pty_links() {
    use std::io::{BufRead, BufReader};
    let dir = scratch("pty");
    let (laser, motors) = (dir.join("laser"), dir.join("motors"));
    for (args, links) in [
        (
            vec![
                "sim".as_ref(),
                "laser".as_ref(),
                "scenarios/paper-arena.toml".as_ref(),
                "--pty".as_ref(),
                laser.as_os_str(),
            ],
            vec![&laser],
        ),
        (
            vec![
                "sim".as_ref(),
                "robot".as_ref(),
                "scenarios/paper-arena.toml".as_ref(),
                "--pty".as_ref(),
                laser.as_os_str(),
                "--motors-pty".as_ref(),
                motors.as_os_str(),
            ],
            vec![&laser, &motors],
        ),
    ] {
        let mut child = odoless()
            .args(&args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut first = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut first)
            .unwrap();
        for link in &links {
            assert!(
                link.symlink_metadata().is_ok(),
                "{args:?}: no link: {first}"
            );
        }
        let sent = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(sent.success());
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(130), "{args:?}");
        for link in &links {
            assert!(
                link.symlink_metadata().is_err(),
                "{args:?}: {} stayed",
                link.display()
            );
        }
    }
}

/// Defect 9: the defaults `run --help` states are the ones used (it said `out/<scenario
/// name>` where the folder is named by the file's stem), and the README no longer says that
/// `scan --out` "comes with the recording issue".
#[test]
fn defect_9_help_and_readme_say_what_is_done() {
    let o = odoless().args(["run", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", text(&o));
    assert!(help.contains("Default out/<file stem>"), "{help}");
    assert!(!help.contains("scenario name>"), "{help}");
    let readme = std::fs::read_to_string("README.md").unwrap();
    assert!(!readme.contains("comes with the recording issue"));
    assert!(
        readme.contains("sweep merge"),
        "the README does not list `sweep merge`"
    );
}

/// Defect 9: `eval --json` stores the relation sets as an object keyed by the set
/// (`"k=1": {…}`); it stored a list of `[label, object]` pairs.
#[test]
fn defect_9_eval_json_keys_the_relation_sets() {
    let dir = scratch("eval-json");
    let tum = |name: &str, wobble: f64| {
        let lines: String = (0..30)
            .map(|i| {
                let x = i as f64 * 0.1 + if i % 2 == 0 { wobble } else { 0.0 };
                format!("{i}.0 {x} 0 0 0 0 0 1\n")
            })
            .collect();
        let p = dir.join(name);
        std::fs::write(&p, lines).unwrap();
        p
    };
    let (traj, reference) = (tum("traj.tum", 0.01), tum("ref.tum", 0.0));
    let json = dir.join("eval.json");
    let o = odoless()
        .arg("eval")
        .arg(&traj)
        .arg("--reference")
        .arg(&reference)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let sets = v["relations"].as_object().unwrap_or_else(|| panic!("{v}"));
    assert_eq!(sets.keys().collect::<Vec<_>>(), ["k=1", "k=10"], "{v}");
    assert!(sets["k=1"]["relations_used"].as_u64().unwrap() > 0, "{v}");
}

/// The first `n` FLASER lines of freiburg-101 with `bad` malformed lines among them.
fn carmen_with_bad_lines(dir: &Path, n: usize, bad: usize) -> Option<PathBuf> {
    use std::io::Read;
    let log = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/carmen/freiburg-101-corrected.log.gz");
    let mut text = String::new();
    flate2::read::GzDecoder::new(std::fs::File::open(log).ok()?)
        .read_to_string(&mut text)
        .ok()?;
    let mut lines: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("FLASER"))
        .take(n)
        .collect();
    for i in 0..bad {
        lines.insert(1 + 2 * i.min(n - 1), "FLASER 3 1 2");
    }
    let p = dir.join("bad-lines.log");
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
    Some(p)
}

/// Defect 9: a log with many malformed lines prints the first ten warnings and a count of the
/// rest (570 bad lines printed 570 warnings); report.json still lists every one. The reasons
/// of uncertain scans are snake_case as every other key (`Degenerate` was Rust's Debug text).
#[test]
fn defect_9_many_bad_lines_print_a_capped_count_and_reasons_are_snake_case() {
    let dir = scratch("bad-lines");
    let Some(log) = carmen_with_bad_lines(&dir, 40, 30) else {
        return;
    };
    let out = dir.join("replay");
    let o = odoless()
        .arg("replay")
        .arg(&log)
        .args(["--set", "slam.min_constraint_ratio=0.99", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.matches(": skipped: ").count(), 10, "{}", text(&o));
    assert!(
        err.contains("bad-lines.log: 20 more malformed lines skipped (30 in all)"),
        "{}",
        text(&o)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["skipped_lines"].as_array().unwrap().len(), 30);
    let reasons = report["uncertain_by_reason"].as_object().unwrap();
    assert!(reasons.contains_key("degenerate"), "{reasons:?}");
    for k in reasons.keys() {
        assert!(
            k.chars().all(|c| c.is_ascii_lowercase() || c == '_'),
            "{k} in {reasons:?}"
        );
    }
}

/// Defect 9: shards of a sweep merge into one table: `sweep merge` reads their runs.jsonl
/// (files or folders), writes one runs.csv with one header (concatenated CSVs repeated it)
/// and ranks the parameter sets as the whole sweep ranks them. A shard given twice, or a line
/// that is not a run, is refused with the file and line named.
#[test]
fn defect_9_sweep_merge_ranks_the_shards_together() {
    let dir = scratch("merge");
    let sweep = |shard: Option<&str>, out: &str| {
        let mut c = odoless();
        c.args([
            "sweep",
            "scenarios/unreachable.toml",
            "--param",
            "planner.safety_margin_m=0.02,0.03",
            "--seeds",
            "2",
            "--out",
        ])
        .arg(dir.join(out));
        if let Some(s) = shard {
            c.args(["--shard", s]);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", text(&o));
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    // The ranking's rows without the wall time (the only figure that differs from run to
    // run, and which breaks ties in the order): passed, ATE and the parameters.
    let ranking = |stdout: &str| -> Vec<String> {
        let mut rows: Vec<String> = stdout
            .lines()
            .skip_while(|l| !l.trim_start().starts_with("rank"))
            .map(|l| {
                let cols: Vec<&str> = l.split_whitespace().collect();
                let mut kept: Vec<&str> = cols[1..5].to_vec();
                kept.extend(cols.iter().skip(6));
                kept.join(" ")
            })
            .collect();
        rows.sort();
        rows
    };
    let whole = sweep(None, "all");
    sweep(Some("1/2"), "a");
    sweep(Some("2/2"), "b");
    let merged = dir.join("merged");
    let o = odoless()
        .args(["sweep", "merge"])
        .arg(dir.join("a"))
        .arg(dir.join("b/runs.jsonl"))
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("merged 4 runs from 2 files"), "{stdout}");
    assert_eq!(ranking(&stdout), ranking(&whole), "{stdout}\nvs\n{whole}");
    assert!(ranking(&stdout).len() == 3, "{stdout}");
    let csv = std::fs::read_to_string(merged.join("runs.csv")).unwrap();
    assert_eq!(csv.matches("index,scenario").count(), 1, "{csv}");
    let index: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(index, ["0", "1", "2", "3"], "{csv}");
    assert_eq!(
        std::fs::read_to_string(merged.join("runs.jsonl"))
            .unwrap()
            .lines()
            .count(),
        4
    );
    // The same shard twice, and a line that is not a run: input errors naming file and line.
    let refused = |shards: &[PathBuf], named: &str| {
        let o = odoless()
            .args(["sweep", "merge"])
            .args(shards)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(named),
            "{}",
            text(&o)
        );
    };
    refused(&[dir.join("a"), dir.join("a")], "runs.jsonl:1 and again in");
    let bad = dir.join("bad.jsonl");
    std::fs::write(&bad, "{\"index\": 0}\n").unwrap();
    refused(&[bad], "bad.jsonl:1: not a sweep run");
}
