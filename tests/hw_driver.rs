//! The project's UTM-30LX driver against `odoless sim laser` over a real pty and over TCP: the
//! scans that come out are the simulator's. And `odoless scan` against the same device.

use odoless_hw::{Endpoint, UtmLaser, UtmParams};
use odoless_robot::{Laser, Scan};
use std::path::{Path, PathBuf};
use std::process::Command;

mod hw_common;
use hw_common::{SCENARIO, VirtualLaser};

fn sim_scans(seed: u64, n: usize) -> Vec<Scan> {
    let (_, mut sim) = odoless::sim_cmd::load_sim(Path::new(SCENARIO), Some(seed)).unwrap();
    (0..n).map(|_| sim.next_scan().unwrap()).collect()
}

fn check(got: &[Scan], want: &[Scan], intensities: bool) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert_eq!(g.first_step, w.first_step, "scan {i}");
        assert_eq!(g.ranges_mm, w.ranges_mm, "scan {i}: ranges");
        if intensities {
            assert_eq!(g.intensities, w.intensities, "scan {i}: intensities");
        }
    }
    for w in got.windows(2) {
        let dt = w[1].stamp_s - w[0].stamp_s;
        assert!(dt > 0.015 && dt < 2.0, "sensor stamps {dt} s apart");
    }
}

#[test]
fn driver_over_the_pty_gets_the_simulator_scans() {
    let link = std::env::temp_dir().join(format!("odoless-hw-driver-{}", std::process::id()));
    let device = VirtualLaser::start(2, &["--pty", link.to_str().unwrap()]);
    assert_eq!(PathBuf::from(&device.at), link);
    let params = UtmParams {
        intensities: true,
        ..UtmParams::default()
    };
    let mut laser = UtmLaser::open(Endpoint::Serial(link.clone()), params).unwrap();
    let got: Vec<Scan> = (0..12).map(|_| laser.next_scan().unwrap()).collect();
    check(&got, &sim_scans(2, 12), true);
    assert_eq!(laser.stats().corrupt, 0);
    drop(laser);
    drop(device);
    // Killed, the server cannot remove its symlink; the test does.
    let _ = std::fs::remove_file(&link);
}

#[test]
fn driver_over_tcp_gets_the_simulator_scans() {
    let device = VirtualLaser::start(4, &["--tcp", "127.0.0.1:0"]);
    let ep = Endpoint::parse(&format!("tcp://{}", device.at));
    let mut laser = UtmLaser::open(ep, UtmParams::default()).unwrap();
    assert_eq!(laser.spec(), &odoless_robot::LaserSpec::utm_30lx());
    let got: Vec<Scan> = (0..12).map(|_| laser.next_scan().unwrap()).collect();
    check(&got, &sim_scans(4, 12), false);
    assert!(got.iter().all(|s| s.intensities.is_none()));
}

#[test]
fn odoless_scan_prints_identity_and_statistics() {
    let device = VirtualLaser::start(1, &["--tcp", "127.0.0.1:0"]);
    let out = Command::new(env!("CARGO_BIN_EXE_odoless"))
        .args([
            "scan",
            "--laser",
            &format!("tcp://{}", device.at),
            "--count",
            "20",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("device: SOKUIKI Sensor TOP-URG UTM-30LX (firmware P.1.05"),
        "{stdout}"
    );
    assert!(
        stdout.contains("model UTM-30LX: steps 0..1080 (front 540)"),
        "{stdout}"
    );
    let total = stdout
        .lines()
        .find(|l| l.starts_with("total: 20 scans in"))
        .unwrap_or_else(|| panic!("{stdout}"));
    // The paper arena is 2 m × 2 m: every range is short.
    let max: u32 = total
        .rsplit(".. ")
        .next()
        .and_then(|r| r.trim_end_matches(" mm").parse().ok())
        .unwrap_or_else(|| panic!("{total}"));
    assert!(max < 3000, "{total}");
    assert!(
        stdout.contains("frames skipped as corrupt: 0, reopens: 0"),
        "{stdout}"
    );
}

#[test]
fn odoless_scan_names_a_missing_device() {
    let out = Command::new(env!("CARGO_BIN_EXE_odoless"))
        .args(["scan", "--laser", "/nonexistent/ttyACM7", "--count", "1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/ttyACM7"), "{err}");
}
