//! A virtual UTM-30LX: any [`Laser`] behind the real device's SCIP 2.0 (scip2.md §4, §5, §10).
//!
//! `VV`, `PP` and `II` answer byte for byte as the recorded real sensor does (with the live
//! clock and laser state in `II`). `BM`, `QT`, `RS`, `TM0/1/2`, `GD`/`GS`, `MD`/`MS`/`ME` behave
//! as §5 describes; `CR` answers `04` as the real one did; `SS` is accepted without effect, as
//! over USB; `HS` is `03` (not on this model); anything else the UTM-30LX does not have — `%ST`,
//! `GE`, `RT`, `RB`, `ND`… — is `0E`. (`%ST`, `RB` and the others are UST/UTM-30LX-EW
//! extensions that hokuyolx sends; no source shows the original UTM-30LX answering `GE` or `RT`,
//! and the recorded real session has none of them, scip2.md §5.2, §5.7, §5.9. The ignored test
//! `real_utm_30lx_answers_the_ust_extensions_as_the_virtual_one` checks this on hardware.)
//! The device pulls one scan from its source every scan period
//! while it measures for a client (and only then, so a client receives the source's scans in
//! order); the first scan of a stream goes out one period after the acknowledgement; each reply
//! is one write, and a scan and another reply are at least
//! [`VirtualUtmConfig::min_write_gap_ms`] apart so that clients which frame replies by reads
//! (hokuyolx) never see two in one read.
//!
//! Choices where the sources are silent (scip2.md §9): a 2-character (`GS`/`MS`) distance
//! beyond 4095 mm is sent as error code 1 (no object within the encodable range) rather than a
//! false 4095; a cluster reports the smallest distance of its group and that step's intensity,
//! or the first step's error code when the whole group is errors (§5.8, §7); a new `MD`/`MS`/`ME`
//! replaces a running one; in time-adjust mode only `TM`, `VV` and `II` are answered, other
//! commands get `0E` (what urg_library expects from `QT`, §5.3).

use crate::scip::{
    Command, Encoding, ReplyBuilder, Request, ScanKind, ScanRange, Status, encode_value,
};
use crate::transport::{Transport, is_timeout};
use odoless_robot::{DeviceError, Laser, LaserSpec, Scan};
use std::collections::VecDeque;
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::{Duration, Instant};

/// What the virtual device says about itself and how it paces its output.
#[derive(Clone, Debug, PartialEq)]
pub struct VirtualUtmConfig {
    /// The `VV` lines, as the recorded sensor sends them.
    pub version: Vec<(String, String)>,
    /// Sensor clock at start-up, ms (the recorded sensor showed `TIME:4991D0`, 80 minutes).
    /// Tests set it near 2^24 to exercise the wrap-around.
    pub clock_start_ms: u32,
    /// Smallest gap between a scan and another write, ms. Default 20.
    pub min_write_gap_ms: u64,
}

impl Default for VirtualUtmConfig {
    fn default() -> Self {
        let kv = |k: &str, v: &str| (k.to_string(), v.to_string());
        Self {
            version: vec![
                kv("VEND", "Hokuyo Automatic Co.,Ltd."),
                kv("PROD", "SOKUIKI Sensor TOP-URG UTM-30LX"),
                kv("FIRM", "P.1.05(17/Apr./2009)"),
                kv("PROT", "SCIP 2.0"),
                kv("SERI", "00903971"),
            ],
            clock_start_ms: 0x49_91D0,
            min_write_gap_ms: 20,
        }
    }
}

/// A scan request in progress: a `GD`/`GS` waiting for its scan, or a running stream.
#[derive(Clone, Debug)]
struct Pending {
    /// The command line as received (echoed, with the count field rewritten for streams).
    line: Vec<u8>,
    kind: ScanKind,
    range: ScanRange,
    continuous: bool,
    interval: u8,
    /// Scans still to send; `None` = until `QT`.
    remaining: Option<u32>,
    /// When the next scan goes out.
    due: Instant,
}

/// Why [`VirtualUtm::serve`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServeEnd {
    /// The client closed the link.
    ClientGone,
    /// The stop flag was set.
    Stopped,
    /// The scan source has no more scans.
    SourceExhausted,
}

/// Counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VirtualUtmStats {
    /// Command lines received.
    pub commands: u64,
    /// Scans pulled from the source.
    pub scans_pulled: u64,
    /// Scan replies sent.
    pub scans_sent: u64,
}

