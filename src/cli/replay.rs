//! `odoless replay FILE`: the SLAM run offline on a recorded log ([`crate::logs::replay`]),
//! its outputs checked before the work and written into one folder, the skipped lines
//! warned of (capped), and a summary line.

use crate::logs::replay::{REPLAY_FILES, load_log, replay_into, write_outputs};
use std::path::PathBuf;

/// `odoless replay …`
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// The log: an odoless `.mcap` recording, a ROS 2 bag (`.mcap` with
    /// `sensor_msgs/msg/LaserScan` in CDR), a CARMEN `.log`/`.clf` (optionally `.gz`) or a
    /// BreezySLAM `.dat`.
    pub file: PathBuf,
    /// Output folder. Default `out/replay/<file stem>`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override a configuration key by its dotted path, e.g. `--set slam.resolution_m=0.03`,
    /// `--set reader.no_return_m=80` or `--set start=[1.0,0.2,90]` (the first scan's pose: x m,
    /// y m, heading in degrees; default an odoless recording's own start, else the origin).
    /// See `config.toml` in the output for every key.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Reject the log at its first malformed line instead of skipping the line.
    #[arg(long)]
    pub strict: bool,
    /// ROS 2 bags: the `sensor_msgs/msg/LaserScan` topic (default: the first one found).
    #[arg(long)]
    pub topic: Option<String>,
    /// The live view.
    #[command(flatten)]
    pub live: crate::cli::live::LiveArgs,
    /// With --live: replay at this many times the log's own pace (default 1: as it was
    /// recorded); `max` as fast as it can. Without --live a replay goes as fast as it can.
    #[arg(long, requires = "live", value_parser = crate::cli::live::parse_speed)]
    pub speed: Option<f64>,
}

/// Runs `odoless replay`.
pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let stem = args
        .file
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "log".into());
    let stem = stem.split('.').next().unwrap_or("log").to_string();
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/replay").join(stem));
    let mut bar = crate::progress::Progress::new(
        &args.file.display().to_string(),
        0,
        "{spinner} replay [{bar:40}] {pos}/{len} scans {elapsed_precise} (eta {eta})",
    );
    let mut sets = args.sets.clone();
    if let Some(t) = &args.topic {
        sets.push(format!("reader.ros2_topic={t:?}"));
    }
    let (log, config) = load_log(&args.file, &sets, args.strict)?;
    // Before the SLAM: the folder must take the outputs, and holds none of an earlier replay.
    crate::output::prepare_dir(&dir, &REPLAY_FILES)?;
    let mut view = args.live.start()?;
    // A live replay is paced by the scans' stamps, here in the command line.
    let stamps_s: Vec<f64> = log.records.iter().map(|r| r.scan.stamp_s).collect();
    let mut pacer = crate::cli::live::Pacer::new(view.as_ref().map(|_| args.speed.unwrap_or(1.0)));
    let progress = |i: usize, n: usize| {
        if let Some(t) = stamps_s.get(i.saturating_sub(1)) {
            pacer.wait(*t);
        }
        bar.set_total(n as u64);
        bar.set(i as u64, || format!("{i} of {n} scans"));
    };
    let sink = view
        .as_mut()
        .map(|v| v as &mut dyn crate::logs::sink::RunSink);
    let (replay, config) = replay_into(&args.file, log, config, progress, sink)?;
    crate::cli::live::stop(view);
    bar.finish(String::new());
    for w in crate::logs::skipped_warnings(&args.file, &replay.report.skipped_lines) {
        errln!("{w}");
    }
    write_outputs(&dir, &replay, &config)?;
    let r = &replay.report;
    outln!(
        "{}: {} scans over {:.1} s of log, {:.2} ms per scan (median {:.2}, max {:.1}); fit median {:.3}, min {:.3}; {} uncertain, {} placed by the refined prediction alone, {} by the first window ({} of its answers overruled), {} moved by the last scan's second opinion, {} second places followed ({} kept), {} followed past the window's border, {} placed by a search over every heading ({} searched), {} relocalised, longest uncertain run {}; tracking {}; map {}×{} cells ({:.1}×{:.1} m), {:.1} MiB in {} tiles, SLAM {:.1} MiB with its score grids; written to {}",
        args.file.display(),
        r.scans,
        r.log_duration_s,
        r.time_per_scan_ms.mean,
        r.time_per_scan_ms.median,
        r.time_per_scan_ms.max,
        r.fit.median,
        r.fit.min,
        r.uncertain_scans,
        r.tracked_scans,
        r.first_window_scans,
        r.first_window_overruled_scans,
        r.moved_by_last_scan,
        r.second_places_followed,
        r.second_places_kept,
        r.border_searched_scans,
        r.full_turn_scans,
        r.full_turn_searched_scans,
        r.relocalised_scans,
        r.longest_uncertain_run,
        if r.lost_track { "LOST" } else { "kept" },
        r.map_cells.0,
        r.map_cells.1,
        r.map_size_m.0,
        r.map_size_m.1,
        r.map_memory_mib,
        r.map_tiles,
        r.slam_memory_mib,
        dir.display()
    )?;
    if let Some(lc) = r.loop_closure {
        outln!(
            "loop closure: {} keyframes in {} submaps; {} searches, {} closures accepted, {} of them rejected by the robust loss; {} optimisations ({} failed); map.png: the optimised trajectory in red over the local one in orange, closures in blue (gray: rejected)",
            lc.keyframes,
            lc.submaps,
            lc.searches,
            lc.accepted,
            lc.rejected,
            lc.optimisations,
            lc.failed_optimisations
        )?;
    }
    Ok(())
}
