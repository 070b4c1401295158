//! A virtual RoboClaw for tests and for driving a simulated robot through the real motor path:
//! it parses packet serial as the controller does, checks every CRC, acknowledges valid
//! packets with 0xFF, drops a packet whose bytes are more than 10 ms apart (as the manual says
//! the controller does), applies its own serial timeout (command 14), and records everything.

use crate::pty::PtyDevice;
use crate::roboclaw::{
    ACK, DRIVE_M1_DUTY, DRIVE_M1M2_DUTY, DRIVE_M2_DUTY, SET_SERIAL_TIMEOUT, crc16, data_len,
};
use crate::transport::{Transport, is_timeout};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

/// Why the motors' duties changed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DutySource {
    /// A duty command from the host.
    Command,
    /// The controller's serial timeout expired.
    SerialTimeout,
}

/// One change of the motor duties.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DutyRecord {
    /// When the controller executed it.
    pub at: Instant,
    /// M1 duty, ±32767.
    pub m1: i16,
    /// M2 duty, ±32767.
    pub m2: i16,
    /// Why.
    pub source: DutySource,
}

/// What the virtual controller saw.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RoboClawLog {
    /// Every duty change, in order.
    pub duties: Vec<DutyRecord>,
    /// Valid packets acknowledged.
    pub acked: u64,
    /// Packets with a wrong CRC (not acknowledged, not executed).
    pub crc_errors: u64,
    /// Packets with a command this controller does not know (ignored).
    pub unknown: u64,
    /// Partial packets dropped after a 10 ms gap.
    pub timeouts: u64,
    /// The serial timeout set by command 14, in 100 ms units (0 = off).
    pub serial_timeout: u8,
}

impl RoboClawLog {
    /// The current duties (M1, M2).
    pub fn current(&self) -> (i16, i16) {
        self.duties.last().map(|d| (d.m1, d.m2)).unwrap_or((0, 0))
    }
}

/// The controller's state and its packet parser.
pub struct VirtualRoboClaw {
    address: u8,
    log: Arc<Mutex<RoboClawLog>>,
    /// When set, valid packets are executed but not acknowledged (a failing link).
    pub drop_acks: Arc<AtomicBool>,
    buf: Vec<u8>,
    last_byte: Option<Instant>,
    last_packet: Instant,
}

impl VirtualRoboClaw {
    /// A controller at `address` (0x80..=0x87).
    pub fn new(address: u8) -> Self {
        let now = Instant::now();
        Self {
            address,
            log: Arc::default(),
            drop_acks: Arc::default(),
            buf: Vec::new(),
            last_byte: None,
            last_packet: now,
        }
    }

    /// The shared log.
    pub fn log(&self) -> Arc<Mutex<RoboClawLog>> {
        self.log.clone()
    }

    fn record(&self, m1: Option<i16>, m2: Option<i16>, source: DutySource) {
        let mut log = self.log.lock().unwrap_or_else(|p| p.into_inner());
        let (c1, c2) = log.current();
        log.duties.push(DutyRecord {
            at: Instant::now(),
            m1: m1.unwrap_or(c1),
            m2: m2.unwrap_or(c2),
            source,
        });
    }

