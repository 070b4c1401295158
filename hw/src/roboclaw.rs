//! The motors: a Basicmicro RoboClaw two-channel controller in packet serial mode, one channel
//! per side of the skid-steer robot, driven by signed duty cycle (the robot has no wheel
//! encoders — the whole point of the method — so there is no speed loop on the controller).
//!
//! Packet serial (RoboClaw user manual, "Packet Serial"): `[address, command, data…, CRC16]`,
//! the CRC16 (CCITT polynomial 0x1021, initial value 0, big-endian) covering address, command
//! and data; the controller answers a valid write with one byte 0xFF and ignores an invalid one
//! (no answer). Multi-byte values are big-endian. Commands used: 34 "drive M1/M2 with signed
//! duty cycle" (two i16, ±32767 = ±100 %), and 14 "set serial timeout" (100 ms units), the
//! controller's own backstop that stops the motors if the host goes silent.
//!
//! **Fail safe at the actuator** (style point 10): [`RoboClaw`] stops the motors when no
//! command arrived within the watchdog timeout (default 250 ms), on any error, and on drop.

use crate::transport::{Transport, is_timeout};
use odoless_robot::{DeviceError, Drive, WheelCmd};
use serde::{Deserialize, Serialize};
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

/// The acknowledgement of a valid write packet.
pub const ACK: u8 = 0xFF;
/// Command 14: set serial timeout, one byte in 100 ms units.
pub const SET_SERIAL_TIMEOUT: u8 = 14;
/// Command 32: drive M1 with signed duty cycle (i16).
pub const DRIVE_M1_DUTY: u8 = 32;
/// Command 33: drive M2 with signed duty cycle (i16).
pub const DRIVE_M2_DUTY: u8 = 33;
/// Command 34: drive M1 and M2 with signed duty cycles (two i16).
pub const DRIVE_M1M2_DUTY: u8 = 34;

/// CRC16 of packet serial: CCITT polynomial 0x1021, initial value 0, no reflection.
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// A packet: address, command, data, CRC16 (big-endian).
pub fn packet(address: u8, command: u8, data: &[u8]) -> Vec<u8> {
    let mut p = Vec::with_capacity(data.len() + 4);
    p.push(address);
    p.push(command);
    p.extend_from_slice(data);
    let crc = crc16(&p);
    p.extend_from_slice(&crc.to_be_bytes());
    p
}

/// Command 34 for duty cycles `m1`, `m2` (±32767).
pub fn duty_packet(address: u8, m1: i16, m2: i16) -> Vec<u8> {
    let mut d = [0u8; 4];
    d[..2].copy_from_slice(&m1.to_be_bytes());
    d[2..].copy_from_slice(&m2.to_be_bytes());
    packet(address, DRIVE_M1M2_DUTY, &d)
}

/// Bytes of data that follow `command` in a host→controller packet, for the commands the
/// virtual controller knows.
pub fn data_len(command: u8) -> Option<usize> {
    match command {
        SET_SERIAL_TIMEOUT => Some(1),
        DRIVE_M1_DUTY | DRIVE_M2_DUTY => Some(2),
        DRIVE_M1M2_DUTY => Some(4),
        _ => None,
    }
}

/// Which controller channel drives a side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Channel {
    /// Motor 1.
    M1,
    /// Motor 2.
    M2,
}

/// The motor controller's parameters, including the calibration from wheel speed to duty.
///
/// Calibration: `duty = sign(v) · (deadband + |v| · duty_per_mps)`, clamped to `max_duty`, and
/// 0 for |v| below 1 mm/s. Without encoders this open-loop map is all there is; measure it on
/// the robot (drive at fixed duties, time a known distance).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RoboClawParams {
    /// Packet serial address, 0x80..=0x87. Default 0x80 (128).
    pub address: u8,
    /// Serial bit rate (ignored over USB). Default 38400.
    pub baud_rate: u32,
    /// The channel of the left side. Default M1 (the right side uses the other).
    pub left_channel: Channel,
    /// Reverse the left motor's direction. Default false.
    pub invert_left: bool,
    /// Reverse the right motor's direction. Default false.
    pub invert_right: bool,
    /// Duty fraction per m/s of wheel speed, 1/(m/s). Default 2.0 (full duty at 0.5 m/s).
    pub duty_per_mps: f64,
    /// Duty fraction needed to overcome static friction, added to any non-zero command.
    /// Default 0.0.
    pub deadband_duty: f64,
    /// Largest duty fraction ever sent, 0..=1. Default 1.0.
    pub max_duty: f64,
    /// Motors stop when no command arrived for this long, ms. Default 250.
    pub watchdog_ms: u64,
    /// Wait for the controller's acknowledgement, ms. Default 50 (the manual gives 10 ms).
    pub ack_timeout_ms: u64,
}

