//! ROS 2 LaserScan messages for the tests that write bags.

use std::io::BufWriter;
use std::path::Path;

/// An MCAP writer at `path`, uncompressed, with the LaserScan schema added, and the schema's id.
pub fn bag_writer(path: &Path) -> (mcap::Writer<BufWriter<std::fs::File>>, u16) {
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .create(BufWriter::new(std::fs::File::create(path).unwrap()))
        .unwrap();
    let schema = w
        .add_schema(
            "sensor_msgs/msg/LaserScan",
            "ros2msg",
            LASER_SCAN_MSG.as_bytes(),
        )
        .unwrap();
    (w, schema)
}

/// Writes `data` on `channel` as message `sequence`, logged and published at `t_ns`.
pub fn write_message(
    w: &mut mcap::Writer<BufWriter<std::fs::File>>,
    channel: u16,
    sequence: u32,
    t_ns: u64,
    data: &[u8],
) {
    let h = mcap::records::MessageHeader {
        channel_id: channel,
        sequence,
        log_time: t_ns,
        publish_time: t_ns,
    };
    w.write_to_known_channel(&h, data).unwrap();
}

/// The LaserScan message definition, as rosbag2 stores it in the schema.
pub const LASER_SCAN_MSG: &str = "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\nfloat32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\nfloat32[] ranges\nfloat32[] intensities\n";

/// CDR little endian, as rosbag2 writes it.
pub fn cdr(stamp_s: f64, angle_min: f32, inc: f32, ranges: &[f32]) -> Vec<u8> {
    let mut b = vec![0u8, 1, 0, 0];
    let sec = stamp_s.floor();
    b.extend((sec as i32).to_le_bytes());
    b.extend((((stamp_s - sec) * 1e9).round() as u32).to_le_bytes());
    b.extend(6u32.to_le_bytes());
    b.extend(b"laser\0");
    while !(b.len() - 4).is_multiple_of(4) {
        b.push(0);
    }
    let n = ranges.len() as f32;
    for v in [
        angle_min,
        angle_min + inc * (n - 1.0),
        inc,
        0.0,
        0.025,
        0.023,
        60.0,
    ] {
        b.extend(v.to_le_bytes());
    }
    b.extend((ranges.len() as u32).to_le_bytes());
    for r in ranges {
        b.extend(r.to_le_bytes());
    }
    b.extend(0u32.to_le_bytes());
    b
}
