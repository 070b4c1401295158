//! `odoless drive` end to end without hardware: the real drivers (SCIP 2.0 over TCP, RoboClaw
//! packet serial over a pty) against `odoless sim robot`, which serves the simulator as a
//! UTM-30LX and as a RoboClaw at once and moves the simulated robot with the duties that arrive
//! at its virtual controller. So the robot in the simulator is driven only by what came over
//! the motor link, in real time. Timeouts are generous and nothing asserts timing.
//!
//! Issue 16: through a proxy that corrupts the laser's handshake and unplugs it for 10 s, the
//! drive stops the motors, waits, and drives on; the simulated world moves on its own clock;
//! the `session end:` line shows the motors at the end of the session.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::thread;
use std::time::{Duration, Instant};

#[allow(dead_code)]
mod hw_common;
use hw_common::proxy::FaultProxy;

const BIN: &str = env!("CARGO_BIN_EXE_odoless");

/// The loop's parameters for the paper's arena (as in the scenario files), the area the arena.
const ARENA_CONFIG: &str = r#"
time_limit_s = 40.0

[planner]
planner = "rrt_connect"
max_iterations = 5000
robot_radius_m = 0.13
safety_margin_m = 0.03

[nav]
area_m = [0.0, 0.0, 2.0, 2.0]
"#;

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("odoless-hw-drive-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Lines of a child's stdout, read in a thread.
fn line_reader(out: impl Read + Send + 'static) -> Receiver<String> {
    let (tx, rx) = channel();
    thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// `odoless sim robot SCENARIO --tcp 127.0.0.1:0 --motors-pty PATH`, killed on drop.
struct SimRobot {
    child: Child,
    laser: String,
    motors: PathBuf,
    lines: Receiver<String>,
}

impl SimRobot {
    fn start(scenario: &str, dir: &Path) -> Self {
        let motors = dir.join("roboclaw");
        let mut child = Command::new(BIN)
            .args([
                "sim",
                "robot",
                scenario,
                "--tcp",
                "127.0.0.1:0",
                "--motors-pty",
            ])
            .arg(&motors)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("start odoless sim robot");
        let lines = line_reader(child.stdout.take().unwrap());
        let first = lines
            .recv_timeout(Duration::from_secs(30))
            .expect("the first line of odoless sim robot");
        // `laser on 127.0.0.1:PORT, motors on PATH: scenario NAME`
        let laser = first
            .strip_prefix("laser on ")
            .and_then(|r| r.split_once(", motors on "))
            .map(|(a, _)| a.to_string())
            .unwrap_or_else(|| panic!("unexpected first line {first:?}"));
        Self {
            child,
            laser: format!("tcp://{laser}"),
            motors,
            lines,
        }
    }

    /// The `session end:` line printed when the drive's laser client leaves.
    fn session_end(&self) -> Session {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let line = self
                .lines
                .recv_timeout(left)
                .expect("a `session end:` line from odoless sim robot");
            if let Some(kv) = line.strip_prefix("session end: ") {
                return Session(
                    kv.split_whitespace()
                        .filter_map(|p| p.split_once('='))
                        .map(|(k, v)| (k.to_string(), v.to_string()))
                        .collect(),
                    line.clone(),
                );
            }
        }
    }
}

impl Drop for SimRobot {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        // Killed, the server cannot remove its symlink.
        let _ = std::fs::remove_file(&self.motors);
    }
}

/// Ground truth and the motor log at the end of a drive.
struct Session(HashMap<String, String>, String);

impl Session {
    fn get<T: std::str::FromStr>(&self, key: &str) -> T {
        self.0
            .get(key)
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {key} in {}", self.1))
    }

    /// The motors were commanded, every packet was valid, and the host itself stopped them.
    fn assert_stopped_by_the_host(&self) {
        assert_eq!(self.get::<u64>("crc_errors"), 0, "{}", self.1);
        assert!(self.get::<u64>("duties") > 0, "no duty arrived: {}", self.1);
        assert_eq!(
            (self.get::<i64>("last_m1"), self.get::<i64>("last_m2")),
            (0, 0),
            "the motors were left running: {}",
            self.1
        );
        assert_eq!(self.get::<String>("last_source"), "command", "{}", self.1);
    }
}

/// A running `odoless drive`.
struct Drive {
    child: Child,
    lines: Receiver<String>,
    stdout: Vec<String>,
    stderr: thread::JoinHandle<String>,
}

impl Drive {
    fn start(robot: &SimRobot, args: &[&str]) -> Self {
        Self::start_via(&robot.laser, robot, args)
    }