impl Default for RoboClawParams {
    fn default() -> Self {
        Self {
            address: 0x80,
            baud_rate: 38_400,
            left_channel: Channel::M1,
            invert_left: false,
            invert_right: false,
            duty_per_mps: 2.0,
            deadband_duty: 0.0,
            max_duty: 1.0,
            watchdog_ms: 250,
            ack_timeout_ms: 50,
        }
    }
}

impl RoboClawParams {
    /// Rejects nonsense, naming the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(0x80..=0x87).contains(&self.address) {
            return Err("motors.address must be within 0x80..=0x87 (128..=135)".into());
        }
        if !(self.duty_per_mps.is_finite() && self.duty_per_mps > 0.0) {
            return Err("motors.duty_per_mps must be positive".into());
        }
        if !(0.0..1.0).contains(&self.deadband_duty) {
            return Err("motors.deadband_duty must be within [0, 1)".into());
        }
        if !(self.max_duty > 0.0 && self.max_duty <= 1.0) {
            return Err("motors.max_duty must be within (0, 1]".into());
        }
        if !(20..=25_000).contains(&self.watchdog_ms) {
            return Err("motors.watchdog_ms must be within 20..=25000".into());
        }
        if self.ack_timeout_ms == 0 || self.ack_timeout_ms > 1000 {
            return Err("motors.ack_timeout_ms must be within 1..=1000".into());
        }
        Ok(())
    }

    /// The signed duty (±32767) for wheel speed `v_mps` on a side with direction `invert`.
    pub fn duty_of_speed(&self, v_mps: f64, invert: bool) -> i16 {
        if !v_mps.is_finite() || v_mps.abs() < 1e-3 {
            return 0;
        }
        let frac = (self.deadband_duty + v_mps.abs() * self.duty_per_mps).min(self.max_duty);
        let d = (frac * 32767.0).round() as i16;
        let d = if v_mps < 0.0 { -d } else { d };
        if invert { -d } else { d }
    }

    /// The wheel speed a duty stands for: the calibration's inverse (0 within the deadband).
    /// The virtual controller uses it to move a simulated robot.
    pub fn speed_of_duty(&self, duty: i16, invert: bool) -> f64 {
        let d = if invert {
            -f64::from(duty)
        } else {
            f64::from(duty)
        };
        let frac = d.abs() / 32767.0;
        let v = ((frac - self.deadband_duty).max(0.0)) / self.duty_per_mps;
        if d < 0.0 { -v } else { v }
    }

    /// The duty pair (M1, M2) for a wheel command.
    pub fn duties(&self, cmd: WheelCmd) -> (i16, i16) {
        let l = self.duty_of_speed(cmd.left_mps, self.invert_left);
        let r = self.duty_of_speed(cmd.right_mps, self.invert_right);
        match self.left_channel {
            Channel::M1 => (l, r),
            Channel::M2 => (r, l),
        }
    }

    /// The wheel command a duty pair stands for.
    pub fn wheel_cmd(&self, m1: i16, m2: i16) -> WheelCmd {
        let (l, r) = match self.left_channel {
            Channel::M1 => (m1, m2),
            Channel::M2 => (m2, m1),
        };
        WheelCmd::new(
            self.speed_of_duty(l, self.invert_left),
            self.speed_of_duty(r, self.invert_right),
        )
    }
}

