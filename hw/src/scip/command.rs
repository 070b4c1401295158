//! SCIP 2.0 commands: encoding for the driver, parsing for the virtual device (scip2.md §2.1, §5).
//!
//! A command line is `<code><parameters>[;<string>]<LF>`. Parameters are fixed-width decimal
//! fields. The optional string part (up to 16 characters) is echoed back by the sensor, which
//! lets a host tell replies to repeated identical commands apart.

use super::Status;
use odoless_robot::LaserSpec;

/// Which distances a scan command asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ScanKind {
    /// 2-character distances, max 4095 mm (`GS`, `MS`).
    Short,
    /// 3-character distances (`GD`, `MD`).
    Distance,
    /// 3-character distance followed by 3-character intensity per step (`ME`, UTM-30LX only).
    WithIntensity,
}

impl ScanKind {
    /// The encoding of each value.
    pub fn encoding(self) -> super::Encoding {
        match self {
            ScanKind::Short => super::Encoding::Two,
            _ => super::Encoding::Three,
        }
    }

    /// Encoded characters per step (distance, plus intensity for `ME`).
    pub fn chars_per_step(self) -> usize {
        match self {
            ScanKind::Short => 2,
            ScanKind::Distance => 3,
            ScanKind::WithIntensity => 6,
        }
    }
}

/// The step range and grouping of a scan command (scip2.md §5.7, §5.8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ScanRange {
    /// First step.
    pub start: u16,
    /// Last step, inclusive.
    pub end: u16,
    /// Adjacent steps merged into one value (`0` and `1` both mean none).
    pub cluster: u8,
}

impl ScanRange {
    /// Every step of `spec`, no merging.
    pub fn full(spec: &LaserSpec) -> Self {
        Self {
            start: spec.amin.min(9999) as u16,
            end: spec.amax.min(9999) as u16,
            cluster: 0,
        }
    }

    /// Steps merged per value, at least 1.
    pub fn group(&self) -> usize {
        usize::from(self.cluster.max(1))
    }

    /// Number of values in a reply: `ceil((end − start + 1) / cluster)`.
    pub fn value_count(&self) -> usize {
        (usize::from(self.end.saturating_sub(self.start)) + 1).div_ceil(self.group())
    }

    /// The device-side checks: `04` end out of range, `05` end before start (scip2.md §5.7).
    pub fn check(&self, spec: &LaserSpec) -> Result<(), Status> {
        if u32::from(self.end) > spec.amax || u32::from(self.start) < spec.amin {
            return Err(Status::num(4));
        }
        if self.end < self.start {
            return Err(Status::num(5));
        }
        Ok(())
    }
}

/// A SCIP 2.0 command the project speaks.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Command {
    /// `VV`: vendor, product, firmware, protocol, serial number.
    Version,
    /// `PP`: the geometry and timing parameters.
    Parameters,
    /// `II`: the sensor's state.
    Info,
    /// `BM`: laser on.
    LaserOn,
    /// `QT`: laser off, stops a running continuous scan.
    Quit,
    /// `RS`: reset (laser off, defaults, timer to zero).
    Reset,
    /// `TM0` / `TM1` / `TM2`: enter time-adjust mode, read the timer, leave (scip2.md §5.3).
    Time(u8),
    /// `SS`: bit rate (no effect over USB).
    BitRate(u32),
    /// `CR`: motor speed (not supported by the UTM-30LX: it answers `04`).
    MotorSpeed(u8),
    /// `HS`: high sensitivity (not available on the UTM-30LX).
    Sensitivity(u8),
    /// `GD` / `GS`: one scan.
    Single {
        /// Distances only; `WithIntensity` is not a single-scan command on the UTM-30LX.
        kind: ScanKind,
        /// Steps and grouping.
        range: ScanRange,
    },
    /// `MD` / `MS` / `ME`: continuous scans.
    Continuous {
        /// Which values per step.
        kind: ScanKind,
        /// Steps and grouping.
        range: ScanRange,
        /// Scans skipped between transmitted ones (0..=9).
        interval: u8,
        /// Scans to send, 0 = until `QT` (0..=99).
        count: u8,
    },
}

