//! Issue 17, item 6: `odoless plan` reads a ROS `map.yaml` (the one `run` writes, or any
//! map_server map) and plans in the world coordinates its origin gives; a malformed yaml is an
//! input error naming the file, the line and the key.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod output_common;
use output_common::text;

fn odoless() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_odoless"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn scratch(tag: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("plan_map_yaml_{tag}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `odoless plan MAP --start … --goal … --out OUT`, and its plan.json when it succeeded.
fn plan(map: &Path, start: &str, goal: &str, out: &Path, extra: &[&str]) -> (Output, Value) {
    let o = odoless()
        .arg("plan")
        .arg(map)
        .args(["--start", start, "--goal", goal, "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    let json = std::fs::read_to_string(out.join("plan.json"))
        .ok()
        .filter(|_| o.status.success())
        .map_or(Value::Null, |s| serde_json::from_str(&s).unwrap());
    (o, json)
}

fn points(v: &Value) -> Vec<[f64; 2]> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
        .collect()
}

/// A 1 m × 1 m map at 2 cm cells whose image's bottom-left corner lies at (−3, 5) m, with a
/// wall across its middle (x = 0.48–0.52 m of the image) from its bottom to 0.8 m up:
/// `map.yaml` in `dir` naming `img/wall.pgm`, in map_server's saved form.
fn wall_map(dir: &Path) -> PathBuf {
    let (w, h) = (50usize, 50usize);
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    for row in 0..h {
        let iy = h - 1 - row; // image row 0 is the top
        for ix in 0..w {
            let wall = (24..26).contains(&ix) && iy < 40;
            pgm.push(if wall { 0 } else { 254 });
        }
    }
    std::fs::create_dir_all(dir.join("img")).unwrap();
    std::fs::write(dir.join("img/wall.pgm"), pgm).unwrap();
    let yaml = dir.join("map.yaml");
    std::fs::write(
        &yaml,
        "image: img/wall.pgm\nresolution: 0.02\norigin: [-3.0, 5.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .unwrap();
    yaml
}

#[test]
fn plan_reads_a_map_yaml_in_world_coordinates() {
    let dir = scratch("world");
    let yaml = wall_map(&dir);
    let out = dir.join("out");
    let (o, json) = plan(
        &yaml,
        "-2.8,5.2",
        "-2.2,5.2",
        &out,
        &["--planner", "rrt_connect", "--inflate-m", "0.06"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let path = points(&json["smoothed"]);
    assert_eq!(path.first(), Some(&[-2.8, 5.2]));
    assert_eq!(path.last(), Some(&[-2.2, 5.2]));
    for p in &path {
        assert!(
            (-3.0..=-2.0).contains(&p[0]) && (5.0..=6.0).contains(&p[1]),
            "{p:?} lies off the map placed at its origin"
        );
    }
    // The wall stands from y = 5.0 to 5.8 m at x = −2.52…−2.48 m (+ 6 cm of safety zone): the
    // path has to go over its top, above 5.8 m, where it crosses x = −2.5 m.
    let crossing = path
        .windows(2)
        .find(|s| s[0][0] < -2.5 && s[1][0] >= -2.5)
        .expect("the path crosses the wall's line");
    let t = (-2.5 - crossing[0][0]) / (crossing[1][0] - crossing[0][0]);
    let y = crossing[0][1] + t * (crossing[1][1] - crossing[0][1]);
    assert!(y > 5.8, "crossed x = −2.5 m at y = {y} m, through the wall");

    // The same start and goal at the image's own coordinates lie off the map.
    let (o, _) = plan(&yaml, "0.2,0.2", "0.8,0.2", &dir.join("off"), &[]);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("outside the occupancy matrix"),
        "{}",
        text(&o)
    );
}

#[test]
fn plan_reads_the_map_yaml_that_run_writes() {
    let dir = scratch("run");
    let run = dir.join("run");
    let o = odoless()
        .args(["run", "scenarios/paper-arena.toml", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let yaml_text = std::fs::read_to_string(run.join("map.yaml")).unwrap();
    // The map's placement as run wrote it: the plan must lie inside it.
    let origin_line = yaml_text
        .lines()
        .find_map(|l| l.strip_prefix("origin: ["))
        .unwrap();
    let origin: Vec<f64> = origin_line
        .trim_end_matches(']')
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    // paper-arena's start and goal, inflated by its safety zone (0.13 m + 0.03 m).
    let (o, json) = plan(
        &run.join("map.yaml"),
        "1.0,0.2",
        "1.0,1.75",
        &dir.join("plan"),
        &["--planner", "rrt_connect", "--inflate-m", "0.16"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let path = points(&json["smoothed"]);
    assert_eq!(path.first(), Some(&[1.0, 0.2]));
    assert_eq!(path.last(), Some(&[1.0, 1.75]));
    assert!(
        path.len() > 2,
        "the box stands between start and goal: {path:?}"
    );
    for p in &path {
        assert!(
            p[0] >= origin[0] && p[1] >= origin[1],
            "{p:?} lies below the map's origin {origin:?}"
        );
    }
}

#[test]
fn a_malformed_map_yaml_names_the_file_line_and_key() {
    let dir = scratch("bad");
    let yaml = wall_map(&dir);
    let good = std::fs::read_to_string(&yaml).unwrap();
    for (from, to, named) in [
        (
            "origin: [-3.0, 5.0, 0.0]",
            "origin: [-3.0, 5.0]",
            "map.yaml:3: `origin`",
        ),
        ("negate: 0", "negate: maybe", "map.yaml:4: `negate`"),
        (
            "resolution: 0.02",
            "resolutoin: 0.02",
            "map.yaml:2: `resolutoin`: unknown key",
        ),
        ("image: img/wall.pgm", "image: img/none.pgm", "img/none.pgm"),
    ] {
        std::fs::write(&yaml, good.replace(from, to)).unwrap();
        let (o, _) = plan(&yaml, "-2.8,5.2", "-2.2,5.2", &dir.join("out"), &[]);
        assert_eq!(o.status.code(), Some(2), "{to}: {}", text(&o));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(stderr.contains(named), "{to}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}