/// Counters of the motor driver.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RoboClawStats {
    /// Duty packets acknowledged.
    pub packets: u64,
    /// Times the watchdog stopped the motors.
    pub watchdog_stops: u64,
    /// Commands that failed (and stopped the motors).
    pub errors: u64,
}

struct Inner<T> {
    link: T,
    name: String,
    params: RoboClawParams,
    last_command: Instant,
    /// Whether the last duty sent was (0, 0).
    stopped: bool,
    stats: RoboClawStats,
}

impl<T: Transport> Inner<T> {
    fn send(&mut self, pkt: &[u8], what: &str) -> Result<(), DeviceError> {
        let _ = self.link.discard_input();
        let timeout = Duration::from_millis(self.params.ack_timeout_ms);
        let _ = self.link.set_timeout(timeout);
        let lost = |name: &str, e: io::Error| DeviceError::Disconnected {
            device: name.to_string(),
            reason: format!("{what}: {e}"),
        };
        self.link
            .write_all(pkt)
            .and_then(|_| self.link.flush())
            .map_err(|e| lost(&self.name, e))?;
        let deadline = Instant::now() + timeout;
        let mut b = [0u8; 1];
        loop {
            match self.link.read(&mut b) {
                Ok(1) if b[0] == ACK => return Ok(()),
                Ok(1) => {
                    return Err(DeviceError::Protocol {
                        device: self.name.clone(),
                        command: what.to_string(),
                        reason: format!(
                            "answered 0x{:02x} instead of the 0xFF acknowledgement",
                            b[0]
                        ),
                    });
                }
                Ok(_) => return Err(lost(&self.name, io::ErrorKind::UnexpectedEof.into())),
                Err(e) if is_timeout(&e) && Instant::now() < deadline => {}
                Err(e) if is_timeout(&e) => {
                    return Err(DeviceError::Timeout {
                        device: self.name.clone(),
                        what: format!("the acknowledgement of {what}"),
                        waited_ms: self.params.ack_timeout_ms,
                    });
                }
                Err(e) => return Err(lost(&self.name, e)),
            }
        }
    }

    fn duty(&mut self, m1: i16, m2: i16) -> Result<(), DeviceError> {
        let pkt = duty_packet(self.params.address, m1, m2);
        self.send(&pkt, "drive M1/M2 duty (34)")?;
        self.stats.packets += 1;
        self.stopped = m1 == 0 && m2 == 0;
        Ok(())
    }

    /// Zero duty, retried once (the manual: after a failed packet, 10 ms of silence clears the
    /// controller's buffer).
    fn stop(&mut self) -> Result<(), DeviceError> {
        match self.duty(0, 0) {
            Ok(()) => Ok(()),
            Err(_) => {
                thread::sleep(Duration::from_millis(12));
                self.duty(0, 0)
            }
        }
    }
}

/// A RoboClaw as the robot's [`Drive`], with a watchdog thread.
pub struct RoboClaw<T: Transport + Send + 'static> {
    inner: Arc<Mutex<Inner<T>>>,
    quit: Arc<AtomicBool>,
    watchdog: Option<JoinHandle<()>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic elsewhere must not keep the motors from being stopped.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl<T: Transport + Send + 'static> RoboClaw<T> {
    /// Takes over the controller on `link`: sets its own serial timeout (the backstop if this
    /// process dies), stops the motors, starts the watchdog.
    pub fn open(link: T, name: &str, params: RoboClawParams) -> Result<Self, DeviceError> {
        params.validate().map_err(|reason| DeviceError::Protocol {
            device: name.to_string(),
            command: "open".into(),
            reason,
        })?;
        let mut inner = Inner {
            link,
            name: name.to_string(),
            last_command: Instant::now(),
            stopped: false,
            stats: RoboClawStats::default(),
            params,
        };
        // Round the watchdog up to the controller's 100 ms units, at least one unit.
        let units = inner.params.watchdog_ms.div_ceil(100).clamp(1, 255) as u8;
        let pkt = packet(inner.params.address, SET_SERIAL_TIMEOUT, &[units]);
        inner.send(&pkt, "set serial timeout (14)")?;
        inner.stop()?;
        let inner = Arc::new(Mutex::new(inner));
        let quit = Arc::new(AtomicBool::new(false));
        let watchdog = {
            let (inner, quit) = (inner.clone(), quit.clone());
            thread::Builder::new()
                .name("roboclaw-watchdog".into())
                .spawn(move || watchdog(&inner, &quit))
                .map_err(|e| DeviceError::Io {
                    device: name.to_string(),
                    source: e,
                })?
        };
        Ok(Self {
            inner,
            quit,
            watchdog: Some(watchdog),
        })
    }

    /// Counters.
    pub fn stats(&self) -> RoboClawStats {
        lock(&self.inner).stats
    }

    /// The parameters.
    pub fn params(&self) -> RoboClawParams {
        lock(&self.inner).params.clone()
    }
}

