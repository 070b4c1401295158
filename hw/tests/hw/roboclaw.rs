//! The RoboClaw driver against the virtual controller over a real pty: every packet's CRC is
//! checked, every duty is recorded, and the motors stop on the watchdog, on errors and on drop.

use odoless_hw::roboclaw::packet;
use odoless_hw::virtual_roboclaw::DutySource;
use odoless_hw::{RoboClaw, RoboClawParams, VirtualRoboClawPty, open_serial};
use odoless_robot::{Drive, WheelCmd};
use std::io::Write;
use std::thread;
use std::time::{Duration, Instant};

fn controller() -> (VirtualRoboClawPty, RoboClaw<serialport::TTYPort>) {
    let dev = VirtualRoboClawPty::spawn(0x80, None).unwrap();
    let link = open_serial(dev.path(), 38_400).unwrap();
    let motors = RoboClaw::open(link, "virtual roboclaw", RoboClawParams::default()).unwrap();
    (dev, motors)
}

/// Waits (generously) until `f` holds for the controller's log.
fn eventually(dev: &VirtualRoboClawPty, what: &str, f: impl Fn(&odoless_hw::RoboClawLog) -> bool) {
    let t = Instant::now();
    while !f(&dev.log()) {
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "{what}: {:?}",
            dev.log()
        );
        thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn commands_arrive_with_valid_crcs_as_calibrated_duties() {
    let (dev, mut motors) = controller();
    let p = RoboClawParams::default();
    let cmds = [
        WheelCmd::new(0.25, 0.25),
        WheelCmd::new(0.1, -0.1),
        WheelCmd::new(-0.4, 0.3),
        WheelCmd::new(2.0, -2.0), // clamped to full duty
    ];
    for c in cmds {
        motors.command(c).unwrap();
    }
    let log = dev.log();
    assert_eq!(log.crc_errors, 0);
    assert_eq!(log.serial_timeout, 3, "250 ms rounded up to 100 ms units");
    // open: one stop; then the four commands, in order, as calibrated.
    let got: Vec<(i16, i16)> = log.duties.iter().map(|d| (d.m1, d.m2)).collect();
    let mut want = vec![(0, 0)];
    want.extend(cmds.iter().map(|c| p.duties(*c)));
    assert_eq!(got, want);
    assert_eq!(want[1], (16384, 16384));
    assert_eq!(want[4], (32767, -32767));
    assert!(log.duties.iter().all(|d| d.source == DutySource::Command));
    assert_eq!(motors.stats().packets, 5);
    assert_eq!(log.acked, 6, "serial timeout + 5 duty packets");
}

#[test]
fn the_watchdog_stops_silent_motors() {
    let (dev, mut motors) = controller();
    let t = Instant::now();
    motors.command(WheelCmd::new(0.2, 0.2)).unwrap();
    eventually(&dev, "watchdog stop", |l| {
        l.duties.len() == 3 && l.current() == (0, 0)
    });
    // Not before the 250 ms timeout (measured from before the command was sent).
    let stop = dev.log().duties[2];
    assert!(
        stop.at - t >= Duration::from_millis(250),
        "{:?}",
        stop.at - t
    );
    assert_eq!(motors.stats().watchdog_stops, 1);
    // Commands keep the motors going while they come in time (checked only if this loaded
    // machine really sent them in time).
    let mut last = Instant::now();
    let mut worst = Duration::ZERO;
    for _ in 0..10 {
        motors.command(WheelCmd::new(0.2, 0.2)).unwrap();
        worst = worst.max(last.elapsed());
        last = Instant::now();
        thread::sleep(Duration::from_millis(20));
    }
    if worst < Duration::from_millis(200) {
        assert_eq!(motors.stats().watchdog_stops, 1, "worst gap {worst:?}");
    }
}

#[test]
fn an_unacknowledged_command_is_an_error_and_stops_the_motors() {
    let (dev, mut motors) = controller();
    motors.command(WheelCmd::new(0.2, 0.2)).unwrap();
    dev.set_drop_acks(true);
    let err = motors.command(WheelCmd::new(0.3, 0.3)).unwrap_err();
    assert!(err.to_string().contains("acknowledgement"), "{err}");
    // The failed command, then the stop the driver sent after it.
    eventually(&dev, "stop after error", |l| l.current() == (0, 0));
    assert_eq!(motors.stats().errors, 1);
    dev.set_drop_acks(false);
    motors.command(WheelCmd::new(0.1, 0.1)).unwrap();
}

#[test]
fn drop_stops_the_motors() {
    let (dev, mut motors) = controller();
    motors.command(WheelCmd::new(0.3, -0.3)).unwrap();
    drop(motors);
    let log = dev.log();
    assert_eq!(log.current(), (0, 0));
    assert_eq!(log.duties.last().unwrap().source, DutySource::Command);
}

#[test]
fn the_virtual_controller_rejects_bad_crcs_and_stops_on_its_own_timeout() {
    let dev = VirtualRoboClawPty::spawn(0x80, None).unwrap();
    let mut link = open_serial(dev.path(), 38_400).unwrap();
    let mut bad = odoless_hw::roboclaw::duty_packet(0x80, 1000, 1000);
    let n = bad.len();
    bad[n - 1] ^= 1;
    link.write_all(&bad).unwrap();
    eventually(&dev, "crc error", |l| l.crc_errors == 1);
    assert!(dev.log().duties.is_empty(), "a bad packet is not executed");
    // Serial timeout 1 (100 ms), then a duty: the controller stops by itself after 100 ms.
    link.write_all(&packet(0x80, 14, &[1])).unwrap();
    link.write_all(&odoless_hw::roboclaw::duty_packet(0x80, 500, -500))
        .unwrap();
    eventually(&dev, "serial timeout", |l| {
        l.duties
            .last()
            .is_some_and(|d| d.source == DutySource::SerialTimeout)
    });
    assert_eq!(dev.log().duties[0].m1, 500);
}