/// The virtual UTM-30LX over a scan source.
pub struct VirtualUtm<L: Laser> {
    source: L,
    spec: LaserSpec,
    cfg: VirtualUtmConfig,
    /// The instant at which the sensor clock read 0.
    clock_zero: Instant,
    laser_on: bool,
    time_adjust: bool,
    bit_rate: Option<u32>,
    pending: Option<Pending>,
    /// Lines received while a single scan was pending: answered after it, in order.
    queued: VecDeque<Vec<u8>>,
    last_pull: Option<Instant>,
    /// When the last write went out, and whether it was a scan.
    last_write: Option<(Instant, bool)>,
    stats: VirtualUtmStats,
}

impl<L: Laser> VirtualUtm<L> {
    /// A device serving `source`'s scans, with the recorded sensor's identity.
    pub fn new(source: L) -> Self {
        Self::with_config(source, VirtualUtmConfig::default())
    }

    /// A device with an explicit configuration.
    pub fn with_config(source: L, cfg: VirtualUtmConfig) -> Self {
        let spec = source.spec().clone();
        let now = Instant::now();
        let clock_zero = now
            .checked_sub(Duration::from_millis(u64::from(cfg.clock_start_ms)))
            .unwrap_or(now);
        Self {
            source,
            spec,
            cfg,
            clock_zero,
            laser_on: false,
            time_adjust: false,
            bit_rate: None,
            pending: None,
            queued: VecDeque::new(),
            last_pull: None,
            last_write: None,
            stats: VirtualUtmStats::default(),
        }
    }

    /// The scan source.
    pub fn source(&self) -> &L {
        &self.source
    }

    /// The scan source, mutably (e.g. to drive a simulator between scans).
    pub fn source_mut(&mut self) -> &mut L {
        &mut self.source
    }

    /// Counters.
    pub fn stats(&self) -> VirtualUtmStats {
        self.stats
    }

    /// The 24-bit sensor clock at `t`, ms.
    pub fn clock_ms(&self, t: Instant) -> u32 {
        (t.saturating_duration_since(self.clock_zero).as_millis() as u64 & 0xFF_FFFF) as u32
    }

    fn period(&self) -> Duration {
        Duration::from_secs_f64(self.spec.period_s())
    }

    /// The client left: stop streaming, laser off (the clock keeps running).
    pub fn disconnect(&mut self) {
        self.pending = None;
        self.queued.clear();
        self.laser_on = false;
        self.time_adjust = false;
    }

    /// Handles one command line (terminator removed) received at `now`; returns the reply to
    /// write now, if any (a `GD` is answered when its scan is due, see [`Self::poll`]).
    pub fn handle_line(&mut self, line: &[u8], now: Instant) -> Option<Vec<u8>> {
        if line.is_empty() {
            return None; // urg_library opens with a bare LF (scip2.md §10)
        }
        if self.pending.as_ref().is_some_and(|p| !p.continuous) {
            self.queued.push_back(line.to_vec());
            return None;
        }
        self.stats.commands += 1;
        let req = match Request::parse(line) {
            Ok(r) => r,
            Err(status) => return Some(ReplyBuilder::new(line, status).finish()),
        };
        self.execute(line, req.command, now)
    }