/// Stops the motors once when no command came within the timeout; keeps trying while the
/// stop fails.
fn watchdog<T: Transport>(inner: &Mutex<Inner<T>>, quit: &AtomicBool) {
    while !quit.load(Ordering::Relaxed) {
        thread::sleep(Duration::from_millis(10));
        let mut g = lock(inner);
        let limit = Duration::from_millis(g.params.watchdog_ms);
        if !g.stopped && g.last_command.elapsed() >= limit && g.stop().is_ok() {
            g.stats.watchdog_stops += 1;
        }
    }
}

impl<T: Transport + Send + 'static> Drive for RoboClaw<T> {
    /// Sends the duties for `cmd`. On failure the motors are stopped (best effort) and the
    /// error returned.
    fn command(&mut self, cmd: WheelCmd) -> Result<(), DeviceError> {
        let mut g = lock(&self.inner);
        let (m1, m2) = g.params.duties(cmd);
        g.last_command = Instant::now();
        match g.duty(m1, m2) {
            Ok(()) => Ok(()),
            Err(e) => {
                g.stats.errors += 1;
                g.stopped = false;
                let _ = g.stop();
                Err(e)
            }
        }
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        let mut g = lock(&self.inner);
        g.last_command = Instant::now();
        g.stop()
    }
}

impl<T: Transport + Send + 'static> Drop for RoboClaw<T> {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Relaxed);
        if let Some(h) = self.watchdog.take() {
            let _ = h.join();
        }
        let _ = lock(&self.inner).stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc16_ccitt_check_value() {
        // The CRC-16/XMODEM check value (poly 0x1021, init 0).
        assert_eq!(crc16(b"123456789"), 0x31C3);
        assert_eq!(crc16(&[]), 0);
    }

    #[test]
    fn duty_packet_layout() {
        let p = duty_packet(0x80, 16383, -16383);
        assert_eq!(&p[..6], &[0x80, 34, 0x3F, 0xFF, 0xC0, 0x01]);
        assert_eq!(u16::from_be_bytes([p[6], p[7]]), crc16(&p[..6]));
    }

    #[test]
    fn calibration_round_trips_and_clamps() {
        let p = RoboClawParams {
            deadband_duty: 0.1,
            left_channel: Channel::M2,
            invert_right: true,
            ..RoboClawParams::default()
        };
        assert!(p.validate().is_ok());
        let (m1, m2) = p.duties(WheelCmd::new(0.2, 0.1));
        // Left on M2: 0.1 + 0.4 = 0.5 → 16384; right on M1, inverted: −(0.1 + 0.2).
        assert_eq!((m1, m2), (-9830, 16384));
        let back = p.wheel_cmd(m1, m2);
        assert!((back.left_mps - 0.2).abs() < 1e-4 && (back.right_mps - 0.1).abs() < 1e-4);
        // Clamped to full duty; the inverted right side turns −5 m/s into +100 %.
        assert_eq!(p.duties(WheelCmd::new(5.0, -5.0)), (32767, 32767));
        assert_eq!(p.duties(WheelCmd::STOP), (0, 0));
        assert_eq!(p.duties(WheelCmd::new(f64::NAN, 0.0)), (0, 0));
        let bad = RoboClawParams {
            address: 3,
            ..RoboClawParams::default()
        };
        assert!(bad.validate().unwrap_err().contains("address"));
    }
}
