//! `odoless sim robot`: the whole simulated robot behind the real devices' protocols, so that
//! `odoless drive` runs against it exactly as against the hardware — the laser served as a
//! UTM-30LX over TCP or a pty (`odoless_hw::VirtualUtm`), the motors as a RoboClaw over a pty
//! (`odoless_hw::VirtualRoboClawPty`, which checks every CRC and records every duty).
//!
//! The world runs on its own clock, as the world around a real robot does: a thread advances
//! the simulator one scan period (25 ms) at a time in real time, whether or not a laser client
//! is streaming, each period with the duties the virtual controller is running at (turned
//! back into wheel speeds with the calibration's inverse, `RoboClawParams::wheel_cmd`). So a
//! robot whose laser client paused or left still moves while its motors run. While a client
//! streams, each period is a laser sweep and the virtual UTM-30LX sends the latest one
//! ([`WorldLaser`]); otherwise the physics just advances. When the thread falls behind (a loaded
//! machine) it simulates the periods that really passed, up to [`MAX_CATCH_UP`] at once.
//!
//! Each time the laser's client leaves, one `session end:` line of `key=value` pairs on stdout
//! reports the ground truth (pose, contacts) and what the motors were told, at the end of the
//! session: once the motors have stopped (the stop that follows a lost laser) or their client
//! has closed its link, or [`SESSION_END_MAX`] after the laser left. For people and for the
//! end-to-end tests of `odoless drive`.

use crate::scenario::drive_config::DriveConfig;
use anyhow::Context;
use odoless_hw::virtual_roboclaw::DutySource;
use odoless_hw::{PtyDevice, RoboClawParams, VirtualRoboClawPty, VirtualUtm, serve_pty, serve_tcp};
use odoless_robot::{DeviceError, Drive, Laser, LaserSpec, Pose2, Scan};
use odoless_sim::Sim;
use std::net::TcpListener;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Arguments of `odoless sim robot`.
#[derive(clap::Args, Debug)]
pub struct SimRobotArgs {
    /// Scenario file (TOML): the world and the robot.
    pub scenario: PathBuf,
    /// Serve the laser on this TCP address (port 0 picks a free port, printed on start).
    #[arg(long, conflicts_with = "pty", required_unless_present = "pty")]
    pub tcp: Option<String>,
    /// Serve the laser on a pseudo-terminal symlinked at this path instead.
    #[arg(long)]
    pub pty: Option<PathBuf>,
    /// Serve the RoboClaw on a pseudo-terminal symlinked at this path.
    #[arg(long)]
    pub motors_pty: PathBuf,
    /// The `odoless drive` configuration whose `motors` section (address, channels,
    /// calibration) the virtual controller uses; default: the RoboClaw defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed of the noise; default: the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
}

/// The ground truth after the last period.
#[derive(Clone, Copy, Debug)]
struct Truth {
    pose: Pose2,
    time_s: f64,
    contacts: u64,
}

/// At most this many scan periods are simulated at once (after a long stall of the host).
pub const MAX_CATCH_UP: u32 = 8;

/// A laser client that asked for a scan within this many periods is streaming: the world
/// sweeps the laser each period for it.
const STREAMING_PERIODS: u32 = 4;

/// The longest a scan request waits for the world's next sweep.
const SCAN_WAIT: Duration = Duration::from_secs(2);

/// The longest the `session end:` line waits for the motors to stop after the laser left.
pub const SESSION_END_MAX: Duration = Duration::from_secs(5);

/// The simulated world and what the laser needs from it.
struct World {
    sim: Sim,
    truth: Truth,
    /// The latest sweep: its number and when it was finished.
    latest: Option<(u64, Instant, Scan)>,
    sweeps: u64,
    /// When the laser last asked for a scan.
    wanted: Option<Instant>,
    /// Why the world stopped, if it did.
    failed: Option<String>,
}

/// The world behind a lock, with a signal for each new sweep.
struct SharedWorld {
    world: Mutex<World>,
    swept: Condvar,
    spec: LaserSpec,
}

