//! SCIP 2.0 replies: framing, parsing and building (scip2.md §2.2–§2.4, §5).
//!
//! A reply is the echo line, a status line (2 characters + checksum), command-specific data
//! lines (each with its own checksum) and an empty line, so every reply ends in two LFs. The
//! framer cuts a byte stream at those ends; [`Reply::parse`] checks the status checksum; the
//! accessors check every data line's checksum and decode it. Nothing here does I/O.

use super::encoding::{append_data_block, checksum, decode_value, decode_values, encode_value};
use super::{Encoding, ScanKind, ScipError, Status};
use odoless_robot::LaserSpec;

/// The largest reply the framer accepts (a full `ME` scan is about 6.8 KB). Anything longer is
/// a stream without reply ends (line noise, or a pty that turns LF into CR LF) and is discarded.
pub const MAX_REPLY_BYTES: usize = 16 * 1024;

/// Cuts a byte stream into replies at each `\n\n`.
#[derive(Debug, Default)]
pub struct Framer {
    buf: Vec<u8>,
    /// Where the search for `\n\n` resumes (everything before has been searched).
    searched: usize,
}

impl Framer {
    /// An empty framer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes held that are not yet a complete reply.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// Drops everything held (after a reopen, or to resynchronise).
    pub fn clear(&mut self) {
        self.buf.clear();
        self.searched = 0;
    }

    /// The next complete reply, including its final `\n\n`. Leading empty lines are skipped
    /// (they belong to no reply). `Err(Oversized)` reports — once — that more than
    /// [`MAX_REPLY_BYTES`] arrived without a reply end; those bytes are dropped.
    pub fn next_reply(&mut self) -> Option<Result<Vec<u8>, ScipError>> {
        let lead = self.buf.iter().take_while(|&&b| b == b'\n').count();
        if lead > 0 {
            self.buf.drain(..lead);
            self.searched = 0;
        }
        let from = self.searched.saturating_sub(1);
        if let Some(i) = self.buf[from..].windows(2).position(|w| w == b"\n\n") {
            let end = from + i + 2;
            let reply: Vec<u8> = self.buf.drain(..end).collect();
            self.searched = 0;
            return Some(Ok(reply));
        }
        self.searched = self.buf.len();
        if self.buf.len() > MAX_REPLY_BYTES {
            let n = self.buf.len();
            self.clear();
            return Some(Err(ScipError::Oversized(n)));
        }
        None
    }
}

/// One reply: the echo, the status and the raw data lines (each still ending in its checksum).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Reply {
    /// The echoed command line.
    pub echo: Vec<u8>,
    /// The status.
    pub status: Status,
    /// The data lines, without LF, each ending in its checksum character.
    pub lines: Vec<Vec<u8>>,
}

/// The decoded data of one scan reply.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ScanData {
    /// The sensor's 24-bit millisecond clock at the scan's first step (scip2.md §8).
    pub timestamp_ms: u32,
    /// One value per (group of) step(s), mm; values below DMIN are error codes (§7).
    pub ranges_mm: Vec<u32>,
    /// Intensities, for `ME`.
    pub intensities: Option<Vec<u32>>,
}

impl Reply {
    /// Parses one framed reply (as returned by [`Framer::next_reply`]) and checks the status
    /// line's checksum. Data lines are checked by the accessors that decode them.
    pub fn parse(block: &[u8]) -> Result<Reply, ScipError> {
        let body = block
            .strip_suffix(b"\n\n")
            .ok_or_else(|| ScipError::Malformed("a reply ends in an empty line".into()))?;
        let mut lines = body.split(|&b| b == b'\n');
        let echo = lines.next().unwrap_or_default().to_vec();
        let status_line = lines
            .next()
            .ok_or_else(|| ScipError::Malformed("reply without status line".into()))?;
        let [a, b, sum] = status_line else {
            return Err(ScipError::Malformed(format!(
                "status line {:?} is not two characters and a checksum",
                String::from_utf8_lossy(status_line)
            )));
        };
        check_sum(&[*a, *b], *sum)?;
        let lines: Vec<Vec<u8>> = lines.map(<[u8]>::to_vec).collect();
        if lines.iter().any(Vec::is_empty) {
            return Err(ScipError::Malformed("empty line inside a reply".into()));
        }
        Ok(Reply {
            echo,
            status: Status([*a, *b]),
            lines,
        })
    }

