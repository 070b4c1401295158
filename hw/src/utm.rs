//! The UTM-30LX driver: SCIP 2.0 over any [`Transport`] (scip2.md §5, §10).
//!
//! [`UtmSession`] speaks the protocol over one open link: probe with `QT` (leaving time-adjust
//! mode if the sensor is in it), read `PP` into a [`LaserSpec`] and `VV`/`II` for the log, pair
//! the host clock with the sensor's (`TM0`, `TM1`×n, `TM2`), then stream `MD` (or `ME` with
//! intensities) and turn each data block into a [`Scan`]. Every read has a deadline. A corrupt
//! frame — bad checksum, truncated, wrong echo, wrong length — is counted and skipped: it never
//! becomes a scan. [`UtmLaser`] wraps a session with a [`Connect`]or, so that after an unplug it
//! reports a clear error and reopens the device on a later call once it is back.

use crate::scip::{
    ClockSync, Command, Framer, Reply, Request, ScanKind, ScanRange, ScipError, SensorClock,
    Status, TmSample, laser_spec,
};
use crate::transport::{Connect, Transport, is_timeout};
use odoless_robot::{DeviceError, Laser, LaserSpec, Scan};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Driver parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UtmParams {
    /// Longest wait for any reply or scan, ms. Default 1000 (40 scan periods).
    pub timeout_ms: u64,
    /// Stream `ME` (distance + intensity) instead of `MD`. Default false.
    pub intensities: bool,
    /// `TM1` exchanges for the clock pairing at open; 0 skips it (then the first scan's arrival
    /// sets the offset). Default 8.
    pub tm_samples: u32,
    /// Times the opening handshake (`QT`, `PP`, `VV`, `II`, clock pairing) is tried before the
    /// open fails: one corrupt byte must not abort a start, and a sensor that keeps answering
    /// garbage must not hold it forever. Default 3.
    pub handshake_attempts: u32,
}

impl Default for UtmParams {
    fn default() -> Self {
        Self {
            timeout_ms: 1000,
            intensities: false,
            tm_samples: 8,
            handshake_attempts: 3,
        }
    }
}

impl UtmParams {
    /// Rejects nonsense, naming the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.timeout_ms < 30 {
            return Err("utm.timeout_ms must be at least 30 (one scan period and more)".into());
        }
        if self.tm_samples > 100 {
            return Err("utm.tm_samples must be at most 100".into());
        }
        if !(1..=20).contains(&self.handshake_attempts) {
            return Err("utm.handshake_attempts must be within 1..=20".into());
        }
        Ok(())
    }
}

/// What the sensor says about itself (`VV` and `II`), for the log.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct DeviceIdentity {
    /// `VV` lines: VEND, PROD, FIRM, PROT, SERI.
    pub version: Vec<(String, String)>,
    /// `II` lines: MODL, LASR, SCSP, MESM, SBPS, TIME, STAT.
    pub state: Vec<(String, String)>,
}

impl DeviceIdentity {
    /// The value of `key` in `VV` or `II`.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.version
            .iter()
            .chain(&self.state)
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// One line: product, firmware, serial number.
    pub fn summary(&self) -> String {
        format!(
            "{} (firmware {}, serial {}, {})",
            self.get("PROD").unwrap_or("unknown product"),
            self.get("FIRM").unwrap_or("?"),
            self.get("SERI").unwrap_or("?"),
            self.get("PROT").unwrap_or("?"),
        )
    }
}

/// Counters, for the log and for tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UtmStats {
    /// Scans delivered.
    pub scans: u64,
    /// Frames skipped as corrupt (checksum, truncation, wrong echo, wrong length).
    pub corrupt: u64,
    /// Successful opens after the first.
    pub reopens: u64,
    /// Opening handshakes that failed (a corrupt or missing reply) and were tried again.
    pub handshake_retries: u64,
}

/// Silence that ends the drain after a failed handshake, ms (a scan period is 25 ms; 100 ms
/// without a byte means nothing more is in flight).
const QUIET_MS: u64 = 100;

/// Consecutive read timeouts after which a session counts as dead and is reopened: the first
/// restarts the stream, a second means the sensor does not answer `QT` either.
const TIMEOUTS_BEFORE_REOPEN: u32 = 2;

