//! ROS map_server maps: a `map.yaml` naming a PGM image (relative to the yaml) and placing it in
//! the world, as `odoless run` writes and `ros2 run nav2_map_server map_saver_cli` saves.
//!
//! The yaml's keys are those of map_server: `image`, `resolution` (m per cell), `origin`
//! (`[x, y, yaw]`, the world pose of the image's bottom-left corner), `negate`,
//! `occupied_thresh`, `free_thresh` and the optional `mode` (`trinary`, the default, or `scale`).
//! A pixel of value `v` out of `maxval` is occupied with probability `p = (maxval − v) / maxval`
//! (`v / maxval` with `negate: 1`), and a cell is blocked when `p > occupied_thresh`, as
//! map_server classifies it. Free and unknown cells are both free to the planner (an unknown cell
//! is a never-observed one, free in the paper's matrix); `scale` mode only changes how map_server
//! grades the free ones, so it blocks the same cells. Rotated maps (`yaw ≠ 0`) and `raw` mode are
//! refused, since the grid cannot hold them.
//!
//! The format is a handful of flat `key: value` lines, so it is read here by hand rather than by
//! a YAML crate: the maintained serde YAML crates bring a full YAML parser for seven keys, and a
//! hand reader can name the line of a bad value. Anything beyond that subset (nested maps,
//! multi-line values, unknown keys) is an error naming the line.

use crate::pgm::{MapError, MapFile, image_to_grid_order, parse_pgm_samples};
use odoless_robot::GridGeometry;
use std::path::{Path, PathBuf};

/// The keys map_server requires, as the error for a missing one lists them.
const REQUIRED: &str = "image, resolution, origin, negate, occupied_thresh and free_thresh";

/// How map_server turns pixel values into occupancy (only the modes the grid can hold).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapMode {
    /// Occupied, free or unknown by the two thresholds (map_server's default).
    Trinary,
    /// As trinary for the occupied cells; map_server grades the free ones.
    Scale,
}

/// A ROS `map.yaml`, read and checked.
#[derive(Clone, Debug, PartialEq)]
pub struct RosMapYaml {
    /// The image, resolved against the yaml's folder.
    pub image: PathBuf,
    /// Metres per cell.
    pub resolution_m: f64,
    /// The world position of the image's bottom-left corner, metres.
    pub origin_m: [f64; 2],
    /// Whether dark means free rather than occupied.
    pub negate: bool,
    /// Occupancy probability above which a cell is occupied.
    pub occupied_thresh: f64,
    /// Occupancy probability below which a cell is free.
    pub free_thresh: f64,
    /// The interpretation of the pixel values.
    pub mode: MapMode,
}

/// One `key: value` line of the yaml.
struct Line<'a> {
    number: usize,
    key: &'a str,
    value: &'a str,
}

