//! `odoless drive`: the closed loop of `nav` on the real robot — the UTM-30LX over SCIP 2.0
//! (`/dev/ttyACM0` or `tcp://HOST:PORT`) as the [`Laser`], the RoboClaw over packet serial as
//! the [`Drive`]. The loop is the very `Navigator` the simulator runs; this module only opens the
//! devices, pairs them into one robot ([`HwRobot`]), reads the configuration file, prints
//! progress and writes the outputs.
//!
//! Safety: the motors stop at the end of every run, on every error (the `Navigator` stops them
//! on its own error paths; any other error drops the RoboClaw driver, whose `Drop` stops them),
//! on Ctrl-C (checked once per scan, so within one scan period or, if the laser went silent,
//! within its read timeout; meanwhile the driver's watchdog stops motors that received no
//! command for `motors.watchdog_ms`). A second Ctrl-C exits at once; the controller's own serial
//! timeout, set by the driver at open, then stops the motors.
//!
//! A lost laser (unplugged, stalled, restarting) stops the motors at once and is reopened with
//! backoff for up to `--reconnect-s` (default 5 s): a line says when it is lost and one when it
//! is back, and the loop drives on; longer, and the run ends with outcome `error`.

use crate::logs::sink::{RunSink, Sinks};
use crate::nav::{NavStats, Navigator, Outcome, Profiler, Stage};
use crate::scenario::drive_config::DriveConfig;
use crate::scenario::report::{StageTimes, draw_map, write_ros_map_of};
use anyhow::Context;
use odoless_hw::{Endpoint, Failure, Reconnect, RoboClaw, UtmLaser, open_serial};
use odoless_robot::nalgebra::Point2;
use odoless_robot::{DeviceError, Drive, Laser, LaserSpec, Pose2, Scan, WheelCmd};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// A progress line once the robot may be moving: a failing stdout must not cut the run short
/// before the motors stop and the outputs are written, so the line is dropped instead (a closed
/// pipe is quiet anyway, see [`crate::stdout`]).
macro_rules! say {
    ($($arg:tt)*) => {{
        let _ = outln!($($arg)*);
    }};
}

/// Default of `--reconnect-s`: short, because the robot stands still while its laser is away
/// (a replugged USB sensor or a restarted stream is back well within it).
pub const DEFAULT_RECONNECT_S: f64 = 5.0;

/// Arguments of `odoless drive`.
#[derive(clap::Args, Debug)]
pub struct DriveArgs {
    /// The laser: a serial device (/dev/ttyACM0) or tcp://HOST:PORT.
    #[arg(long)]
    pub laser: String,
    /// The RoboClaw motor controller: a serial device (/dev/ttyACM1, /dev/ttyS1, a pty).
    #[arg(long)]
    pub motors: PathBuf,
    /// A goal in the map frame, metres; repeat for several, visited in order.
    #[arg(long = "goal", value_name = "X,Y", required = true, value_parser = parse_goal,
          allow_hyphen_values = true)]
    pub goals: Vec<[f64; 2]>,
    /// Configuration (TOML): sections robot, slam, planner, follower, nav, motors, utm.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The robot's start pose in the map frame (overrides robot.start; default 0,0,0).
    #[arg(long, value_name = "X,Y,HEADING_DEG", value_parser = parse_start,
          allow_hyphen_values = true)]
    pub start: Option<[f64; 3]>,
    /// Output folder: report.json, config.toml (the effective configuration), map.png,
    /// map.pgm + map.yaml.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Record the run (scans, wheel commands, estimated poses) to this MCAP file.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// With --record: write /scan (every scan), /tf and /map as ROS 2 messages in CDR
    /// (sensor_msgs/msg/LaserScan, tf2_msgs/msg/TFMessage, nav_msgs/msg/OccupancyGrid) instead
    /// of Foxglove's JSON, so that `ros2 bag play` publishes them; the lossless topics stay and
    /// the recording replays as any other.
    #[arg(long, requires = "record")]
    pub ros2: bool,
    /// Seconds of sensor time between progress lines.
    #[arg(long, default_value_t = 1.0)]
    pub every: f64,
    /// Keep reconnecting a lost laser for up to this many seconds (the motors stopped
    /// meanwhile) before the run ends with an error; 0 ends it at the first failed read.
    #[arg(long, default_value_t = DEFAULT_RECONNECT_S)]
    pub reconnect_s: f64,
    /// The live view (the robot runs at its own pace).
    #[command(flatten)]
    pub live: crate::cli::live::LiveArgs,
}