/// The host clock as seconds since the UNIX epoch, read through a monotonic clock so that it
/// never steps back while a driver runs.
#[derive(Clone, Copy, Debug)]
struct HostClock {
    origin: Instant,
    origin_unix_s: f64,
}

impl HostClock {
    fn new() -> Self {
        let unix = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        Self {
            origin: Instant::now(),
            origin_unix_s: unix,
        }
    }
    fn now_s(&self) -> f64 {
        self.origin_unix_s + self.origin.elapsed().as_secs_f64()
    }
}

/// The protocol over one open link.
pub struct UtmSession<T: Transport> {
    link: T,
    name: String,
    params: UtmParams,
    framer: Framer,
    spec: LaserSpec,
    identity: DeviceIdentity,
    clock: SensorClock,
    host: HostClock,
    sync: Option<ClockSync>,
    stream: Option<(Request, ScanKind, ScanRange)>,
    /// The stream went quiet and may still be running on the sensor (stale blocks on their
    /// way, or the sensor still measuring): stop it with `QT` before starting a new one.
    stale_stream: bool,
    stats: UtmStats,
    last_host_stamp_s: Option<f64>,
    buf: Vec<u8>,
}

impl<T: Transport> UtmSession<T> {
    /// Opens the sensor on `link`: `QT` probe, `PP`, `VV`, `II`, clock pairing. The stream
    /// starts with the first [`Self::next_scan`]. A handshake that fails on a corrupt or
    /// missing reply is tried again after a `QT` and a drain, up to
    /// [`UtmParams::handshake_attempts`] times; a lost link fails at once.
    pub fn open(link: T, name: &str, params: UtmParams) -> Result<Self, DeviceError> {
        params.validate().map_err(|reason| DeviceError::Protocol {
            device: name.to_string(),
            command: "open".into(),
            reason,
        })?;
        let mut s = Self {
            link,
            name: name.to_string(),
            params,
            framer: Framer::new(),
            spec: LaserSpec::default(),
            identity: DeviceIdentity::default(),
            clock: SensorClock::new(),
            host: HostClock::new(),
            sync: None,
            stream: None,
            stale_stream: false,
            stats: UtmStats::default(),
            last_host_stamp_s: None,
            buf: vec![0; 8192],
        };
        let _ = s.link.discard_input();
        let attempts = s.params.handshake_attempts.max(1);
        let mut attempt = 1;
        loop {
            match s.handshake() {
                Ok(()) => return Ok(s),
                Err(e @ (DeviceError::Disconnected { .. } | DeviceError::Io { .. })) => {
                    return Err(e);
                }
                Err(e) if attempt >= attempts => return Err(last_of(e, attempts)),
                Err(_) => {
                    attempt += 1;
                    s.stats.handshake_retries += 1;
                    s.quit_and_drain()?;
                }
            }
        }
    }

    /// One opening handshake: probe, parameters, identity, clock pairing.
    fn handshake(&mut self) -> Result<(), DeviceError> {
        self.probe()?;
        let pp = self.expect_ok(&Request::new(Command::Parameters))?;
        self.spec = laser_spec(&self.info_of(&pp, "PP")?).map_err(|e| self.protocol("PP", e))?;
        let vv = self.expect_ok(&Request::new(Command::Version))?;
        self.identity.version = self.info_of(&vv, "VV")?;
        let ii = self.expect_ok(&Request::new(Command::Info))?;
        self.identity.state = self.info_of(&ii, "II")?;
        if self.params.tm_samples > 0 {
            self.sync = Some(self.sync_clock(self.params.tm_samples)?);
        }
        Ok(())
    }