impl RosMapYaml {
    /// Parses the text of the yaml at `path` (the path resolves `image` and names the file in
    /// errors).
    pub fn parse(path: &Path, text: &str) -> Result<Self, MapError> {
        let bad = |line: usize, key: &str, reason: String| MapError::BadYaml {
            path: path.to_path_buf(),
            line,
            key: key.to_string(),
            reason,
        };
        let mut lines: Vec<Line<'_>> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let number = i + 1;
            let content = strip_comment(raw);
            if content.trim().is_empty() || content.trim() == "---" {
                continue;
            }
            if content.starts_with([' ', '\t']) {
                return Err(bad(
                    number,
                    content.trim(),
                    "indented line: a map.yaml holds flat `key: value` lines only".into(),
                ));
            }
            let Some((key, value)) = content.split_once(':') else {
                return Err(bad(number, content.trim(), "expected `key: value`".into()));
            };
            let key = key.trim();
            if lines.iter().any(|l| l.key == key) {
                return Err(bad(number, key, "given twice".into()));
            }
            lines.push(Line {
                number,
                key,
                value: value.trim(),
            });
        }
        let find = |key: &'static str| lines.iter().find(|l| l.key == key);
        let need = |key: &'static str| {
            find(key).ok_or_else(|| MapError::MissingYamlKey {
                path: path.to_path_buf(),
                key,
                needed: REQUIRED,
            })
        };
        if let Some(l) = lines.iter().find(|l| {
            ![
                "image",
                "resolution",
                "origin",
                "negate",
                "occupied_thresh",
                "free_thresh",
                "mode",
            ]
            .contains(&l.key)
        }) {
            return Err(bad(
                l.number,
                l.key,
                format!("unknown key (expected {REQUIRED}, or mode)"),
            ));
        }
        let number = |l: &Line<'_>| -> Result<f64, MapError> {
            unquote(l.value)
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(l.number, l.key, format!("{:?} is not a number", l.value)))
        };

        let image_line = need("image")?;
        let image = unquote(image_line.value);
        if image.is_empty() {
            return Err(bad(image_line.number, "image", "empty path".into()));
        }
        let image = path
            .parent()
            .unwrap_or(Path::new(""))
            .join(Path::new(image));

        let l = need("resolution")?;
        let resolution_m = number(l)?;
        if resolution_m <= 0.0 {
            return Err(bad(l.number, l.key, format!("{resolution_m} must be > 0")));
        }

        let l = need("origin")?;
        let origin: Vec<f64> = l
            .value
            .strip_prefix('[')
            .and_then(|v| v.strip_suffix(']'))
            .and_then(|v| {
                v.split(',')
                    .map(|x| x.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
                    .collect::<Option<Vec<f64>>>()
            })
            .filter(|v| v.len() == 3)
            .ok_or_else(|| {
                bad(
                    l.number,
                    l.key,
                    format!("{:?} is not [x, y, yaw] in numbers", l.value),
                )
            })?;
        if origin[2] != 0.0 {
            return Err(bad(
                l.number,
                l.key,
                format!(
                    "yaw {} rad: a rotated map is not supported (the grid is axis-aligned)",
                    origin[2]
                ),
            ));
        }

        let l = need("negate")?;
        let negate = match unquote(l.value) {
            "0" | "false" => false,
            "1" | "true" => true,
            v => return Err(bad(l.number, l.key, format!("{v:?} is not 0 or 1"))),
        };

        let threshold = |key: &'static str| -> Result<(f64, usize), MapError> {
            let l = need(key)?;
            let v = number(l)?;
            if !(0.0..=1.0).contains(&v) {
                return Err(bad(l.number, key, format!("{v} is not within 0..=1")));
            }
            Ok((v, l.number))
        };
        let (occupied_thresh, _) = threshold("occupied_thresh")?;
        let (free_thresh, free_line) = threshold("free_thresh")?;
        if free_thresh > occupied_thresh {
            return Err(bad(
                free_line,
                "free_thresh",
                format!("{free_thresh} is above occupied_thresh {occupied_thresh}"),
            ));
        }

        let mode = match find("mode") {
            None => MapMode::Trinary,
            Some(l) => match unquote(l.value) {
                "trinary" => MapMode::Trinary,
                "scale" => MapMode::Scale,
                "raw" => {
                    return Err(bad(
                        l.number,
                        l.key,
                        "raw mode is not supported (trinary or scale)".into(),
                    ));
                }
                v => {
                    return Err(bad(
                        l.number,
                        l.key,
                        format!("{v:?} is not trinary, scale or raw"),
                    ));
                }
            },
        };
        Ok(Self {
            image,
            resolution_m,
            origin_m: [origin[0], origin[1]],
            negate,
            occupied_thresh,
            free_thresh,
            mode,
        })
    }

    /// Whether a pixel of value `v` (out of `maxval`) is an occupied cell.
    pub fn occupied(&self, v: u16, maxval: u32) -> bool {
        let dark = f64::from(v) / f64::from(maxval);
        let p = if self.negate { dark } else { 1.0 - dark };
        p > self.occupied_thresh
    }
}

/// The line without a trailing `# comment` (a `#` outside quotes).
fn strip_comment(line: &str) -> &str {
    let mut quote = None;
    for (i, c) in line.char_indices() {
        match (c, quote) {
            ('"' | '\'', None) => quote = Some(c),
            (q, Some(open)) if q == open => quote = None,
            ('#', None) => return &line[..i],
            _ => {}
        }
    }
    line
}

/// A scalar without its surrounding quotes, if it has them.
fn unquote(v: &str) -> &str {
    for q in ['"', '\''] {
        if let Some(inner) = v.strip_prefix(q).and_then(|v| v.strip_suffix(q)) {
            return inner;
        }
    }
    v
}

