//! Bad input is a clear error, never a panic: real logs with seeded mutations (tokens replaced
//! by garbage, removed or repeated, lines cut; bytes of binary files flipped, files truncated)
//! are read and, when they read, replayed through the SLAM. Every case must end in `Ok` or
//! `Err`; a panic fails the test.

use odoless::eval::{read_relations, read_tum};
use odoless::logs::record::Recorder;
use odoless::logs::replay::replay_log;
use odoless::logs::{ReadOptions, read_log};
use odoless_robot::{LaserSpec, Pose2, Scan};
use proptest::prelude::*;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

mod ros2_common;
use ros2_common::{bag_writer, cdr, write_message};

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(rel)
}

fn tmp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("logs_fuzz");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// The first `n` lines of a (possibly gzipped) text log that are not comments or parameters.
fn head(path: &Path, n: usize) -> Vec<String> {
    let mut text = String::new();
    let file = std::fs::File::open(path).unwrap();
    if path.extension().is_some_and(|e| e == "gz") {
        flate2::read::GzDecoder::new(file)
            .read_to_string(&mut text)
            .unwrap();
    } else {
        std::io::BufReader::new(file)
            .read_to_string(&mut text)
            .unwrap();
    }
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("PARAM"))
        .take(n)
        .map(str::to_string)
        .collect()
}

/// What a token may become.
const GARBAGE: [&str; 12] = [
    "",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "1e309",
    "-1",
    "0",
    "4294967296",
    "99999999999999999999",
    "x",
    "\u{fffd}",
];

/// One edit of a line: `(which token, what)`; what < GARBAGE.len() replaces it, the next
/// value removes it, the one after repeats it, the last cuts the line there.
fn mutate(lines: &[String], edits: &[(usize, usize, usize)]) -> String {
    let mut lines: Vec<Vec<String>> = lines
        .iter()
        .map(|l| l.split(' ').map(str::to_string).collect())
        .collect();
    for &(line, token, what) in edits {
        let n = lines.len();
        let l = &mut lines[line % n];
        if l.is_empty() {
            continue;
        }
        let t = token % l.len();
        match what % (GARBAGE.len() + 3) {
            w if w < GARBAGE.len() => l[t] = GARBAGE[w].to_string(),
            w if w == GARBAGE.len() => {
                l.remove(t);
            }
            w if w == GARBAGE.len() + 1 => {
                let v = l[t].clone();
                l.insert(t, v);
            }
            _ => l.truncate(t),
        }
    }
    let mut out: Vec<String> = lines.into_iter().map(|l| l.join(" ")).collect();
    out.push(String::new());
    out.join("\n")
}

/// Reads `path` leniently and strictly, and replays it when it reads.
fn read_and_replay(path: &Path) {
    for strict in [false, true] {
        let options = ReadOptions {
            strict,
            ..ReadOptions::default()
        };
        if read_log(path, &options).is_ok() {
            let _ = replay_log(path, &[], strict, |_, _| {});
        }
    }
}

fn edits() -> impl Strategy<Value = Vec<(usize, usize, usize)>> {
    prop::collection::vec((0usize..1000, 0usize..2000, 0usize..100), 1..6)
}

/// A small odoless recording: 12 scans of 1081 beams with their spec and poses.
fn recording(name: &str) -> Vec<u8> {
    let path = tmp(name);
    let spec = LaserSpec::utm_30lx();
    let mut r = Recorder::create(&path).unwrap();
    for k in 0..12u32 {
        let stamp_s = f64::from(k) * 0.025;
        let scan = Scan {
            stamp_s,
            first_step: spec.amin,
            ranges_mm: (0..spec.step_count() as u32)
                .map(|i| 500 + (i * 7 + k) % 3000)
                .collect(),
            intensities: None,
        };
        r.scan(&spec, &scan).unwrap();
        r.estimate(stamp_s, &Pose2::new(0.01 * f64::from(k), 0.0, 0.0))
            .unwrap();
    }
    r.finish().unwrap();
    std::fs::read(&path).unwrap()
}

/// A ROS 2 bag of 6 LaserScans whose CDR payloads went through `corrupt`, in a valid MCAP.
fn bag(path: &Path, corrupt: impl Fn(usize, &mut Vec<u8>)) {
    let (mut w, schema) = bag_writer(path);
    let ch = w
        .add_channel(schema, "/scan", "cdr", &BTreeMap::new())
        .unwrap();
    for k in 0..6usize {
        let ranges: Vec<f32> = (0..181).map(|i| 1.0 + (i % 17) as f32 * 0.1).collect();
        let mut data = cdr(k as f64 * 0.1, -1.57, 0.0174, &ranges);
        corrupt(k, &mut data);
        write_message(&mut w, ch, k as u32, k as u64 * 100_000_000, &data);
    }
    w.finish().unwrap();
}