    /// Sends `QT` without awaiting its reply and drops everything that arrives until the link
    /// has been quiet for a while (bounded by `timeout_ms`): what a failed handshake left in
    /// flight — its late replies, the `QT` reply, scan blocks — so the next attempt starts
    /// clean. Only a lost link is an error.
    fn quit_and_drain(&mut self) -> Result<(), DeviceError> {
        self.stream = None;
        self.stale_stream = false;
        self.send(&Request::new(Command::Quit))?;
        let quiet = Duration::from_millis(QUIET_MS.min(self.params.timeout_ms));
        let deadline = Instant::now() + Duration::from_millis(self.params.timeout_ms);
        self.link
            .set_timeout(quiet)
            .map_err(|e| self.lost("QT", &e))?;
        while Instant::now() < deadline {
            match self.link.read(&mut self.buf) {
                Ok(0) => {
                    return Err(DeviceError::Disconnected {
                        device: self.name.clone(),
                        reason: "the link closed while draining after QT".into(),
                    });
                }
                Ok(_) => {}
                Err(e) if is_timeout(&e) => break,
                Err(e) => return Err(self.lost("QT", &e)),
            }
        }
        self.framer.clear();
        let _ = self.link.discard_input();
        Ok(())
    }

    /// The sensor's parameters (`PP`).
    pub fn spec(&self) -> &LaserSpec {
        &self.spec
    }

    /// What the sensor said about itself.
    pub fn identity(&self) -> &DeviceIdentity {
        &self.identity
    }

    /// Counters.
    pub fn stats(&self) -> UtmStats {
        self.stats
    }

    /// The host↔sensor clock pairing, if made.
    pub fn clock_sync(&self) -> Option<ClockSync> {
        self.sync
    }

    /// Host time (s since the UNIX epoch) of the first step of the last scan: its sensor time
    /// corrected by the clock pairing.
    pub fn last_host_stamp_s(&self) -> Option<f64> {
        self.last_host_stamp_s
    }

    /// `QT`, and `TM2` + `QT` again if the sensor answers `0E` because it is in time-adjust
    /// mode (what urg_library does, scip2.md §5.3). Scan blocks still in flight are skipped.
    fn probe(&mut self) -> Result<(), DeviceError> {
        let qt = Request::new(Command::Quit);
        let r = self.request(&qt)?;
        if r.status == Status::OK {
            return Ok(());
        }
        if r.status == Status::UNDEFINED {
            self.request(&Request::new(Command::Time(2)))?;
            self.expect_ok(&qt)?;
            return Ok(());
        }
        Err(self.refused("QT", r.status))
    }

    /// Pairs the clocks: `TM0`, `n` × `TM1`, `TM2` (scip2.md §5.3). Stops a running stream.
    pub fn sync_clock(&mut self, n: u32) -> Result<ClockSync, DeviceError> {
        self.stream = None;
        let r = self.request(&Request::new(Command::Time(0)))?;
        if r.status != Status::OK && r.status != Status::num(2) {
            return Err(self.refused("TM0", r.status));
        }
        let mut samples = Vec::with_capacity(n as usize);
        for _ in 0..n {
            let sent = self.host.now_s();
            let r = self.expect_ok(&Request::new(Command::Time(1)))?;
            let received = self.host.now_s();
            let raw = r.timer_ms().map_err(|e| self.protocol("TM1", e))?;
            samples.push(TmSample {
                host_sent_s: sent,
                host_received_s: received,
                sensor_s: self.clock.unwrap(raw) as f64 / 1000.0,
            });
        }
        let r = self.request(&Request::new(Command::Time(2)))?;
        if r.status != Status::OK && r.status != Status::num(3) {
            return Err(self.refused("TM2", r.status));
        }
        ClockSync::from_samples(&samples).ok_or_else(|| self.protocol_msg("TM1", "no samples"))
    }

    /// Starts continuous scanning over all steps (`MD`/`ME`, count 0 = until `QT`). After a
    /// stream went quiet, `QT` first: the old stream may still be running, and its blocks carry
    /// the very echo the new `MD` will get (scip2.md §5.8).
    fn start_stream(&mut self) -> Result<(), DeviceError> {
        if self.stale_stream {
            self.expect_ok(&Request::new(Command::Quit))?;
            self.stale_stream = false;
        }
        let kind = if self.params.intensities {
            ScanKind::WithIntensity
        } else {
            ScanKind::Distance
        };
        let range = ScanRange::full(&self.spec);
        let req = Request::new(Command::Continuous {
            kind,
            range,
            interval: 0,
            count: 0,
        });
        self.expect_ok(&req)?;
        self.stream = Some((req, kind, range));
        Ok(())
    }