/// Reads a ROS `map.yaml` and its image into a map placed where the yaml says.
pub fn load_ros_map(yaml: &Path) -> Result<MapFile, MapError> {
    let text = std::fs::read_to_string(yaml).map_err(|source| MapError::Io {
        path: yaml.to_path_buf(),
        source,
    })?;
    let meta = RosMapYaml::parse(yaml, &text)?;
    let bytes = std::fs::read(&meta.image).map_err(|source| MapError::Io {
        path: meta.image.clone(),
        source,
    })?;
    let image = parse_pgm_samples(&bytes).map_err(|reason| MapError::BadPgm {
        path: meta.image.clone(),
        reason,
    })?;
    let occupied: Vec<bool> = image
        .samples
        .iter()
        .map(|&v| meta.occupied(v, image.maxval))
        .collect();
    let name = yaml
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or_default()
        .to_string();
    Ok(MapFile {
        name,
        geometry: GridGeometry {
            origin_m: meta.origin_m,
            resolution_m: meta.resolution_m,
            width: image.width,
            height: image.height,
        },
        blocked: image_to_grid_order(image.width, image.height, &occupied),
        start: None,
        goal: None,
        inflation_m: None,
        sidecar: None,
    })
}

/// A map file by its extension: a ROS `map.yaml` (`.yaml`, `.yml`) or a bare PGM with its
/// optional sidecar (anything else).
pub fn load_any_map(path: &Path) -> Result<MapFile, MapError> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("yaml" | "yml") => load_ros_map(path),
        _ => crate::pgm::load_map(path),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAVED: &str = "image: map.pgm\nresolution: 0.05\norigin: [-1.5, 2.25, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";

    fn parse(text: &str) -> Result<RosMapYaml, MapError> {
        RosMapYaml::parse(Path::new("/maps/lab/map.yaml"), text)
    }

    #[test]
    fn a_saved_map_yaml_parses() {
        let m = parse(SAVED).unwrap();
        assert_eq!(m.image, Path::new("/maps/lab/map.pgm"));
        assert_eq!(m.resolution_m, 0.05);
        assert_eq!(m.origin_m, [-1.5, 2.25]);
        assert!(!m.negate);
        assert_eq!(m.mode, MapMode::Trinary);
        // Quotes, comments, a document marker and `mode` as map_saver writes them.
        let m = parse(
            "---\nimage: \"my map.pgm\" # saved\nmode: scale\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 1\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
        )
        .unwrap();
        assert_eq!(m.image, Path::new("/maps/lab/my map.pgm"));
        assert!(m.negate);
        assert_eq!(m.mode, MapMode::Scale);
    }

    #[test]
    fn thresholds_follow_map_server() {
        let m = parse(SAVED).unwrap();
        // What `odoless run` writes: 0 occupied, 205 unknown, 254 free.
        assert!(m.occupied(0, 255));
        assert!(!m.occupied(205, 255));
        assert!(!m.occupied(254, 255));
        // p = (255 − v)/255 > 0.65 ⇔ v < 89.25.
        assert!(m.occupied(89, 255));
        assert!(!m.occupied(90, 255));
        let negated = RosMapYaml { negate: true, ..m };
        assert!(negated.occupied(255, 255));
        assert!(!negated.occupied(0, 255));
    }

    #[test]
    fn bad_yaml_names_the_line_and_the_key() {
        let cases: &[(&str, &str)] = &[
            ("resolution: fine", "map.yaml:2: `resolution`"),
            ("resolution: -1", "map.yaml:2: `resolution`"),
            ("origin: [1, 2]", "map.yaml:3: `origin`"),
            ("origin: [1, 2, 0.5]", "map.yaml:3: `origin`: yaw"),
            ("negate: 2", "map.yaml:4: `negate`"),
            ("occupied_thresh: 1.5", "map.yaml:5: `occupied_thresh`"),
            ("free_thresh: 0.9", "map.yaml:6: `free_thresh`"),
            ("resolutoin: 0.05", "map.yaml:2: `resolutoin`: unknown key"),
            (
                "  resolution: 0.05",
                "map.yaml:2: `resolution: 0.05`: indented",
            ),
            ("just words", "map.yaml:2: `just words`"),
        ];
        for (replacement, expected) in cases {
            let key = replacement.trim().split(':').next().unwrap();
            let key = if SAVED.contains(&format!("{key}:")) {
                key
            } else {
                "resolution"
            };
            let text: String = SAVED
                .lines()
                .map(|l| {
                    if l.starts_with(&format!("{key}:")) {
                        format!("{replacement}\n")
                    } else {
                        format!("{l}\n")
                    }
                })
                .collect();
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.contains(expected), "{replacement:?}: {e}");
        }
        let e = parse(&format!("{SAVED}resolution: 0.05\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("map.yaml:7: `resolution`: given twice"), "{e}");
        let e = parse("image: map.pgm\n").unwrap_err().to_string();
        assert!(e.contains("/maps/lab/map.yaml: no `resolution` key"), "{e}");
        let e = parse(&format!("{SAVED}mode: raw\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("map.yaml:7: `mode`: raw mode"), "{e}");
    }
}
