//! The SCIP 2.0 character encodings and the checksum (scip2.md §2.3, §3).
//!
//! Values travel as base-64 digits of 6 bits each, most significant first, every digit offset by
//! 0x30 so that it is a printable character in `0`..`o`. The checksum of a line is the low 6 bits
//! of the byte sum, offset the same way. Nothing here does I/O.

use super::ScipError;

/// How many characters encode one value (scip2.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Encoding {
    /// 2 characters, 12 bits, max 4095: `GS`/`MS` distances.
    Two,
    /// 3 characters, 18 bits, max 262143: `GD`/`MD`/`ME` distances and `ME` intensities.
    Three,
    /// 4 characters, 24 bits, max 16777215: timestamps.
    Four,
}

impl Encoding {
    /// Characters per value.
    pub const fn chars(self) -> usize {
        match self {
            Encoding::Two => 2,
            Encoding::Three => 3,
            Encoding::Four => 4,
        }
    }

    /// The largest value this encoding can carry.
    pub const fn max_value(self) -> u32 {
        (1u32 << (6 * self.chars())) - 1
    }
}

/// The checksum character of `bytes`: `(Σ bytes & 0x3F) + 0x30` (scip2.md §2.3).
pub fn checksum(bytes: &[u8]) -> u8 {
    let sum = bytes
        .iter()
        .fold(0u32, |s, &b| s.wrapping_add(u32::from(b)));
    (sum & 0x3F) as u8 + 0x30
}

/// Whether `c` is a valid encoded digit (`0x30..=0x6F`). Checking this as well as the checksum
/// means that any single corrupted data character is caught: within the 64-character alphabet no
/// substitution leaves the 6-bit sum unchanged.
pub fn is_digit(c: u8) -> bool {
    (0x30..=0x6F).contains(&c)
}

/// Decodes one value of any length (1..=4 characters): `v = (v << 6) | (c − 0x30)`.
pub fn decode_value(chars: &[u8]) -> Result<u32, ScipError> {
    if chars.is_empty() || chars.len() > 4 {
        return Err(ScipError::Malformed(format!(
            "a value has 1 to 4 characters, got {}",
            chars.len()
        )));
    }
    chars.iter().try_fold(0u32, |v, &c| {
        if is_digit(c) {
            Ok((v << 6) | u32::from(c - 0x30))
        } else {
            Err(ScipError::Malformed(format!(
                "byte 0x{c:02x} is not an encoded digit"
            )))
        }
    })
}

/// Encodes `value` with `enc`, appending to `out`. Values above the encoding's maximum are
/// saturated to it; callers that must not saturate check [`Encoding::max_value`] first.
pub fn encode_value(value: u32, enc: Encoding, out: &mut Vec<u8>) {
    let v = value.min(enc.max_value());
    for i in (0..enc.chars()).rev() {
        out.push(((v >> (6 * i)) & 0x3F) as u8 + 0x30);
    }
}

/// Decodes a run of fixed-width values (the concatenated data of a scan, line checksums already
/// removed). The run must be a whole number of values.
pub fn decode_values(data: &[u8], enc: Encoding) -> Result<Vec<u32>, ScipError> {
    let n = enc.chars();
    if !data.len().is_multiple_of(n) {
        return Err(ScipError::Malformed(format!(
            "{} data characters are not a whole number of {n}-character values",
            data.len()
        )));
    }
    data.chunks_exact(n).map(decode_value).collect()
}

/// Cuts encoded data into the 64-character lines of a data block, each followed by its
/// checksum and LF (scip2.md §2.4), appending to `out`. The cut ignores value boundaries.
pub fn append_data_block(data: &[u8], out: &mut Vec<u8>) {
    for line in data.chunks(64) {
        out.extend_from_slice(line);
        out.push(checksum(line));
        out.push(b'\n');
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn spec_examples() {
        // [SPEC-p7], [SPEC-p8] (scip2.md §3): 5432 mm → "1Dh", 16,000,000 ms → "m2@0".
        let mut out = Vec::new();
        encode_value(5432, Encoding::Three, &mut out);
        assert_eq!(out, b"1Dh");
        out.clear();
        encode_value(16_000_000, Encoding::Four, &mut out);
        assert_eq!(out, b"m2@0");
        assert_eq!(decode_value(b"1Dh").unwrap(), 5432);
        assert_eq!(decode_value(b"m2@0").unwrap(), 16_000_000);
    }

    #[test]
    fn status_checksums_of_the_recording() {
        // scip2.md §2.3: 00→P, 99→b, 02→R, 04→T, 0E→e, 10→Q; info lines exclude the ';'.
        for (s, c) in [
            ("00", b'P'),
            ("99", b'b'),
            ("02", b'R'),
            ("04", b'T'),
            ("0E", b'e'),
            ("10", b'Q'),
            ("DMIN:23", b'7'),
            ("AFRT:540", b'0'),
        ] {
            assert_eq!(checksum(s.as_bytes()), c, "{s}");
        }
    }

    #[test]
    fn rejects_bad_digits_and_lengths() {
        assert!(decode_value(b"").is_err());
        assert!(decode_value(b"00000").is_err());
        assert!(decode_value(b"0p").is_err());
        assert!(decode_value(b"/0").is_err());
        assert!(decode_values(b"0000", Encoding::Three).is_err());
    }

    #[test]
    fn data_block_cut_at_64() {
        let data = vec![b'0'; 6486];
        let mut out = Vec::new();
        append_data_block(&data, &mut out);
        // 101 full lines + one of 22 characters (scip2.md §2.4).
        assert_eq!(out.len(), 101 * 66 + 24);
    }

    proptest! {
        #[test]
        fn round_trip(v in 0u32..(1 << 24)) {
            for enc in [Encoding::Two, Encoding::Three, Encoding::Four] {
                let mut out = Vec::new();
                encode_value(v, enc, &mut out);
                prop_assert_eq!(out.len(), enc.chars());
                prop_assert_eq!(decode_value(&out).unwrap(), v.min(enc.max_value()));
            }
        }

        #[test]
        fn one_substituted_digit_changes_the_checksum(
            line in proptest::collection::vec(0x30u8..=0x6F, 1..=64),
            at in 0usize..64,
            new in 0x30u8..=0x6F,
        ) {
            let at = at % line.len();
            prop_assume!(line[at] != new);
            let mut bad = line.clone();
            bad[at] = new;
            prop_assert_ne!(checksum(&line), checksum(&bad));
        }
    }
}
