//! Integer arrays packed for JSON messages: each value's difference to the one before it along
//! the array (the first against 0), zigzag-mapped and written as a LEB128 varint, the bytes in
//! standard base64. A scan's neighbouring ranges and intensities differ by a few tens, so most
//! values take one byte where a JSON number takes five with its comma, and zstd then codes those
//! bytes close to their entropy: paper-arena's lossless scans take 1.8 MB compressed instead of
//! 3.1 MB as JSON arrays (README, "Recording"). Unpacking checks every byte and value: a
//! damaged message is an error, never a panic.

/// Standard base64 with padding (RFC 4648 §4), as Foxglove's JSON encoding of `bytes` fields
/// wants.
pub fn base64(bytes: &[u8]) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

/// The bytes of standard base64 text with canonical padding.
pub fn unbase64(text: &str) -> Result<Vec<u8>, String> {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD
        .decode(text)
        .map_err(|e| format!("not base64: {e}"))
}

/// `values` packed: differences, zigzag, varint, base64.
pub fn pack(values: &[u32]) -> String {
    base64(&varints(values))
}

/// `values` packed as [`pack`] packs them, before base64: differences, zigzag, varint.
pub fn varints(values: &[u32]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(values.len() + values.len() / 4);
    let mut last = 0i64;
    for &v in values {
        let d = i64::from(v) - last;
        last = i64::from(v);
        let mut z = ((d << 1) ^ (d >> 63)) as u64;
        loop {
            let b = (z & 0x7f) as u8;
            z >>= 7;
            if z == 0 {
                bytes.push(b);
                break;
            }
            bytes.push(b | 0x80);
        }
    }
    bytes
}

/// The values [`pack`] packed.
pub fn unpack(text: &str) -> Result<Vec<u32>, String> {
    let bytes = unbase64(text)?;
    let mut out = Vec::with_capacity(bytes.len());
    let mut last = 0i64;
    let mut iter = bytes.iter();
    while let Some(&first) = iter.next() {
        let mut z = u64::from(first & 0x7f);
        let mut byte = first;
        let mut shift = 7;
        while byte & 0x80 != 0 {
            byte = *iter.next().ok_or("a varint is cut short")?;
            if shift >= 35 {
                return Err("a difference takes more than 5 varint bytes".into());
            }
            z |= u64::from(byte & 0x7f) << shift;
            shift += 7;
        }
        let d = (z >> 1) as i64 ^ -((z & 1) as i64);
        last += d;
        let v = u32::try_from(last)
            .map_err(|_| format!("value {} at {} is not a u32", last, out.len()))?;
        out.push(v);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_the_rfc_4648_vectors() {
        for (plain, encoded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), encoded, "{plain:?}");
            assert_eq!(unbase64(encoded).unwrap(), plain.as_bytes(), "{encoded:?}");
        }
        // The last two letters of the alphabet, and bytes with the high bit set.
        assert_eq!(base64(&[0xfb, 0xef, 0xbe, 0xff, 0xff, 0xff]), "++++////");
        assert_eq!(base64(&[0xff, 0xfe, 0x00, 0x10]), "//4AEA==");
        for bad in ["Zg=", "Z===", "Zg==Zm8=", "Zm9*", "Zm9v\n"] {
            assert!(unbase64(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn packing_round_trips_every_u32() {
        let values = [0, 1, 2, 60_000, 1, u32::MAX, 0, u32::MAX, 3160, 3150, 7, 7];
        assert_eq!(unpack(&pack(&values)).unwrap(), values);
        assert_eq!(unpack(&pack(&[])).unwrap(), Vec::<u32>::new());
        // Small differences take one byte each.
        assert_eq!(unbase64(&pack(&[934, 933, 913, 918])).unwrap().len(), 2 + 3);
    }

    proptest::proptest! {
        #[test]
        fn any_values_round_trip(values in proptest::collection::vec(proptest::num::u32::ANY, 0..200)) {
            proptest::prop_assert_eq!(unpack(&pack(&values)).unwrap(), values);
        }

        /// Any bytes, base64'd, unpack to values or to an error, never a panic.
        #[test]
        fn damaged_packs_are_errors(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..64)) {
            let _ = unpack(&base64(&bytes));
        }
    }
}
