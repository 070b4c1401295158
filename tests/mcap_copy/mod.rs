//! A copy of an MCAP file with the same schemas, channels and messages (sequence numbers and
//! times kept) written under another compression, its messages rewritten if asked: how the
//! tests make a zstd or lz4 bag, or a recording as odoless wrote them before issue 17, out of
//! one they already have.

use std::collections::HashMap;
use std::io::BufWriter;
use std::path::Path;

/// Copies `src` to `dst`, chunked, each chunk compressed with `compression` (none: stored).
pub fn copy_compressed(src: &Path, dst: &Path, compression: Option<mcap::Compression>) {
    copy_rewritten(src, dst, compression, |_, data| Some(data.to_vec()));
}

/// [`copy_compressed`], each message's data replaced by `rewrite(topic, data)` (none: left out).
pub fn copy_rewritten(
    src: &Path,
    dst: &Path,
    compression: Option<mcap::Compression>,
    rewrite: impl Fn(&str, &[u8]) -> Option<Vec<u8>>,
) {
    let bytes = std::fs::read(src).unwrap();
    let file = BufWriter::new(std::fs::File::create(dst).unwrap());
    let mut w = mcap::WriteOptions::new()
        .compression(compression)
        .create(file)
        .unwrap();
    let mut channels: HashMap<u16, u16> = HashMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let Some(data) = rewrite(&m.channel.topic, &m.data) else {
            continue;
        };
        let channel = match channels.get(&m.channel.id) {
            Some(c) => *c,
            None => {
                let schema = m
                    .channel
                    .schema
                    .as_ref()
                    .map_or(0, |s| w.add_schema(&s.name, &s.encoding, &s.data).unwrap());
                let c = w
                    .add_channel(
                        schema,
                        &m.channel.topic,
                        &m.channel.message_encoding,
                        &m.channel.metadata,
                    )
                    .unwrap();
                channels.insert(m.channel.id, c);
                c
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.finish().unwrap();
}

/// The compression of each chunk of an MCAP file, as its summary lists them ("" when stored).
pub fn chunk_compressions(path: &Path) -> Vec<String> {
    let bytes = std::fs::read(path).unwrap();
    mcap::Summary::read(&bytes)
        .unwrap()
        .expect("the file has a summary")
        .chunk_indexes
        .iter()
        .map(|c| c.compression.clone())
        .collect()
}