fn parse_numbers<const N: usize>(s: &str, what: &str) -> Result<[f64; N], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{what} {s:?}: {e}"))?;
    let arr: [f64; N] = v
        .try_into()
        .map_err(|_| format!("{what} {s:?}: expected {N} comma-separated numbers"))?;
    if arr.iter().any(|x| !x.is_finite()) {
        return Err(format!("{what} {s:?}: not finite"));
    }
    Ok(arr)
}

fn parse_goal(s: &str) -> Result<[f64; 2], String> {
    parse_numbers(s, "goal X,Y")
}

fn parse_start(s: &str) -> Result<[f64; 3], String> {
    parse_numbers(s, "start X,Y,HEADING_DEG")
}

/// A laser and a motor driver paired into the one robot the `Navigator` drives. Fields drop in
/// order: the motors (stopped by their `Drop`) before the laser.
pub struct HwRobot<L, D> {
    /// The motor controller.
    pub motors: D,
    /// The laser.
    pub laser: L,
    /// How long a lost laser is waited for.
    pub reconnect: Reconnect,
    /// Set by Ctrl-C: ends the wait for a lost laser.
    pub interrupted: Arc<AtomicBool>,
}

impl<L: Laser, D: Drive> Laser for HwRobot<L, D> {
    fn spec(&self) -> &LaserSpec {
        self.laser.spec()
    }

