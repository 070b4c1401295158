//! Against real hardware: run with `cargo test -p odoless-hw --release -- --ignored` on the
//! robot. `ODOLESS_LASER` (default `/dev/ttyACM0`, or `tcp://HOST:PORT`) and `ODOLESS_MOTORS`
//! (default `/dev/ttyACM1`) name the devices. The motor test turns the wheels slowly for half a
//! second: lift the robot first.

use crate::common::Synthetic;
use odoless_hw::scip::Reply;
use odoless_hw::{
    Connect, Endpoint, RoboClaw, RoboClawParams, UtmLaser, UtmParams, UtmSession, VirtualUtm,
    open_serial,
};
use odoless_robot::{Drive, Laser, WheelCmd};
use std::time::{Duration, Instant};

fn env_or(key: &str, default: &str) -> String {
    std::env::var(key).unwrap_or_else(|_| default.to_string())
}

#[test]
#[ignore = "needs a UTM-30LX"]
fn real_utm_30lx_streams_at_40_hz() {
    let ep = Endpoint::parse(&env_or("ODOLESS_LASER", "/dev/ttyACM0"));
    let params = UtmParams {
        intensities: true,
        ..UtmParams::default()
    };
    let mut laser = UtmLaser::open(ep, params).unwrap();
    assert_eq!(laser.spec().step_count(), 1081);
    let t = Instant::now();
    for _ in 0..80 {
        let s = laser.next_scan().unwrap();
        assert_eq!(s.ranges_mm.len(), 1081);
        assert_eq!(s.intensities.as_ref().map(Vec::len), Some(1081));
    }
    let hz = 80.0 / t.elapsed().as_secs_f64();
    assert!((35.0..45.0).contains(&hz), "{hz} Hz");
    assert_eq!(laser.stats().corrupt, 0);
}

/// What the virtual UTM-30LX refuses because the sources show no UTM-30LX answering it (the
/// recorded real session has none of these; scip2.md §5.2, §5.7, §5.9): the real sensor must
/// answer each with the same status. `GE` is sent with the laser on, `RB` once only (a UST
/// reboots on the second), followed by `QT`. Settles issue 16.5 on hardware.
#[test]
#[ignore = "needs a UTM-30LX"]
fn real_utm_30lx_answers_the_ust_extensions_as_the_virtual_one() {
    let mut ep = Endpoint::parse(&env_or("ODOLESS_LASER", "/dev/ttyACM0"));
    let params = UtmParams {
        tm_samples: 0,
        ..UtmParams::default()
    };
    let link = ep.connect().unwrap();
    let mut real = UtmSession::open(link, &ep.name(), params).unwrap();
    let mut virt = VirtualUtm::new(Synthetic::new(1));
    let now = Instant::now();
    for line in ["BM", "GE0000108000", "QT", "RT", "%ST", "RB", "QT"] {
        let got = real.request_line(line).unwrap().status;
        let reply = virt
            .handle_line(line.as_bytes(), now)
            .expect("the virtual device answers each of these at once");
        let want = Reply::parse(&reply).unwrap().status;
        eprintln!("{line}: real {got}, virtual {want}");
        assert_eq!(got, want, "{line}");
    }
}

#[test]
#[ignore = "needs a RoboClaw with the wheels off the ground"]
fn real_roboclaw_runs_and_stops() {
    let path = env_or("ODOLESS_MOTORS", "/dev/ttyACM1");
    let params = RoboClawParams::default();
    let link = open_serial(path.as_ref(), params.baud_rate).unwrap();
    let mut m = RoboClaw::open(link, &path, params).unwrap();
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(500) {
        m.command(WheelCmd::new(0.05, 0.05)).unwrap();
        std::thread::sleep(Duration::from_millis(25));
    }
    m.stop().unwrap();
    assert_eq!(m.stats().errors, 0);
}
