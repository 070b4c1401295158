//! `--live` for `run`, `replay` and `drive`: the options of the live view
//! ([`crate::live::LiveView`]) and the pacing that makes a simulated run or a replay watchable.
//! Pacing belongs here, in the command line, because it reads the wall clock: the loop and
//! the SLAM never do, so a paced run computes exactly what an unpaced one does.

use crate::live::{DEFAULT_PORT, LiveView};
use std::time::{Duration, Instant};

/// The live view's options, shared by the commands that have it.
#[derive(clap::Args, Debug, Clone)]
pub struct LiveArgs {
    /// Serve the run live to Foxglove over WebSocket (Open connection → Foxglove WebSocket →
    /// ws://localhost:8765; layout in foxglove/odoless-layout.json).
    #[arg(long)]
    pub live: bool,
    /// The live view's address to bind.
    #[arg(long, default_value = "127.0.0.1", requires = "live")]
    pub bind: String,
    /// The live view's port; 0 takes any free port (printed on start).
    #[arg(long, default_value_t = DEFAULT_PORT, requires = "live")]
    pub port: u16,
    /// With --live: start only once a client has subscribed, to watch from the first scan.
    #[arg(long, requires = "live")]
    pub wait_for_client: bool,
}

impl LiveArgs {
    /// Starts the server when `--live` was given and says where it listens (on stderr, so that
    /// `--json` output stays clean).
    pub fn start(&self) -> anyhow::Result<Option<LiveView>> {
        if !self.live {
            return Ok(None);
        }
        let view = LiveView::start(&self.bind, self.port)?;
        errln!(
            "live view: ws://{}:{} (Foxglove: Open connection → Foxglove WebSocket)",
            self.bind,
            view.port()
        );
        if self.wait_for_client {
            errln!("live view: waiting for a client to subscribe (Ctrl-C to give up)");
            view.wait_for_subscriber();
        }
        Ok(Some(view))
    }
}

/// How long a live view stays up after its run to let connected clients take what is queued.
pub const LINGER: Duration = Duration::from_millis(300);

/// Stops a live view, first letting connected clients take what is queued.
pub fn stop(view: Option<LiveView>) {
    if let Some(v) = view {
        if v.client_count() > 0 {
            std::thread::sleep(LINGER);
        }
        v.stop();
    }
}

/// Holds a run back to `speed` × real time: [`Pacer::wait`] with each scan's time returns when
/// the wall clock has caught up with it.
pub struct Pacer {
    speed: f64,
    start: Option<(Instant, f64)>,
}

impl Pacer {
    /// A pacer at `speed` × real time; `None` or a non-positive or infinite speed does not
    /// wait at all.
    pub fn new(speed: Option<f64>) -> Self {
        Self {
            speed: speed.filter(|s| s.is_finite() && *s > 0.0).unwrap_or(0.0),
            start: None,
        }
    }

    /// Waits until `t_s` (run time, s) is due at the pacer's speed; the first call sets the
    /// origin.
    pub fn wait(&mut self, t_s: f64) {
        if self.speed <= 0.0 {
            return;
        }
        let (wall0, t0) = *self.start.get_or_insert((Instant::now(), t_s));
        let due = Duration::from_secs_f64(((t_s - t0) / self.speed).max(0.0));
        let elapsed = wall0.elapsed();
        if due > elapsed {
            std::thread::sleep(due - elapsed);
        }
    }
}

/// Reads `--speed`: a positive, finite factor, or `max` (infinite: as fast as it can, with the
/// live view serving it).
pub fn parse_speed(s: &str) -> Result<f64, String> {
    if s.trim() == "max" {
        return Ok(f64::INFINITY);
    }
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|e| format!("--speed {s:?}: {e}"))?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!(
            "--speed {s:?}: must be a positive number (1 = real time) or max"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_must_be_positive_and_finite() {
        assert_eq!(parse_speed("2.5"), Ok(2.5));
        assert!(parse_speed("0").is_err());
        assert!(parse_speed("-1").is_err());
        assert!(parse_speed("inf").is_err());
        assert_eq!(parse_speed("max"), Ok(f64::INFINITY));
        assert!(parse_speed("fast").is_err());
    }

    #[test]
    fn a_pacer_without_speed_does_not_wait() {
        let mut p = Pacer::new(None);
        let t = Instant::now();
        p.wait(0.0);
        p.wait(1000.0);
        assert!(t.elapsed() < Duration::from_secs(1));
    }
}
