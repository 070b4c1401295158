//! The recorded session of a real UTM-30LX (firmware P.1.05), decoded exactly; the virtual
//! device and the driver checked against it byte for byte.

use crate::common::{Scripted, open_replies, recorded, recorded_replies, recorded_reply};
use odoless_hw::scip::{Reply, ReplyBuilder, ScanKind, Status, laser_spec};
use odoless_hw::{UtmParams, UtmSession, VirtualUtm};
use odoless_robot::LaserSpec;
use std::time::Instant;

#[test]
fn host_side_of_the_recording_is_the_documented_session() {
    let w = recorded("logw");
    assert_eq!(
        String::from_utf8(w).unwrap(),
        "VV\nVV\nPP\nII\nBM\nCR00\nVV\nPP\nII\nME0000108001101\n"
    );
}

#[test]
fn recorded_replies_decode_exactly() {
    let replies: Vec<Reply> = recorded_replies()
        .iter()
        .map(|b| Reply::parse(b).unwrap())
        .collect();
    let echoes: Vec<String> = replies
        .iter()
        .map(|r| String::from_utf8(r.echo.clone()).unwrap())
        .collect();
    assert_eq!(
        echoes,
        [
            "VV",
            "VV",
            "PP",
            "II",
            "BM",
            "CR00",
            "VV",
            "PP",
            "II",
            "ME0000108001101",
            "ME0000108001100"
        ]
    );
    // VV
    let vv = replies[0].info().unwrap();
    assert_eq!(
        vv[1],
        ("PROD".into(), "SOKUIKI Sensor TOP-URG UTM-30LX".into())
    );
    assert_eq!(vv[4], ("SERI".into(), "00903971".into()));
    // PP → exactly the UTM-30LX spec.
    let spec = laser_spec(&replies[2].info().unwrap()).unwrap();
    assert_eq!(spec, LaserSpec::utm_30lx());
    // II, with the comment included in the checksum (scip2.md §2.3).
    let ii = replies[3].info().unwrap();
    assert_eq!(ii.len(), 7);
    assert_eq!(ii[5], ("TIME".into(), "4991D0".into()));
    // BM → 02 (already on), CR → 04 (not supported).
    assert_eq!(replies[4].status, Status::num(2));
    assert_eq!(replies[4].status.meaning("BM"), "the laser is already on");
    assert_eq!(replies[5].status, Status::num(4));
    // The ME acknowledgement, then one scan.
    assert_eq!(replies[9].status, Status::OK);
    assert!(replies[9].lines.is_empty());
    let me = &replies[10];
    assert_eq!(me.status, Status::STREAMING);
    assert_eq!(me.lines.len(), 1 + 102);
    let scan = me.scan(ScanKind::WithIntensity, 1081).unwrap();
    assert_eq!(scan.timestamp_ms, 0x49_9269);
    let r = &scan.ranges_mm;
    let i = scan.intensities.as_ref().unwrap();
    assert_eq!((r.len(), i.len()), (1081, 1081));
    assert_eq!(r.iter().min(), Some(&45));
    assert_eq!(r.iter().max(), Some(&5856));
    assert_eq!(i.iter().min(), Some(&137));
    assert_eq!(i.iter().max(), Some(&16219));
    // The first pair, decoded by hand independently of the codec.
    let raw = &me.lines[1][..6];
    let d = |c: &[u8]| c.iter().fold(0u32, |v, &b| (v << 6) | u32::from(b - 0x30));
    assert_eq!((r[0], i[0]), (d(&raw[..3]), d(&raw[3..])));
    // The timestamp leads the scan by 28 ms against II's TIME:49924D (scip2.md §5.1).
    assert_eq!(scan.timestamp_ms - 0x49_924D, 28);
    // Re-encoding the decoded scan gives the recorded bytes back, byte for byte.
    let mut data = Vec::new();
    for (r, i) in r.iter().zip(i) {
        odoless_hw::scip::encode_value(*r, odoless_hw::scip::Encoding::Three, &mut data);
        odoless_hw::scip::encode_value(*i, odoless_hw::scip::Encoding::Three, &mut data);
    }
    let rebuilt = ReplyBuilder::new(b"ME0000108001100", Status::STREAMING)
        .timestamp(scan.timestamp_ms)
        .data(&data)
        .finish();
    assert_eq!(rebuilt, recorded_replies()[10]);
}

#[test]
fn virtual_device_answers_as_the_recorded_sensor() {
    let mut dev = VirtualUtm::new(crate::common::Synthetic::new(1));
    let now = Instant::now();
    for cmd in ["VV", "PP", "CR00"] {
        assert_eq!(
            dev.handle_line(cmd.as_bytes(), now).unwrap(),
            recorded_reply(cmd),
            "{cmd}"
        );
    }
    // BM: 00 the first time, then 02 as recorded.
    assert_eq!(dev.handle_line(b"BM", now).unwrap(), b"BM\n00P\n\n");
    assert_eq!(dev.handle_line(b"BM", now).unwrap(), recorded_reply("BM"));
    // II: identical except the live clock.
    let ii = dev.handle_line(b"II", now).unwrap();
    let rec = recorded_reply("II");
    let strip_time = |b: &[u8]| -> Vec<String> {
        String::from_utf8_lossy(b)
            .lines()
            .filter(|l| !l.starts_with("TIME:"))
            .map(str::to_string)
            .collect()
    };
    assert_eq!(strip_time(&ii), strip_time(&rec));
    let info = Reply::parse(&ii).unwrap().info().unwrap();
    let time = u32::from_str_radix(&info[5].1, 16).unwrap();
    assert!(time >= 0x49_91D0 && info[5].1.len() == 6, "{}", info[5].1);
}

#[test]
fn driver_opens_on_recorded_replies_and_decodes_the_recorded_scan() {
    // The recorded scan, re-echoed for the driver's ME request (cluster 00, count 00); its data
    // lines are the recorded bytes unchanged.
    let rec = recorded_replies()[10].clone();
    let body = &rec[b"ME0000108001100\n".len()..];
    let mut stream = b"ME0000108000000\n00P\n\n".to_vec();
    for _ in 0..2 {
        stream.extend_from_slice(b"ME0000108000000\n");
        stream.extend_from_slice(body);
    }
    let link = Scripted::new(open_replies(), stream);
    let params = UtmParams {
        intensities: true,
        tm_samples: 0,
        ..UtmParams::default()
    };
    let mut s = UtmSession::open(link, "recorded", params).unwrap();
    assert_eq!(s.spec(), &LaserSpec::utm_30lx());
    assert_eq!(s.identity().get("FIRM"), Some("P.1.05(17/Apr./2009)"));
    assert_eq!(s.identity().get("STAT"), Some("Sensor works well."));
    let want = Reply::parse(&rec)
        .unwrap()
        .scan(ScanKind::WithIntensity, 1081)
        .unwrap();
    for _ in 0..2 {
        let scan = s.next_scan().unwrap();
        assert_eq!(scan.ranges_mm, want.ranges_mm);
        assert_eq!(scan.intensities, want.intensities);
        assert_eq!(scan.first_step, 0);
        assert!((scan.stamp_s - f64::from(0x49_9269u32) / 1000.0).abs() < 1e-9);
    }
    assert_eq!(s.stats().corrupt, 0);
    assert!(s.last_host_stamp_s().is_some());
}
