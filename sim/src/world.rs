//! Builds the rapier world of a scenario: walls and static objects, zero gravity.

use crate::SimError;
use crate::config::{ObjectConfig, WorldConfig};
use crate::polygon;
use rapier2d::prelude::*;

/// Converts a world point in metres (f64, above the seam) to rapier's f32 vector.
pub(crate) fn vec2(p: [f64; 2]) -> Vector {
    Vector::new(p[0] as f32, p[1] as f32)
}

/// A collider's `user_data` holds its surface's reflectivity (f32 bits), which the laser's
/// intensity model reads back through [`reflectivity_of`].
pub(crate) fn with_reflectivity(col: ColliderBuilder, reflectivity: f64) -> ColliderBuilder {
    col.user_data(u128::from((reflectivity as f32).to_bits()))
}

/// The reflectivity [`with_reflectivity`] stored in a collider (the robot's own collider,
/// which stores none, reads 0, and the laser never sees it).
pub(crate) fn reflectivity_of(c: &Collider) -> f32 {
    f32::from_bits(c.user_data as u32)
}

/// Inserts the arena walls and the objects of `cfg` into `physics` as fixed colliders.
/// Returns their handles, walls first.
pub fn build_static_world(
    physics: &mut PhysicsWorld,
    cfg: &WorldConfig,
) -> Result<Vec<ColliderHandle>, SimError> {
    let a = &cfg.arena;
    let (w, h, t) = (a.width_m, a.height_m, a.wall_thickness_m);
    // Each wall: centre and half extents; the corners are covered by the bottom and top walls.
    let walls = [
        ([0.5 * w, -0.5 * t], [0.5 * w + t, 0.5 * t]),
        ([0.5 * w, h + 0.5 * t], [0.5 * w + t, 0.5 * t]),
        ([-0.5 * t, 0.5 * h], [0.5 * t, 0.5 * h]),
        ([w + 0.5 * t, 0.5 * h], [0.5 * t, 0.5 * h]),
    ];
    let mut handles = Vec::new();
    for (c, he) in walls {
        let col = ColliderBuilder::cuboid(he[0] as f32, he[1] as f32).translation(vec2(c));
        let col = with_reflectivity(col, a.reflectivity);
        handles.push(physics.insert_collider(col, None));
    }
    for (i, o) in cfg.objects.iter().enumerate() {
        let col = match o {
            ObjectConfig::Box {
                center_m,
                size_m,
                angle_deg,
                ..
            } => ColliderBuilder::cuboid(0.5 * size_m[0] as f32, 0.5 * size_m[1] as f32)
                .translation(vec2(*center_m))
                .rotation(angle_deg.to_radians() as f32),
            ObjectConfig::Cylinder {
                center_m, radius_m, ..
            } => ColliderBuilder::ball(*radius_m as f32).translation(vec2(*center_m)),
            ObjectConfig::Polygon { points_m, .. } => {
                polygon_collider(points_m).map_err(|why| {
                    SimError::Config(format!("world.objects[{i}].points_m: the polygon {why}"))
                })?
            }
        };
        handles.push(physics.insert_collider(with_reflectivity(col, o.reflectivity()), None));
    }
    Ok(handles)
}

/// A polygon's collider: one convex shape when it is convex, else the triangles of its
/// outline (see [`crate::polygon`]).
fn polygon_collider(points_m: &[[f64; 2]]) -> Result<ColliderBuilder, String> {
    polygon::check_simple(points_m)?;
    let pts: Vec<Vector> = points_m.iter().map(|p| vec2(*p)).collect();
    if polygon::is_convex(points_m) {
        return ColliderBuilder::convex_hull(&pts)
            .ok_or_else(|| "has no 2D convex hull (its vertices are collinear)".to_string());
    }
    let parts = polygon::triangulate(points_m)?
        .into_iter()
        .map(|[a, b, c]| {
            (
                Pose::IDENTITY,
                SharedShape::triangle(pts[a], pts[b], pts[c]),
            )
        })
        .collect();
    Ok(ColliderBuilder::compound(parts))
}

/// Inserts the moving obstacles as kinematic bodies; returns their body handles in order.
pub fn build_movers(physics: &mut PhysicsWorld, cfg: &WorldConfig) -> Vec<RigidBodyHandle> {
    cfg.movers
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let body =
                RigidBodyBuilder::kinematic_position_based().translation(vec2(m.place_at(i, 0.0)));
            physics
                .insert(
                    body,
                    with_reflectivity(ColliderBuilder::ball(m.radius_m as f32), m.reflectivity),
                )
                .0
        })
        .collect()
}
