//! Against real hardware: run with `cargo test -p odoless-hw --release -- --ignored` on the
//! robot. `ODOLESS_LASER` (default `/dev/ttyACM0`, or `tcp://HOST:PORT`) and `ODOLESS_MOTORS`
//! (default `/dev/ttyACM1`) name the devices. The motor test turns the wheels slowly for half a
//! second: lift the robot first.

use odoless_hw::{Endpoint, RoboClaw, RoboClawParams, UtmLaser, UtmParams, open_serial};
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