    /// The next scan of the stream (starting it if needed). Corrupt frames are skipped and
    /// counted; the wait for a good one is bounded by `timeout_ms`.
    pub fn next_scan(&mut self) -> Result<Scan, DeviceError> {
        if self.stream.is_none() {
            self.start_stream()?;
        }
        let Some((req, kind, range)) = self.stream.clone() else {
            return Err(self.protocol_msg("MD", "stream not running"));
        };
        let code = req.command.code();
        let deadline = Instant::now() + Duration::from_millis(self.params.timeout_ms);
        loop {
            let reply = match self.read_reply(deadline, code) {
                Ok(r) => r,
                Err(e) => {
                    // Silence may mean the sensor stopped streaming, or that its blocks are
                    // held up somewhere: stop and restart it on the next call.
                    self.stream = None;
                    self.stale_stream = true;
                    return Err(e);
                }
            };
            let reply = match reply {
                Ok(r) => r,
                Err(_) => {
                    self.stats.corrupt += 1;
                    continue;
                }
            };
            if !req.matches_scan_echo(&reply.echo) || !reply.status.is_well_formed() {
                self.stats.corrupt += 1;
                continue;
            }
            if reply.status == Status::OK && reply.lines.is_empty() {
                continue; // a repeated acknowledgement
            }
            if reply.status != Status::STREAMING {
                self.stream = None;
                return Err(self.refused(code, reply.status));
            }
            let data = match reply.scan(kind, range.value_count()) {
                Ok(d) => d,
                Err(_) => {
                    self.stats.corrupt += 1;
                    continue;
                }
            };
            let arrived = self.host.now_s();
            let sensor_s = self.clock.unwrap(data.timestamp_ms) as f64 / 1000.0;
            let sweep_s = self.spec.sweep_s();
            let sync = self.sync.get_or_insert(ClockSync {
                offset_s: arrived - sweep_s - sensor_s,
                uncertainty_s: self.spec.period_s(),
            });
            sync.observe_arrival(sensor_s, sweep_s, arrived);
            self.last_host_stamp_s = Some(sync.host_time_s(sensor_s));
            self.stats.scans += 1;
            return Ok(Scan {
                stamp_s: sensor_s,
                first_step: u32::from(range.start),
                ranges_mm: data.ranges_mm,
                intensities: data.intensities,
            });
        }
    }

    /// Stops the stream and switches the laser off (`QT`).
    pub fn stop(&mut self) -> Result<(), DeviceError> {
        self.stream = None;
        self.stale_stream = false;
        self.expect_ok(&Request::new(Command::Quit)).map(|_| ())
    }

    /// Sends `req` and returns the reply whose echo is its line, skipping anything else (scan
    /// blocks still in flight, corrupt frames) until the deadline. A data block (`99`) is never
    /// the reply to a command, even when its echo equals the command's: the blocks of an
    /// endless `MD` carry the `MD` line unchanged (scip2.md §5.8).
    pub fn request(&mut self, req: &Request) -> Result<Reply, DeviceError> {
        self.send(req)?;
        self.await_reply(req.command.code(), &req.echo().into_bytes())
    }

    /// Sends one raw command line (no terminator) and returns its reply, as [`Self::request`]
    /// does: for probing what a device answers to commands this driver does not speak (the
    /// UST-series `%ST`, `RB`, …). A line with a terminator or a non-ASCII byte is refused.
    pub fn request_line(&mut self, line: &str) -> Result<Reply, DeviceError> {
        if !line.is_ascii() || line.contains(['\n', '\r']) || line.len() < 2 {
            return Err(self.protocol_msg(line, "not a single command line"));
        }
        let mut bytes = line.as_bytes().to_vec();
        bytes.push(b'\n');
        self.write(line, &bytes)?;
        self.await_reply(line, line.as_bytes())
    }

    /// The reply whose echo is `echo`, skipping stream blocks and corrupt frames.
    fn await_reply(&mut self, code: &str, echo: &[u8]) -> Result<Reply, DeviceError> {
        let deadline = Instant::now() + Duration::from_millis(self.params.timeout_ms);
        loop {
            match self.read_reply(deadline, code)? {
                Ok(r) if self.is_stream_block(&r) => {}
                Ok(r) if r.echo == echo => return Ok(r),
                _ => self.stats.corrupt += 1,
            }
        }
    }

