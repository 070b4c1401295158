//! SCIP 2.0 status codes and what each means for each command (scip2.md §5, §6).
//!
//! A status is two characters. `00` accepts a command and `99` marks a data block of a running
//! `MD`/`MS`/`ME`; the letter codes `0A`..`0I` are common to every command; the numeric codes
//! `01`..`98` mean different things for different commands. The meanings are those of Hokuyo's
//! C-42-03320B (the UTM-30LX's document), not the UST-era table in hokuyolx (§6 caveat b).

use std::fmt;

/// A two-character status as sent on the status line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Status(pub [u8; 2]);

impl Status {
    /// `00`: accepted, normal.
    pub const OK: Status = Status(*b"00");
    /// `99`: a data block of a running continuous scan.
    pub const STREAMING: Status = Status(*b"99");
    /// `0E`: undefined command (what a UTM-30LX emulator answers for commands it lacks).
    pub const UNDEFINED: Status = Status(*b"0E");
    /// `0C`: insufficient parameters.
    pub const BAD_PARAMETERS: Status = Status(*b"0C");
    /// `0G`: string part longer than 16 characters.
    pub const STRING_TOO_LONG: Status = Status(*b"0G");
    /// `0H`: invalid character in the string part.
    pub const STRING_BAD_CHAR: Status = Status(*b"0H");
    /// `10` for `GD`/`GS`: the laser is off.
    pub const LASER_OFF: Status = Status(*b"10");

    /// A status from two digits (`Status::num(2)` is `02`).
    pub const fn num(n: u8) -> Status {
        Status([b'0' + (n / 10) % 10, b'0' + n % 10])
    }

    /// The two characters.
    pub fn as_str(&self) -> &str {
        std::str::from_utf8(&self.0).unwrap_or("??")
    }

    /// The status as a number when both characters are digits.
    pub fn number(&self) -> Option<u8> {
        let [a, b] = self.0;
        (a.is_ascii_digit() && b.is_ascii_digit()).then(|| (a - b'0') * 10 + (b - b'0'))
    }

    /// Whether both characters are digits or capital letters, as every SCIP 2.0 status is. A
    /// status line that is not is a corrupt frame, even if its checksum happens to match.
    pub fn is_well_formed(&self) -> bool {
        self.0
            .iter()
            .all(|c| c.is_ascii_digit() || c.is_ascii_uppercase())
    }

    /// Whether this status accepts the command (`00`, or `99` for a scan block).
    pub fn is_ok(&self) -> bool {
        *self == Status::OK || *self == Status::STREAMING
    }

    /// What this status means in reply to `command` (its two-letter code, e.g. `"MD"`), from
    /// C-42-03320B as summarised in scip2.md §5–§6.
    pub fn meaning(&self, command: &str) -> &'static str {
        let code: &[u8] = command.as_bytes();
        let cmd = [
            code.first().copied().unwrap_or(b'?'),
            code.get(1).copied().unwrap_or(b'?'),
        ];
        match &self.0 {
            b"00" => return "command accepted",
            b"99" => return "data block of a continuous scan",
            b"0A" => return "the sensor could not build its reply",
            b"0B" => return "buffer shortage, or the same command sent while it is being processed",
            b"0C" => return "insufficient parameters (1)",
            b"0D" => return "undefined command (1)",
            b"0E" => return "undefined command (2): this sensor does not have this command",
            b"0F" => return "insufficient parameters (2)",
            b"0G" => return "string part longer than 16 characters",
            b"0H" => return "invalid character in the string part",
            b"0I" => return "the sensor is in firmware-update mode",
            _ => {}
        }
        let Some(n) = self.number() else {
            return "unknown status";
        };
        match (&cmd, n) {
            (b"BM", 1) => "laser malfunction: the laser could not be switched on",
            (b"BM", 2) => "the laser is already on",
            (b"TM", 1) => "invalid control code",
            (b"TM", 2) => "TM0 while already in time-adjust mode",
            (b"TM", 3) => "TM2 while not in time-adjust mode",
            (b"TM", 4) => "TM1 while not in time-adjust mode",
            (b"SS", 1) => "bit rate is not numeric",
            (b"SS", 2) => "invalid bit rate",
            (b"SS", 3) => "already at this bit rate",
            (b"SS", 4) => "not supported by this model",
            (b"CR", 1) => "invalid motor speed parameter",
            (b"CR", 2) => "motor speed out of range",
            (b"CR", 3) => "already at this motor speed",
            (b"CR", 4) => "not supported by this model",
            (b"HS", 1) => "parameter error",
            (b"HS", 2) => "already in this sensitivity mode",
            (b"HS", 3) => "not supported by this model",
            (b"GD" | b"GS" | b"GE" | b"MD" | b"MS" | b"ME", 1) => "start step is not numeric",
            (b"GD" | b"GS" | b"GE" | b"MD" | b"MS" | b"ME", 2) => "end step is not numeric",
            (b"GD" | b"GS" | b"GE" | b"MD" | b"MS" | b"ME", 3) => "cluster count is not numeric",
            (b"GD" | b"GS" | b"GE" | b"MD" | b"MS" | b"ME", 4) => "end step out of range",
            (b"GD" | b"GS" | b"GE" | b"MD" | b"MS" | b"ME", 5) => {
                "end step smaller than start step"
            }
            (b"MD" | b"MS" | b"ME", 6) => "scan interval is not numeric",
            (b"MD" | b"MS" | b"ME", 7) => "number of scans is not numeric",
            (b"GD" | b"GS" | b"GE", 10) => "the laser is off (send BM first)",
            (b"MD" | b"MS" | b"ME", 21..=49) => "processing stopped to verify an error",
            (b"MD" | b"MS" | b"ME", 98) => "resuming after the laser was confirmed normal",
            (_, 50..=97) => "hardware trouble (laser, motor or internal error)",
            (b"GD" | b"GS" | b"GE", 98) => "hardware trouble (laser, motor or internal error)",
            _ => "unknown status for this command",
        }
    }
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meanings_depend_on_the_command() {
        assert_eq!(Status::num(2).meaning("BM"), "the laser is already on");
        assert_eq!(Status::num(4).meaning("CR"), "not supported by this model");
        assert_eq!(
            Status::num(4).meaning("TM"),
            "TM1 while not in time-adjust mode"
        );
        assert_eq!(Status::num(4).meaning("MD"), "end step out of range");
        assert_eq!(
            Status::LASER_OFF.meaning("GD"),
            "the laser is off (send BM first)"
        );
        assert!(Status::UNDEFINED.meaning("%S").contains("undefined"));
        assert!(Status::num(57).meaning("MD").starts_with("hardware"));
        assert!(Status::num(30).meaning("ME").contains("verify"));
        assert_eq!(Status(*b"Zz").meaning("MD"), "unknown status");
        assert_eq!(Status::num(7).number(), Some(7));
        assert_eq!(Status::UNDEFINED.number(), None);
        assert!(Status::STREAMING.is_ok() && !Status::num(1).is_ok());
        assert!(Status::UNDEFINED.is_well_formed() && !Status(*b"9y").is_well_formed());
    }
}
