//! Readers for laser logs recorded by others: CARMEN (`FLASER`, `ROBOTLASER1`; plain or gzip)
//! and BreezySLAM `.dat` (and, through [`crate::logs::record`], odoless's own MCAP recordings). Each turns a file into [`Scan`]s with one [`LaserSpec`], in the
//! device encoding the seam uses (u32 millimetres, error codes below `dmin_mm`).
//!
//! What a log says besides the ranges — the laser pose a SLAM of its own produced, wheel
//! odometry — is kept beside each scan for comparison only: the replay never feeds it to the
//! SLAM. A malformed line is reported with its line number and skipped, or, in strict mode,
//! stops the read with an error. Nothing here panics on bad input.

pub mod breezy;
pub mod carmen;
pub mod mcap_chunks;
pub mod packed;
pub mod record;
pub mod replay;
pub mod ros2;
pub mod ros2_write;
pub mod sink;

use odoless_robot::{LaserSpec, Pose2, Scan};
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// Why a log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file could not be opened or read (including a corrupt gzip stream).
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A malformed line, in strict mode.
    #[error("{path}:{line}: {message}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// The file holds no scan at all.
    #[error("{path}: no laser scans in the log")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// An odoless MCAP recording that could not be read.
    #[error(transparent)]
    Recording(#[from] crate::logs::record::RecordError),
    /// The file's format could not be told from its name or its first lines.
    #[error("{path}: unknown log format (expected a CARMEN .log/.clf[.gz] or a BreezySLAM .dat)")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
}

/// The formats the readers know.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LogFormat {
    /// CARMEN text log.
    Carmen,
    /// BreezySLAM / CoreSLAM `.dat`.
    Breezy,
    /// odoless's own MCAP recording (`odoless run --record`, `odoless scan --out`), read by
    /// [`crate::logs::record::read_scans`].
    Mcap,
    /// A ROS 2 bag in MCAP with `sensor_msgs/msg/LaserScan` in CDR ([`ros2::read_ros2_bag`]).
    Ros2,
}

/// Odometry as a log records it (never used by the SLAM).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Odometry {
    /// An odometry pose (CARMEN: `odom_x odom_y odom_theta`, or ROBOTLASER1's robot pose).
    Pose(Pose2),
    /// Raw wheel encoder ticks (BreezySLAM fields 2 and 3).
    Ticks {
        /// Left wheel ticks.
        left: i64,
        /// Right wheel ticks.
        right: i64,
    },
}

/// One scan of a log with what the log says beside it.
#[derive(Clone, Debug, PartialEq)]
pub struct LogRecord {
    /// 1-based line number in the file.
    pub line: usize,
    /// The scan in the seam's encoding; `stamp_s` is the log's timestamp (CARMEN: the
    /// ipc_timestamp, which relation files refer to).
    pub scan: Scan,
    /// The laser pose the log gives (CARMEN: gmapping's corrected pose in the corrected logs).
    pub laser_pose: Option<Pose2>,
    /// Odometry the log gives.
    pub odometry: Option<Odometry>,
}

/// A malformed line that was skipped.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct SkippedLine {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong with it.
    pub message: String,
}

/// Skipped lines named one by one in the warnings of [`skipped_warnings`]; the rest are counted.
pub const MAX_WARNINGS: usize = 10;

/// The warnings for the lines skipped in `file`: the first [`MAX_WARNINGS`] by line number and
/// message, then one line counting the rest, so that a log with hundreds of bad lines does not
/// bury the command's output (every skipped line is still in the report the command writes).
pub fn skipped_warnings(file: &Path, skipped: &[SkippedLine]) -> Vec<String> {
    let mut lines: Vec<String> = skipped
        .iter()
        .take(MAX_WARNINGS)
        .map(|s| {
            format!(
                "warning: {}:{}: skipped: {}",
                file.display(),
                s.line,
                s.message
            )
        })
        .collect();
    if skipped.len() > MAX_WARNINGS {
        lines.push(format!(
            "warning: {}: {} more malformed lines skipped ({} in all)",
            file.display(),
            skipped.len() - MAX_WARNINGS,
            skipped.len()
        ));
    }
    lines
}

/// A whole log.
#[derive(Clone, Debug)]
pub struct Log {
    /// Its format.
    pub format: LogFormat,
    /// The laser, the same for every scan.
    pub spec: LaserSpec,
    /// The scans in file order.
    pub records: Vec<LogRecord>,
    /// Malformed lines skipped (empty in strict mode).
    pub skipped: Vec<SkippedLine>,
    /// An odoless recording: the run's start pose and SLAM parameters.
    pub setup: Option<crate::logs::record::Setup>,
    /// An odoless recording of a simulated run: the true poses, `(stamp_s, pose)`.
    pub truth: Vec<(f64, Pose2)>,
}

/// How to read a log.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadOptions {
    /// Stop at the first malformed line instead of skipping it.
    pub strict: bool,
    /// CARMEN `FLASER`: ranges at or above this are "no return", m. A SICK reports 81.91 m;
    /// the ACES log 50 m (its real returns reach 49.9 m). Default 50.
    pub carmen_no_return_m: f64,
    /// ROS 2 bags: the LaserScan topic. Default: the first topic carrying LaserScans.
    pub ros2_topic: Option<String>,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            strict: false,
            carmen_no_return_m: 50.0,
            ros2_topic: None,
        }
    }
}

/// A line-by-line parser of one format.
pub(crate) trait LineParser {
    /// Parses one line (comments and blank lines included); `Ok(None)` when it holds no scan.
    fn parse(&mut self, text: &str) -> Result<Option<LogRecord>, String>;
    /// The laser, once at least one scan was parsed.
    fn spec(&self) -> Option<LaserSpec>;
}