    fn execute(&mut self, line: &[u8], cmd: Command, now: Instant) -> Option<Vec<u8>> {
        let status = |s: Status| Some(ReplyBuilder::new(line, s).finish());
        if self.time_adjust && !matches!(cmd, Command::Time(_) | Command::Version | Command::Info) {
            return status(Status::UNDEFINED);
        }
        match cmd {
            Command::Version => {
                let mut b = ReplyBuilder::new(line, Status::OK);
                for (k, v) in &self.cfg.version {
                    b = b.info(k, v);
                }
                Some(b.finish())
            }
            Command::Parameters => {
                let s = &self.spec;
                let b = ReplyBuilder::new(line, Status::OK)
                    .info("MODL", &format!("{}(Hokuyo Automatic Co.,Ltd.)", s.model))
                    .info("DMIN", &s.dmin_mm.to_string())
                    .info("DMAX", &s.dmax_mm.to_string())
                    .info("ARES", &s.ares.to_string())
                    .info("AMIN", &s.amin.to_string())
                    .info("AMAX", &s.amax.to_string())
                    .info("AFRT", &s.afrt.to_string())
                    .info("SCAN", &s.scan_rpm.to_string());
                Some(b.finish())
            }
            Command::Info => {
                let s = &self.spec;
                let b = ReplyBuilder::new(line, Status::OK)
                    .info("MODL", &format!("{}(Hokuyo Automatic Co.,Ltd.)", s.model))
                    .info("LASR", if self.laser_on { "ON" } else { "OFF" })
                    .info(
                        "SCSP",
                        &format!("Initial({}[rpm])<-Default setting by user", s.scan_rpm),
                    )
                    .info("MESM", "CLASSIC")
                    .info("SBPS", "USB Full Speed")
                    .info("TIME", &format!("{:06X}", self.clock_ms(now)))
                    .info("STAT", "Sensor works well.");
                Some(b.finish())
            }
            Command::LaserOn => {
                if self.laser_on {
                    status(Status::num(2))
                } else {
                    self.laser_on = true;
                    status(Status::OK)
                }
            }
            Command::Quit => {
                self.pending = None;
                self.laser_on = false;
                status(Status::OK)
            }
            Command::Reset => {
                self.pending = None;
                self.laser_on = false;
                self.bit_rate = None;
                self.clock_zero = now;
                status(Status::OK)
            }
            Command::Time(code) => match (code, self.time_adjust) {
                (0, false) => {
                    self.pending = None;
                    self.laser_on = false;
                    self.time_adjust = true;
                    status(Status::OK)
                }
                (0, true) => status(Status::num(2)),
                (1, true) => Some(
                    ReplyBuilder::new(line, Status::OK)
                        .timestamp(self.clock_ms(now))
                        .finish(),
                ),
                (1, false) => status(Status::num(4)),
                (2, true) => {
                    self.time_adjust = false;
                    status(Status::OK)
                }
                (2, false) => status(Status::num(3)),
                _ => status(Status::num(1)),
            },
            Command::BitRate(rate) => {
                const RATES: [u32; 7] = [19200, 38400, 57600, 115200, 250000, 500000, 750000];
                if !RATES.contains(&rate) {
                    status(Status::num(2))
                } else if self.bit_rate == Some(rate) {
                    status(Status::num(3))
                } else {
                    self.bit_rate = Some(rate);
                    status(Status::OK)
                }
            }
            // The recorded sensor answered CR00 with 04 (scip2.md §5.5).
            Command::MotorSpeed(_) => status(Status::num(4)),
            Command::Sensitivity(_) => status(Status::num(3)),
            Command::Single { kind, range } => {
                if let Err(s) = range.check(&self.spec) {
                    return status(s);
                }
                if !self.laser_on {
                    return status(Status::LASER_OFF);
                }
                self.pending = Some(Pending {
                    line: line.to_vec(),
                    kind,
                    range,
                    continuous: false,
                    interval: 0,
                    remaining: Some(1),
                    due: self.next_measurement(now),
                });
                None
            }
            Command::Continuous {
                kind,
                range,
                interval,
                count,
            } => {
                if let Err(s) = range.check(&self.spec) {
                    return status(s);
                }
                self.laser_on = true;
                let period = self.period() * (u32::from(interval) + 1);
                self.pending = Some(Pending {
                    line: line.to_vec(),
                    kind,
                    range,
                    continuous: true,
                    interval,
                    remaining: (count > 0).then_some(u32::from(count)),
                    due: now + period,
                });
                status(Status::OK)
            }
        }
    }

    /// When the next scan can be measured: now, but not sooner than one period after the last.
    fn next_measurement(&self, now: Instant) -> Instant {
        match self.last_pull {
            Some(t) => now.max(t + self.period()),
            None => now,
        }
    }

    /// When [`Self::poll`] next has something to send.
    pub fn next_due(&self) -> Option<Instant> {
        self.pending.as_ref().map(|p| p.due)
    }

