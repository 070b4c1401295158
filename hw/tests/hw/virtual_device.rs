//! The project's driver against its own virtual UTM-30LX over a real pty and over TCP: the
//! scans that come out are the scans the source put in.

use crate::common::{Synthetic, assert_same_scans};
use odoless_hw::scip::{Reply, Status};
use odoless_hw::{
    Endpoint, PtyDevice, ServeEnd, UtmLaser, UtmParams, VirtualUtm, VirtualUtmConfig, serve_pty,
    serve_tcp,
};
use odoless_robot::{DeviceError, Laser, Scan};
use std::net::TcpListener;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

fn temp_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("odoless-hw-{name}-{}", std::process::id()))
}

struct Server {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<ServeEnd>>,
}

impl Server {
    fn finish(mut self) -> ServeEnd {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.take().unwrap().join().unwrap()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn pty_server(seed: u64, link: PathBuf, cfg: VirtualUtmConfig) -> Server {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    let handle = thread::spawn(move || {
        let mut pty = PtyDevice::create(Some(&link)).unwrap();
        tx.send(()).unwrap();
        let mut dev = VirtualUtm::with_config(Synthetic::new(seed), cfg);
        serve_pty(&mut dev, &mut pty, &s, |_| {}).unwrap()
    });
    rx.recv().unwrap();
    Server {
        stop,
        handle: Some(handle),
    }
}

fn tcp_server(seed: u64, listener: TcpListener) -> Server {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let handle = thread::spawn(move || {
        let mut dev = VirtualUtm::new(Synthetic::new(seed));
        serve_tcp(&mut dev, &listener, &s, |_| {}).unwrap()
    });
    Server {
        stop,
        handle: Some(handle),
    }
}

fn scans<L: Laser>(laser: &mut L, n: usize) -> Vec<Scan> {
    (0..n).map(|_| laser.next_scan().unwrap()).collect()
}

/// Stamps advance by about one period (25 ms) of the device's live clock; generous bounds.
fn assert_live_stamps(scans: &[Scan]) {
    for w in scans.windows(2) {
        let dt = w[1].stamp_s - w[0].stamp_s;
        assert!(
            dt > 0.015 && dt < 2.0,
            "stamps {} → {}",
            w[0].stamp_s,
            w[1].stamp_s
        );
    }
}

#[test]
fn driver_over_a_real_pty_gets_the_source_scans() {
    let link = temp_path("pty");
    let server = pty_server(7, link.clone(), VirtualUtmConfig::default());
    let ep = Endpoint::Serial(link.clone());
    let params = UtmParams {
        intensities: true,
        ..UtmParams::default()
    };
    {
        let mut laser = UtmLaser::open(ep.clone(), params).unwrap();
        let s = laser.session().unwrap();
        assert_eq!(
            s.identity().get("PROD"),
            Some("SOKUIKI Sensor TOP-URG UTM-30LX")
        );
        let sync = s.clock_sync().unwrap();
        assert!(sync.uncertainty_s < 0.5);
        let got = scans(&mut laser, 12);
        assert_same_scans(&got, &Synthetic::expected(7, 12), true);
        assert_live_stamps(&got);
        assert_eq!(laser.stats().corrupt, 0);
        // Host stamps: the last scan's first step was measured before now, not long before.
        let host = laser.session().unwrap().last_host_stamp_s().unwrap();
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs_f64();
        assert!(
            host < now && host > now - 1.0,
            "host stamp {host}, now {now}"
        );
    }
    // A second client on the same pty (the first one closed it): the stream continues with
    // the source's next scans, and no stale bytes of the first session confuse it.
    let mut laser = UtmLaser::open(ep, UtmParams::default()).unwrap();
    let got = scans(&mut laser, 3);
    let all = Synthetic::expected(7, 40);
    let first = all
        .iter()
        .position(|s| s.ranges_mm == got[0].ranges_mm)
        .expect("a source scan");
    assert!(first >= 12);
    assert_same_scans(&got, &strip(&all[first..first + 3]), false);
    drop(laser);
    assert_eq!(server.finish(), ServeEnd::Stopped);
    assert!(!link.exists(), "the symlink is removed with the device");
}

fn strip(s: &[Scan]) -> Vec<Scan> {
    s.iter()
        .map(|s| Scan {
            intensities: None,
            ..s.clone()
        })
        .collect()
}

#[test]
fn driver_over_tcp_gets_the_source_scans() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let server = tcp_server(11, listener);
    let mut laser = UtmLaser::open(
        Endpoint::parse(&format!("tcp://{addr}")),
        UtmParams::default(),
    )
    .unwrap();
    assert_eq!(laser.spec(), &odoless_robot::LaserSpec::utm_30lx());
    let got = scans(&mut laser, 10);
    assert_same_scans(&got, &strip(&Synthetic::expected(11, 10)), false);
    assert_live_stamps(&got);
    drop(laser);
    server.finish();
}

#[test]
fn unplug_is_a_clear_error_and_the_driver_reopens() {
    let link = temp_path("unplug");
    let server = pty_server(3, link.clone(), VirtualUtmConfig::default());
    let mut laser = UtmLaser::open(Endpoint::Serial(link.clone()), UtmParams::default()).unwrap();
    scans(&mut laser, 2);
    // Unplug: the device (pty master) goes away.
    server.finish();
    let err = loop {
        match laser.next_scan() {
            Ok(_) => continue, // scans already in the buffer
            Err(e) => break e,
        }
    };
    assert!(matches!(err, DeviceError::Disconnected { .. }), "{err}");
    assert!(!laser.is_connected());
    // Still unplugged: reopening fails at once, with the path in the message.
    let err = laser.next_scan().unwrap_err();
    assert!(
        err.to_string().contains(&link.display().to_string()),
        "{err}"
    );
    // Plugged back in: scans again.
    let server = pty_server(5, link.clone(), VirtualUtmConfig::default());
    let got = scans(&mut laser, 3);
    assert_same_scans(&got, &strip(&Synthetic::expected(5, 3)), false);
    assert_eq!(laser.stats().reopens, 1);
    drop(laser);
    server.finish();
}

#[test]
fn the_24_bit_clock_wraps_and_the_driver_unwraps_it() {
    let link = temp_path("wrap");
    // Start 300 ms before the wrap: the clock pairing and the first scans straddle it.
    let cfg = VirtualUtmConfig {
        clock_start_ms: (1 << 24) - 300,
        ..VirtualUtmConfig::default()
    };
    let server = pty_server(9, link.clone(), cfg);
    let params = UtmParams {
        tm_samples: 2,
        ..UtmParams::default()
    };
    let mut laser = UtmLaser::open(Endpoint::Serial(link), params).unwrap();
    let got = scans(&mut laser, 30);
    assert_live_stamps(&got);
    assert!(got.last().unwrap().stamp_s > f64::from(1u32 << 24) / 1000.0);
    drop(laser);
    server.finish();
}

#[test]
fn device_state_machine() {
    let mut d = VirtualUtm::new(Synthetic::new(1));
    let t0 = Instant::now();
    let status = |d: &mut VirtualUtm<Synthetic>, line: &str| {
        let r = d.handle_line(line.as_bytes(), t0).expect("a reply");
        Reply::parse(&r).unwrap().status
    };
    assert_eq!(status(&mut d, "GD0000108000"), Status::LASER_OFF);
    assert_eq!(status(&mut d, "%ST"), Status::UNDEFINED);
    assert_eq!(status(&mut d, "GE0000108000"), Status::UNDEFINED);
    assert_eq!(status(&mut d, "RT"), Status::UNDEFINED);
    // RB twice: a UST reboots (01, then 00); no source shows a UTM-30LX doing so.
    assert_eq!(status(&mut d, "RB"), Status::UNDEFINED);
    assert_eq!(status(&mut d, "RB"), Status::UNDEFINED);
    assert_eq!(status(&mut d, "HS1"), Status::num(3));
    assert_eq!(status(&mut d, "SS115200"), Status::OK);
    assert_eq!(status(&mut d, "SS115200"), Status::num(3));
    assert_eq!(status(&mut d, "SS115201"), Status::num(2));
    assert_eq!(status(&mut d, "MD0000108100000"), Status::num(4));
    assert_eq!(status(&mut d, "MD0100000900000"), Status::num(5));
    // Time-adjust mode: TM1 reads the clock; other commands are refused with 0E.
    assert_eq!(status(&mut d, "TM1"), Status::num(4));
    assert_eq!(status(&mut d, "TM2"), Status::num(3));
    assert_eq!(status(&mut d, "TM0"), Status::OK);
    assert_eq!(status(&mut d, "TM0"), Status::num(2));
    assert_eq!(status(&mut d, "QT"), Status::UNDEFINED);
    let r = d.handle_line(b"TM1;a", t0).unwrap();
    let tm = Reply::parse(&r).unwrap();
    assert_eq!(tm.echo, b"TM1;a");
    assert_eq!(tm.timer_ms().unwrap(), d.clock_ms(t0));
    assert_eq!(status(&mut d, "TM2"), Status::OK);
    // RS sets the clock to zero.
    assert_eq!(status(&mut d, "RS"), Status::OK);
    let r = d.handle_line(b"TM0", t0);
    assert!(r.is_some());
    let r = d
        .handle_line(b"TM1", t0 + Duration::from_millis(5))
        .unwrap();
    assert_eq!(Reply::parse(&r).unwrap().timer_ms().unwrap(), 5);
    assert_eq!(status(&mut d, "TM2"), Status::OK);
    // A finite MS with interval 1: acknowledgement now, scans one and two double-periods on,
    // with the count of scans still to come in the echo; then the laser is off again.
    let t = Instant::now();
    let ack = d.handle_line(b"MS0000108001102;x", t).unwrap();
    assert_eq!(ack, b"MS0000108001102;x\n00P\n\n");
    assert!(d.poll(t + Duration::from_millis(49)).unwrap().is_none());
    let s1 = d.poll(t + Duration::from_millis(50)).unwrap().unwrap();
    assert!(s1.starts_with(b"MS0000108001101;x\n99b\n"));
    assert!(d.poll(t + Duration::from_millis(60)).unwrap().is_none());
    let s2 = d.poll(t + Duration::from_millis(100)).unwrap().unwrap();
    assert!(s2.starts_with(b"MS0000108001100;x\n99b\n"));
    let scan = Reply::parse(&s2)
        .unwrap()
        .scan(odoless_hw::scip::ScanKind::Short, 1081)
        .unwrap();
    assert!(scan.ranges_mm.iter().all(|&r| r <= 4095));
    assert_eq!(d.stats().scans_pulled, 4);
    assert!(d.next_due().is_none());
    assert_eq!(status(&mut d, "GD0000108000"), Status::LASER_OFF);
}
