//! `odoless scan --laser DEV`: the real laser (or a virtual one) from the command line — device
//! identity, then live statistics: scan rate, valid beams, nearest and farthest range.
//! `--out FILE` records the scans (with the laser spec) to MCAP, see `logs/record.rs`.
//!
//! The link may go away (unplugged, a stalled stream, a sensor that restarts): a line says so,
//! the driver reopens it with backoff for up to `--reconnect-s`, and a line says when it is
//! back. The summary (scans, corrupt frames, reopens) is printed on every exit: `--count`,
//! Ctrl-C, a closed stdout, or giving up.

use anyhow::Context;
use odoless_hw::{Endpoint, Failure, Reconnect, UtmLaser, UtmParams};
use odoless_robot::Laser;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Default of `--reconnect-s`: an hour, so that an unattended recording survives an unplug.
pub const DEFAULT_RECONNECT_S: f64 = 3600.0;

/// Arguments of `odoless scan`.
#[derive(clap::Args, Debug)]
pub struct ScanArgs {
    /// The laser: a serial device (/dev/ttyACM0) or tcp://HOST:PORT.
    #[arg(long)]
    pub laser: String,
    /// Stop after this many scans (default: run until interrupted, or until the reader of
    /// stdout closes it).
    #[arg(long)]
    pub count: Option<u64>,
    /// Stream distances and intensities (ME) instead of distances only (MD).
    #[arg(long)]
    pub intensities: bool,
    /// Seconds between statistics lines.
    #[arg(long, default_value_t = 1.0)]
    pub every: f64,
    /// Record the scans (with the laser spec) to this MCAP file; `odoless replay` reads it.
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
    /// With --out: record the scans also as ROS 2 `sensor_msgs/msg/LaserScan` on /scan (CDR),
    /// so that `ros2 bag play` publishes them.
    #[arg(long, requires = "out")]
    pub ros2: bool,
    /// Keep reconnecting a lost laser for up to this many seconds (with backoff, at most 2 s
    /// between attempts) before giving up; 0 gives up at the first failed read.
    #[arg(long, default_value_t = DEFAULT_RECONNECT_S)]
    pub reconnect_s: f64,
}

/// Statistics over a window of scans.
#[derive(Debug, Default)]
struct Window {
    scans: u64,
    valid: u64,
    beams: u64,
    min_mm: Option<u32>,
    max_mm: Option<u32>,
}

impl Window {
    fn add(&mut self, ranges: &[u32], dmin: u32, dmax: u32) {
        self.scans += 1;
        self.beams += ranges.len() as u64;
        for &r in ranges.iter().filter(|&&r| r >= dmin && r <= dmax) {
            self.valid += 1;
            self.min_mm = Some(self.min_mm.map_or(r, |m| m.min(r)));
            self.max_mm = Some(self.max_mm.map_or(r, |m| m.max(r)));
        }
    }

    fn line(&self, seconds: f64) -> String {
        let mm = |v: Option<u32>| v.map_or("-".to_string(), |v| format!("{v} mm"));
        format!(
            "{} scans in {seconds:.2} s = {:.1} Hz; valid beams {:.1} % ({:.0} per scan); range {} .. {}",
            self.scans,
            self.scans as f64 / seconds.max(1e-9),
            100.0 * self.valid as f64 / self.beams.max(1) as f64,
            self.valid as f64 / self.scans.max(1) as f64,
            mm(self.min_mm),
            mm(self.max_mm),
        )
    }
}

/// Sleeps `d` in short slices; returns early once `stop` is set.
fn sleep_unless(stop: &AtomicBool, d: Duration) {
    let end = Instant::now() + d;
    while !stop.load(Ordering::SeqCst) {
        let now = Instant::now();
        if now >= end {
            break;
        }
        std::thread::sleep((end - now).min(Duration::from_millis(50)));
    }
}