    /// The `KEY:value` pairs of a `VV`/`PP`/`II` reply, each line's checksum checked. The
    /// checksum covers everything before the `;` (scip2.md §2.3); some UTM-30LX firmware left
    /// a `<-` comment out of it, which is accepted too.
    pub fn info(&self) -> Result<Vec<(String, String)>, ScipError> {
        self.lines
            .iter()
            .map(|line| {
                let (text, sum) = match line.as_slice() {
                    [text @ .., b';', sum] => (text, *sum),
                    _ => {
                        return Err(ScipError::Malformed(format!(
                            "info line {:?} does not end in ;checksum",
                            String::from_utf8_lossy(line)
                        )));
                    }
                };
                if checksum(text) != sum {
                    let short = text.windows(2).position(|w| w == b"<-").map(|i| &text[..i]);
                    if short.is_none_or(|s| checksum(s) != sum) {
                        check_sum(text, sum)?;
                    }
                }
                let text = std::str::from_utf8(text)
                    .map_err(|_| ScipError::Malformed("info line is not ASCII".into()))?;
                let (k, v) = text.split_once(':').ok_or_else(|| {
                    ScipError::Malformed(format!("info line {text:?} has no ':'"))
                })?;
                Ok((k.to_string(), v.to_string()))
            })
            .collect()
    }

    /// The `TM1` timer value: one 4-character line (scip2.md §5.3).
    pub fn timer_ms(&self) -> Result<u32, ScipError> {
        match self.lines.as_slice() {
            [line] => timestamp(line),
            _ => Err(ScipError::Malformed(format!(
                "TM1 reply has {} data lines, expected 1",
                self.lines.len()
            ))),
        }
    }

    /// Decodes a scan reply (`GD`/`GS` status `00`, `MD`/`MS`/`ME` status `99`): the timestamp
    /// line, then the data blocks concatenated across lines after dropping each line's
    /// checksum, so values split across lines decode whole (scip2.md §2.4). `values` is the
    /// number of values the request asked for; any other number is an error, never a short or
    /// shifted scan.
    pub fn scan(&self, kind: ScanKind, values: usize) -> Result<ScanData, ScipError> {
        let (ts, blocks) = self
            .lines
            .split_first()
            .ok_or_else(|| ScipError::Malformed("scan reply without timestamp".into()))?;
        let timestamp_ms = timestamp(ts)?;
        let mut data = Vec::with_capacity(blocks.len() * 64);
        for (i, line) in blocks.iter().enumerate() {
            let Some((sum, text)) = line.split_last() else {
                return Err(ScipError::Malformed("empty data line".into()));
            };
            if text.is_empty() || text.len() > 64 {
                return Err(ScipError::Malformed(format!(
                    "data line {} has {} characters, expected 1..=64",
                    i + 1,
                    text.len()
                )));
            }
            if i + 1 < blocks.len() && text.len() != 64 {
                return Err(ScipError::Malformed(format!(
                    "data line {} is short ({} characters) but not the last",
                    i + 1,
                    text.len()
                )));
            }
            check_sum(text, *sum)?;
            data.extend_from_slice(text);
        }
        let expected = values * kind.chars_per_step();
        if data.len() != expected {
            return Err(ScipError::Malformed(format!(
                "scan has {} data characters, expected {expected} for {values} values",
                data.len()
            )));
        }
        let decoded = decode_values(&data, kind.encoding())?;
        Ok(match kind {
            ScanKind::WithIntensity => {
                let (r, i): (Vec<u32>, Vec<u32>) =
                    decoded.chunks_exact(2).map(|p| (p[0], p[1])).unzip();
                ScanData {
                    timestamp_ms,
                    ranges_mm: r,
                    intensities: Some(i),
                }
            }
            _ => ScanData {
                timestamp_ms,
                ranges_mm: decoded,
                intensities: None,
            },
        })
    }
}

