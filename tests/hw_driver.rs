//! The project's UTM-30LX driver against `odoless sim laser` over a real pty and over TCP: the
//! scans that come out are the simulator's. And `odoless scan` against the same device, also
//! through a proxy that stalls the stream, corrupts the handshake and unplugs the link (issue
//! 16), over TCP and over a pty.

use odoless_hw::{Endpoint, UtmLaser, UtmParams};
use odoless_robot::{Laser, Scan};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

mod hw_common;
use hw_common::proxy::FaultProxy;
use hw_common::{SCENARIO, VirtualLaser};

fn sim_scans(seed: u64, n: usize) -> Vec<Scan> {
    let (_, mut sim) = odoless::scenario::load_sim(Path::new(SCENARIO), Some(seed)).unwrap();
    (0..n).map(|_| sim.next_scan().unwrap()).collect()
}

fn check(got: &[Scan], want: &[Scan], intensities: bool) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert_eq!(g.first_step, w.first_step, "scan {i}");
        assert_eq!(g.ranges_mm, w.ranges_mm, "scan {i}: ranges");
        if intensities {
            assert_eq!(g.intensities, w.intensities, "scan {i}: intensities");
        }
    }
    for w in got.windows(2) {
        let dt = w[1].stamp_s - w[0].stamp_s;
        assert!(dt > 0.015 && dt < 2.0, "sensor stamps {dt} s apart");
    }
}

#[test]
fn driver_over_the_pty_gets_the_simulator_scans() {
    let link = std::env::temp_dir().join(format!("odoless-hw-driver-{}", std::process::id()));
    let device = VirtualLaser::start(2, &["--pty", link.to_str().unwrap()]);
    assert_eq!(PathBuf::from(&device.at), link);
    let params = UtmParams {
        intensities: true,
        ..UtmParams::default()
    };
    let mut laser = UtmLaser::open(Endpoint::Serial(link.clone()), params).unwrap();
    let got: Vec<Scan> = (0..12).map(|_| laser.next_scan().unwrap()).collect();
    check(&got, &sim_scans(2, 12), true);
    assert_eq!(laser.stats().corrupt, 0);
    drop(laser);
    drop(device);
    // Killed, the server cannot remove its symlink; the test does.
    let _ = std::fs::remove_file(&link);
}

#[test]
fn driver_over_tcp_gets_the_simulator_scans() {
    let device = VirtualLaser::start(4, &["--tcp", "127.0.0.1:0"]);
    let ep = Endpoint::parse(&format!("tcp://{}", device.at));
    let mut laser = UtmLaser::open(ep, UtmParams::default()).unwrap();
    assert_eq!(laser.spec(), &odoless_robot::LaserSpec::utm_30lx());
    let got: Vec<Scan> = (0..12).map(|_| laser.next_scan().unwrap()).collect();
    check(&got, &sim_scans(4, 12), false);
    assert!(got.iter().all(|s| s.intensities.is_none()));
}