/// Six ROBOTLASER1 lines of 181 beams over 180°.
fn robotlaser1_lines() -> Vec<String> {
    (0..6)
        .map(|k| {
            let ranges: Vec<String> =
                (0..181).map(|i| format!("{:.2}", 1.0 + f64::from((i + k) % 23) * 0.1)).collect();
            let t = 10.0 + f64::from(k) * 0.2;
            format!(
                "ROBOTLASER1 0 -1.5707963 3.1415926 0.0174533 81.9 0.01 0 181 {} 0 {x} 0 0 {x} 0 0 0.1 0 0 0 0 {t} host {t}",
                ranges.join(" "),
                x = 0.05 * f64::from(k)
            )
        })
        .collect()
}

fn tum_lines() -> Vec<String> {
    (0..8)
        .map(|i| format!("{i}.5 1.0 2.0 0 0 0 0.3826834 0.9238795"))
        .collect()
}

fn relation_lines() -> Vec<String> {
    (0..8)
        .map(|i| format!("{i}.5 {}.5 1.0 0.1 0 0 0 0.2", i + 1))
        .collect()
}

fn carmen_lines() -> Vec<String> {
    head(&data("carmen/freiburg-101-corrected.log.gz"), 60)
}

fn breezyslam_lines() -> Vec<String> {
    head(&data("breezyslam/exp1.dat"), 12)
}

/// The inputs the mutations start from are valid: each reads, with all its scans.
#[test]
fn the_unmutated_inputs_read_completely() {
    let scans = |path: &Path| {
        read_log(
            path,
            &ReadOptions {
                strict: true,
                ..ReadOptions::default()
            },
        )
        .unwrap()
        .records
        .len()
    };
    let text = |name: &str, lines: Vec<String>| {
        let path = tmp(name);
        std::fs::write(&path, mutate(&lines, &[])).unwrap();
        scans(&path)
    };
    assert_eq!(text("base-carmen.log", carmen_lines()), 4);
    assert_eq!(text("base-robotlaser1.log", robotlaser1_lines()), 6);
    assert_eq!(text("base-breezy.dat", breezyslam_lines()), 12);
    let rec = tmp("base-recording.mcap");
    std::fs::write(&rec, recording("base-written.mcap")).unwrap();
    assert_eq!(scans(&rec), 12);
    let ros2 = tmp("base-ros2.mcap");
    bag(&ros2, |_, _| {});
    assert_eq!(scans(&ros2), 6);
    let tum = tmp("base.tum");
    std::fs::write(&tum, mutate(&tum_lines(), &[])).unwrap();
    assert_eq!(read_tum(&tum).unwrap().len(), 8);
    let rel = tmp("base.relations");
    std::fs::write(&rel, mutate(&relation_lines(), &[])).unwrap();
    assert_eq!(read_relations(&rel).unwrap().len(), 8);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_carmen_logs_never_panic(edits in edits()) {
        let lines = carmen_lines();
        let path = tmp(&format!("carmen-{}.log", std::process::id()));
        std::fs::write(&path, mutate(&lines, &edits)).unwrap();
        read_and_replay(&path);
    }

    #[test]
    fn mutated_robotlaser1_lines_never_panic(edits in edits()) {
        let lines = robotlaser1_lines();
        let path = tmp(&format!("robotlaser1-{}.log", std::process::id()));
        std::fs::write(&path, mutate(&lines, &edits)).unwrap();
        read_and_replay(&path);
    }

    #[test]
    fn mutated_breezyslam_logs_never_panic(edits in edits()) {
        let lines = breezyslam_lines();
        let path = tmp(&format!("breezy-{}.dat", std::process::id()));
        std::fs::write(&path, mutate(&lines, &edits)).unwrap();
        read_and_replay(&path);
    }

    #[test]
    fn corrupted_recordings_never_panic(
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut bytes = recording("fuzz-written.mcap");
        for (at, v) in &flips {
            let i = at.index(bytes.len());
            bytes[i] ^= v.max(&1);
        }
        if flips.len() % 2 == 0 {
            let n = cut.index(bytes.len());
            bytes.truncate(n.max(8));
        }
        let path = tmp(&format!("bad-{}.mcap", std::process::id()));
        std::fs::write(&path, &bytes).unwrap();
        read_and_replay(&path);
    }

    #[test]
    fn corrupted_ros2_laser_scans_never_panic(
        flips in prop::collection::vec((0usize..6, any::<prop::sample::Index>(), any::<u8>()), 1..6),
        cut in prop::option::of((0usize..6, any::<prop::sample::Index>())),
    ) {
        let path = tmp(&format!("ros2-{}.mcap", std::process::id()));
        bag(&path, |k, data| {
            for (m, at, v) in &flips {
                if *m == k {
                    let i = at.index(data.len());
                    data[i] ^= v.max(&1);
                }
            }
            if let Some((m, at)) = &cut
                && *m == k
            {
                let n = at.index(data.len());
                data.truncate(n);
            }
        });
        read_and_replay(&path);
    }

    #[test]
    fn mutated_trajectories_and_relations_never_panic(edits in edits()) {
        let (tum, rel) = (tum_lines(), relation_lines());
        let (a, b) = (tmp("fuzz.tum"), tmp("fuzz.relations"));
        std::fs::write(&a, mutate(&tum, &edits)).unwrap();
        std::fs::write(&b, mutate(&rel, &edits)).unwrap();
        let _ = read_tum(&a);
        let _ = read_relations(&b);
    }
}