/// Opens the laser, prints what it is, then statistics until `--count` scans, Ctrl-C or a
/// closed stdout. Exit code 0, 130 after Ctrl-C; a device error (3) when the laser cannot be
/// opened or stays lost longer than `--reconnect-s`, after the summary.
pub fn run(args: &ScanArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        args.every.is_finite() && args.every > 0.0,
        "--every must be positive"
    );
    anyhow::ensure!(
        args.reconnect_s.is_finite() && args.reconnect_s >= 0.0,
        "--reconnect-s must be zero or positive"
    );
    if let Some(file) = &args.out {
        crate::output::check_file(file)?;
    }
    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        ctrlc::set_handler(move || {
            if flag.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
        })
        .context("cannot install the Ctrl-C handler")?;
    }
    let endpoint = Endpoint::parse(&args.laser);
    let params = UtmParams {
        intensities: args.intensities,
        ..UtmParams::default()
    };
    let mut laser = UtmLaser::open(endpoint.clone(), params)
        .with_context(|| format!("cannot open the laser at {endpoint}"))?;
    if let Some(s) = laser.session() {
        outln!("device: {}", s.identity().summary())?;
        let spec = s.spec();
        outln!(
            "model {}: steps {}..{} (front {}), {} per turn, {}..{} mm, {} rpm",
            spec.model,
            spec.amin,
            spec.amax,
            spec.afrt,
            spec.ares,
            spec.dmin_mm,
            spec.dmax_mm,
            spec.scan_rpm
        )?;
        if let Some(stat) = s.identity().get("STAT") {
            outln!("status: {stat}")?;
        }
        if let Some(c) = s.clock_sync() {
            outln!(
                "clock: host − sensor = {:.3} s (± {:.0} µs, half the best TM1 round trip)",
                c.offset_s,
                c.uncertainty_s * 1e6
            )?;
        }
    }
    let spec = laser.spec().clone();
    let mut recorder = match &args.out {
        Some(p) if args.ros2 => Some(crate::logs::record::Recorder::create_ros2(p)?),
        Some(p) => Some(crate::logs::record::Recorder::create(p)?),
        None => None,
    };
    let start = Instant::now();
    let mut total = Window::default();
    let ended = stream(
        args,
        &mut laser,
        &spec,
        &mut recorder,
        &mut total,
        &interrupted,
    );
    // The summary on every exit, the recording closed properly.
    let st = laser.stats();
    outln!("total: {}", total.line(start.elapsed().as_secs_f64()))?;
    if let (Some(r), Some(p)) = (recorder, &args.out) {
        r.finish()?;
        outln!("recorded {} scans to {}", total.scans, p.display())?;
    }
    outln!(
        "frames skipped as corrupt: {}, reopens: {}, handshake retries: {}",
        st.corrupt,
        st.reopens,
        st.handshake_retries
    )?;
    ended?;
    Ok(if interrupted.load(Ordering::SeqCst) {
        outln!("interrupted by Ctrl-C")?;
        ExitCode::from(crate::cli::exit::INTERRUPTED)
    } else {
        ExitCode::SUCCESS
    })
}

/// The scan loop: statistics each `--every` seconds, reconnecting through outages. Returns
/// at `--count`, Ctrl-C or a closed stdout; an error when the laser stayed lost too long or the
/// recording failed.
fn stream<C: odoless_hw::Connect>(
    args: &ScanArgs,
    laser: &mut UtmLaser<C>,
    spec: &odoless_robot::LaserSpec,
    recorder: &mut Option<crate::logs::record::Recorder>,
    total: &mut Window,
    interrupted: &AtomicBool,
) -> anyhow::Result<()> {
    let mut window = Window::default();
    let mut window_start = Instant::now();
    let every = Duration::from_secs_f64(args.every);
    let mut reconnect = Reconnect::new(Duration::from_secs_f64(args.reconnect_s));
    let mut last_error = String::new();
    while args.count.is_none_or(|n| total.scans < n) {
        if interrupted.load(Ordering::SeqCst) {
            break;
        }
        match laser.next_scan() {
            Ok(scan) => {
                if let Some(back) = reconnect.succeeded(Instant::now()) {
                    outln!(
                        "laser back after {:.1} s ({} failed attempts, {} reopens so far)",
                        back.lost_for.as_secs_f64(),
                        back.failures,
                        laser.stats().reopens
                    )?;
                    last_error.clear();
                }
                window.add(&scan.ranges_mm, spec.dmin_mm, spec.dmax_mm);
                total.add(&scan.ranges_mm, spec.dmin_mm, spec.dmax_mm);
                if let Some(r) = recorder.as_mut() {
                    r.scan(spec, &scan)?;
                }
            }
            Err(e) => {
                let message = e.to_string();
                let wait = match reconnect.failed(Instant::now()) {
                    Failure::Lost { retry_in } => {
                        outln!(
                            "laser lost: {message}; reconnecting for up to {} s",
                            reconnect.give_up_after().as_secs_f64()
                        )?;
                        retry_in
                    }
                    Failure::StillLost { retry_in, .. } => {
                        // Each new reason once, not once per attempt.
                        if message != last_error {
                            errln!("error: {message}");
                        }
                        retry_in
                    }
                    Failure::GiveUp { lost_for, failures } => {
                        // The device's error, so that the exit code is a device error's.
                        return Err(anyhow::Error::new(e).context(format!(
                            "the laser was lost for {:.1} s ({failures} failed attempts, \
                             --reconnect-s {}); giving up",
                            lost_for.as_secs_f64(),
                            args.reconnect_s
                        )));
                    }
                };
                last_error = message;
                sleep_unless(interrupted, wait);
            }
        }
        if window_start.elapsed() >= every {
            outln!("{}", window.line(window_start.elapsed().as_secs_f64()))?;
            window = Window::default();
            window_start = Instant::now();
            if crate::stdout::closed() {
                // `odoless scan … | head`: the reader has what it wanted; end as if at
                // `--count`, with the recording closed properly.
                break;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_counts_only_distances() {
        let mut w = Window::default();
        w.add(&[1, 23, 500, 60001, 4], 23, 60000);
        assert_eq!((w.valid, w.beams), (2, 5));
        assert_eq!((w.min_mm, w.max_mm), (Some(23), Some(500)));
        assert!(
            w.line(0.5)
                .starts_with("1 scans in 0.50 s = 2.0 Hz; valid beams 40.0 %")
        );
    }
}