/// Reads `path`, telling the format from its name (`.mcap` an odoless recording, `.dat`
/// BreezySLAM; `.log`, `.clf`, with or without `.gz`, CARMEN) or, failing that, from its first
/// meaningful line. Gzip is detected from the content, whatever the name.
pub fn read_log(path: &Path, options: &ReadOptions) -> Result<Log, LogError> {
    let format = detect_format(path)?;
    if format == LogFormat::Mcap {
        // An odoless recording, or else a ROS 2 bag with LaserScans.
        return match read_mcap(path) {
            Err(LogError::Recording(crate::logs::record::RecordError::Content { .. })) => {
                ros2::read_ros2_bag(path, options.ros2_topic.as_deref(), options.strict)
            }
            other => other,
        };
    }
    let reader = open(path)?;
    match format {
        LogFormat::Carmen => read_with(
            path,
            reader,
            carmen::CarmenParser::new(options.carmen_no_return_m),
            format,
            options,
        ),
        LogFormat::Breezy => read_with(path, reader, breezy::BreezyParser::new(), format, options),
        LogFormat::Mcap | LogFormat::Ros2 => read_mcap(path),
    }
}

/// An odoless recording: its lossless scans and laser spec, nothing else.
fn read_mcap(path: &Path) -> Result<Log, LogError> {
    let crate::logs::record::Recorded {
        spec,
        scans,
        setup,
        truth,
    } = crate::logs::record::read_scans(path)?;
    if scans.is_empty() {
        return Err(LogError::Empty {
            path: path.to_path_buf(),
        });
    }
    let records = scans
        .into_iter()
        .enumerate()
        .map(|(i, scan)| LogRecord {
            line: i + 1,
            scan,
            laser_pose: None,
            odometry: None,
        })
        .collect();
    Ok(Log {
        format: LogFormat::Mcap,
        spec,
        records,
        skipped: Vec::new(),
        setup,
        truth,
    })
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> LogError + '_ {
    move |source| LogError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Opens a file, decompressing gzip when the first two bytes are its magic number.
pub fn open(path: &Path) -> Result<Box<dyn BufRead>, LogError> {
    let mut file = std::fs::File::open(path).map_err(io_error(path))?;
    let mut magic = [0u8; 2];
    let n = file.read(&mut magic).map_err(io_error(path))?;
    let file = std::fs::File::open(path).map_err(io_error(path))?;
    Ok(if n == 2 && magic == [0x1f, 0x8b] {
        Box::new(BufReader::new(flate2::read::MultiGzDecoder::new(file)))
    } else {
        Box::new(BufReader::new(file))
    })
}

fn detect_format(path: &Path) -> Result<LogFormat, LogError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let name = name.strip_suffix(".gz").unwrap_or(&name);
    if name.ends_with(".mcap") {
        return Ok(LogFormat::Mcap);
    }
    if name.ends_with(".dat") {
        return Ok(LogFormat::Breezy);
    }
    if name.ends_with(".log") || name.ends_with(".clf") {
        return Ok(LogFormat::Carmen);
    }
    // Sniff: the first line that is neither blank nor a comment.
    let reader = open(path)?;
    for line in reader.lines().take(1000) {
        let Ok(line) = line else { break };
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let first = t.split_whitespace().next().unwrap_or("");
        if first
            .chars()
            .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
            && first.starts_with(|c: char| c.is_ascii_uppercase())
        {
            return Ok(LogFormat::Carmen);
        }
        if t.split_whitespace().all(|f| f.parse::<i64>().is_ok()) {
            return Ok(LogFormat::Breezy);
        }
        break;
    }
    Err(LogError::UnknownFormat {
        path: path.to_path_buf(),
    })
}

fn read_with(
    path: &Path,
    reader: Box<dyn BufRead>,
    mut parser: impl LineParser,
    format: LogFormat,
    options: &ReadOptions,
) -> Result<Log, LogError> {
    let mut records = Vec::new();
    let mut skipped = Vec::new();
    for (i, line) in reader.split(b'\n').enumerate() {
        let number = i + 1;
        let bytes = line.map_err(io_error(path))?;
        let outcome = match std::str::from_utf8(&bytes) {
            Ok(text) => parser.parse(text),
            Err(_) => Err("not valid UTF-8".to_string()),
        };
        match outcome {
            Ok(Some(mut record)) => {
                record.line = number;
                records.push(record);
            }
            Ok(None) => {}
            Err(message) if options.strict => {
                return Err(LogError::Malformed {
                    path: path.to_path_buf(),
                    line: number,
                    message,
                });
            }
            Err(message) => skipped.push(SkippedLine {
                line: number,
                message,
            }),
        }
    }
    match parser.spec() {
        Some(spec) if !records.is_empty() => Ok(Log {
            format,
            spec,
            records,
            skipped,
            setup: None,
            truth: Vec::new(),
        }),
        _ => Err(LogError::Empty {
            path: path.to_path_buf(),
        }),
    }
}

/// Parses field `name` of a line as `T`, naming the field in the error.
pub(crate) fn field<T: std::str::FromStr>(
    fields: &[&str],
    index: usize,
    name: &str,
) -> Result<T, String> {
    let raw = fields.get(index).ok_or_else(|| {
        format!(
            "missing field {index} ({name}): the line has {} fields",
            fields.len()
        )
    })?;
    raw.parse()
        .map_err(|_| format!("field {index} ({name}) is not a number: {raw:?}"))
}

/// A finite float field.
pub(crate) fn float(fields: &[&str], index: usize, name: &str) -> Result<f64, String> {
    let v: f64 = field(fields, index, name)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("field {index} ({name}) is not finite: {v}"))
    }
}
