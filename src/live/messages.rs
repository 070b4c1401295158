//! The run's data as Foxglove messages (`foxglove::messages`), for the live view. The scan's
//! metres and the grid's cells come from the recorder's conversions
//! ([`crate::logs::record::ranges_m`], [`crate::logs::record::grid_bytes`]), so that the live
//! view and a recording show the same thing; the scene entities (path, tree, goals, footprint,
//! movers) are the live view's own.

use crate::logs::record::{grid_bytes, nanos, ranges_m, scan_angles_rad};
use crate::nav::movers::Mover;
use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, Grid, LaserScan, LinePrimitive,
    PackedElementField, Point3, Pose, Quaternion, SceneEntity, SpherePrimitive, Timestamp, Vector2,
    Vector3, line_primitive, packed_element_field,
};
use odoless_planner::Plan;
use odoless_robot::nalgebra::Point2;
use odoless_robot::{LaserSpec, Pose2, Scan};
use odoless_slam::Map;

/// The fixed frame: the map's (in simulation, the world's).
pub const MAP_FRAME: &str = "map";
/// The robot at the SLAM's estimate.
pub const BASE_FRAME: &str = "base_link";
/// The laser, at the robot's centre (the seam's scans are taken there).
pub const LASER_FRAME: &str = "laser";
/// The robot at the simulator's true pose.
pub const TRUTH_FRAME: &str = "truth";
/// Height of the footprint and the movers' bodies in the 3D panel, m (only for drawing).
const BODY_HEIGHT_M: f64 = 0.1;

/// A stamp in seconds as a Foxglove timestamp (scan time, not wall time).
pub fn timestamp(t_s: f64) -> Timestamp {
    let ns = nanos(t_s);
    Timestamp::new(
        u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
        (ns % 1_000_000_000) as u32,
    )
}

fn rotation(theta: f64) -> Quaternion {
    let half = 0.5 * theta;
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: half.sin(),
        w: half.cos(),
    }
}

fn pose_at(x: f64, y: f64, theta: f64) -> Pose {
    Pose {
        position: Some(Vector3 { x, y, z: 0.0 }),
        orientation: Some(rotation(theta)),
    }
}

fn point(p: &Point2<f64>) -> Point3 {
    Point3 {
        x: p.x,
        y: p.y,
        z: 0.0,
    }
}

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// A scan in frame `laser`, ranges in metres (error codes as 0, which Foxglove leaves out),
/// without its intensities.
pub fn laser_scan(spec: &LaserSpec, scan: &Scan) -> LaserScan {
    let (start_angle, end_angle) = scan_angles_rad(spec, scan);
    LaserScan {
        timestamp: Some(timestamp(scan.stamp_s)),
        frame_id: LASER_FRAME.into(),
        pose: Some(pose_at(0.0, 0.0, 0.0)),
        start_angle,
        end_angle,
        ranges: ranges_m(spec, scan),
        // As on the recording's `/scan`: Foxglove draws a scan in one colour, and the
        // intensities would double each message (8 bytes a beam).
        intensities: Vec::new(),
    }
}

/// The map as a grid in frame `map`: one `occupancy` byte per cell,
/// [`crate::logs::record::GRID_OCCUPIED`] where
/// the map holds an obstacle.
pub fn grid(t_s: f64, map: &Map) -> Grid {
    let g = map.geometry();
    Grid {
        timestamp: Some(timestamp(t_s)),
        frame_id: MAP_FRAME.into(),
        pose: Some(pose_at(g.origin_m[0], g.origin_m[1], 0.0)),
        column_count: g.width,
        cell_size: Some(Vector2 {
            x: g.resolution_m,
            y: g.resolution_m,
        }),
        row_stride: g.width,
        cell_stride: 1,
        fields: vec![PackedElementField {
            name: "occupancy".into(),
            offset: 0,
            r#type: packed_element_field::NumericType::Uint8 as i32,
        }],
        data: grid_bytes(map).into(),
    }
}

/// The transform `parent` → `child` placing `child` at `pose`.
pub fn transform(t_s: f64, parent: &str, child: &str, pose: &Pose2) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(t_s)),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(Vector3 {
            x: pose.x(),
            y: pose.y(),
            z: 0.0,
        }),
        rotation: Some(rotation(pose.theta())),
    }
}

fn entity(t_s: f64, frame: &str, id: &str) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(t_s)),
        frame_id: frame.into(),
        id: id.into(),
        ..SceneEntity::default()
    }
}

fn line(kind: line_primitive::Type, points: Vec<Point3>, color: Color, px: f64) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: Some(pose_at(0.0, 0.0, 0.0)),
        thickness: px,
        scale_invariant: true,
        points,
        color: Some(color),
        ..LinePrimitive::default()
    }
}

/// The path being followed (green line, map frame); none while there is no path.
pub fn path(t_s: f64, path: Option<&[Point2<f64>]>) -> SceneEntity {
    let mut e = entity(t_s, MAP_FRAME, "path");
    if let Some(p) = path.filter(|p| p.len() >= 2) {
        e.lines.push(line(
            line_primitive::Type::LineStrip,
            p.iter().map(point).collect(),
            rgba(0.1, 0.8, 0.2, 1.0),
            3.0,
        ));
    }
    e
}

