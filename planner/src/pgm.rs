//! Map files: a binary PGM (P5) image of blocked (dark) and free (light) cells, with an optional
//! JSON sidecar giving the resolution, start and goal (the planner benchmark maps; see
//! `../shared/data/README.md`).
//!
//! Image row 0 is the top; the world origin is the image's bottom-left corner, so cell
//! `(column, rows − 1 − row)` is the pixel at `(column, row)` and its lower-left corner lies at
//! `(column, rows − 1 − row) × resolution`. A pixel is blocked when its value is below half the
//! maximum value (`< 128` for 8-bit files).

use odoless_robot::GridGeometry;
use odoless_robot::nalgebra::Point2;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Resolution assumed when a map has no sidecar: the paper's 1 cm cells (§4).
pub const DEFAULT_RESOLUTION_M: f64 = 0.01;

/// Why a map file could not be read.
#[derive(Debug, Error)]
pub enum MapError {
    /// The file could not be read.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The PGM data is malformed.
    #[error("{path} is not a valid binary PGM (P5): {reason}")]
    BadPgm {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A ROS `map.yaml` line is malformed or holds a value out of range.
    #[error("{path}:{line}: `{key}`: {reason}")]
    BadYaml {
        /// The yaml file.
        path: PathBuf,
        /// Its line, from 1.
        line: usize,
        /// The key on that line (the whole line when it has none).
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// A ROS `map.yaml` lacks a key it must have.
    #[error("{path}: no `{key}` key (a ROS map.yaml needs {needed})")]
    MissingYamlKey {
        /// The yaml file.
        path: PathBuf,
        /// The missing key.
        key: &'static str,
        /// Every key it needs.
        needed: &'static str,
    },
    /// The JSON sidecar is malformed or disagrees with the image.
    #[error("bad map sidecar {path}: {reason}")]
    BadSidecar {
        /// The sidecar.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// A map read from disk.
#[derive(Clone, Debug, PartialEq)]
pub struct MapFile {
    /// The map's name: the file stem (without `.pgm`, or `.yaml` for a ROS map).
    pub name: String,
    /// Grid placement: for a bare PGM origin (0, 0) and the sidecar's resolution; for a ROS
    /// `map.yaml` its origin and resolution.
    pub geometry: GridGeometry,
    /// Blocked cells, row-major in grid order (row 0 at the bottom).
    pub blocked: Vec<bool>,
    /// Start from the sidecar, metres.
    pub start: Option<Point2<f64>>,
    /// Goal from the sidecar, metres.
    pub goal: Option<Point2<f64>>,
    /// How much the image is already inflated by, metres, if the sidecar says.
    pub inflation_m: Option<f64>,
    /// The sidecar read, if any.
    pub sidecar: Option<PathBuf>,
}

/// The sidecar keys this crate uses; other keys are allowed (it is a foreign format).
#[derive(Debug, Deserialize)]
struct Sidecar {
    resolution: f64,
    width_cells: Option<u32>,
    height_cells: Option<u32>,
    start: Option<[f64; 2]>,
    goal: Option<[f64; 2]>,
    inflation_m: Option<f64>,
}

/// Parses binary PGM bytes into `(width, height, blocked)`, blocked in *image* order (row 0 at
/// the top).
pub fn parse_pgm(bytes: &[u8]) -> Result<(u32, u32, Vec<bool>), String> {
    let image = parse_pgm_samples(bytes)?;
    let blocked = image
        .samples
        .iter()
        .map(|&v| 2 * u32::from(v) < image.maxval + 1)
        .collect();
    Ok((image.width, image.height, blocked))
}

/// A binary PGM's samples as stored, for readers that apply their own thresholds (a ROS
/// `map.yaml`'s `occupied_thresh` and `free_thresh`).
#[derive(Clone, Debug, PartialEq)]
pub struct PgmImage {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// The largest sample value the header allows (255 for 8-bit files).
    pub maxval: u32,
    /// The samples in *image* order (row 0 at the top).
    pub samples: Vec<u16>,
}

/// Parses binary PGM bytes into their samples.
pub fn parse_pgm_samples(bytes: &[u8]) -> Result<PgmImage, String> {
    let mut pos = 0usize;
    let mut token = || -> Result<String, String> {
        loop {
            while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
                pos += 1;
            }
            if pos < bytes.len() && bytes[pos] == b'#' {
                while pos < bytes.len() && bytes[pos] != b'\n' {
                    pos += 1;
                }
                continue;
            }
            break;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() && bytes[pos] != b'#' {
            pos += 1;
        }
        if start == pos {
            return Err("header ends early".into());
        }
        Ok(String::from_utf8_lossy(&bytes[start..pos]).into_owned())
    };
    let magic = token()?;
    if magic != "P5" {
        return Err(format!("magic is {magic:?}, expected \"P5\""));
    }
    let num = |s: String, what: &str| -> Result<u32, String> {
        s.parse::<u32>()
            .map_err(|_| format!("{what} {s:?} is not a number"))
    };
    let width = num(token()?, "width")?;
    let height = num(token()?, "height")?;
    let maxval = num(token()?, "maxval")?;
    if width == 0 || height == 0 {
        return Err(format!("empty image {width} × {height}"));
    }
    if maxval == 0 || maxval > 65535 {
        return Err(format!("maxval {maxval} outside 1..=65535"));
    }
    // Exactly one whitespace byte separates the header from the samples.
    if pos >= bytes.len() || !bytes[pos].is_ascii_whitespace() {
        return Err("no whitespace after maxval".into());
    }
    pos += 1;
    let n = width as usize * height as usize;
    let bytes_per = if maxval < 256 { 1 } else { 2 };
    let data = &bytes[pos..];
    let needed = n.saturating_mul(bytes_per);
    if data.len() < needed {
        return Err(format!(
            "{} data bytes for {width} × {height} pixels, expected {needed}",
            data.len()
        ));
    }
    let samples = (0..n)
        .map(|i| {
            if bytes_per == 1 {
                u16::from(data[i])
            } else {
                u16::from(data[2 * i]) << 8 | u16::from(data[2 * i + 1])
            }
        })
        .collect();
    Ok(PgmImage {
        width,
        height,
        maxval,
        samples,
    })
}

/// Cells in image order (row 0 at the top) reordered into grid order (row 0 at the bottom).
pub(crate) fn image_to_grid_order<T: Copy>(width: u32, height: u32, image: &[T]) -> Vec<T> {
    let (w, h) = (width as usize, height as usize);
    (0..h)
        .rev()
        .flat_map(|row| image[row * w..(row + 1) * w].iter().copied())
        .collect()
}

/// The sidecar path for a map: `NAME.json` beside `NAME.pgm`, or for `NAME.raw.pgm` also
/// `NAME.json`. `None` if neither exists.
pub fn sidecar_path(pgm: &Path) -> Option<PathBuf> {
    let own = pgm.with_extension("json");
    if own.is_file() {
        return Some(own);
    }
    let stem = pgm.file_stem()?.to_str()?;
    let base = stem.strip_suffix(".raw")?;
    let twin = pgm.with_file_name(format!("{base}.json"));
    twin.is_file().then_some(twin)
}

/// Reads a PGM map and its sidecar (if any; without one the resolution is
/// [`DEFAULT_RESOLUTION_M`] and there is no start or goal).
pub fn load_map(pgm: &Path) -> Result<MapFile, MapError> {
    let bytes = std::fs::read(pgm).map_err(|source| MapError::Io {
        path: pgm.to_path_buf(),
        source,
    })?;
    let (width, height, image) = parse_pgm(&bytes).map_err(|reason| MapError::BadPgm {
        path: pgm.to_path_buf(),
        reason,
    })?;
    let sidecar = sidecar_path(pgm);
    let meta = match &sidecar {
        None => None,
        Some(path) => {
            let bad = |reason: String| MapError::BadSidecar {
                path: path.clone(),
                reason,
            };
            let text = std::fs::read_to_string(path).map_err(|source| MapError::Io {
                path: path.clone(),
                source,
            })?;
            let meta: Sidecar = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
            if !(meta.resolution.is_finite() && meta.resolution > 0.0) {
                return Err(bad(format!("resolution {} must be > 0", meta.resolution)));
            }
            if meta.width_cells.is_some_and(|w| w != width)
                || meta.height_cells.is_some_and(|h| h != height)
            {
                return Err(bad(format!(
                    "says {:?} × {:?} cells but the image is {width} × {height}",
                    meta.width_cells, meta.height_cells
                )));
            }
            for (key, p) in [("start", meta.start), ("goal", meta.goal)] {
                if p.is_some_and(|p| !p.iter().all(|v| v.is_finite())) {
                    return Err(bad(format!("{key} is not finite")));
                }
            }
            Some(meta)
        }
    };
    let resolution_m = meta.as_ref().map_or(DEFAULT_RESOLUTION_M, |m| m.resolution);
    let blocked = image_to_grid_order(width, height, &image);
    let name = pgm
        .file_name()
        .and_then(|s| s.to_str())
        .map(|s| s.strip_suffix(".pgm").unwrap_or(s).to_string())
        .unwrap_or_default();
    let point = |p: Option<[f64; 2]>| p.map(|[x, y]| Point2::new(x, y));
    Ok(MapFile {
        name,
        geometry: GridGeometry {
            origin_m: [0.0, 0.0],
            resolution_m,
            width,
            height,
        },
        blocked,
        start: meta.as_ref().and_then(|m| point(m.start)),
        goal: meta.as_ref().and_then(|m| point(m.goal)),
        inflation_m: meta.as_ref().and_then(|m| m.inflation_m),
        sidecar,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_tiny_pgm_with_a_comment() {
        let mut bytes = b"P5\n# made by hand\n3 2\n255\n".to_vec();
        bytes.extend_from_slice(&[0, 255, 127, 128, 255, 0]);
        let (w, h, b) = parse_pgm(&bytes).unwrap();
        assert_eq!((w, h), (3, 2));
        assert_eq!(b, vec![true, false, true, false, false, true]);
    }

    #[test]
    fn malformed_pgms_are_errors_not_panics() {
        for bad in [
            &b""[..],
            b"P2\n3 2\n255\n",
            b"P5\n3\n",
            b"P5\n3 2\n255\n\x00\x00",
            b"P5\n0 2\n255\n",
            b"P5\n-3 2\n255\n",
            b"P5\n3 2\n0\n\x00\x00\x00\x00\x00\x00",
            b"P5\n4294967295 4294967295 65535\n\x00",
        ] {
            assert!(parse_pgm(bad).is_err(), "{bad:?}");
        }
    }

    proptest::proptest! {
        /// Arbitrary bytes after a plausible header never panic the parser, and whatever it accepts
        /// has one cell per pixel.
        #[test]
        fn garbage_never_panics(head in "P5[ \\n#0-9a-z]{0,24}", tail in proptest::collection::vec(proptest::num::u8::ANY, 0..64)) {
            let mut bytes = head.into_bytes();
            bytes.extend(tail);
            if let Ok((w, h, blocked)) = parse_pgm(&bytes) {
                proptest::prop_assert_eq!(blocked.len(), w as usize * h as usize);
            }
        }
    }

    #[test]
    fn missing_file_is_an_io_error() {
        let e = load_map(Path::new("/nonexistent/odoless/map.pgm"));
        assert!(matches!(e, Err(MapError::Io { .. })));
    }

    #[test]
    fn rows_are_flipped_and_sidecar_read() {
        let dir = std::env::temp_dir().join(format!("odoless-pgm-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pgm = dir.join("tiny.pgm");
        let mut bytes = b"P5 2 2 255\n".to_vec();
        bytes.extend_from_slice(&[0, 255, 255, 255]); // top-left blocked
        std::fs::write(&pgm, &bytes).unwrap();
        std::fs::write(
            dir.join("tiny.json"),
            r#"{"resolution": 0.5, "width_cells": 2, "height_cells": 2, "start": [0.25, 0.25], "goal": [0.75, 0.25], "note": "x"}"#,
        )
        .unwrap();
        let m = load_map(&pgm).unwrap();
        assert_eq!(m.name, "tiny");
        assert_eq!(m.geometry.resolution_m, 0.5);
        // Image (0, 0) top-left is grid cell (0, 1).
        assert_eq!(m.blocked, vec![false, false, true, false]);
        assert_eq!(m.start, Some(Point2::new(0.25, 0.25)));
        std::fs::write(
            dir.join("tiny.json"),
            r#"{"resolution": 0.5, "width_cells": 3}"#,
        )
        .unwrap();
        assert!(matches!(load_map(&pgm), Err(MapError::BadSidecar { .. })));
        std::fs::write(dir.join("tiny.json"), "{").unwrap();
        assert!(matches!(load_map(&pgm), Err(MapError::BadSidecar { .. })));
        std::fs::remove_dir_all(&dir).ok();
    }
}