fn check_sum(text: &[u8], sent: u8) -> Result<(), ScipError> {
    let computed = checksum(text);
    if computed == sent {
        Ok(())
    } else {
        Err(ScipError::Checksum {
            line: String::from_utf8_lossy(text).into_owned(),
            sent: char::from(sent),
            computed: char::from(computed),
        })
    }
}

fn timestamp(line: &[u8]) -> Result<u32, ScipError> {
    match line {
        [t @ .., sum] if t.len() == 4 => {
            check_sum(t, *sum)?;
            decode_value(t)
        }
        _ => Err(ScipError::Malformed(format!(
            "timestamp line {:?} is not 4 characters and a checksum",
            String::from_utf8_lossy(line)
        ))),
    }
}

/// The `PP` keys and values as a [`LaserSpec`]. All of DMIN, DMAX, ARES, AMIN, AMAX, AFRT and
/// SCAN are required (urg_library refuses less, scip2.md §10). The model is MODL up to its
/// first `(`: `UTM-30LX(Hokuyo Automatic Co.,Ltd.)` → `UTM-30LX`.
pub fn laser_spec(info: &[(String, String)]) -> Result<LaserSpec, ScipError> {
    let get = |k: &str| {
        info.iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.as_str())
            .ok_or_else(|| ScipError::Malformed(format!("PP reply lacks {k}")))
    };
    let num = |k: &str| -> Result<u32, ScipError> {
        let v = get(k)?;
        v.parse()
            .map_err(|_| ScipError::Malformed(format!("PP {k}:{v} is not a number")))
    };
    let model = get("MODL").unwrap_or("unknown");
    let spec = LaserSpec {
        model: model.split('(').next().unwrap_or(model).trim().to_string(),
        amin: num("AMIN")?,
        amax: num("AMAX")?,
        afrt: num("AFRT")?,
        ares: num("ARES")?,
        dmin_mm: num("DMIN")?,
        dmax_mm: num("DMAX")?,
        scan_rpm: num("SCAN")?,
        first_angle_rad: None,
        angle_increment_rad: None,
        scan_period_s: None,
    };
    spec.validate()
        .map_err(|e| ScipError::Malformed(format!("PP describes no possible device: {e}")))?;
    Ok(spec)
}

/// Builds replies byte for byte as a UTM-30LX sends them (used by the virtual device).
#[derive(Debug)]
pub struct ReplyBuilder {
    out: Vec<u8>,
}

impl ReplyBuilder {
    /// Starts a reply: the echo and the status line.
    pub fn new(echo: &[u8], status: Status) -> Self {
        let mut out = Vec::with_capacity(64);
        out.extend_from_slice(echo);
        out.push(b'\n');
        out.extend_from_slice(&status.0);
        out.push(checksum(&status.0));
        out.push(b'\n');
        Self { out }
    }

    /// An info line `KEY:value;sum` (the checksum excludes the `;`, scip2.md §2.3).
    pub fn info(mut self, key: &str, value: &str) -> Self {
        let start = self.out.len();
        self.out.extend_from_slice(key.as_bytes());
        self.out.push(b':');
        self.out.extend_from_slice(value.as_bytes());
        let sum = checksum(&self.out[start..]);
        self.out.push(b';');
        self.out.push(sum);
        self.out.push(b'\n');
        self
    }