    fn is_stream_block(&self, r: &Reply) -> bool {
        r.status == Status::STREAMING
            && r.echo.len() >= 2
            && matches!(&r.echo[..2], b"MD" | b"MS" | b"ME")
    }

    fn expect_ok(&mut self, req: &Request) -> Result<Reply, DeviceError> {
        let r = self.request(req)?;
        if r.status == Status::OK {
            Ok(r)
        } else {
            Err(self.refused(req.command.code(), r.status))
        }
    }

    fn send(&mut self, req: &Request) -> Result<(), DeviceError> {
        self.write(req.command.code(), &req.encode())
    }

    /// Writes one encoded command (`code` names it in a lost link's error).
    fn write(&mut self, code: &str, bytes: &[u8]) -> Result<(), DeviceError> {
        let _ = self
            .link
            .set_timeout(Duration::from_millis(self.params.timeout_ms));
        self.link
            .write_all(bytes)
            .and_then(|_| self.link.flush())
            .map_err(|e| self.lost(code, &e))
    }

    /// The next framed reply before `deadline`. The outer error is the link's (timeout,
    /// disconnect); the inner one a corrupt frame.
    fn read_reply(
        &mut self,
        deadline: Instant,
        what: &str,
    ) -> Result<Result<Reply, ScipError>, DeviceError> {
        loop {
            if let Some(block) = self.framer.next_reply() {
                return Ok(block.and_then(|b| Reply::parse(&b)));
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(DeviceError::Timeout {
                    device: self.name.clone(),
                    what: format!("the reply to {what}"),
                    waited_ms: self.params.timeout_ms,
                });
            }
            let wait = (deadline - now).min(Duration::from_millis(100));
            if let Err(e) = self.link.set_timeout(wait) {
                return Err(self.lost(what, &e));
            }
            match self.link.read(&mut self.buf) {
                Ok(0) => {
                    return Err(DeviceError::Disconnected {
                        device: self.name.clone(),
                        reason: format!("the link closed while waiting for {what}"),
                    });
                }
                Ok(n) => {
                    let (buf, framer) = (&self.buf, &mut self.framer);
                    framer.push(&buf[..n]);
                }
                Err(e) if is_timeout(&e) => {}
                Err(e) => return Err(self.lost(what, &e)),
            }
        }
    }

    fn info_of(&self, r: &Reply, code: &str) -> Result<Vec<(String, String)>, DeviceError> {
        r.info().map_err(|e| self.protocol(code, e))
    }

    fn lost(&self, what: &str, e: &std::io::Error) -> DeviceError {
        DeviceError::Disconnected {
            device: self.name.clone(),
            reason: format!("{what}: {e}"),
        }
    }

    fn refused(&self, code: &str, status: Status) -> DeviceError {
        DeviceError::Protocol {
            device: self.name.clone(),
            command: code.to_string(),
            reason: format!("status {status}: {}", status.meaning(code)),
        }
    }

    fn protocol(&self, code: &str, e: ScipError) -> DeviceError {
        self.protocol_msg(code, &e.to_string())
    }

    fn protocol_msg(&self, code: &str, reason: &str) -> DeviceError {
        DeviceError::Protocol {
            device: self.name.clone(),
            command: code.to_string(),
            reason: reason.to_string(),
        }
    }
}

/// The error of the last of `n` failed handshakes, saying so (the earlier ones may have failed
/// otherwise).
fn last_of(e: DeviceError, n: u32) -> DeviceError {
    if n < 2 {
        return e;
    }
    let note = format!(" (the last of {n} handshake attempts)");
    match e {
        DeviceError::Protocol {
            device,
            command,
            reason,
        } => DeviceError::Protocol {
            device,
            command,
            reason: reason + &note,
        },
        DeviceError::Timeout {
            device,
            what,
            waited_ms,
        } => DeviceError::Timeout {
            device,
            what: what + &note,
            waited_ms,
        },
        other => other,
    }
}

impl<T: Transport> Drop for UtmSession<T> {
    /// Switches the laser off on the way out; the sensor may be gone already, so errors are
    /// ignored and nothing is awaited.
    fn drop(&mut self) {
        let _ = self.link.set_timeout(Duration::from_millis(100));
        let _ = self.link.write_all(&Request::new(Command::Quit).encode());
        let _ = self.link.flush();
    }
}

