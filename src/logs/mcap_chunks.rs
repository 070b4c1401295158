//! A walk over an MCAP file's records, into its chunks, before its messages are read. The `mcap`
//! crate's message stream sets no bound on the length of a record inside a compressed chunk and
//! reserves that length before it decompresses the record, so a damaged chunk (a length that
//! decompresses to exabytes) aborts the process instead of failing the read. The same walk with
//! a bound, [`MAX_RECORD_BYTES`], fails instead, and the stream that follows sees the same
//! lengths. Found by `tests/logs_fuzz.rs` once recordings were compressed.

use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

/// The longest record read, bytes: 256 MiB (a recording's largest message, the map of a 30 m
/// floor, takes 4 MiB; writers cut chunks of 1–4 MiB).
pub const MAX_RECORD_BYTES: usize = 256 << 20;

/// Walks every record of the MCAP file `bytes`, the records in its chunks decompressed, and
/// fails with what is wrong when one is malformed or longer than [`MAX_RECORD_BYTES`].
pub fn check_records(bytes: &[u8]) -> Result<(), String> {
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default().with_record_length_limit(MAX_RECORD_BYTES),
    );
    let mut rest = bytes;
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| e.to_string())? {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            LinearReadEvent::Record { .. } => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn recording() -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .create(&mut out)
            .unwrap();
        let c = w
            .add_channel(0, "/t", "json", &std::collections::BTreeMap::new())
            .unwrap();
        for k in 0..100 {
            let header = mcap::records::MessageHeader {
                channel_id: c,
                sequence: k,
                log_time: u64::from(k),
                publish_time: u64::from(k),
            };
            w.write_to_known_channel(&header, format!("{{\"k\": {k}}}").as_bytes())
                .unwrap();
        }
        w.finish().unwrap();
        drop(w);
        out.into_inner()
    }

    #[test]
    fn a_whole_file_passes_and_a_cut_one_fails() {
        let bytes = recording();
        assert_eq!(check_records(&bytes), Ok(()));
        assert!(check_records(&bytes[..bytes.len() / 2]).is_err());
        assert!(check_records(b"not an mcap file").is_err());
    }
}
