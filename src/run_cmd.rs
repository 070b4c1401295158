//! `odoless run`: one scenario or a whole folder of them, closed loop in the simulator.

use crate::report::{RunReport, junit_xml, write_run};
use crate::run::load_with_overrides;
use anyhow::Context;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `odoless run`.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// Scenario files or folders of them (every `*.toml` inside, in name order).
    #[arg(required = true)]
    pub scenarios: Vec<PathBuf>,
    /// Output folder: report.json, config.toml, map.png, map.pgm/.yaml (one sub-folder per
    /// scenario when several run). Default out/<scenario name>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override a scenario key by its dotted path, e.g. `--set slam.window_linear_m=0.08`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Also write a JUnit XML report (one test case per scenario) to this file.
    #[arg(long)]
    pub junit: Option<PathBuf>,
    /// Record the run (scans, wheel commands, estimated and true poses) to this MCAP file.
    /// One scenario only.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Print the report as JSON instead of the summary (one object per line).
    #[arg(long)]
    pub json: bool,
}

/// Expands folders into their `*.toml` files, sorted.
pub fn scenario_files(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("cannot read {}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "toml"))
                .collect();
            files.sort();
            out.extend(files);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// Runs one scenario file with overrides, writing its outputs into `out`.
pub fn run_one(
    file: &Path,
    sets: &[String],
    out: &Path,
    show_progress: bool,
    record: Option<&Path>,
) -> anyhow::Result<RunReport> {
    let scenario = load_with_overrides(file, sets)?;
    let bar = if show_progress {
        let b = indicatif::ProgressBar::new((scenario.time_limit_s * 10.0) as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("{prefix:>16} [{bar:30}] {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        b.set_prefix(scenario.name.clone());
        Some(b)
    } else {
        None
    };
    let mut tick = |t: f64| {
        if let Some(b) = &bar {
            b.set_position((t * 10.0) as u64);
            b.set_message(format!("{t:.1} s simulated"));
        }
    };
    let mut recorder = match record {
        Some(p) => Some(crate::record::Recorder::create(p)?),
        None => None,
    };
    let (report, art) =
        crate::run::run_scenario_recorded(&scenario, file, &mut tick, recorder.as_mut())?;
    if let Some(r) = recorder {
        r.finish()?;
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    write_run(out, &scenario, &report, &art)
        .with_context(|| format!("cannot write the outputs into {}", out.display()))?;
    Ok(report)
}

/// Runs the scenarios; prints a summary (or a table for several); exits non-zero when an
/// expectation fails that is not a known failure.
pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let files = scenario_files(&args.scenarios)?;
    if files.is_empty() {
        anyhow::bail!("no scenario files found in {:?}", args.scenarios);
    }
    let progress = std::io::stderr().is_terminal() && !args.json;
    let several = files.len() > 1;
    if several && args.record.is_some() {
        anyhow::bail!("--record records one scenario; {} were given", files.len());
    }
    let mut reports = Vec::new();
    for file in &files {
        let stem = file
            .file_stem()
            .map_or("run".into(), |s| s.to_string_lossy().to_string());
        let out = match (&args.out, several) {
            (Some(d), true) => d.join(&stem),
            (Some(d), false) => d.clone(),
            (None, _) => PathBuf::from("out").join(&stem),
        };
        let report = run_one(file, &args.sets, &out, progress, args.record.as_deref())?;
        if args.json {
            outln!("{}", serde_json::to_string(&report)?)?;
        } else if !several {
            out!("{}", report.summary())?;
            outln!("  wrote {}", out.display())?;
        }
        reports.push(report);
    }
    if several && !args.json {
        print_table(&reports)?;
    }
    if let Some(j) = &args.junit {
        std::fs::write(j, junit_xml(&reports))
            .with_context(|| format!("cannot write {}", j.display()))?;
    }
    Ok(if reports.iter().any(RunReport::fails_suite) {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// The suite table.
pub fn print_table(reports: &[RunReport]) -> std::io::Result<()> {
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
    for r in reports {
        outln!(
            "{:<18} {:<14} {:<12} {:>6} {:>8.2} {:>9.1} {:>6} {:>6} {:>6} {:>7} {:>8.0}",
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
            r.realtime_factor
        )?;
    }
    outln!(
        "(coll: the robot moved into something; struck: a mover struck it standing still; \
         movers: tracks the loop confirmed, drawn in each map.png)"
    )?;
    for r in reports.iter().filter(|r| !r.passed) {
        out!("{}", r.summary())?;
    }
    Ok(())
}