/// A UTM-30LX as a [`Laser`]: a session that is reopened through its [`Connect`]or after the
/// device went away (unplugged, connection closed).
pub struct UtmLaser<C: Connect> {
    connector: C,
    params: UtmParams,
    session: Option<UtmSession<C::Link>>,
    spec: LaserSpec,
    stats: UtmStats,
    opened: u64,
    timeouts_in_a_row: u32,
}

impl<C: Connect> UtmLaser<C> {
    /// Opens the device now (a missing device is an error here, not at the first scan).
    pub fn open(mut connector: C, params: UtmParams) -> Result<Self, DeviceError> {
        let session = Self::connect(&mut connector, &params)?;
        Ok(Self {
            spec: session.spec().clone(),
            connector,
            params,
            session: Some(session),
            stats: UtmStats::default(),
            opened: 1,
            timeouts_in_a_row: 0,
        })
    }

    fn connect(c: &mut C, params: &UtmParams) -> Result<UtmSession<C::Link>, DeviceError> {
        let name = c.name();
        let link = c.connect().map_err(|e| DeviceError::Disconnected {
            device: name.clone(),
            reason: format!("cannot open: {e}"),
        })?;
        UtmSession::open(link, &name, params.clone())
    }

    /// Whether a session is open (false after the device went away, until it is reopened).
    pub fn is_connected(&self) -> bool {
        self.session.is_some()
    }

    /// The open session, for identity, clock and host stamps.
    pub fn session(&self) -> Option<&UtmSession<C::Link>> {
        self.session.as_ref()
    }

    /// Counters over all sessions.
    pub fn stats(&self) -> UtmStats {
        let cur = self.session.as_ref().map(|s| s.stats()).unwrap_or_default();
        UtmStats {
            scans: self.stats.scans + cur.scans,
            corrupt: self.stats.corrupt + cur.corrupt,
            reopens: self.opened.saturating_sub(1),
            handshake_retries: self.stats.handshake_retries + cur.handshake_retries,
        }
    }

    /// Stops scanning (`QT`); the next `next_scan` starts again.
    pub fn stop(&mut self) -> Result<(), DeviceError> {
        match self.session.as_mut() {
            Some(s) => s.stop(),
            None => Ok(()),
        }
    }

    fn drop_session(&mut self) {
        if let Some(s) = self.session.take() {
            let st = s.stats();
            self.stats.scans += st.scans;
            self.stats.corrupt += st.corrupt;
            self.stats.handshake_retries += st.handshake_retries;
        }
    }
}

impl<C: Connect> Laser for UtmLaser<C> {
    fn spec(&self) -> &LaserSpec {
        &self.spec
    }

    /// The next scan. After a disconnect the error is returned once, and later calls try to
    /// reopen the device (each attempt bounded by the timeouts), so a caller that keeps calling
    /// gets scans again when the device is back. A session that stays silent through a stream
    /// restart is closed and reopened too (a link that hangs without closing). How long to keep
    /// calling is the caller's choice, see [`crate::Reconnect`].
    fn next_scan(&mut self) -> Result<Scan, DeviceError> {
        if self.session.is_none() {
            let s = Self::connect(&mut self.connector, &self.params)?;
            self.spec = s.spec().clone();
            self.session = Some(s);
            self.opened += 1;
        }
        let result = match self.session.as_mut() {
            Some(s) => s.next_scan(),
            None => return Err(DeviceError::EndOfData),
        };
        match &result {
            Ok(_) => self.timeouts_in_a_row = 0,
            Err(DeviceError::Disconnected { .. } | DeviceError::Io { .. }) => {
                self.timeouts_in_a_row = 0;
                self.drop_session();
            }
            Err(DeviceError::Timeout { .. }) => {
                self.timeouts_in_a_row += 1;
                if self.timeouts_in_a_row >= TIMEOUTS_BEFORE_REOPEN {
                    self.timeouts_in_a_row = 0;
                    self.drop_session();
                }
            }
            Err(_) => {}
        }
        result
    }
}