impl SharedWorld {
    fn lock(&self) -> MutexGuard<'_, World> {
        self.world.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn period(&self) -> Duration {
        Duration::from_secs_f64(self.spec.period_s())
    }

    fn truth(&self) -> Truth {
        self.lock().truth
    }

    /// Advances the world in real time until `stop`: each period the controller's current
    /// duties become the wheel command, then the laser sweeps (a client is streaming) or the
    /// physics just advances.
    fn run(&self, controller: &VirtualRoboClawPty, params: &RoboClawParams, stop: &AtomicBool) {
        let period = self.period();
        let mut next = Instant::now() + period;
        while !stop.load(Ordering::Relaxed) {
            let now = Instant::now();
            if now < next {
                std::thread::sleep((next - now).min(Duration::from_millis(5)));
                continue;
            }
            // The periods that really passed, at most MAX_CATCH_UP; beyond, time is skipped.
            let behind = now.duration_since(next).as_secs_f64() / period.as_secs_f64();
            let periods = (1 + behind as u32).min(MAX_CATCH_UP);
            next += period * periods;
            if next <= now {
                next = now + period;
            }
            let mut w = self.lock();
            let (m1, m2) = controller.current();
            if let Err(e) = w.sim.command(params.wheel_cmd(m1, m2)) {
                w.failed = Some(format!("the simulated robot refused a wheel command: {e}"));
                self.swept.notify_all();
                return;
            }
            let streaming = w
                .wanted
                .is_some_and(|t| now.duration_since(t) < period * STREAMING_PERIODS);
            for i in 0..periods {
                if streaming && i + 1 == periods {
                    match w.sim.next_scan() {
                        Ok(scan) => {
                            w.sweeps += 1;
                            let n = w.sweeps;
                            w.latest = Some((n, Instant::now(), scan));
                        }
                        Err(e) => {
                            w.failed = Some(format!("the simulated laser failed: {e}"));
                            self.swept.notify_all();
                            return;
                        }
                    }
                } else {
                    w.sim.advance(period.as_secs_f64());
                }
            }
            w.truth = Truth {
                pose: w.sim.true_pose(),
                time_s: w.sim.time_s(),
                contacts: w.sim.contacts().events,
            };
            drop(w);
            self.swept.notify_all();
        }
    }
}

/// The world's laser as the virtual UTM-30LX's scan source: each request gets the world's next
/// fresh sweep, never one it had already, never one from before it asked.
pub struct WorldLaser<'a> {
    shared: &'a SharedWorld,
    last: u64,
}

impl Laser for WorldLaser<'_> {
    fn spec(&self) -> &LaserSpec {
        &self.shared.spec
    }

    fn next_scan(&mut self) -> Result<Scan, DeviceError> {
        let asked = Instant::now();
        let fresh_after = asked.checked_sub(self.shared.period()).unwrap_or(asked);
        let mut w = self.shared.lock();
        w.wanted = Some(asked);
        loop {
            if let Some(reason) = &w.failed {
                return Err(DeviceError::Protocol {
                    device: "simulated world".into(),
                    command: "sweep".into(),
                    reason: reason.clone(),
                });
            }
            if let Some((n, at, scan)) = &w.latest
                && *n > self.last
                && *at >= fresh_after
            {
                self.last = *n;
                return Ok(scan.clone());
            }
            let waited = asked.elapsed();
            if waited >= SCAN_WAIT {
                return Err(DeviceError::Timeout {
                    device: "simulated world".into(),
                    what: "a sweep".into(),
                    waited_ms: waited.as_millis() as u64,
                });
            }
            w = self
                .shared
                .swept
                .wait_timeout(w, SCAN_WAIT - waited)
                .map(|(g, _)| g)
                .unwrap_or_else(|p| p.into_inner().0);
        }
    }
}