    /// The scan reply due at `now`, if any. Source errors end the service.
    pub fn poll(&mut self, now: Instant) -> Result<Option<Vec<u8>>, DeviceError> {
        let Some(p) = self.pending.as_ref() else {
            return Ok(None);
        };
        if now < p.due {
            return Ok(None);
        }
        let mut p = p.clone();
        // Scans skipped by the interval are still measured (and so pulled from the source).
        let mut scan = self.pull(now)?;
        for _ in 0..p.interval {
            scan = self.pull(now)?;
        }
        // The scan was measured over the period before it was due: its first step's time is on
        // the device's scan grid, so consecutive stamps differ by whole periods even when the
        // host is late in sending.
        let stamp = self.clock_ms(p.due.checked_sub(self.period()).unwrap_or(p.due));
        let remaining = p.remaining.map(|r| r.saturating_sub(1));
        let mut echo = p.line.clone();
        let status = if p.continuous {
            if let Some(r) = remaining {
                let digits = format!("{:02}", r.min(99));
                echo[13..15].copy_from_slice(digits.as_bytes());
            }
            Status::STREAMING
        } else {
            Status::OK
        };
        let data = encode_scan(&scan, &self.spec, p.kind, p.range);
        let reply = ReplyBuilder::new(&echo, status)
            .timestamp(stamp)
            .data(&data)
            .finish();
        self.stats.scans_sent += 1;
        match remaining {
            Some(0) => {
                self.pending = None;
                if p.continuous {
                    // After the last scan of a finite request the laser goes off (§5.8).
                    self.laser_on = false;
                }
            }
            _ => {
                let step = self.period() * (u32::from(p.interval) + 1);
                // Never catch up by sending back to back: after a late scan the next one is the
                // first grid slot at least half a period away. The slots skipped are not pulled
                // from the source, so a client still receives the source's scans in order.
                let mut next = p.due + step;
                while next < now + step / 2 {
                    next += step;
                }
                p.due = next;
                p.remaining = remaining;
                self.pending = Some(p);
            }
        }
        Ok(Some(reply))
    }

    fn pull(&mut self, now: Instant) -> Result<Scan, DeviceError> {
        let s = self.source.next_scan()?;
        self.last_pull = Some(now);
        self.stats.scans_pulled += 1;
        Ok(s)
    }

    /// Lines that waited behind a single scan, now answerable.
    fn take_queued(&mut self) -> Option<Vec<u8>> {
        if self.pending.as_ref().is_some_and(|p| !p.continuous) {
            return None;
        }
        self.queued.pop_front()
    }

    /// Serves one client on `link` until it leaves, `stop` is set, or the source ends.
    /// `initial` holds bytes already read from the link. Reads must time out (see
    /// [`Transport`]); writes are bounded by a 2 s timeout, after which the client counts as
    /// gone.
    pub fn serve<T: Transport>(
        &mut self,
        link: &mut T,
        initial: &[u8],
        stop: &AtomicBool,
    ) -> Result<ServeEnd, DeviceError> {
        let mut lines = LineSplitter::default();
        let mut buf = [0u8; 1024];
        let mut incoming: VecDeque<Vec<u8>> = lines.push(initial).into();
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(ServeEnd::Stopped);
            }
            // 1. Commands first, in order (a GD holds later lines until its scan is out).
            while let Some(line) = self.take_queued().or_else(|| {
                if self.pending.as_ref().is_some_and(|p| !p.continuous) {
                    None
                } else {
                    incoming.pop_front()
                }
            }) {
                if let Some(reply) = self.handle_line(&line, Instant::now())
                    && !self.write(link, &reply, false)
                {
                    return Ok(ServeEnd::ClientGone);
                }
            }
            // 2. A scan that is due.
            match self.poll(Instant::now()) {
                Ok(Some(reply)) => {
                    if !self.write(link, &reply, true) {
                        return Ok(ServeEnd::ClientGone);
                    }
                    continue;
                }
                Ok(None) => {}
                Err(DeviceError::EndOfData) => return Ok(ServeEnd::SourceExhausted),
                Err(e) => return Err(e),
            }
            // 3. Wait for input until the next scan is due.
            let now = Instant::now();
            let wait = self
                .next_due()
                .map(|d| d.saturating_duration_since(now))
                .unwrap_or(Duration::from_millis(50))
                .clamp(Duration::from_millis(1), Duration::from_millis(50));
            if link.set_timeout(wait).is_err() {
                return Ok(ServeEnd::ClientGone);
            }
            match link.read(&mut buf) {
                Ok(0) => return Ok(ServeEnd::ClientGone),
                Ok(n) => incoming.extend(lines.push(&buf[..n])),
                Err(e) if is_timeout(&e) => {}
                Err(_) => return Ok(ServeEnd::ClientGone),
            }
        }
    }

    /// One reply, one write. A scan and any other reply are at least `min_write_gap_ms`
    /// apart (a scan in flight when the client sends `QT` must not arrive in the same read as
    /// the `QT` reply); replies to commands are paced by the client itself and go out at once,
    /// which keeps `TM1` round trips short. False when the client is gone.
    fn write<T: Transport>(&mut self, link: &mut T, reply: &[u8], is_scan: bool) -> bool {
        let gap = Duration::from_millis(self.cfg.min_write_gap_ms);
        if let Some((t, was_scan)) = self.last_write
            && (was_scan || is_scan)
        {
            let since = t.elapsed();
            if since < gap {
                thread::sleep(gap - since);
            }
        }
        let _ = link.set_timeout(Duration::from_secs(2));
        let ok = write_all(link, reply).is_ok() && link.flush().is_ok();
        self.last_write = Some((Instant::now(), is_scan));
        ok
    }
}

