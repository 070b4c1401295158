//! The driver through the faults of issue 16, deterministically, over scripted links: a stream
//! that went quiet while stale blocks were still on their way restarts (`QT` first; a `99`
//! block is never a command's reply, even with the command's echo), and a corrupt byte in the
//! opening handshake costs a retry after `QT` and a drain, not the open.

use crate::common::{Scripted, Synthetic, open_replies, recorded_reply};
use odoless_hw::scip::{ReplyBuilder, ScanKind, ScanRange, Status};
use odoless_hw::virtual_utm::encode_scan;
use odoless_hw::{UtmParams, UtmSession};
use odoless_robot::{DeviceError, LaserSpec, Scan};

const MD: &str = "MD0000108000000";

fn md_block(scan: &Scan, ts: u32) -> Vec<u8> {
    let spec = LaserSpec::default();
    let data = encode_scan(scan, &spec, ScanKind::Distance, ScanRange::full(&spec));
    ReplyBuilder::new(MD.as_bytes(), Status::STREAMING)
        .timestamp(ts)
        .data(&data)
        .finish()
}

fn ack(line: &str) -> Vec<u8> {
    ReplyBuilder::new(line.as_bytes(), Status::OK).finish()
}

fn cat(parts: &[&[u8]]) -> Vec<u8> {
    parts.concat()
}

fn params(tm_samples: u32) -> UtmParams {
    UtmParams {
        timeout_ms: 60,
        tm_samples,
        ..UtmParams::default()
    }
}

fn lines(written: &std::sync::Mutex<Vec<Vec<u8>>>) -> Vec<String> {
    written
        .lock()
        .unwrap()
        .iter()
        .map(|l| String::from_utf8_lossy(l).into_owned())
        .collect()
}

/// Issue 16.1 as the driver sees it: the first `MD` is acknowledged, then nothing comes in
/// time; when the held-up bytes arrive, blocks of the old stream come before the `QT` reply
/// and before the new `MD`'s acknowledgement, with exactly that `MD`'s echo.
#[test]
fn a_stalled_stream_restarts_past_stale_blocks_with_the_same_echo() {
    let want = Synthetic::expected(16, 4);
    let mut replies = open_replies();
    replies.push((MD, ack(MD)));
    replies.push(("QT", cat(&[&md_block(&want[0], 100), &ack("QT")])));
    replies.push((
        MD,
        cat(&[
            &md_block(&want[1], 125),
            &ack(MD),
            &md_block(&want[2], 150),
            &md_block(&want[3], 175),
        ]),
    ));
    let link = Scripted::new(replies, Vec::new());
    let written = link.written.clone();
    let mut s = UtmSession::open(link, "stall", params(0)).unwrap();
    let e = s.next_scan().unwrap_err();
    assert!(matches!(e, DeviceError::Timeout { .. }), "{e}");
    let a = s.next_scan().unwrap();
    let b = s.next_scan().unwrap();
    assert_eq!(a.ranges_mm, want[2].ranges_mm);
    assert_eq!(b.ranges_mm, want[3].ranges_mm);
    assert_eq!(lines(&written), ["QT", "PP", "VV", "II", MD, "QT", MD]);
    // Stale blocks are not corrupt frames.
    assert_eq!(s.stats().corrupt, 0);
}

/// The recorded `II` reply with one byte of its MODL line flipped.
fn corrupt_ii() -> Vec<u8> {
    let mut ii = recorded_reply("II");
    let at = ii.windows(5).position(|w| w == b"MODL:").unwrap() + 6;
    ii[at] ^= 1;
    ii
}

/// Issue 16.2: a checksum error in `II` makes the driver send `QT`, drain, and start over.
#[test]
fn a_corrupt_ii_reply_costs_one_handshake_retry() {
    let mut replies = open_replies();
    let ii = replies.iter().position(|(l, _)| *l == "II").unwrap();
    replies.insert(ii, ("II", corrupt_ii()));
    let link = Scripted::new(replies, Vec::new());
    let written = link.written.clone();
    let s = UtmSession::open(link, "corrupt-ii", params(0)).unwrap();
    assert_eq!(s.stats().handshake_retries, 1);
    assert_eq!(s.identity().get("STAT"), Some("Sensor works well."));
    assert_eq!(
        lines(&written),
        ["QT", "PP", "VV", "II", "QT", "QT", "PP", "VV", "II"]
    );
}

/// Issue 16.2 in the clock pairing: a corrupt `TM1` timestamp; the retry leaves and re-enters
/// time-adjust mode.
#[test]
fn a_corrupt_tm1_reply_costs_one_handshake_retry() {
    let tm1 = |ms: u32| ReplyBuilder::new(b"TM1", Status::OK).timestamp(ms).finish();
    let mut bad = tm1(5000);
    bad[8] ^= 1; // the first timestamp character, after "TM1\n00P\n"
    let mut replies = open_replies();
    replies.extend([
        ("TM0", ack("TM0")),
        ("TM1", bad),
        ("TM1", tm1(5010)),
        ("TM2", ack("TM2")),
    ]);
    let link = Scripted::new(replies, Vec::new());
    let written = link.written.clone();
    let s = UtmSession::open(link, "corrupt-tm1", params(2)).unwrap();
    assert_eq!(s.stats().handshake_retries, 1);
    assert!(s.clock_sync().is_some());
    let w = lines(&written);
    assert_eq!(&w[..6], ["QT", "PP", "VV", "II", "TM0", "TM1"]);
    assert_eq!(&w[6..8], ["QT", "QT"], "QT and a drain, then the probe");
    assert_eq!(&w[w.len() - 4..], ["TM0", "TM1", "TM1", "TM2"]);
}

/// A sensor that keeps answering garbage fails the open after `handshake_attempts`, naming
/// the checksum error.
#[test]
fn a_handshake_that_stays_corrupt_fails_after_its_attempts() {
    let mut replies = open_replies();
    for (l, r) in replies.iter_mut() {
        if *l == "II" {
            *r = corrupt_ii();
        }
    }
    let link = Scripted::new(replies, Vec::new());
    let written = link.written.clone();
    let Err(e) = UtmSession::open(link, "garbage", params(0)) else {
        panic!("a corrupt II every time must fail the open");
    };
    assert!(e.to_string().contains("checksum mismatch"), "{e}");
    assert!(
        e.to_string().contains("the last of 3 handshake attempts"),
        "{e}"
    );
    let ii = lines(&written).iter().filter(|l| *l == "II").count();
    assert_eq!(ii, UtmParams::default().handshake_attempts as usize);
}