/// Waits for the end of a laser session: the motors stopped (whoever stopped them) or their
/// client gone, at most [`SESSION_END_MAX`]. The laser leaving first is what a lost laser
/// looks like; the stop follows it.
fn wait_for_session_end(controller: &VirtualRoboClawPty) {
    let left = Instant::now();
    while left.elapsed() < SESSION_END_MAX
        && controller.client_connected()
        && controller.current() != (0, 0)
    {
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The `session end:` line.
fn session_line(truth: &Truth, controller: &VirtualRoboClawPty) -> String {
    let log = controller.log();
    let nonzero = log
        .duties
        .iter()
        .filter(|d| d.source == DutySource::Command && (d.m1, d.m2) != (0, 0))
        .count();
    let (m1, m2) = log.current();
    let source = match log.duties.last().map(|d| d.source) {
        Some(DutySource::Command) => "command",
        Some(DutySource::SerialTimeout) => "serial_timeout",
        None => "none",
    };
    format!(
        "session end: true_x_m={:.4} true_y_m={:.4} true_heading_deg={:.2} sim_time_s={:.3} \
         contacts={} duties={} nonzero_duties={nonzero} last_m1={m1} last_m2={m2} \
         last_source={source} crc_errors={} acked={}",
        truth.pose.x(),
        truth.pose.y(),
        truth.pose.theta().to_degrees(),
        truth.time_s,
        truth.contacts,
        log.duties.len(),
        log.crc_errors,
        log.acked,
    )
}

/// Serves until killed. The first line on stdout says where: `laser on ADDR|PATH, motors on
/// PATH: scenario NAME`.
pub fn run(args: &SimRobotArgs) -> anyhow::Result<std::process::ExitCode> {
    let (scenario, sim) = crate::scenario::load_sim(&args.scenario, args.seed)?;
    let params = match &args.config {
        Some(p) => DriveConfig::from_file(p)?.motors,
        None => RoboClawParams::default(),
    };
    let controller = VirtualRoboClawPty::spawn(params.address, Some(&args.motors_pty))
        .with_context(|| format!("cannot create a pty at {}", args.motors_pty.display()))?;
    let shared = SharedWorld {
        spec: sim.spec().clone(),
        world: Mutex::new(World {
            truth: Truth {
                pose: sim.true_pose(),
                time_s: sim.time_s(),
                contacts: 0,
            },
            sim,
            latest: None,
            sweeps: 0,
            wanted: None,
            failed: None,
        }),
        swept: Condvar::new(),
    };
    let stop = crate::cli::exit::stop_on_ctrl_c()?;
    let stop_world = AtomicBool::new(false);
    std::thread::scope(|scope| {
        scope.spawn(|| shared.run(&controller, &params, &stop_world));
        let served = serve(args, &scenario.name, &shared, &controller, stop);
        stop_world.store(true, Ordering::Relaxed);
        served
    })?;
    // The controller (and its pty's link) goes with this function's end.
    Ok(crate::cli::exit::served_exit_code(stop))
}

/// The laser server, until it ends.
fn serve(
    args: &SimRobotArgs,
    scenario: &str,
    shared: &SharedWorld,
    controller: &VirtualRoboClawPty,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let mut device = VirtualUtm::new(WorldLaser { shared, last: 0 });
    let report = |arrived: bool| {
        if arrived {
            errln!("laser client connected");
        } else {
            wait_for_session_end(controller);
            let t = shared.truth();
            // The server runs until killed: a closed or failing stdout only loses this line.
            let _ = outln!("{}", session_line(&t, controller));
        }
    };
    let end = if let Some(path) = &args.pty {
        let mut pty = PtyDevice::create(Some(path))
            .with_context(|| format!("cannot create a pty at {}", path.display()))?;
        outln!(
            "laser on {}, motors on {}: scenario {scenario}",
            pty.path().display(),
            controller.path().display(),
        )?;
        serve_pty(&mut device, &mut pty, stop, report)?
    } else {
        let addr = args.tcp.as_deref().unwrap_or("127.0.0.1:10940");
        let listener =
            TcpListener::bind(addr).with_context(|| format!("cannot listen on {addr}"))?;
        outln!(
            "laser on {}, motors on {}: scenario {scenario}",
            listener.local_addr()?,
            controller.path().display(),
        )?;
        serve_tcp(&mut device, &listener, stop, |peer| report(peer.is_some()))?
    };
    errln!("{end:?}");
    Ok(())
}
