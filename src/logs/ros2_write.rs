//! ROS 2 messages for `--ros2` recordings: `sensor_msgs/msg/LaserScan`,
//! `tf2_msgs/msg/TFMessage` and `nav_msgs/msg/OccupancyGrid` in CDR (XCDR1, little endian, as
//! rosbag2 writes them), with their `ros2msg` schemas: each type's definition followed by those
//! of the types it uses, separated as rosbag2 separates them, so that `ros2 bag play` and
//! any MCAP ROS 2 decoder read them without the message packages installed.
//!
//! The LaserScan is the reader's [`LaserScanMsg`] ([`super::ros2`]), so a scan written here
//! reads back there. Only what the recorder needs is here: no general CDR serialiser.

use super::ros2::LaserScanMsg;
use odoless_robot::{Cell, GridGeometry, LaserSpec, Pose2, Scan};
use odoless_slam::Map;

/// Between two definitions in a `ros2msg` schema.
const SEPARATOR: &str =
    "================================================================================\n";

const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";
const POINT: &str = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str =
    "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";

/// A schema: the type's own definition, then each dependency's after a separator.
fn schema(own: &str, deps: &[&str]) -> String {
    let mut s = own.to_string();
    for d in deps {
        s.push_str(SEPARATOR);
        s.push_str(d);
    }
    s
}

/// `sensor_msgs/msg/LaserScan`'s name and full definition.
pub fn laser_scan_schema() -> (&'static str, String) {
    (
        super::ros2::LASER_SCAN,
        schema(
            "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\n\
             float32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\n\
             float32[] ranges\nfloat32[] intensities\n",
            &[HEADER, TIME],
        ),
    )
}

/// `tf2_msgs/msg/TFMessage`'s name and full definition.
pub fn tf_message_schema() -> (&'static str, String) {
    (
        "tf2_msgs/msg/TFMessage",
        schema(
            "geometry_msgs/TransformStamped[] transforms\n",
            &[
                "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n\
                 geometry_msgs/Transform transform\n",
                HEADER,
                TIME,
                "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\n\
                 geometry_msgs/Quaternion rotation\n",
                VECTOR3,
                QUATERNION,
            ],
        ),
    )
}

/// `nav_msgs/msg/OccupancyGrid`'s name and full definition.
pub fn occupancy_grid_schema() -> (&'static str, String) {
    (
        "nav_msgs/msg/OccupancyGrid",
        schema(
            "std_msgs/Header header\nnav_msgs/MapMetaData info\nint8[] data\n",
            &[
                HEADER,
                TIME,
                "MSG: nav_msgs/MapMetaData\nbuiltin_interfaces/Time map_load_time\nfloat32 resolution\n\
                 uint32 width\nuint32 height\ngeometry_msgs/Pose origin\n",
                "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\n\
                 geometry_msgs/Quaternion orientation\n",
                POINT,
                QUATERNION,
            ],
        ),
    )
}

/// A CDR message being written: the encapsulation header (little endian), then the body, each
/// primitive aligned to its size from the body's first byte.
struct CdrWriter {
    buf: Vec<u8>,
}

impl CdrWriter {
    fn new(capacity: usize) -> Self {
        let mut buf = Vec::with_capacity(capacity + 4);
        buf.extend([0u8, 1, 0, 0]);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend(v.to_le_bytes());
    }

    fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend(v.to_le_bytes());
    }

    fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend(v.to_le_bytes());
    }

    fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend(v.to_le_bytes());
    }

    /// A string: its length with the NUL, the bytes, the NUL.
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend(s.as_bytes());
        self.buf.push(0);
    }

    fn f32_seq(&mut self, v: &[f32]) {
        self.u32(v.len() as u32);
        for x in v {
            self.buf.extend(x.to_le_bytes());
        }
    }

    fn i8_seq(&mut self, v: &[i8]) {
        self.u32(v.len() as u32);
        self.buf.extend(v.iter().map(|x| *x as u8));
    }

    /// `builtin_interfaces/Time` from seconds (negative stamps as 0).
    fn time(&mut self, t_s: f64) {
        let ns = super::record::nanos(t_s);
        self.i32(i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX));
        self.u32((ns % 1_000_000_000) as u32);
    }

    fn header(&mut self, t_s: f64, frame_id: &str) {
        self.time(t_s);
        self.string(frame_id);
    }

    /// `geometry_msgs/Quaternion` of a rotation by `theta` about z.
    fn rotation(&mut self, theta: f64) {
        let half = 0.5 * theta;
        for v in [0.0, 0.0, half.sin(), half.cos()] {
            self.f64(v);
        }
    }

    fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// Encodes a LaserScan as CDR little endian (what rosbag2 writes).
pub fn encode_laser_scan(s: &LaserScanMsg) -> Vec<u8> {
    let mut w = CdrWriter::new(64 + s.frame_id.len() + 4 * (s.ranges.len() + s.intensities.len()));
    w.header(s.stamp_s, &s.frame_id);
    for v in [
        s.angle_min,
        s.angle_max,
        s.angle_increment,
        s.time_increment,
        s.scan_time,
        s.range_min,
        s.range_max,
    ] {
        w.f32(v);
    }
    w.f32_seq(&s.ranges);
    w.f32_seq(&s.intensities);
    w.finish()
}

