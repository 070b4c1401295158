//! `odoless run`: one scenario or a whole folder of them, closed loop in the simulator.

use crate::progress::Progress;
use crate::scenario::html::{HtmlCase, write_suite_html};
use crate::scenario::report::{RUN_FILES, RunReport, SuiteCase, junit_xml, write_run};
use crate::scenario::run::load_with_overrides;
use crate::scenario::{Scenario, ScenarioError};
use anyhow::Context;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Arguments of `odoless run`.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// Scenario files or folders of them (every `*.toml` inside, in name order).
    #[arg(required = true)]
    pub scenarios: Vec<PathBuf>,
    /// Output folder: report.json, config.toml (the configuration used), map.png, run.gif
    /// (the run animated), map.pgm + map.yaml, trajectory.tum (the SLAM's estimate) and
    /// truth.tum (the simulator's true poses). With several scenarios, one sub-folder each,
    /// named by the file's stem.
    /// Default out/<file stem>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override a scenario key by its dotted path, e.g. `--set slam.window_linear_m=0.08` or
    /// `--set robot.start=[1.0,0.2,90]` (x m, y m, heading in degrees).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Also write a JUnit XML report (one test case per scenario) to this file.
    #[arg(long)]
    pub junit: Option<PathBuf>,
    /// Also write the suite report for people to this file: one self-contained HTML page
    /// (pictures embedded) with the suite's table and each scenario's map.png, run.gif,
    /// figures and expectations.
    #[arg(long)]
    pub html: Option<PathBuf>,
    /// Record the run (scans, wheel commands, estimated and true poses) to this MCAP file.
    /// One scenario only.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// With --record: write /scan (every scan), /tf and /map as ROS 2 messages in CDR
    /// (sensor_msgs/msg/LaserScan, tf2_msgs/msg/TFMessage, nav_msgs/msg/OccupancyGrid) instead
    /// of Foxglove's JSON, so that `ros2 bag play` publishes them; the lossless topics stay and
    /// the recording replays as any other.
    #[arg(long, requires = "record")]
    pub ros2: bool,
    /// Print the report as JSON instead of the summary (one object per line).
    #[arg(long)]
    pub json: bool,
    /// Scenarios run at once in a suite; default: all cores. Every run is the same as alone
    /// (seeded, no shared state); only its wall time and real-time factor share the machine,
    /// so use `--jobs 1` to time runs one by one.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Do not write run.gif (the animation of the run; it costs a few per cent of a run's
    /// wall time, see README).
    #[arg(long)]
    pub no_gif: bool,
    /// The live view (one scenario only).
    #[command(flatten)]
    pub live: crate::cli::live::LiveArgs,
    /// With --live: run at this many times real time (default 1: real time, so that it can be
    /// watched); `max` as fast as it can. Without --live a run goes as fast as it can.
    #[arg(long, requires = "live", value_parser = crate::cli::live::parse_speed)]
    pub speed: Option<f64>,
}

/// Runs one scenario (read from `file`), writing its outputs into `out`.
pub fn run_one(
    file: &Path,
    scenario: &Scenario,
    out: &Path,
    show_progress: bool,
    record: Option<(&Path, bool)>,
    live: Option<(&mut crate::live::LiveView, f64)>,
    animate: bool,
) -> anyhow::Result<RunReport> {
    let mut progress = if show_progress {
        Progress::new(
            &scenario.name,
            (scenario.time_limit_s * 10.0) as u64,
            "{prefix:>16} [{bar:30}] {msg}",
        )
    } else {
        Progress::hidden()
    };
    // A live run is paced at `speed` × real time here, in the command line, never in the loop.
    let (view, speed) = match live {
        Some((v, speed)) => (Some(v), Some(speed)),
        None => (None, None),
    };
    let mut pacer = crate::cli::live::Pacer::new(speed);
    let mut tick = |t: f64| {
        pacer.wait(t);
        progress.set((t * 10.0) as u64, || format!("{t:.1} s simulated"))
    };
    let mut recorder = match record {
        Some((p, false)) => Some(crate::logs::record::Recorder::create(p)?),
        Some((p, true)) => Some(crate::logs::record::Recorder::create_ros2(p)?),
        None => None,
    };
    let mut sinks = crate::logs::sink::Sinks::new();
    sinks.push_some(recorder.as_mut());
    sinks.push_some(view);
    let sink: Option<&mut dyn crate::logs::sink::RunSink> =
        (!sinks.is_empty()).then_some(&mut sinks);
    let (report, art) =
        crate::scenario::run::run_scenario_with(scenario, file, &mut tick, sink, animate)?;
    drop(sinks);
    if let Some(r) = recorder {
        r.finish()?;
    }
    progress.finish(format!(
        "{} at {:.1} s simulated",
        report.outcome.as_str(),
        report.sim_time_s
    ));
    write_run(out, scenario, &report, &art)?;
    Ok(report)
}

