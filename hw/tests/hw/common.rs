//! Shared test fixtures: the recorded session, a synthetic laser, a scripted link.

#![allow(dead_code)]

use odoless_hw::Transport;
use odoless_hw::recording::{parse_log, stream};
use odoless_hw::scip::Framer;
use odoless_robot::{DeviceError, Laser, LaserSpec, Scan};
use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// `shared/data/scip/` beside the project root.
pub fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/scip")
}

/// The recorded byte stream `example_utm_30lx.{ext}`, concatenated.
pub fn recorded(ext: &str) -> Vec<u8> {
    let p = data_dir().join(format!("example_utm_30lx.{ext}"));
    let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    stream(&parse_log(&bytes).unwrap())
}

/// The replies of the recorded sensor, framed.
pub fn recorded_replies() -> Vec<Vec<u8>> {
    let mut f = Framer::new();
    f.push(&recorded("logr"));
    let mut out = Vec::new();
    while let Some(r) = f.next_reply() {
        out.push(r.unwrap());
    }
    assert_eq!(f.pending(), 0);
    out
}

/// The recorded reply whose echo is `echo` (the first one).
pub fn recorded_reply(echo: &str) -> Vec<u8> {
    let want = format!("{echo}\n");
    recorded_replies()
        .into_iter()
        .find(|r| r.starts_with(want.as_bytes()))
        .unwrap_or_else(|| panic!("no recorded reply to {echo}"))
}

/// A deterministic laser: pseudo-random ranges with some error codes, intensities, 25 ms
/// stamps. The same seed gives the same scans.
pub struct Synthetic {
    spec: LaserSpec,
    state: u64,
    n: u64,
}

impl Synthetic {
    pub fn new(seed: u64) -> Self {
        Self {
            spec: LaserSpec::default(),
            state: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
            n: 0,
        }
    }

    fn next(&mut self) -> u64 {
        // xorshift64*
        self.state ^= self.state >> 12;
        self.state ^= self.state << 25;
        self.state ^= self.state >> 27;
        self.state.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// The first `n` scans of a fresh source with this seed.
    pub fn expected(seed: u64, n: usize) -> Vec<Scan> {
        let mut s = Synthetic::new(seed);
        (0..n).map(|_| s.next_scan().unwrap()).collect()
    }
}

impl Laser for Synthetic {
    fn spec(&self) -> &LaserSpec {
        &self.spec
    }

    fn next_scan(&mut self) -> Result<Scan, DeviceError> {
        let steps = self.spec.step_count();
        let mut ranges = Vec::with_capacity(steps);
        let mut intens = Vec::with_capacity(steps);
        for _ in 0..steps {
            let r = self.next();
            ranges.push(if r.is_multiple_of(20) {
                1 + (r >> 8) as u32 % 5
            } else {
                23 + (r >> 8) as u32 % 59_978
            });
            intens.push((r >> 40) as u32 % (1 << 18));
        }
        let stamp_s = self.n as f64 * 0.025;
        self.n += 1;
        Ok(Scan {
            stamp_s,
            first_step: 0,
            ranges_mm: ranges,
            intensities: Some(intens),
        })
    }
}

/// A link that answers each command line from a table and, after a stream command's reply,
/// delivers a prepared byte stream in small chunks. A line listed more than once gets its
/// replies in order, the last one for good.
pub struct Scripted {
    pub replies: Vec<(Vec<u8>, Vec<u8>)>,
    pub stream: Vec<u8>,
    /// Every line written, shared so a test can look after the link moved into a driver.
    pub written: Arc<Mutex<Vec<Vec<u8>>>>,
    line: Vec<u8>,
    out: VecDeque<u8>,
    chunk: usize,
}

impl Scripted {
    pub fn new(replies: Vec<(&str, Vec<u8>)>, stream: Vec<u8>) -> Self {
        Self {
            replies: replies
                .into_iter()
                .map(|(l, r)| (l.as_bytes().to_vec(), r))
                .collect(),
            stream,
            written: Arc::default(),
            line: Vec::new(),
            out: VecDeque::new(),
            chunk: 37,
        }
    }
}

impl Read for Scripted {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.out.is_empty() {
            std::thread::sleep(Duration::from_millis(1));
            return Err(io::ErrorKind::TimedOut.into());
        }
        let n = buf.len().min(self.chunk).min(self.out.len());
        for b in buf.iter_mut().take(n) {
            *b = self.out.pop_front().unwrap_or(0);
        }
        Ok(n)
    }
}

impl Write for Scripted {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        for &b in buf {
            if b == b'\n' {
                let line = std::mem::take(&mut self.line);
                if let Some(i) = self.replies.iter().position(|(l, _)| *l == line) {
                    self.out.extend(self.replies[i].1.iter().copied());
                    if self.replies[i + 1..].iter().any(|(l, _)| *l == line) {
                        self.replies.remove(i);
                    }
                }
                if line.starts_with(b"MD") || line.starts_with(b"ME") {
                    let s = std::mem::take(&mut self.stream);
                    self.out.extend(s);
                }
                self.written
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .push(line);
            } else {
                self.line.push(b);
            }
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Transport for Scripted {
    fn set_timeout(&mut self, _: Duration) -> io::Result<()> {
        Ok(())
    }
}

/// Replies of a healthy sensor to the driver's open sequence (QT, PP, VV, II; no TM), taken
/// from the recording where it has them.
pub fn open_replies() -> Vec<(&'static str, Vec<u8>)> {
    vec![
        ("QT", b"QT\n00P\n\n".to_vec()),
        ("PP", recorded_reply("PP")),
        ("VV", recorded_reply("VV")),
        ("II", recorded_reply("II")),
    ]
}

/// Asserts that `got` is `want` scan for scan in everything the device reports: first step,
/// ranges, intensities (when `with_intensities`).
pub fn assert_same_scans(got: &[Scan], want: &[Scan], with_intensities: bool) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert_eq!(g.first_step, w.first_step, "scan {i}");
        assert_eq!(g.ranges_mm, w.ranges_mm, "scan {i}: ranges");
        if with_intensities {
            assert_eq!(g.intensities, w.intensities, "scan {i}: intensities");
        } else {
            assert_eq!(g.intensities, None, "scan {i}");
        }
    }
}