impl Command {
    /// The two-letter code.
    pub fn code(&self) -> &'static str {
        match self {
            Command::Version => "VV",
            Command::Parameters => "PP",
            Command::Info => "II",
            Command::LaserOn => "BM",
            Command::Quit => "QT",
            Command::Reset => "RS",
            Command::Time(_) => "TM",
            Command::BitRate(_) => "SS",
            Command::MotorSpeed(_) => "CR",
            Command::Sensitivity(_) => "HS",
            Command::Single { kind, .. } => match kind {
                ScanKind::Short => "GS",
                // GE is not a UTM-30LX command (scip2.md §5.7); encode the distances.
                ScanKind::Distance | ScanKind::WithIntensity => "GD",
            },
            Command::Continuous { kind, .. } => match kind {
                ScanKind::Short => "MS",
                ScanKind::Distance => "MD",
                ScanKind::WithIntensity => "ME",
            },
        }
    }

    /// The command line without string part or terminator, e.g. `MD0000108000000`.
    pub fn line(&self) -> String {
        let code = self.code();
        match self {
            Command::Time(c) => format!("{code}{}", c % 10),
            Command::BitRate(b) => format!("{code}{:06}", b % 1_000_000),
            Command::MotorSpeed(s) => format!("{code}{:02}", s % 100),
            Command::Sensitivity(s) => format!("{code}{}", s % 10),
            Command::Single { range, .. } => format!(
                "{code}{:04}{:04}{:02}",
                range.start % 10000,
                range.end % 10000,
                range.cluster % 100
            ),
            Command::Continuous {
                range,
                interval,
                count,
                ..
            } => format!(
                "{code}{:04}{:04}{:02}{}{:02}",
                range.start % 10000,
                range.end % 10000,
                range.cluster % 100,
                interval % 10,
                count % 100
            ),
            _ => code.to_string(),
        }
    }
}

/// A command with its optional string part: what one line on the wire carries.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Request {
    /// The command.
    pub command: Command,
    /// The string part (without the `;`), echoed back by the sensor.
    pub tag: Option<String>,
}

impl Request {
    /// A request without string part.
    pub fn new(command: Command) -> Self {
        Self { command, tag: None }
    }

    /// A request with string part `tag` (≤ 16 of letters, digits, space, `.` `_` `+` `@`).
    pub fn tagged(command: Command, tag: &str) -> Self {
        Self {
            command,
            tag: Some(tag.to_string()),
        }
    }

    /// The line as the sensor echoes it (no terminator).
    pub fn echo(&self) -> String {
        match &self.tag {
            Some(t) => format!("{};{t}", self.command.line()),
            None => self.command.line(),
        }
    }

    /// The bytes to send: the line and LF, the terminator every tested client uses (§2.1).
    pub fn encode(&self) -> Vec<u8> {
        let mut v = self.echo().into_bytes();
        v.push(b'\n');
        v
    }

    /// Whether `echo` is this request's echo on a data block of a continuous scan: the same
    /// line except the count field, which holds the scans still to come (scip2.md §5.8).
    pub fn matches_scan_echo(&self, echo: &[u8]) -> bool {
        let mine = self.echo().into_bytes();
        if !matches!(self.command, Command::Continuous { .. }) {
            return echo == mine.as_slice();
        }
        echo.len() == mine.len()
            && echo[..13] == mine[..13]
            && echo[13..15].iter().all(u8::is_ascii_digit)
            && echo[15..] == mine[15..]
    }