/// Runs the scenarios; prints a summary (or a table for several). Every file is read and
/// checked before the first run: in a suite, a file that cannot run is an errored case in the
/// table and the JUnit report, and the others run. Exit code 0 when every expectation held (or
/// failed as a known failure), 1 when one failed, 2 when a scenario could not run.
pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let files = crate::scenario::scenario_files(&args.scenarios)?;
    if files.is_empty() {
        anyhow::bail!("no scenario files found in {:?}", args.scenarios);
    }
    let progress = !args.json;
    let several = files.len() > 1;
    if several && args.record.is_some() {
        anyhow::bail!("--record records one scenario; {} were given", files.len());
    }
    if several && args.live.live {
        anyhow::bail!("--live serves one scenario; {} were given", files.len());
    }
    let checked: Vec<(&PathBuf, Result<Scenario, ScenarioError>)> =
        if !several && args.junit.is_none() && args.html.is_none() {
            // One file: its error is the command's.
            vec![(&files[0], Ok(load_with_overrides(&files[0], &args.sets)?))]
        } else {
            files
                .iter()
                .map(|f| (f, load_with_overrides(f, &args.sets)))
                .collect()
        };
    let bad: Vec<String> = checked
        .iter()
        .filter_map(|(_, s)| Some(s.as_ref().err()?.to_string()))
        .collect();
    if !bad.is_empty() {
        for e in &bad {
            errln!("error: {e}");
        }
        errln!(
            "{} of {} scenario files cannot run; running the others",
            bad.len(),
            files.len()
        );
    }
    // Before the first run: every output can be written, and no output folder holds the files
    // of an earlier run.
    let out_dir = |file: &Path| {
        let stem = file
            .file_stem()
            .map_or("run".into(), |s| s.to_string_lossy().to_string());
        match (&args.out, several) {
            (Some(d), true) => d.join(&stem),
            (Some(d), false) => d.clone(),
            (None, _) => PathBuf::from("out").join(&stem),
        }
    };
    for (file, scenario) in &checked {
        if scenario.is_ok() {
            crate::output::prepare_dir(&out_dir(file), &RUN_FILES)?;
        }
    }
    for file in args.junit.iter().chain(&args.record).chain(&args.html) {
        crate::output::check_file(file)?;
    }
    use crate::cli::exit;
    // The exit code of the cases that could not run: an input error, or an I/O error (an
    // output that could not be written) when there was one.
    let mut errored = (!bad.is_empty()).then_some(exit::INPUT);
    // For the HTML page: each case's description and output folder.
    let mut pages: Vec<(String, Option<PathBuf>)> = Vec::new();
    let total = checked.len();
    // The runs, in parallel when there are several: each one's line is printed as it ends,
    // the reports below in file order.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(if several { args.jobs.unwrap_or(0) } else { 1 })
        .build()
        .context("cannot start the worker threads")?;
    let parallel = pool.current_num_threads() > 1;
    let finished = AtomicUsize::new(0);
    let done = |what: &str| {
        let k = finished.fetch_add(1, Ordering::Relaxed) + 1;
        Progress::done(format_args!("[{k}/{total}] {what}"));
    };
    // The live view serves one scenario (checked above): behind a lock only to reach the
    // run's thread.
    let view = std::sync::Mutex::new(args.live.start()?);
    let outcomes: Vec<Option<anyhow::Result<RunReport>>> = pool.install(|| {
        checked
            .par_iter()
            .map(|(file, scenario)| {
                let Ok(scenario) = scenario else {
                    done(&format!("{}: ERROR", file.display()));
                    return None;
                };
                // One bar on the terminal at a time: with several runs at once, lines only.
                let bar = progress && !parallel;
                // Locked only when there is a view (one scenario): a lock held by every run
                // would make the suite's runs take turns.
                let mut view = args.live.live.then(|| {
                    view.lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                });
                let live = view
                    .as_mut()
                    .and_then(|v| v.as_mut())
                    .map(|v| (v, args.speed.unwrap_or(1.0)));
                let result = run_one(
                    file,
                    scenario,
                    &out_dir(file),
                    bar,
                    args.record.as_deref().map(|p| (p, args.ros2)),
                    live,
                    !args.no_gif,
                );
                match &result {
                    Ok(report) => done(&format!(
                        "{}: {} — {} in {:.1} s simulated, {:.1} s wall",
                        report.scenario,
                        report.verdict(),
                        report.outcome.as_str(),
                        report.sim_time_s,
                        report.wall_time_s
                    )),
                    Err(_) => done(&format!("{}: ERROR", file.display())),
                }
                Some(result)
            })
            .collect()
    });
    let mut cases = Vec::new();
    for ((file, scenario), outcome) in checked.into_iter().zip(outcomes) {
        let stem = file
            .file_stem()
            .map_or("run".into(), |s| s.to_string_lossy().to_string());
        let errored_case = |message: String| SuiteCase::Errored {
            name: stem.clone(),
            file: file.display().to_string(),
            message,
        };
        let description = scenario
            .as_ref()
            .map_or_else(|_| String::new(), |s| s.description.clone());
        let out = out_dir(file);
        let report = match outcome {
            // Not run: the file did not load.
            None => {
                let message = scenario.err().map_or_else(String::new, |e| e.to_string());
                cases.push(errored_case(message));
                pages.push((String::new(), None));
                continue;
            }
            Some(Ok(r)) => r,
            Some(Err(e)) if several || args.junit.is_some() || args.html.is_some() => {
                let message = crate::cli::error_message(&e);
                errln!("error: {message}");
                errored = errored.max(Some(crate::cli::exit::exit_code_of(&e)));
                cases.push(errored_case(message));
                pages.push((description, None));
                continue;
            }
            Some(Err(e)) => return Err(e),
        };
        if args.json {
            outln!("{}", serde_json::to_string(&report)?)?;
        } else if !several {
            out!("{}", report.summary())?;
            outln!("  wrote {}", out.display())?;
        }
        cases.push(SuiteCase::Ran(Box::new(report)));
        pages.push((description, Some(out)));
    }
    crate::cli::live::stop(
        view.into_inner()
            .unwrap_or_else(std::sync::PoisonError::into_inner),
    );
    if args.json {
        for case in &cases {
            if let SuiteCase::Errored { file, message, .. } = case {
                outln!("{}", serde_json::json!({ "file": file, "error": message }))?;
            }
        }
    } else if several {
        print_table(&cases)?;
    }
    if let Some(j) = &args.junit {
        crate::output::write(j, junit_xml(&cases))?;
    }
    if let Some(page) = &args.html {
        let html_cases: Vec<HtmlCase<'_>> = cases
            .iter()
            .zip(pages)
            .map(|(case, (description, out_dir))| HtmlCase {
                case,
                description,
                out_dir,
            })
            .collect();
        write_suite_html(page, &html_cases)?;
        if !args.json {
            outln!("wrote {}", page.display())?;
        }
    }
    let failed = cases
        .iter()
        .filter_map(SuiteCase::report)
        .any(RunReport::fails_suite);
    Ok(ExitCode::from(match errored {
        Some(code) => code,
        None if failed => exit::NOT_MET,
        None => exit::SUCCESS,
    }))
}