    /// With the laser reached at `laser` (a proxy in front of the robot's).
    fn start_via(laser: &str, robot: &SimRobot, args: &[&str]) -> Self {
        let mut child = Command::new(BIN)
            .args(["drive", "--laser", laser, "--motors"])
            .arg(&robot.motors)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start odoless drive");
        let lines = line_reader(child.stdout.take().unwrap());
        let mut err = child.stderr.take().unwrap();
        let stderr = thread::spawn(move || {
            let mut s = String::new();
            let _ = err.read_to_string(&mut s);
            s
        });
        Self {
            child,
            lines,
            stdout: Vec::new(),
            stderr,
        }
    }

    /// Waits for a stdout line containing `what`.
    fn wait_for_line(&mut self, what: &str) {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    let hit = l.contains(what);
                    self.stdout.push(l);
                    if hit {
                        return;
                    }
                }
                Err(_) => panic!("no line with {what:?}:\n{}", self.stdout.join("\n")),
            }
        }
    }

    /// Waits for the exit (killing it after a generous timeout); stdout and stderr.
    fn finish(mut self) -> (ExitStatus, String, String) {
        let deadline = Instant::now() + Duration::from_secs(120);
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("odoless drive did not finish:\n{}", self.stdout.join("\n"));
            }
            thread::sleep(Duration::from_millis(50));
        };
        self.stdout.extend(self.lines.iter());
        let stderr = self.stderr.join().unwrap_or_default();
        (status, self.stdout.join("\n"), stderr)
    }
}