    /// Parses one received command line (terminator removed), as the sensor does. The error is
    /// the status the sensor answers with (scip2.md §2.1, §5, §6): `0E` for a command the
    /// UTM-30LX does not have, `0C` for parameters of the wrong length, the command's own
    /// numeric codes for non-numeric fields, `0G`/`0H` for a bad string part.
    pub fn parse(line: &[u8]) -> Result<Request, Status> {
        let (head, tag) = match line.iter().position(|&b| b == b';') {
            Some(i) => (&line[..i], Some(&line[i + 1..])),
            None => (line, None),
        };
        let tag = match tag {
            None => None,
            Some(t) if t.len() > 16 => return Err(Status::STRING_TOO_LONG),
            Some(t) if !t.iter().all(|&c| is_tag_char(c)) => return Err(Status::STRING_BAD_CHAR),
            Some(t) => Some(String::from_utf8_lossy(t).into_owned()),
        };
        if head.len() < 2 {
            return Err(Status::UNDEFINED);
        }
        let (code, p) = head.split_at(2);
        let no_params = |c: Command| {
            if p.is_empty() {
                Ok(c)
            } else {
                Err(Status::BAD_PARAMETERS)
            }
        };
        let command = match code {
            b"VV" => no_params(Command::Version),
            b"PP" => no_params(Command::Parameters),
            b"II" => no_params(Command::Info),
            b"BM" => no_params(Command::LaserOn),
            b"QT" => no_params(Command::Quit),
            b"RS" => no_params(Command::Reset),
            b"TM" => match p {
                [c @ b'0'..=b'2'] => Ok(Command::Time(c - b'0')),
                [_] => Err(Status::num(1)),
                _ => Err(Status::BAD_PARAMETERS),
            },
            b"SS" => {
                if p.len() != 6 {
                    Err(Status::BAD_PARAMETERS)
                } else {
                    field(p, 1).map(Command::BitRate)
                }
            }
            b"CR" => {
                if p.len() != 2 {
                    Err(Status::BAD_PARAMETERS)
                } else {
                    field(p, 1).map(|v| Command::MotorSpeed(v as u8))
                }
            }
            b"HS" => match p {
                [c @ b'0'..=b'1'] => Ok(Command::Sensitivity(c - b'0')),
                [_] => Err(Status::num(1)),
                _ => Err(Status::BAD_PARAMETERS),
            },
            b"GD" | b"GS" => {
                if p.len() != 10 {
                    Err(Status::BAD_PARAMETERS)
                } else {
                    scan_range(p).map(|range| Command::Single {
                        kind: if code == b"GS" {
                            ScanKind::Short
                        } else {
                            ScanKind::Distance
                        },
                        range,
                    })
                }
            }
            b"MD" | b"MS" | b"ME" => {
                if p.len() != 13 {
                    Err(Status::BAD_PARAMETERS)
                } else {
                    scan_range(&p[..10]).and_then(|range| {
                        let interval = field(&p[10..11], 6)? as u8;
                        let count = field(&p[11..13], 7)? as u8;
                        Ok(Command::Continuous {
                            kind: match code {
                                b"MS" => ScanKind::Short,
                                b"ME" => ScanKind::WithIntensity,
                                _ => ScanKind::Distance,
                            },
                            range,
                            interval,
                            count,
                        })
                    })
                }
            }
            _ => Err(Status::UNDEFINED),
        }?;
        Ok(Request { command, tag })
    }
}

fn is_tag_char(c: u8) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, b' ' | b'.' | b'_' | b'+' | b'@')
}

/// A decimal field; `err` is the status number for "not numeric".
fn field(p: &[u8], err: u8) -> Result<u32, Status> {
    if p.is_empty() || !p.iter().all(u8::is_ascii_digit) {
        return Err(Status::num(err));
    }
    Ok(p.iter().fold(0u32, |v, &d| v * 10 + u32::from(d - b'0')))
}