/// The last plan's trees (thin gray segments, each node to its parent) and its raw path
/// (orange), map frame.
pub fn tree(t_s: f64, plan: Option<&Plan>) -> SceneEntity {
    let mut e = entity(t_s, MAP_FRAME, "tree");
    let Some(plan) = plan else { return e };
    let mut segments = Vec::new();
    for t in &plan.trees {
        for (node, parent) in t.nodes.iter().zip(&t.parents) {
            if let Some(p) = t.nodes.get(*parent as usize) {
                segments.push(point(p));
                segments.push(point(node));
            }
        }
    }
    if !segments.is_empty() {
        e.lines.push(line(
            line_primitive::Type::LineList,
            segments,
            rgba(0.6, 0.6, 0.6, 0.7),
            1.0,
        ));
    }
    if plan.raw.len() >= 2 {
        e.lines.push(line(
            line_primitive::Type::LineStrip,
            plan.raw.iter().map(point).collect(),
            rgba(1.0, 0.55, 0.0, 0.9),
            2.0,
        ));
    }
    e
}

/// The goals as discs of their tolerance: the one being driven to in red, the others blue.
pub fn goals(t_s: f64, goals: &[(Point2<f64>, f64)], current: usize) -> SceneEntity {
    let mut e = entity(t_s, MAP_FRAME, "goals");
    for (i, (p, tolerance_m)) in goals.iter().enumerate() {
        let d = 2.0 * tolerance_m.max(0.02);
        e.spheres.push(SpherePrimitive {
            pose: Some(pose_at(p.x, p.y, 0.0)),
            size: Some(Vector3 {
                x: d,
                y: d,
                z: 0.02,
            }),
            color: Some(if i == current {
                rgba(0.9, 0.1, 0.1, 0.8)
            } else {
                rgba(0.2, 0.3, 0.9, 0.6)
            }),
        });
    }
    e
}

/// The robot's footprint, a box `[length, width]` in frame `base_link`.
pub fn footprint(t_s: f64, footprint_m: [f64; 2]) -> SceneEntity {
    let mut e = entity(t_s, BASE_FRAME, "footprint");
    e.frame_locked = true;
    e.cubes.push(CubePrimitive {
        pose: Some(Pose {
            position: Some(Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.5 * BODY_HEIGHT_M,
            }),
            orientation: Some(rotation(0.0)),
        }),
        size: Some(Vector3 {
            x: footprint_m[0],
            y: footprint_m[1],
            z: BODY_HEIGHT_M,
        }),
        color: Some(rgba(0.2, 0.6, 1.0, 0.5)),
    });
    e
}

/// The movers the loop tracks, as cylinders of their seen radius with a line to where they
/// will be in one second, map frame.
pub fn movers(t_s: f64, movers: &[Mover]) -> SceneEntity {
    let mut e = entity(t_s, MAP_FRAME, "movers");
    for m in movers {
        let d = 2.0 * m.radius_m.max(0.02);
        e.cylinders.push(CylinderPrimitive {
            pose: Some(Pose {
                position: Some(Vector3 {
                    x: m.position.x,
                    y: m.position.y,
                    z: 0.5 * BODY_HEIGHT_M,
                }),
                orientation: Some(rotation(0.0)),
            }),
            size: Some(Vector3 {
                x: d,
                y: d,
                z: BODY_HEIGHT_M,
            }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(rgba(0.8, 0.2, 0.8, 0.7)),
        });
        e.lines.push(line(
            line_primitive::Type::LineStrip,
            vec![point(&m.position), point(&m.at(1.0))],
            rgba(0.8, 0.2, 0.8, 1.0),
            2.0,
        ));
    }
    e
}

/// What of the loop's scene (path, goals, footprint, tree, movers) went out last: the live
/// view and the recorder send it again only when it changed, and every so often for a client
/// or a player that starts late.
#[derive(Debug, Default)]
pub struct SceneChanges {
    path: Option<Vec<Point2<f64>>>,
    goal: Option<usize>,
    plans: Option<u64>,
    /// Whether the last movers sent were none (then none again is not sent).
    movers_none: bool,
    /// When the scene is next due unchanged, s of scan time.
    next_s: Option<f64>,
}

/// What [`SceneChanges::due`] found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SceneDue {
    /// A plan was made since the scene last went out (the tree changed).
    pub new_plan: bool,
}

impl SceneChanges {
    /// Whether movers are to be sent (`none`: the loop tracks none): not when none would
    /// follow none. Counts them as sent when they are.
    pub fn movers_due(&mut self, none: bool) -> bool {
        let due = !(none && self.movers_none);
        if due {
            self.movers_none = none;
        }
        due
    }

    /// Whether the scene is to be sent after the scan at `t_s`: it changed (the path, the
    /// goal or a new plan) or `period_s` of scan time has passed since the last whole multiple
    /// of it. Counts it as sent when it is.
    pub fn due(
        &mut self,
        t_s: f64,
        nav: &crate::nav::Navigator,
        period_s: f64,
    ) -> Option<SceneDue> {
        let plans = nav.stats().plans;
        let new_plan = self.plans != Some(plans);
        let changed =
            new_plan || self.path.as_deref() != nav.path() || self.goal != Some(nav.goal_index());
        if !changed && self.next_s.is_some_and(|next| t_s < next) {
            return None;
        }
        self.plans = Some(plans);
        self.path = nav.path().map(<[_]>::to_vec);
        self.goal = Some(nav.goal_index());
        self.next_s = Some(((t_s / period_s).floor() + 1.0) * period_s);
        Some(SceneDue { new_plan })
    }
}