/// The suite table: a row per case, the files that could not run marked ERROR.
pub fn print_table(cases: &[SuiteCase]) -> std::io::Result<()> {
    outln!(
        "{:<18} {:<14} {:<12} {:>6} {:>8} {:>9} {:>6} {:>6} {:>6} {:>7} {:>8}",
        "scenario",
        "verdict",
        "outcome",
        "goals",
        "ATE cm",
        "sim s",
        "coll",
        "struck",
        "movers",
        "replans",
        "RTF"
    )?;
    for case in cases {
        let r = match case {
            SuiteCase::Ran(r) => r,
            SuiteCase::Errored { name, .. } => {
                outln!(
                    "{name:<18} {:<14} {:<12} {:>6} {:>8} {:>9} {:>6} {:>6} {:>6} {:>7} {:>8}",
                    "ERROR",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    "-"
                )?;
                continue;
            }
        };
        outln!(
            "{:<18} {:<14} {:<12} {:>6} {:>8.2} {:>9.1} {:>6} {:>6} {:>6} {:>7} {:>8}",
            r.scenario,
            r.verdict(),
            r.outcome.as_str(),
            format!("{}/{}", r.goals_reached, r.goals_total),
            r.ate_rmse_m * 100.0,
            r.sim_time_s,
            r.collisions,
            r.struck_while_still,
            r.movers_tracked,
            r.replans,
            crate::scenario::report::factor(r.realtime_factor)
        )?;
    }
    outln!(
        "(coll: the robot moved into something; struck: a mover struck it standing still; \
         movers: tracks the loop confirmed, drawn in each map.png)"
    )?;
    for case in cases {
        match case {
            SuiteCase::Ran(r) if !r.passed => out!("{}", r.summary())?,
            SuiteCase::Errored { name, message, .. } => outln!("{name}: ERROR — {message}")?,
            SuiteCase::Ran(_) => {}
        }
    }
    Ok(())
}