    /// A 4-character timestamp line (24-bit, so it wraps).
    pub fn timestamp(mut self, ms: u32) -> Self {
        let mut t = Vec::with_capacity(4);
        encode_value(ms & 0xFF_FFFF, Encoding::Four, &mut t);
        self.out.extend_from_slice(&t);
        self.out.push(checksum(&t));
        self.out.push(b'\n');
        self
    }

    /// Encoded measurement data, cut into 64-character lines with their checksums.
    pub fn data(mut self, encoded: &[u8]) -> Self {
        append_data_block(encoded, &mut self.out);
        self
    }

    /// Ends the reply with the empty line.
    pub fn finish(mut self) -> Vec<u8> {
        self.out.push(b'\n');
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn framer_cuts_at_double_lf_across_pushes() {
        let mut f = Framer::new();
        f.push(b"\nQT\n00");
        assert!(f.next_reply().is_none());
        f.push(b"P\n\nBM\n02R\n");
        assert_eq!(f.next_reply().unwrap().unwrap(), b"QT\n00P\n\n");
        assert!(f.next_reply().is_none());
        f.push(b"\n");
        assert_eq!(f.next_reply().unwrap().unwrap(), b"BM\n02R\n\n");
        assert_eq!(f.pending(), 0);
    }

    #[test]
    fn framer_drops_runaway_input() {
        let mut f = Framer::new();
        f.push(&vec![b'x'; MAX_REPLY_BYTES + 1]);
        assert!(matches!(f.next_reply(), Some(Err(ScipError::Oversized(_)))));
        f.push(b"QT\n00P\n\n");
        assert!(f.next_reply().unwrap().is_ok());
    }

    #[test]
    fn builder_and_parser_agree() {
        let r = ReplyBuilder::new(b"PP", Status::OK)
            .info("DMIN", "23")
            .info("AFRT", "540")
            .finish();
        assert_eq!(r, b"PP\n00P\nDMIN:23;7\nAFRT:540;0\n\n");
        let p = Reply::parse(&r).unwrap();
        assert_eq!(p.info().unwrap()[1], ("AFRT".into(), "540".into()));
        let mut enc = Vec::new();
        for v in [45u32, 5856, 1] {
            encode_value(v, Encoding::Three, &mut enc);
        }
        let r = ReplyBuilder::new(b"GD0000000200", Status::OK)
            .timestamp(0x49_9269)
            .data(&enc)
            .finish();
        let s = Reply::parse(&r)
            .unwrap()
            .scan(ScanKind::Distance, 3)
            .unwrap();
        assert_eq!(s.ranges_mm, vec![45, 5856, 1]);
        assert_eq!(s.timestamp_ms, 0x49_9269);
        assert!(
            Reply::parse(&r)
                .unwrap()
                .scan(ScanKind::Distance, 4)
                .is_err()
        );
    }

    #[test]
    fn firmware_comment_checksum_variant_is_accepted() {
        // scip2.md §2.3: some firmware excluded "<-..." from the sum.
        let text = b"SCSP:Initial(2400[rpm])<-Default setting by user";
        let short = checksum(b"SCSP:Initial(2400[rpm])");
        let mut block = b"II\n00P\n".to_vec();
        block.extend_from_slice(text);
        block.extend_from_slice(&[b';', short, b'\n', b'\n']);
        assert!(Reply::parse(&block).unwrap().info().is_ok());
    }

    #[test]
    fn malformed_replies_are_errors() {
        for bad in [
            &b"QT\n\n"[..],
            b"QT\n00Q\n\n",
            b"QT\n0\n\n",
            b"QT\n00P",
            b"GD\n00P\nxx\n\n",
        ] {
            let r = Reply::parse(bad);
            let r = r.and_then(|r| r.scan(ScanKind::Distance, 1).map(|_| ()));
            assert!(r.is_err(), "{:?}", String::from_utf8_lossy(bad));
        }
        let pp = vec![("DMIN".to_string(), "23".to_string())];
        assert!(laser_spec(&pp).is_err());
    }
}
