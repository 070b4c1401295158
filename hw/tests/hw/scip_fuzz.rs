//! The decoder and the driver under random and mutated byte streams: no panic, no hang, and a
//! mutated frame is skipped, never delivered as a wrong scan.

use crate::common::{Scripted, Synthetic, open_replies};
use odoless_hw::scip::{Framer, Reply, ReplyBuilder, ScanKind, ScanRange, Status, laser_spec};
use odoless_hw::virtual_utm::encode_scan;
use odoless_hw::{UtmParams, UtmSession};
use odoless_robot::{DeviceError, LaserSpec, Scan};
use proptest::prelude::*;

const MD: &[u8] = b"MD0000108000000";

fn scan_reply(scan: &Scan, ts: u32) -> Vec<u8> {
    let spec = LaserSpec::default();
    let data = encode_scan(scan, &spec, ScanKind::Distance, ScanRange::full(&spec));
    ReplyBuilder::new(MD, Status::STREAMING)
        .timestamp(ts)
        .data(&data)
        .finish()
}

/// Runs every decoder entry point over `bytes`; the result does not matter, only that it
/// returns.
fn decode_everything(bytes: &[u8]) {
    let mut f = Framer::new();
    for chunk in bytes.chunks(97) {
        f.push(chunk);
        while let Some(block) = f.next_reply() {
            if let Ok(r) = block.and_then(|b| Reply::parse(&b)) {
                let _ = r.info().map(|i| laser_spec(&i));
                let _ = r.timer_ms();
                for kind in [ScanKind::Short, ScanKind::Distance, ScanKind::WithIntensity] {
                    let _ = r.scan(kind, 1081);
                    let _ = r.scan(kind, r.lines.len());
                }
            }
        }
    }
}

#[derive(Clone, Debug)]
enum Mutation {
    Replace(usize, u8),
    Delete(usize),
    Insert(usize, u8),
}

fn mutate(bytes: &mut Vec<u8>, m: &Mutation) {
    match *m {
        Mutation::Replace(i, b) => {
            let i = i % bytes.len();
            bytes[i] = b;
        }
        Mutation::Delete(i) => {
            let i = i % bytes.len();
            bytes.remove(i);
        }
        Mutation::Insert(i, b) => {
            let i = i % (bytes.len() + 1);
            bytes.insert(i, b);
        }
    }
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Replace(i, b)),
        any::<usize>().prop_map(Mutation::Delete),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Insert(i, b)),
    ]
}

/// The driver's scans from a stream of three scan replies, the middle one mutated by `muts`;
/// it reads until the stream runs dry (a timeout).
fn drive(muts: &[Mutation]) -> (Vec<Scan>, Vec<Scan>, u64) {
    let want = Synthetic::expected(42, 3);
    let mut b = scan_reply(&want[1], 1025);
    for m in muts {
        mutate(&mut b, m);
    }
    let mut stream = MD.to_vec();
    stream.extend_from_slice(b"\n00P\n\n");
    stream.extend_from_slice(&scan_reply(&want[0], 1000));
    stream.extend_from_slice(&b);
    stream.extend_from_slice(&scan_reply(&want[2], 1050));
    let params = UtmParams {
        timeout_ms: 30,
        tm_samples: 0,
        ..UtmParams::default()
    };
    let mut s = UtmSession::open(Scripted::new(open_replies(), stream), "fuzz", params).unwrap();
    let mut got = Vec::new();
    loop {
        match s.next_scan() {
            Ok(scan) => got.push(scan),
            Err(DeviceError::Timeout { .. }) => break,
            Err(e) => panic!("only timeouts end a corrupt stream, got {e}"),
        }
        assert!(got.len() <= 3);
    }
    (got, want, s.stats().corrupt)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
        decode_everything(&bytes);
    }

    #[test]
    fn random_protocol_alphabet_never_panics(
        bytes in proptest::collection::vec(
            prop_oneof![Just(b'\n'), Just(b';'), Just(b':'), 0x30u8..=0x6F], 0..4096)
    ) {
        decode_everything(&bytes);
    }

    #[test]
    fn mutated_replies_never_panic(muts in proptest::collection::vec(mutation(), 1..20)) {
        let mut b = scan_reply(&Synthetic::expected(1, 1)[0], 7);
        for m in &muts {
            mutate(&mut b, m);
        }
        decode_everything(&b);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// One mutation anywhere in the middle frame: the first scan arrives, the middle one arrives
    /// exactly or not at all (counted as corrupt), and nothing arrives that was not sent.
    #[test]
    fn one_mutation_never_yields_a_wrong_scan(m in mutation()) {
        let (got, want, corrupt) = drive(&[m]);
        prop_assert!(!got.is_empty());
        prop_assert_eq!(&got[0].ranges_mm, &want[0].ranges_mm);
        let mut k = 0;
        for g in &got {
            while k < want.len() && want[k].ranges_mm != g.ranges_mm {
                k += 1;
            }
            prop_assert!(k < want.len(), "a scan that was never sent");
            k += 1;
        }
        if got.len() < 3 {
            prop_assert!(corrupt >= 1);
        }
    }

    /// Many mutations: no panic and no hang — the driver ends in a timeout (checked in
    /// `drive`) with at most the three scans sent, the first intact. (Several mutations can in
    /// principle forge a 6-bit checksum, so exactness is only claimed for one.)
    #[test]
    fn many_mutations_end_in_a_timeout(muts in proptest::collection::vec(mutation(), 2..12)) {
        let (got, want, _) = drive(&muts);
        prop_assert!(got.len() <= 3);
        prop_assert_eq!(&got[0].ranges_mm, &want[0].ranges_mm);
    }
}

#[test]
fn an_unmutated_stream_delivers_every_scan() {
    let (got, want, corrupt) = drive(&[]);
    crate::common::assert_same_scans(
        &got,
        &want
            .iter()
            .map(|s| Scan {
                intensities: None,
                ..s.clone()
            })
            .collect::<Vec<_>>(),
        false,
    );
    assert_eq!(corrupt, 0);
    // The timestamps are the sensor's, in seconds.
    assert!((got[1].stamp_s - 1.025).abs() < 1e-9);
}

#[test]
fn a_silent_stream_times_out_and_is_restarted() {
    let link = Scripted::new(open_replies(), b"MD0000108000000\n00P\n\n".to_vec());
    let written = link.written.clone();
    let params = UtmParams {
        timeout_ms: 30,
        tm_samples: 0,
        ..UtmParams::default()
    };
    let mut s = UtmSession::open(link, "silent", params).unwrap();
    for _ in 0..2 {
        let e = s.next_scan().unwrap_err();
        assert!(matches!(e, DeviceError::Timeout { .. }), "{e}");
    }
    let md = written
        .lock()
        .unwrap()
        .iter()
        .filter(|l| l.as_slice() == MD)
        .count();
    // The first MD was acknowledged, then silence; the second call stopped the quiet stream
    // with QT and sent MD again (its ack never came: the script answers MD once).
    assert_eq!(md, 2);
    let w = written.lock().unwrap();
    assert_eq!(&w[w.len() - 2..], [b"QT".to_vec(), MD.to_vec()]);
}