/// `write_all`, retrying writes that time out for at most a few rounds (a pty accepts a few KB
/// at a time while its reader drains it).
fn write_all<T: Transport>(link: &mut T, mut data: &[u8]) -> io::Result<()> {
    let mut stalls = 0;
    while !data.is_empty() {
        match link.write(data) {
            Ok(0) => return Err(io::ErrorKind::WriteZero.into()),
            Ok(n) => data = &data[n..],
            Err(e) if is_timeout(&e) && stalls < 3 => stalls += 1,
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// Encodes the steps `range` of `scan` as the data of a scan reply.
pub fn encode_scan(scan: &Scan, spec: &LaserSpec, kind: ScanKind, range: ScanRange) -> Vec<u8> {
    let at = |step: u32| -> (u32, u32) {
        let i = step.checked_sub(scan.first_step).map(|i| i as usize);
        let r = i.and_then(|i| scan.ranges_mm.get(i)).copied().unwrap_or(1);
        let v = i
            .and_then(|i| scan.intensities.as_ref()?.get(i))
            .copied()
            .unwrap_or(0);
        (r, v)
    };
    let mut out = Vec::with_capacity(range.value_count() * kind.chars_per_step());
    let g = range.group() as u32;
    let (start, end) = (u32::from(range.start), u32::from(range.end));
    let mut s = start;
    while s <= end {
        let group_end = (s + g - 1).min(end);
        let first = at(s);
        let (r, v) = (s..=group_end)
            .map(at)
            .filter(|(r, _)| *r >= spec.dmin_mm)
            .min_by_key(|(r, _)| *r)
            .unwrap_or(first);
        match kind {
            ScanKind::Short => {
                let r = if r > Encoding::Two.max_value() { 1 } else { r };
                encode_value(r, Encoding::Two, &mut out);
            }
            ScanKind::Distance => encode_value(r, Encoding::Three, &mut out),
            ScanKind::WithIntensity => {
                encode_value(r, Encoding::Three, &mut out);
                encode_value(v, Encoding::Three, &mut out);
            }
        }
        s = group_end + 1;
    }
    out
}

/// Splits received bytes into command lines: LF, CR or CR LF end a line (scip2.md §2.1).
#[derive(Debug, Default)]
pub struct LineSplitter {
    buf: Vec<u8>,
    after_cr: bool,
}

impl LineSplitter {
    /// Longest line kept; longer input is cut (no SCIP command comes near it).
    pub const MAX_LINE: usize = 256;

    /// Appends bytes; returns the lines they complete.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        for &b in bytes {
            match b {
                b'\n' if self.after_cr => self.after_cr = false,
                b'\n' | b'\r' => {
                    self.after_cr = b == b'\r';
                    out.push(std::mem::take(&mut self.buf));
                }
                _ => {
                    self.after_cr = false;
                    if self.buf.len() < Self::MAX_LINE {
                        self.buf.push(b);
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_lines_on_any_terminator() {
        let mut s = LineSplitter::default();
        assert_eq!(
            s.push(b"VV\nPP\r\nII\rB"),
            vec![b"VV".to_vec(), b"PP".to_vec(), b"II".to_vec()]
        );
        assert_eq!(s.push(b"M\n\n"), vec![b"BM".to_vec(), Vec::new()]);
    }

    #[test]
    fn clusters_take_the_nearest_valid_distance() {
        let spec = LaserSpec::default();
        let scan = Scan {
            stamp_s: 0.0,
            first_step: 0,
            ranges_mm: vec![500, 1, 300, 2, 3, 5000],
            intensities: Some(vec![10, 20, 30, 40, 50, 60]),
        };
        let range = ScanRange {
            start: 0,
            end: 5,
            cluster: 2,
        };
        let enc = encode_scan(&scan, &spec, ScanKind::WithIntensity, range);
        let v = crate::scip::decode_values(&enc, Encoding::Three).unwrap();
        assert_eq!(v, vec![500, 10, 300, 30, 5000, 60]);
        let range = ScanRange {
            start: 3,
            end: 5,
            cluster: 0,
        };
        let enc = encode_scan(&scan, &spec, ScanKind::Short, range);
        let v = crate::scip::decode_values(&enc, Encoding::Two).unwrap();
        assert_eq!(v, vec![2, 3, 1]);
    }
}