#[test]
fn odoless_scan_prints_identity_and_statistics() {
    let device = VirtualLaser::start(1, &["--tcp", "127.0.0.1:0"]);
    let out = Command::new(env!("CARGO_BIN_EXE_odoless"))
        .args([
            "scan",
            "--laser",
            &format!("tcp://{}", device.at),
            "--count",
            "20",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("device: SOKUIKI Sensor TOP-URG UTM-30LX (firmware P.1.05"),
        "{stdout}"
    );
    assert!(
        stdout.contains("model UTM-30LX: steps 0..1080 (front 540)"),
        "{stdout}"
    );
    let total = stdout
        .lines()
        .find(|l| l.starts_with("total: 20 scans in"))
        .unwrap_or_else(|| panic!("{stdout}"));
    // The paper arena is 2 m × 2 m: every range is short.
    let max: u32 = total
        .rsplit(".. ")
        .next()
        .and_then(|r| r.trim_end_matches(" mm").parse().ok())
        .unwrap_or_else(|| panic!("{total}"));
    assert!(max < 3000, "{total}");
    assert!(
        stdout.contains("frames skipped as corrupt: 0, reopens: 0"),
        "{stdout}"
    );
}

#[test]
fn odoless_scan_names_a_missing_device() {
    let out = Command::new(env!("CARGO_BIN_EXE_odoless"))
        .args(["scan", "--laser", "/nonexistent/ttyACM7", "--count", "1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/ttyACM7"), "{err}");
}

/// `odoless scan --laser AT ARGS…` as a child: stdout lines as they come, stderr at the end.
struct ScanRun {
    child: std::process::Child,
    lines: std::sync::mpsc::Receiver<String>,
    stdout: Vec<String>,
    stderr: std::thread::JoinHandle<String>,
}

impl ScanRun {
    fn start(at: &str, args: &[&str]) -> Self {
        use std::io::{BufRead, BufReader, Read};
        let mut child = Command::new(env!("CARGO_BIN_EXE_odoless"))
            .args(["scan", "--laser", at])
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("start odoless scan");
        let out = child.stdout.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut err = child.stderr.take().unwrap();
        let stderr = std::thread::spawn(move || {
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

    /// Waits (generously) for a stdout line containing `what`.
    fn wait_for(&mut self, what: &str) {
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

    /// Waits for the exit (killing it after a generous timeout): status, stdout, stderr.
    fn finish(mut self) -> (std::process::ExitStatus, String, String) {
        let deadline = Instant::now() + Duration::from_secs(120);
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("odoless scan did not finish:\n{}", self.stdout.join("\n"));
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        self.stdout.extend(self.lines.iter());
        let stderr = self.stderr.join().unwrap_or_default();
        (status, self.stdout.join("\n"), stderr)
    }
}

/// Asserts a successful `odoless scan --count n` that lost the laser once and got it back.
fn assert_rode_out_an_outage(run: (std::process::ExitStatus, String, String), n: u64) {
    let (status, stdout, stderr) = run;
    assert!(status.success(), "{status}\n{stdout}\n{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(
        stdout.matches("laser lost: ").count(),
        1,
        "one outage:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("laser back after "), "{stdout}\n{stderr}");
    assert!(
        stdout.contains(&format!("total: {n} scans in")),
        "{stdout}\n{stderr}"
    );
}

fn pty_link(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("odoless-proxy-{tag}-{}", std::process::id()))
}

/// Issue 16.1: a stream that goes quiet for 1.5 s while its blocks are still on their way
/// (held by the proxy, none lost) restarts; the stale `99` blocks of the old `MD`, which
/// carry the new `MD`'s echo, are not taken for its reply.
fn stall_case(proxy: &FaultProxy) {
    let mut scan = ScanRun::start(&proxy.at, &["--count", "160"]);
    scan.wait_for("scans in");
    proxy.stall(Duration::from_millis(1500));
    let run = scan.finish();
    // The symptom of the bug: a data block taken for the reply to the restarting MD.
    assert!(!run.2.contains("status 99"), "{}\n{}", run.1, run.2);
    assert_rode_out_an_outage(run, 160);
}

#[test]
fn scan_restarts_the_stream_after_a_stall_over_tcp() {
    let device = VirtualLaser::start(21, &["--tcp", "127.0.0.1:0"]);
    let proxy = FaultProxy::tcp(&device.at);
    stall_case(&proxy);
}

#[test]
fn scan_restarts_the_stream_after_a_stall_over_a_pty() {
    let device = VirtualLaser::start(22, &["--tcp", "127.0.0.1:0"]);
    let link = pty_link("stall");
    let proxy = FaultProxy::pty(&device.at, &link);
    stall_case(&proxy);
}

/// Issue 16.2: one corrupt byte in the opening handshake costs a retry, not the start.
fn corrupt_handshake_case(proxy: &FaultProxy, pattern: &[u8], offset: usize) {
    proxy.corrupt_after(pattern, offset);
    let scan = ScanRun::start(&proxy.at, &["--count", "20"]);
    let (status, stdout, stderr) = scan.finish();
    assert!(status.success(), "{status}\n{stdout}\n{stderr}");
    assert_eq!(proxy.corrupted(), 1, "the byte was corrupted");
    assert!(
        stdout.contains("handshake retries: 1"),
        "{stdout}\n{stderr}"
    );
    assert!(stdout.contains("total: 20 scans in"), "{stdout}\n{stderr}");
    assert!(stdout.contains("device: SOKUIKI Sensor TOP-URG UTM-30LX"));
}

#[test]
fn a_corrupt_tm1_reply_over_tcp_costs_a_handshake_retry() {
    let device = VirtualLaser::start(23, &["--tcp", "127.0.0.1:0"]);
    let proxy = FaultProxy::tcp(&device.at);
    // The first character of the first TM1 timestamp.
    corrupt_handshake_case(&proxy, b"TM1\n00P\n", 0);
}

#[test]
fn a_corrupt_ii_reply_over_a_pty_costs_a_handshake_retry() {
    let device = VirtualLaser::start(24, &["--tcp", "127.0.0.1:0"]);
    let link = pty_link("corrupt");
    let proxy = FaultProxy::pty(&device.at, &link);
    // Inside II's MODL line.
    corrupt_handshake_case(&proxy, b"II\n00P\n", 3);
}

/// Issue 16.3: an unplug longer than the old 4.5 s of retries; the scan goes on afterwards.
fn unplug_case(proxy: &FaultProxy) {
    let mut scan = ScanRun::start(&proxy.at, &["--count", "200"]);
    scan.wait_for("scans in");
    proxy.unplug(Duration::from_secs(10));
    let run = scan.finish();
    assert!(run.1.contains("reopens: 1,"), "{}\n{}", run.1, run.2);
    assert_eq!(proxy.unplugs(), 1);
    assert_rode_out_an_outage(run, 200);
}

#[test]
fn scan_reconnects_after_a_10_s_unplug_over_tcp() {
    let device = VirtualLaser::start(25, &["--tcp", "127.0.0.1:0"]);
    let proxy = FaultProxy::tcp(&device.at);
    unplug_case(&proxy);
}

#[test]
fn scan_reconnects_after_a_10_s_unplug_over_a_pty() {
    let device = VirtualLaser::start(26, &["--tcp", "127.0.0.1:0"]);
    let link = pty_link("unplug");
    let proxy = FaultProxy::pty(&device.at, &link);
    unplug_case(&proxy);
}

/// Issue 16.3 and 16.4: past `--reconnect-s` the scan gives up (exit 3, a device error, since
/// issue 18.5), after its summary.
#[test]
fn scan_gives_up_after_reconnect_s_and_still_prints_its_summary() {
    let device = VirtualLaser::start(27, &["--tcp", "127.0.0.1:0"]);
    let proxy = FaultProxy::tcp(&device.at);
    let mut scan = ScanRun::start(&proxy.at, &["--reconnect-s", "1"]);
    scan.wait_for("scans in");
    proxy.unplug(Duration::from_secs(10));
    let (status, stdout, stderr) = scan.finish();
    assert_eq!(status.code(), Some(3), "{stdout}\n{stderr}");
    assert!(stdout.contains("laser lost: "), "{stdout}");
    assert!(stderr.contains("giving up"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stdout.contains("total: "), "{stdout}");
    assert!(stdout.contains("frames skipped as corrupt: "), "{stdout}");
}

/// Issue 16.4: Ctrl-C ends the scan with its summary, exit code 130.
#[test]
fn scan_prints_its_summary_on_ctrl_c() {
    let device = VirtualLaser::start(28, &["--tcp", "127.0.0.1:0"]);
    let mut scan = ScanRun::start(&format!("tcp://{}", device.at), &[]);
    scan.wait_for("scans in");
    let sent = Command::new("kill")
        .args(["-INT", &scan.child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let (status, stdout, stderr) = scan.finish();
    assert_eq!(status.code(), Some(130), "{stdout}\n{stderr}");
    let total = stdout
        .lines()
        .find(|l| l.starts_with("total: "))
        .unwrap_or_else(|| panic!("no summary:\n{stdout}\n{stderr}"));
    let n: u64 = total
        .strip_prefix("total: ")
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{total}"));
    assert!(n > 0, "{total}");
    assert!(
        stdout.contains("frames skipped as corrupt: 0, reopens: 0"),
        "{stdout}"
    );
    assert!(stdout.contains("interrupted by Ctrl-C"), "{stdout}");
}