/// A scan as a ROS LaserScan in `frame_id`: ranges in metres as the recording's display copy
/// has them ([`super::record::ranges_m`]: the device's error codes as 0, below `range_min`,
/// which ROS consumers take as no measurement), without the intensities.
pub fn laser_scan_msg(spec: &LaserSpec, scan: &Scan, frame_id: &str) -> LaserScanMsg {
    let (angle_min, angle_max) = super::record::scan_angles_rad(spec, scan);
    let beams = scan.ranges_mm.len().max(2) as f64;
    LaserScanMsg {
        stamp_s: scan.stamp_s,
        frame_id: frame_id.into(),
        angle_min: angle_min as f32,
        angle_max: angle_max as f32,
        angle_increment: ((angle_max - angle_min) / (beams - 1.0)) as f32,
        time_increment: if spec.ares > 0 {
            (spec.period_s() / f64::from(spec.ares)) as f32
        } else {
            0.0
        },
        scan_time: spec.period_s() as f32,
        range_min: (f64::from(spec.dmin_mm) / 1000.0) as f32,
        range_max: (f64::from(spec.dmax_mm) / 1000.0) as f32,
        ranges: super::record::ranges_m(spec, scan)
            .into_iter()
            .map(|r| r as f32)
            .collect(),
        // Empty, as on the display copy: the intensities at f32 doubled the message (8.7 KB a
        // UTM-30LX scan), compress poorly and cost paper-arena 0.05 s of its 0.6 s of CPU; the
        // lossless copy keeps them.
        intensities: Vec::new(),
    }
}

/// A `tf2_msgs/msg/TFMessage` of transforms `(parent, child, pose of child in parent)`, all
/// stamped `t_s`.
pub fn encode_tf_message(t_s: f64, transforms: &[(&str, &str, Pose2)]) -> Vec<u8> {
    let mut w = CdrWriter::new(128 * transforms.len());
    w.u32(transforms.len() as u32);
    for (parent, child, pose) in transforms {
        w.header(t_s, parent);
        w.string(child);
        for v in [pose.x(), pose.y(), 0.0] {
            w.f64(v);
        }
        w.rotation(pose.theta());
    }
    w.finish()
}

/// The cell values of a ROS occupancy grid: 100 occupied, 0 observed free, -1 unknown, rows of
/// increasing y from the origin, as `map.pgm` has them (upside down there).
pub fn occupancy_values(map: &Map) -> Vec<i8> {
    let g = *map.geometry();
    let mut data = Vec::with_capacity(g.len());
    for row in 0..g.height as i32 {
        for col in 0..g.width as i32 {
            data.push(if map.value(Cell::new(col, row)) < 0.0 {
                0
            } else {
                -1
            });
        }
    }
    // The occupied cells over the rest, read a word of them at a time.
    for cell in map.occupied_cells() {
        if let Some(i) = g.index_of(cell) {
            data[i] = 100;
        }
    }
    data
}

/// A `nav_msgs/msg/OccupancyGrid` of a map in frame `frame_id`, stamped `t_s`: its geometry
/// and its cells as [`occupancy_values`] reads them.
pub fn encode_occupancy_grid(t_s: f64, frame_id: &str, g: &GridGeometry, values: &[i8]) -> Vec<u8> {
    let mut w = CdrWriter::new(128 + values.len());
    w.header(t_s, frame_id);
    w.time(t_s); // map_load_time
    w.f32(g.resolution_m as f32);
    w.u32(g.width);
    w.u32(g.height);
    for v in [g.origin_m[0], g.origin_m[1], 0.0] {
        w.f64(v);
    }
    w.rotation(0.0);
    w.i8_seq(values);
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_laser_scan_reads_back() {
        let s = super::super::ros2::tests::sample(3);
        let back = super::super::ros2::decode_laser_scan(&encode_laser_scan(&s)).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn a_tf_message_lays_out_its_doubles_on_eight_bytes() {
        let b = encode_tf_message(1.5, &[("map", "base_link", Pose2::new(1.0, 2.0, 0.0))]);
        // header 4 | count 4 | sec 4 | nsec 4 | "map\0" 4+4 | "base_link\0" 4+10, pad to 8
        let body = &b[4..];
        assert_eq!(u32::from_le_bytes(body[0..4].try_into().unwrap()), 1);
        assert_eq!(i32::from_le_bytes(body[4..8].try_into().unwrap()), 1);
        assert_eq!(
            u32::from_le_bytes(body[8..12].try_into().unwrap()),
            500_000_000
        );
        let x_at = (12 + 8 + 14usize).div_ceil(8) * 8;
        assert_eq!(
            f64::from_le_bytes(body[x_at..x_at + 8].try_into().unwrap()),
            1.0
        );
        // translation (3) + rotation (4) doubles end the message.
        assert_eq!(body.len(), x_at + 7 * 8);
    }

    #[test]
    fn schemas_hold_every_type_they_use() {
        let (_, tf) = tf_message_schema();
        for t in [
            "MSG: geometry_msgs/TransformStamped",
            "MSG: geometry_msgs/Transform\n",
            "MSG: std_msgs/Header",
            "MSG: builtin_interfaces/Time",
            "MSG: geometry_msgs/Vector3",
            "MSG: geometry_msgs/Quaternion",
        ] {
            assert!(tf.contains(t), "{t}");
        }
        let (_, grid) = occupancy_grid_schema();
        assert!(
            grid.contains("MSG: nav_msgs/MapMetaData")
                && grid.contains("MSG: geometry_msgs/Pose\n")
        );
    }
}