    /// Feeds received bytes at `now`; returns the bytes to answer.
    pub fn feed(&mut self, bytes: &[u8], now: Instant) -> Vec<u8> {
        if let Some(t) = self.last_byte
            && !self.buf.is_empty()
            && now.duration_since(t) > Duration::from_millis(10)
        {
            self.buf.clear();
            self.lock().timeouts += 1;
        }
        let mut out = Vec::new();
        for &b in bytes {
            self.buf.push(b);
            self.last_byte = Some(now);
            if let Some(ack) = self.try_packet(now) {
                out.extend_from_slice(&ack);
            }
        }
        out
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, RoboClawLog> {
        self.log.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn try_packet(&mut self, now: Instant) -> Option<Vec<u8>> {
        if self.buf[0] != self.address {
            self.buf.clear(); // not for us (or line noise): wait for an address byte
            return None;
        }
        let cmd = *self.buf.get(1)?;
        let Some(n) = data_len(cmd) else {
            self.buf.clear();
            self.lock().unknown += 1;
            return None;
        };
        if self.buf.len() < 2 + n + 2 {
            return None;
        }
        let pkt = std::mem::take(&mut self.buf);
        let crc = u16::from_be_bytes([pkt[2 + n], pkt[3 + n]]);
        if crc16(&pkt[..2 + n]) != crc {
            self.lock().crc_errors += 1;
            return None;
        }
        self.last_packet = now;
        let d = &pkt[2..2 + n];
        let i16_at = |i: usize| i16::from_be_bytes([d[i], d[i + 1]]);
        match cmd {
            SET_SERIAL_TIMEOUT => self.lock().serial_timeout = d[0],
            DRIVE_M1_DUTY => self.record(Some(i16_at(0)), None, DutySource::Command),
            DRIVE_M2_DUTY => self.record(None, Some(i16_at(0)), DutySource::Command),
            DRIVE_M1M2_DUTY => self.record(Some(i16_at(0)), Some(i16_at(2)), DutySource::Command),
            _ => {}
        }
        self.lock().acked += 1;
        if self.drop_acks.load(Ordering::Relaxed) {
            None
        } else {
            Some(vec![ACK])
        }
    }

    /// Applies the controller's serial timeout at `now`: motors off when the host has been
    /// silent for longer than it.
    pub fn tick(&mut self, now: Instant) {
        let (units, current) = {
            let log = self.lock();
            (log.serial_timeout, log.current())
        };
        let limit = Duration::from_millis(100 * u64::from(units));
        if units > 0 && current != (0, 0) && now.duration_since(self.last_packet) > limit {
            self.record(Some(0), Some(0), DutySource::SerialTimeout);
        }
    }

    /// Serves one host on `link` until it leaves or `stop` is set.
    pub fn serve<T: Transport>(&mut self, link: &mut T, initial: &[u8], stop: &AtomicBool) {
        let mut buf = [0u8; 256];
        let reply = self.feed(initial, Instant::now());
        if !reply.is_empty() && link.write_all(&reply).is_err() {
            return;
        }
        while !stop.load(Ordering::Relaxed) {
            self.tick(Instant::now());
            if link.set_timeout(Duration::from_millis(5)).is_err() {
                return;
            }
            match link.read(&mut buf) {
                Ok(0) => return,
                Ok(n) => {
                    let reply = self.feed(&buf[..n], Instant::now());
                    if !reply.is_empty()
                        && (link.write_all(&reply).and_then(|_| link.flush())).is_err()
                    {
                        return;
                    }
                }
                Err(e) if is_timeout(&e) => {}
                Err(_) => return,
            }
        }
    }
}

/// A virtual controller serving a pty in a thread.
pub struct VirtualRoboClawPty {
    path: PathBuf,
    log: Arc<Mutex<RoboClawLog>>,
    drop_acks: Arc<AtomicBool>,
    /// Whether a host holds the pty open (set while it is served).
    connected: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl VirtualRoboClawPty {
    /// Creates the pty (symlinked at `link` if given) and starts serving.
    pub fn spawn(address: u8, link: Option<&Path>) -> io::Result<Self> {
        let mut pty = PtyDevice::create(link)?;
        let path = pty.path().to_path_buf();
        let mut dev = VirtualRoboClaw::new(address);
        let (log, drop_acks) = (dev.log(), dev.drop_acks.clone());
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let connected = Arc::new(AtomicBool::new(false));
        let c = connected.clone();
        let handle = thread::Builder::new()
            .name("virtual-roboclaw".into())
            .spawn(move || {
                while let Ok(Some(initial)) = pty.wait_for_client(&s) {
                    c.store(true, Ordering::SeqCst);
                    dev.serve(pty.master(), &initial, &s);
                    c.store(false, Ordering::SeqCst);
                    dev.tick(Instant::now());
                }
            })?;
        Ok(Self {
            path,
            log,
            drop_acks,
            connected,
            stop,
            handle: Some(handle),
        })
    }

    /// The path a host opens.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether a host holds the controller's pty open right now (what tells the end of a
    /// session from a pause in it).
    pub fn client_connected(&self) -> bool {
        self.connected.load(Ordering::SeqCst)
    }

    /// A copy of the log so far.
    pub fn log(&self) -> RoboClawLog {
        self.log.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// The duties (M1, M2) the motors run at now, without copying the log.
    pub fn current(&self) -> (i16, i16) {
        self.log.lock().unwrap_or_else(|p| p.into_inner()).current()
    }

    /// Executes but no longer acknowledges packets (or again, with false).
    pub fn set_drop_acks(&self, on: bool) {
        self.drop_acks.store(on, Ordering::Relaxed);
    }
}

impl Drop for VirtualRoboClawPty {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
