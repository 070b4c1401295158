//! How long a command keeps trying to get its laser back, and how often: the policy behind
//! `odoless scan` and `odoless drive` riding out an unplug, a stall or a restart of the sensor.
//!
//! [`Reconnect`] does no I/O and keeps no clock of its own: the caller reports each failed and
//! each good read with the time it happened, and is told whether this failure began an outage
//! (say so: a line when the link is lost), how long to wait before the next attempt
//! (exponential backoff, so a sensor that is away for an hour is not hammered), whether to give
//! up (the outage lasted longer than the user allowed), and, on the first good read, how long
//! the outage was (a line when the link is back). The attempts themselves are the driver's
//! ([`crate::UtmLaser`] reopens the device on the next call after a disconnect).

use std::time::{Duration, Instant};

/// First wait after a failure, ms: a stalled stream usually resumes within a few scan periods.
pub const FIRST_RETRY_MS: u64 = 100;
/// Longest wait between attempts, ms: a replugged sensor is found within this much.
pub const MAX_RETRY_MS: u64 = 2000;

/// What to do after a failed read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Failure {
    /// The link was good until now: an outage begins. Wait `retry_in`, then try again.
    Lost {
        /// Wait before the next attempt.
        retry_in: Duration,
    },
    /// The outage goes on: wait `retry_in`, then try again.
    StillLost {
        /// Wait before the next attempt.
        retry_in: Duration,
        /// Failed attempts in this outage so far, this one included.
        failures: u32,
    },
    /// The outage has lasted longer than allowed: stop.
    GiveUp {
        /// How long the link has been lost.
        lost_for: Duration,
        /// Failed attempts in this outage, this one included.
        failures: u32,
    },
}

/// The link came back after an outage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Recovered {
    /// From the first failure to the first good read.
    pub lost_for: Duration,
    /// Failed attempts during the outage.
    pub failures: u32,
}

#[derive(Clone, Copy, Debug)]
struct Outage {
    since: Instant,
    failures: u32,
    next_wait: Duration,
}

/// The reconnect policy of one command: keep trying for up to `give_up_after`, waiting
/// [`FIRST_RETRY_MS`] after the first failure and twice as long after each further one, at most
/// [`MAX_RETRY_MS`].
#[derive(Clone, Debug)]
pub struct Reconnect {
    give_up_after: Duration,
    outage: Option<Outage>,
}

impl Reconnect {
    /// A policy that gives up when an outage has lasted `give_up_after` (zero: at the first
    /// failure).
    pub fn new(give_up_after: Duration) -> Self {
        Self {
            give_up_after,
            outage: None,
        }
    }

    /// How long an outage may last.
    pub fn give_up_after(&self) -> Duration {
        self.give_up_after
    }

    /// Whether the link is lost (a failure since the last good read).
    pub fn is_lost(&self) -> bool {
        self.outage.is_some()
    }

    /// A read failed at `now`.
    pub fn failed(&mut self, now: Instant) -> Failure {
        let first = Duration::from_millis(FIRST_RETRY_MS);
        let max = Duration::from_millis(MAX_RETRY_MS);
        let began = self.outage.is_none();
        let o = self.outage.get_or_insert(Outage {
            since: now,
            failures: 0,
            next_wait: first,
        });
        o.failures += 1;
        let lost_for = now.saturating_duration_since(o.since);
        // The wait must not carry the outage past the limit unnoticed: the attempt after it
        // is the last one.
        let left = self.give_up_after.saturating_sub(lost_for);
        if left.is_zero() {
            return Failure::GiveUp {
                lost_for,
                failures: o.failures,
            };
        }
        let retry_in = o.next_wait.min(left);
        o.next_wait = (o.next_wait * 2).min(max);
        if began {
            Failure::Lost { retry_in }
        } else {
            Failure::StillLost {
                retry_in,
                failures: o.failures,
            }
        }
    }

    /// A read succeeded at `now`; `Some` when that ends an outage.
    pub fn succeeded(&mut self, now: Instant) -> Option<Recovered> {
        self.outage.take().map(|o| Recovered {
            lost_for: now.saturating_duration_since(o.since),
            failures: o.failures,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn backs_off_until_the_limit_then_gives_up() {
        let t0 = Instant::now();
        let mut r = Reconnect::new(Duration::from_secs(5));
        assert!(!r.is_lost());
        assert_eq!(r.failed(t0), Failure::Lost { retry_in: ms(100) });
        assert!(r.is_lost());
        let mut waits = Vec::new();
        let mut t = t0;
        loop {
            t += ms(50); // each attempt takes a while too
            match r.failed(t) {
                Failure::StillLost { retry_in, .. } => {
                    waits.push(retry_in.as_millis());
                    t += retry_in;
                }
                Failure::GiveUp { lost_for, failures } => {
                    assert!(lost_for >= Duration::from_secs(5));
                    assert_eq!(failures as usize, waits.len() + 2);
                    break;
                }
                Failure::Lost { .. } => panic!("a second outage began inside the first"),
            }
        }
        // 200, 400, 800, 1600, then capped at 2000 and cut at the limit.
        assert_eq!(&waits[..4], &[200, 400, 800, 1600]);
        assert!(waits[4..].iter().all(|&w| w <= 2000));
        assert!(t - t0 >= Duration::from_secs(5));
    }

    #[test]
    fn a_good_read_ends_the_outage_and_resets_the_backoff() {
        let t0 = Instant::now();
        let mut r = Reconnect::new(Duration::from_secs(60));
        assert_eq!(r.succeeded(t0), None);
        r.failed(t0);
        r.failed(t0 + ms(500));
        assert_eq!(
            r.succeeded(t0 + ms(1500)),
            Some(Recovered {
                lost_for: ms(1500),
                failures: 2
            })
        );
        assert!(!r.is_lost());
        assert_eq!(r.failed(t0 + ms(2000)), Failure::Lost { retry_in: ms(100) });
    }

    #[test]
    fn zero_means_no_reconnecting() {
        let t0 = Instant::now();
        let mut r = Reconnect::new(Duration::ZERO);
        assert_eq!(
            r.failed(t0),
            Failure::GiveUp {
                lost_for: Duration::ZERO,
                failures: 1
            }
        );
    }
}