fn scan_range(p: &[u8]) -> Result<ScanRange, Status> {
    Ok(ScanRange {
        start: field(&p[0..4], 1)? as u16,
        end: field(&p[4..8], 2)? as u16,
        cluster: field(&p[8..10], 3)? as u8,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn full() -> ScanRange {
        ScanRange::full(&LaserSpec::default())
    }

    #[test]
    fn encodes_what_real_clients_send() {
        // scip2.md §10: hokuyolx, urg_library, hokuyo_node and the recording.
        let md = Command::Continuous {
            kind: ScanKind::Distance,
            range: full(),
            interval: 0,
            count: 0,
        };
        assert_eq!(Request::new(md).encode(), b"MD0000108000000\n");
        let me = Command::Continuous {
            kind: ScanKind::WithIntensity,
            range: ScanRange {
                cluster: 1,
                ..full()
            },
            interval: 1,
            count: 1,
        };
        assert_eq!(Request::new(me).echo(), "ME0000108001101");
        let gd = Command::Single {
            kind: ScanKind::Distance,
            range: ScanRange {
                cluster: 1,
                ..full()
            },
        };
        assert_eq!(Request::new(gd).echo(), "GD0000108001");
        assert_eq!(Request::tagged(Command::Time(1), "a").encode(), b"TM1;a\n");
        assert_eq!(Request::new(Command::MotorSpeed(0)).echo(), "CR00");
        assert_eq!(Request::new(Command::BitRate(115200)).echo(), "SS115200");
        assert_eq!(Request::new(Command::Sensitivity(1)).echo(), "HS1");
        for (c, s) in [
            (Command::Version, "VV"),
            (Command::Parameters, "PP"),
            (Command::Info, "II"),
            (Command::LaserOn, "BM"),
            (Command::Quit, "QT"),
            (Command::Reset, "RS"),
        ] {
            assert_eq!(Request::new(c.clone()).echo(), s);
            assert_eq!(Request::parse(s.as_bytes()), Ok(Request::new(c)));
        }
    }

    #[test]
    fn parses_and_round_trips() {
        for line in [
            "MD0000108000000",
            "ME0000108001101",
            "MS0100020003205",
            "GD0000108001",
            "GS0540054000",
            "TM0",
            "TM1;b",
            "SS115200",
            "CR00",
            "HS0",
            "QT;x.y_z+1@ 2",
        ] {
            let r = Request::parse(line.as_bytes()).unwrap();
            assert_eq!(r.echo(), line);
        }
    }

    #[test]
    fn parse_errors_are_the_sensor_statuses() {
        let e = |s: &str| Request::parse(s.as_bytes()).unwrap_err();
        assert_eq!(e("%ST"), Status::UNDEFINED);
        assert_eq!(e("GE0000108000"), Status::UNDEFINED);
        assert_eq!(e("ND0000108001000"), Status::UNDEFINED);
        assert_eq!(e("X"), Status::UNDEFINED);
        assert_eq!(e("MD00001080000"), Status::BAD_PARAMETERS);
        assert_eq!(e("MDx000108000000"), Status::num(1));
        assert_eq!(e("MD0000x08000000"), Status::num(2));
        assert_eq!(e("MD00001080x0000"), Status::num(3));
        assert_eq!(e("MD0000108000x00"), Status::num(6));
        assert_eq!(e("MD00001080000x0"), Status::num(7));
        assert_eq!(e("TM3"), Status::num(1));
        assert_eq!(e("SS11520a"), Status::num(1));
        assert_eq!(e("VV;abcdefghijklmnopq"), Status::STRING_TOO_LONG);
        assert_eq!(e("VV;a-b"), Status::STRING_BAD_CHAR);
        assert_eq!(e("VV1"), Status::BAD_PARAMETERS);
    }

    #[test]
    fn range_checks_and_counts() {
        let spec = LaserSpec::default();
        assert_eq!(full().value_count(), 1081);
        let r = ScanRange {
            start: 0,
            end: 1080,
            cluster: 2,
        };
        assert_eq!(r.value_count(), 541);
        assert_eq!(
            ScanRange { end: 1081, ..r }.check(&spec),
            Err(Status::num(4))
        );
        assert_eq!(
            ScanRange {
                start: 10,
                end: 9,
                cluster: 0
            }
            .check(&spec),
            Err(Status::num(5))
        );
        assert!(r.check(&spec).is_ok());
    }

    #[test]
    fn scan_echo_has_the_remaining_count() {
        let r = Request::parse(b"ME0000108001101").unwrap();
        assert!(r.matches_scan_echo(b"ME0000108001100"));
        assert!(!r.matches_scan_echo(b"ME0000108001x00"));
        assert!(!r.matches_scan_echo(b"MD0000108001100"));
        assert!(!r.matches_scan_echo(b"ME000010800110"));
        let t = Request::parse(b"MD0000108000000;a").unwrap();
        assert!(t.matches_scan_echo(b"MD0000108000000;a"));
        assert!(!t.matches_scan_echo(b"MD0000108000000;b"));
    }
}