#[test]
fn drive_reaches_two_goals_through_the_virtual_devices() {
    let dir = scratch("reach");
    let config = dir.join("robot.toml");
    std::fs::write(&config, ARENA_CONFIG).unwrap();
    let out = dir.join("out");
    let robot = SimRobot::start("scenarios/paper-arena.toml", &dir);
    let drive = Drive::start(
        &robot,
        &[
            "--goal",
            "0.75,0.55",
            "--goal",
            "1.25,0.45",
            "--start",
            "1.0,0.2,90",
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let (status, stdout, stderr) = drive.finish();
    let session = robot.session_end();
    assert!(status.success(), "{status}\n{stdout}\n{stderr}");
    assert!(
        stdout.contains("laser: tcp://127.0.0.1:") && stdout.contains("UTM-30LX"),
        "{stdout}"
    );
    for want in [
        "goal 1/2 reached",
        "goal 2/2 reached",
        "outcome: reached: reached all 2 goals",
    ] {
        assert!(stdout.contains(want), "{want:?} missing:\n{stdout}");
    }
    // The simulated robot really went there, moved only by the duties over the motor link.
    session.assert_stopped_by_the_host();
    assert!(session.get::<u64>("nonzero_duties") > 20, "{}", session.1);
    assert_eq!(session.get::<u64>("contacts"), 0, "{}", session.1);
    let (x, y): (f64, f64) = (session.get("true_x_m"), session.get("true_y_m"));
    let off = (x - 1.25).hypot(y - 0.45);
    assert!(
        off < 0.05 + 0.03,
        "true end ({x}, {y}) is {off} m off the goal"
    );

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["outcome"], "reached");
    assert_eq!(report["goals_reached"], 2);
    assert_eq!(report["interrupted"], false);
    assert_eq!(report["laser_corrupt_frames"], 0);
    assert!(report["motor_packets"].as_u64().unwrap() > 20, "{report}");
    let png = std::fs::read(out.join("map.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(out.join("map.pgm").is_file() && out.join("map.yaml").is_file());
    // The effective configuration: --start applied, loadable as a config file again.
    let cfg =
        odoless::scenario::drive_config::DriveConfig::from_file(&out.join("config.toml")).unwrap();
    assert_eq!(cfg.robot.start, [1.0, 0.2, 90.0]);
    assert_eq!(cfg.nav.area_m, Some([0.0, 0.0, 2.0, 2.0]));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn drive_ends_unreachable_without_moving() {
    let dir = scratch("unreachable");
    let config = dir.join("robot.toml");
    std::fs::write(
        &config,
        format!("{ARENA_CONFIG}\n[robot]\nstart = [1.0, 0.2, 90.0]\n"),
    )
    .unwrap();
    let robot = SimRobot::start("scenarios/unreachable.toml", &dir);
    let drive = Drive::start(
        &robot,
        &["--goal", "1.75,1.75", "--config", config.to_str().unwrap()],
    );
    let (status, stdout, stderr) = drive.finish();
    let session = robot.session_end();
    // The outcome was not met: 1.
    assert_eq!(status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("outcome: unreachable: goal is unreachable"),
        "{stdout}\n{stderr}"
    );
    session.assert_stopped_by_the_host();
    let (x, y): (f64, f64) = (session.get("true_x_m"), session.get("true_y_m"));
    assert!(
        (x - 1.0).hypot(y - 0.2) < 0.02,
        "the robot moved to ({x}, {y})"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_stops_the_motors_before_exiting() {
    let dir = scratch("ctrlc");
    let config = dir.join("robot.toml");
    std::fs::write(&config, ARENA_CONFIG).unwrap();
    let robot = SimRobot::start("scenarios/paper-arena.toml", &dir);
    // A goal across the arena: tens of seconds away.
    let mut drive = Drive::start(
        &robot,
        &[
            "--goal",
            "1.0,1.75",
            "--start",
            "1.0,0.2,90",
            "--config",
            config.to_str().unwrap(),
            "--out",
            dir.join("out").to_str().unwrap(),
        ],
    );
    drive.wait_for_line("planned:");
    // Let it drive for a while, then Ctrl-C.
    thread::sleep(Duration::from_millis(1500));
    let sent = Command::new("kill")
        .args(["-INT", &drive.child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let (status, stdout, stderr) = drive.finish();
    let session = robot.session_end();
    assert_eq!(status.code(), Some(130), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("outcome: interrupted: interrupted by Ctrl-C"),
        "{stdout}"
    );
    // Issue 18.5: the report says so too (it said `error`).
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/report.json")).unwrap())
            .unwrap();
    assert_eq!(report["outcome"], "interrupted", "{report}");
    assert_eq!(report["interrupted"], true);
    assert!(session.get::<u64>("nonzero_duties") > 0, "{}", session.1);
    session.assert_stopped_by_the_host();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_laser_is_a_clear_error_with_the_motors_stopped() {
    // The controller in this process, so that its log can be read after the drive exits.
    let controller = odoless_hw::VirtualRoboClawPty::spawn(0x80, None).unwrap();
    let out = Command::new(BIN)
        .args(["drive", "--laser", "tcp://127.0.0.1:1", "--motors"])
        .arg(controller.path())
        .args(["--goal", "1,1"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    // A device error: 3.
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("cannot open the laser at tcp://127.0.0.1:1"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let log = controller.log();
    assert_eq!(log.crc_errors, 0);
    assert_eq!(
        log.serial_timeout, 3,
        "the controller's own backstop is set"
    );
    assert!(!log.duties.is_empty(), "{log:?}");
    assert!(log.duties.iter().all(|d| (d.m1, d.m2) == (0, 0)), "{log:?}");
}

/// The robot's configuration refuses the same impossible mover settings as a scenario.
#[test]
fn a_drive_config_with_an_impossible_mover_horizon_is_an_error() {
    let Err(err) = odoless::scenario::drive_config::DriveConfig::from_toml(
        "[nav]\nmover_evade_horizon_s = 1e9\n",
        Path::new("robot.toml"),
    ) else {
        panic!("a 1e9 s horizon must be refused");
    };
    let msg = err.to_string();
    assert!(
        msg.contains("robot.toml") && msg.contains("nav.mover_evade_horizon_s"),
        "{msg}"
    );
}

/// Issue 16.2, 16.3 and 16.8 for `odoless drive`: a corrupt byte in the laser's first
/// handshake costs a retry; a 10 s unplug mid-drive stops the motors at once, is reported, and
/// the drive goes on to its goals when the laser is back. The `session end:` line of the
/// laser session cut by the unplug shows the motors as the host left them after the laser went
/// away: stopped.
#[test]
fn drive_stops_for_a_10_s_laser_unplug_and_drives_on() {
    let dir = scratch("unplug");
    let config = dir.join("robot.toml");
    std::fs::write(&config, ARENA_CONFIG).unwrap();
    let out = dir.join("out");
    let robot = SimRobot::start("scenarios/paper-arena.toml", &dir);
    let proxy = FaultProxy::tcp(robot.laser.strip_prefix("tcp://").unwrap());
    proxy.corrupt_after(b"TM1\n00P\n", 0);
    let mut drive = Drive::start_via(
        &proxy.at,
        &robot,
        &[
            "--goal",
            "0.75,0.55",
            "--goal",
            "1.25,0.45",
            "--start",
            "1.0,0.2,90",
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--reconnect-s",
            "30",
        ],
    );
    drive.wait_for_line("planned:");
    thread::sleep(Duration::from_millis(1000));
    proxy.unplug(Duration::from_secs(10));
    let cut = robot.session_end();
    let (status, stdout, stderr) = drive.finish();
    let last = robot.session_end();
    assert!(status.success(), "{status}\n{stdout}\n{stderr}");
    assert_eq!(proxy.corrupted(), 1);
    assert!(
        stdout.contains("laser lost: ") && stdout.contains("motors stopped"),
        "{stdout}"
    );
    assert!(stdout.contains("laser back after "), "{stdout}");
    assert!(stdout.contains("goal 2/2 reached"), "{stdout}");
    // The session the unplug cut: the motors had been driven, and the host stopped them.
    assert!(cut.get::<u64>("nonzero_duties") > 0, "{}", cut.1);
    cut.assert_stopped_by_the_host();
    last.assert_stopped_by_the_host();
    let (x, y): (f64, f64) = (last.get("true_x_m"), last.get("true_y_m"));
    let off = (x - 1.25).hypot(y - 0.45);
    assert!(
        off < 0.05 + 0.03,
        "true end ({x}, {y}) is {off} m off the goal"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["laser_handshake_retries"], 1, "{report}");
    assert_eq!(report["laser_reopens"], 1, "{report}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 16.7: the world moves while its motors run, with no laser client at all. Two short
/// laser sessions frame a second of driving through the motor link alone; the `session end:`
/// lines show the robot moved in between.
#[test]
fn the_simulated_world_moves_while_no_laser_client_streams() {
    use odoless_hw::{Endpoint, RoboClaw, RoboClawParams, UtmLaser, UtmParams, open_serial};
    use odoless_robot::{Drive as _, Laser as _, WheelCmd};
    let dir = scratch("world-clock");
    let robot = SimRobot::start("scenarios/paper-arena.toml", &dir);
    let look = || {
        let params = UtmParams {
            tm_samples: 0,
            ..UtmParams::default()
        };
        let mut laser = UtmLaser::open(Endpoint::parse(&robot.laser), params).unwrap();
        laser.next_scan().unwrap();
    };
    look();
    let before = robot.session_end();
    let params = RoboClawParams::default();
    let link = open_serial(&robot.motors, params.baud_rate).unwrap();
    let mut motors = RoboClaw::open(link, "virtual", params).unwrap();
    let until = Instant::now() + Duration::from_millis(1000);
    while Instant::now() < until {
        motors
            .command(WheelCmd {
                left_mps: 0.15,
                right_mps: 0.15,
            })
            .unwrap();
        thread::sleep(Duration::from_millis(50));
    }
    motors.stop().unwrap();
    look();
    let after = robot.session_end();
    let moved = (after.get::<f64>("true_x_m") - before.get::<f64>("true_x_m"))
        .hypot(after.get::<f64>("true_y_m") - before.get::<f64>("true_y_m"));
    assert!(
        moved > 0.05,
        "the robot moved {moved} m:\n{}\n{}",
        before.1,
        after.1
    );
    assert!(
        after.get::<f64>("sim_time_s") > before.get::<f64>("sim_time_s") + 0.5,
        "{}\n{}",
        before.1,
        after.1
    );
    drop(motors);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 16.3 for `odoless drive`: a laser lost for longer than `--reconnect-s` ends the run
/// (outcome `error`, exit 2) with the motors stopped by the host when the laser went away.
#[test]
fn drive_gives_up_on_a_laser_lost_longer_than_reconnect_s() {
    let dir = scratch("giveup");
    let config = dir.join("robot.toml");
    std::fs::write(&config, ARENA_CONFIG).unwrap();
    let robot = SimRobot::start("scenarios/paper-arena.toml", &dir);
    let proxy = FaultProxy::tcp(robot.laser.strip_prefix("tcp://").unwrap());
    // A goal across the arena: tens of seconds away.
    let mut drive = Drive::start_via(
        &proxy.at,
        &robot,
        &[
            "--goal",
            "1.0,1.75",
            "--start",
            "1.0,0.2,90",
            "--config",
            config.to_str().unwrap(),
            "--reconnect-s",
            "1",
        ],
    );
    drive.wait_for_line("planned:");
    thread::sleep(Duration::from_millis(1000));
    proxy.unplug(Duration::from_secs(10));
    let cut = robot.session_end();
    let (status, stdout, stderr) = drive.finish();
    // The laser lost for good: a device error, 3.
    assert_eq!(status.code(), Some(3), "{stdout}\n{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stdout.contains("laser lost: "), "{stdout}");
    assert!(stdout.contains("giving up"), "{stdout}");
    assert!(stdout.contains("outcome: error: laser: "), "{stdout}");
    assert!(cut.get::<u64>("nonzero_duties") > 0, "{}", cut.1);
    cut.assert_stopped_by_the_host();
    let _ = std::fs::remove_dir_all(&dir);
}