    /// The next scan; through an outage of the laser, the motors stopped at its start, until
    /// the laser is back (then a line says so) or the outage outlasts the reconnect limit or
    /// Ctrl-C comes (then the last error).
    fn next_scan(&mut self) -> Result<Scan, DeviceError> {
        loop {
            let e = match self.laser.next_scan() {
                Ok(scan) => {
                    if let Some(back) = self.reconnect.succeeded(Instant::now()) {
                        say!(
                            "laser back after {:.1} s ({} failed attempts); driving on",
                            back.lost_for.as_secs_f64(),
                            back.failures
                        );
                    }
                    return Ok(scan);
                }
                Err(e) => e,
            };
            let wait = match self.reconnect.failed(Instant::now()) {
                Failure::Lost { retry_in } => {
                    // Never drive blind: stop before waiting for the laser.
                    let stopped = match self.motors.stop() {
                        Ok(()) => "motors stopped".to_string(),
                        Err(m) => format!("stopping the motors failed: {m}"),
                    };
                    say!(
                        "laser lost: {e}; {stopped}; reconnecting for up to {} s",
                        self.reconnect.give_up_after().as_secs_f64()
                    );
                    retry_in
                }
                Failure::StillLost { retry_in, .. } => retry_in,
                Failure::GiveUp { lost_for, failures } => {
                    say!(
                        "laser lost for {:.1} s ({failures} failed attempts); giving up",
                        lost_for.as_secs_f64()
                    );
                    return Err(e);
                }
            };
            let end = Instant::now() + wait;
            while Instant::now() < end {
                if self.interrupted.load(Ordering::SeqCst) {
                    return Err(e);
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

impl<L, D: Drive> Drive for HwRobot<L, D> {
    fn command(&mut self, cmd: WheelCmd) -> Result<(), DeviceError> {
        self.motors.command(cmd)
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.motors.stop()
    }
}

/// Per-stage wall-clock totals, seconds.
#[derive(Default)]
struct StageClock {
    started: BTreeMap<Stage, Instant>,
    total_s: BTreeMap<Stage, f64>,
}

impl Profiler for StageClock {
    fn begin(&mut self, stage: Stage) {
        self.started.insert(stage, Instant::now());
    }
    fn end(&mut self, stage: Stage) {
        if let Some(t) = self.started.remove(&stage) {
            *self.total_s.entry(stage).or_default() += t.elapsed().as_secs_f64();
        }
    }
}

impl StageClock {
    fn ms_per_scan(&self, scans: u64) -> StageTimes {
        let n = scans.max(1) as f64;
        let ms = |s: Stage| self.total_s.get(&s).copied().unwrap_or(0.0) * 1e3 / n;
        StageTimes {
            scan: ms(Stage::Scan),
            slam: ms(Stage::Slam),
            occupancy: ms(Stage::Occupancy),
            movers: ms(Stage::Movers),
            plan: ms(Stage::Plan),
            follow: ms(Stage::Follow),
        }
    }
}

/// `report.json` of a drive.
#[derive(Clone, Debug, Serialize)]
pub struct DriveReport {
    /// The laser's endpoint.
    pub laser: String,
    /// What the laser said it is (`VV`).
    pub laser_device: String,
    /// The motor controller's device.
    pub motors: String,
    /// How the run ended (`error` also after Ctrl-C: see `interrupted`).
    pub outcome: Outcome,
    /// Why, for people.
    pub message: String,
    /// Whether Ctrl-C ended the run.
    pub interrupted: bool,
    /// The goals, metres.
    pub goals: Vec<[f64; 2]>,
    /// Goals reached.
    pub goals_reached: usize,
    /// Start pose `[x_m, y_m, heading_deg]`.
    pub start: [f64; 3],
    /// Last estimated pose `[x_m, y_m, heading_deg]`.
    pub final_pose: [f64; 3],
    /// Sensor time from the first to the last scan, s.
    pub duration_s: f64,
    /// Wall time of the run, s.
    pub wall_time_s: f64,
    /// Length of the estimated trajectory, m.
    pub path_length_m: f64,
    /// The loop's counters.
    pub stats: NavStats,
    /// Frames the laser driver skipped as corrupt.
    pub laser_corrupt_frames: u64,
    /// Times the laser was reopened.
    pub laser_reopens: u64,
    /// Opening handshakes of the laser that failed on a corrupt or missing reply and were
    /// tried again.
    pub laser_handshake_retries: u64,
    /// Duty packets the controller acknowledged.
    pub motor_packets: u64,
    /// Times the driver's watchdog stopped the motors.
    pub motor_watchdog_stops: u64,
    /// Motor commands that failed.
    pub motor_errors: u64,
    /// Mean wall time per scan of each stage, ms.
    pub stage_ms_per_scan: StageTimes,
}

fn pose_array(p: &Pose2) -> [f64; 3] {
    [p.x(), p.y(), p.theta().to_degrees()]
}

/// Opens the devices, runs the loop to its end (or Ctrl-C), stops the motors, writes the
/// outputs. Exit code ([`crate::cli::exit`]) 0 when every goal was reached, 1 for another
/// outcome of the loop, 3 when a device failed (outcome `error`), 130 after Ctrl-C.
pub fn run(args: &DriveArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        args.every.is_finite() && args.every > 0.0,
        "--every must be positive"
    );
    anyhow::ensure!(
        args.reconnect_s.is_finite() && args.reconnect_s >= 0.0,
        "--reconnect-s must be zero or positive"
    );
    let cfg = match &args.config {
        Some(p) => DriveConfig::from_file(p)?,
        None => DriveConfig::default(),
    };
    let cfg = cfg
        .resolve(args.start, &args.goals)
        .map_err(|m| match &args.config {
            Some(p) => anyhow::anyhow!("{}: {m}", p.display()),
            None => anyhow::anyhow!("{m}"),
        })?;

    // Before the devices open: the outputs can be written, and none of an earlier drive stays.
    if let Some(dir) = &args.out {
        crate::output::prepare_dir(dir, &DRIVE_FILES)?;
    }
    if let Some(file) = &args.record {
        crate::output::check_file(file)?;
    }

    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        ctrlc::set_handler(move || {
            if flag.swap(true, Ordering::SeqCst) {
                errln!(
                    "second Ctrl-C: exiting now (the controller's serial timeout stops the motors)"
                );
                std::process::exit(130);
            }
            errln!("Ctrl-C: stopping the motors");
        })
        .context("cannot install the Ctrl-C handler")?;
    }

    // The motors first, so that they are stopped (and known to answer) before the laser spins.
    let motors_name = args.motors.display().to_string();
    let link = open_serial(&args.motors, cfg.motors.baud_rate)
        .with_context(|| format!("cannot open the motor controller at {motors_name}"))?;
    let motors = RoboClaw::open(link, &motors_name, cfg.motors.clone())
        .with_context(|| format!("the motor controller at {motors_name} does not answer"))?;
    let endpoint = Endpoint::parse(&args.laser);
    let laser = UtmLaser::open(endpoint.clone(), cfg.utm.clone())
        .with_context(|| format!("cannot open the laser at {endpoint}"))?;
    let laser_device = laser
        .session()
        .map(|s| s.identity().summary())
        .unwrap_or_default();
    outln!("laser: {endpoint}: {laser_device}")?;
    outln!(
        "motors: {motors_name}: RoboClaw at 0x{:02x}, watchdog {} ms",
        cfg.motors.address,
        cfg.motors.watchdog_ms
    )?;
    let mut robot = HwRobot {
        motors,
        laser,
        reconnect: Reconnect::new(Duration::from_secs_f64(args.reconnect_s)),
        interrupted: interrupted.clone(),
    };
    let mut nav = Navigator::new(cfg.nav_config(&args.goals), robot.spec().clone())?;
    let start = cfg.robot.start;
    outln!(
        "start: ({:.3}, {:.3}) m, {:.1}°; area {:?} m; {} goal(s)",
        start[0],
        start[1],
        start[2],
        cfg.nav.area_m.unwrap_or_default(),
        args.goals.len()
    )?;

    let mut recorder = match &args.record {
        Some(p) => {
            let mut rec = if args.ros2 {
                crate::logs::record::Recorder::create_ros2(p)?
            } else {
                crate::logs::record::Recorder::create(p)?
            };
            rec.setup(&crate::logs::record::Setup {
                start: cfg.robot.start,
                slam: cfg.slam.clone(),
            })?;
            Some(rec)
        }
        None => None,
    };
    let mut view = args.live.start()?;
    let wall = Instant::now();
    let mut clock = StageClock::default();
    let mut first_stamp: Option<f64> = None;
    let mut last_print: Option<f64> = None;
    let mut reached = 0;
    let was_interrupted;
    let (outcome, message) = loop {
        if interrupted.load(Ordering::SeqCst) {
            was_interrupted = true;
            break (Outcome::Interrupted, "interrupted by Ctrl-C".to_string());
        }
        let mut sinks = Sinks::new();
        sinks.push_some(recorder.as_mut());
        sinks.push_some(view.as_mut());
        let info = if sinks.is_empty() {
            nav.step(&mut robot, &mut clock)
        } else {
            let info = nav.step(
                &mut crate::logs::record::Recording::new(&mut robot, &mut sinks),
                &mut clock,
            );
            let recorded = sinks
                .estimate(info.estimate.stamp_s, &info.estimate.pose)
                .and_then(|()| sinks.map_if_due(info.estimate.stamp_s, nav.slam().map()))
                .and_then(|()| sinks.navigation(info.estimate.stamp_s, &nav));
            if let Err(err) = recorded {
                errln!("error: recording: {err}");
            }
            info
        };
        drop(sinks);
        let e = &info.estimate;
        if info.finished.is_none() || e.valid_points > 0 {
            let t0 = *first_stamp.get_or_insert(e.stamp_s);
            let t = e.stamp_s - t0;
            let goal = args.goals.get(nav.stats().goals_reached);
            if info.planned {
                let path = nav.path().unwrap_or_default();
                let len: f64 = path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
                say!(
                    "t {t:7.2} s  {} path of {} points, {len:.2} m",
                    if info.replanned {
                        "replanned:"
                    } else {
                        "planned:"
                    },
                    path.len()
                );
            }
            if nav.stats().goals_reached > reached {
                reached = nav.stats().goals_reached;
                say!(
                    "t {t:7.2} s  goal {reached}/{} reached at {}",
                    args.goals.len(),
                    e.pose
                );
            }
            if last_print.is_none_or(|p| t - p >= args.every) {
                last_print = Some(t);
                let to_goal = goal.map_or(String::new(), |g| {
                    let d = (Point2::new(g[0], g[1]) - e.pose.position()).norm();
                    format!(
                        "  goal {}/{} ({}, {}) {d:.2} m away",
                        reached + 1,
                        args.goals.len(),
                        g[0],
                        g[1]
                    )
                });
                say!(
                    "t {t:7.2} s  pose {}{}{to_goal}  cmd ({:+.2}, {:+.2}) m/s",
                    e.pose,
                    if e.uncertain { " (uncertain)" } else { "" },
                    info.cmd.left_mps,
                    info.cmd.right_mps
                );
            }
        }
        if let Some(o) = info.finished {
            // Ctrl-C while the laser was away ends the wait with the laser's error.
            was_interrupted = o == Outcome::Error && interrupted.load(Ordering::SeqCst);
            let o = if was_interrupted {
                Outcome::Interrupted
            } else {
                o
            };
            break (o, info.message.unwrap_or_default());
        }
    };
    // Whatever the outcome: the motors stop now (the Navigator has stopped them at its end
    // already; after Ctrl-C this is the stop).
    let stopped = robot.stop();
    if let (Some(mut rec), Some(p)) = (recorder, &args.record) {
        // The map as the drive left it, stamped with its last scan.
        if let Some(last) = nav.slam().trajectory().last()
            && let Err(err) = rec.grid(last.stamp_s, nav.slam().map())
        {
            errln!("error: recording: {err}");
        }
        match rec.finish() {
            Ok(()) => say!("recorded the run to {}", p.display()),
            Err(e) => errln!("error: {e}"),
        }
    }
    if let (Some(v), Some(last)) = (view.as_mut(), nav.slam().trajectory().last()) {
        let _ = v.final_map(last.stamp_s, nav.slam().map());
    }
    crate::cli::live::stop(view);
    say!("outcome: {}: {message}", outcome.as_str());
    if let Err(e) = &stopped {
        errln!("error: stopping the motors: {e}");
    }

    let trajectory: Vec<(f64, Pose2)> = nav
        .slam()
        .trajectory()
        .iter()
        .map(|t| (t.stamp_s, t.pose))
        .collect();
    if let Some(dir) = &args.out {
        let laser_stats = robot.laser.stats();
        let motor_stats = robot.motors.stats();
        let stats = nav.stats().clone();
        let report = DriveReport {
            laser: endpoint.to_string(),
            laser_device,
            motors: motors_name,
            outcome,
            message: message.clone(),
            interrupted: was_interrupted,
            goals: args.goals.clone(),
            goals_reached: stats.goals_reached,
            start,
            final_pose: pose_array(&nav.slam().pose()),
            duration_s: match (trajectory.first(), trajectory.last()) {
                (Some(a), Some(b)) => b.0 - a.0,
                _ => 0.0,
            },
            wall_time_s: wall.elapsed().as_secs_f64(),
            path_length_m: trajectory
                .windows(2)
                .map(|w| w[0].1.distance_m(&w[1].1))
                .sum(),
            stage_ms_per_scan: clock.ms_per_scan(stats.scans),
            stats,
            laser_corrupt_frames: laser_stats.corrupt,
            laser_reopens: laser_stats.reopens,
            laser_handshake_retries: laser_stats.handshake_retries,
            motor_packets: motor_stats.packets,
            motor_watchdog_stops: motor_stats.watchdog_stops,
            motor_errors: motor_stats.errors,
        };
        write_outputs(dir, &cfg, &report, &nav, &trajectory)?;
        say!("wrote {}", dir.display());
    }
    stopped.context("the motors may still be running")?;
    use crate::cli::exit;
    Ok(ExitCode::from(match outcome {
        Outcome::Reached => exit::SUCCESS,
        Outcome::Interrupted => exit::INTERRUPTED,
        // The laser lost for longer than --reconnect-s, a motor command that failed.
        Outcome::Error => exit::IO,
        _ => exit::NOT_MET,
    }))
}

/// What `odoless drive --out` writes.
const DRIVE_FILES: [&str; 5] = [
    "report.json",
    "config.toml",
    "map.png",
    "map.pgm",
    "map.yaml",
];

/// `report.json`, `config.toml`, `map.png`, `map.pgm` + `map.yaml`.
fn write_outputs(
    dir: &Path,
    cfg: &DriveConfig,
    report: &DriveReport,
    nav: &Navigator,
    trajectory: &[(f64, Pose2)],
) -> Result<(), crate::output::OutputError> {
    use crate::output;
    std::fs::create_dir_all(dir).map_err(output::at(dir))?;
    output::write_json(&dir.join("report.json"), report)?;
    output::write_toml(&dir.join("config.toml"), cfg)?;
    let goals: Vec<Point2<f64>> = report
        .goals
        .iter()
        .map(|g| Point2::new(g[0], g[1]))
        .collect();
    // No ground truth on the robot: only the estimated trajectory is drawn.
    let mut figure = draw_map(nav, &[], trajectory, &goals);
    figure.title = format!(
        "drive on {} — {} ({}/{} goals){}",
        report.laser,
        report.outcome.as_str(),
        report.goals_reached,
        report.goals.len(),
        if report.interrupted {
            " — interrupted"
        } else {
            ""
        }
    );
    figure.subtitle = format!(
        "{:.1} s driven ({:.1} s wall) · path {:.2} m · replans {} · laser frames corrupt {}",
        report.duration_s,
        report.wall_time_s,
        report.path_length_m,
        report.stats.replans,
        report.laser_corrupt_frames
    );
    output::save_picture(&figure, &dir.join("map.png"))?;
    write_ros_map_of(dir, nav)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goals_and_start_parse() {
        assert_eq!(parse_goal("1.5,-2").unwrap(), [1.5, -2.0]);
        assert_eq!(parse_start("0, 0.2, 90").unwrap(), [0.0, 0.2, 90.0]);
        assert!(parse_goal("1").unwrap_err().contains("expected 2"));
        assert!(parse_goal("1,x").is_err());
        assert!(parse_goal("1,inf").is_err());
    }
}
