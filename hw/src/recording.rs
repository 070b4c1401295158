//! Byte-stream recordings in flexiport's LogWriter format, as in the recorded real UTM-30LX
//! session (`shared/data/scip/`, see its README): records of big-endian u32 seconds, u32
//! microseconds, u32 length, then that many bytes.

/// One record: when it was logged and what was read or written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LogRecord {
    /// Seconds part of the time stamp.
    pub sec: u32,
    /// Microseconds part of the time stamp.
    pub usec: u32,
    /// The bytes.
    pub bytes: Vec<u8>,
}

impl LogRecord {
    /// The time stamp, s.
    pub fn time_s(&self) -> f64 {
        f64::from(self.sec) + 1e-6 * f64::from(self.usec)
    }
}

/// Why a recording cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("recording truncated at byte {offset}: {what}")]
pub struct RecordingError {
    /// Where the file ended early.
    pub offset: usize,
    /// What was being read.
    pub what: &'static str,
}

/// Parses a whole log file.
pub fn parse_log(data: &[u8]) -> Result<Vec<LogRecord>, RecordingError> {
    let mut out = Vec::new();
    let mut at = 0;
    let u32_at = |at: usize| -> Option<u32> {
        data.get(at..at + 4)
            .map(|b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    };
    while at < data.len() {
        let header = (u32_at(at), u32_at(at + 4), u32_at(at + 8));
        let (Some(sec), Some(usec), Some(len)) = header else {
            return Err(RecordingError {
                offset: at,
                what: "record header",
            });
        };
        let start = at + 12;
        let end = start.checked_add(len as usize).filter(|&e| e <= data.len());
        let Some(end) = end else {
            return Err(RecordingError {
                offset: start,
                what: "record bytes",
            });
        };
        out.push(LogRecord {
            sec,
            usec,
            bytes: data[start..end].to_vec(),
        });
        at = end;
    }
    Ok(out)
}

/// The concatenated byte stream of a recording.
pub fn stream(records: &[LogRecord]) -> Vec<u8> {
    records
        .iter()
        .flat_map(|r| r.bytes.iter().copied())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_records_and_rejects_truncation() {
        let mut d = Vec::new();
        for (s, u, b) in [(0u32, 32u32, &b"VV"[..]), (1, 5, b"\n")] {
            d.extend_from_slice(&s.to_be_bytes());
            d.extend_from_slice(&u.to_be_bytes());
            d.extend_from_slice(&(b.len() as u32).to_be_bytes());
            d.extend_from_slice(b);
        }
        let r = parse_log(&d).unwrap();
        assert_eq!(stream(&r), b"VV\n");
        assert!((r[1].time_s() - 1.000005).abs() < 1e-12);
        assert!(parse_log(&d[..d.len() - 1]).is_err());
        assert!(parse_log(&d[..5]).is_err());
    }
}
