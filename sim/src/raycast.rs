//! Ray casts against the world's colliders, specialised for a laser sweep.
//!
//! rapier's query pipeline is general: each ray walks its BVH from the root. The beams of one
//! sweep all start within a few millimetres of one point and every collider but the robot's
//! own takes part, so a flat list of the colliders' AABBs (objects before walls, so the near
//! hits come first) with a slab test per beam clipped to the best hit so far, followed by
//! parry2d's exact ray cast on the shapes whose box the ray enters, finds the same first hit
//! with much less bookkeeping. The shapes and their poses are the rapier colliders' own. An
//! axis-aligned cuboid (the arena's walls, unrotated boxes) is its own box: for those the slab
//! test is the exact ray cast, and its entry face gives the normal.

use rapier2d::prelude::*;

/// One collider as the laser sees it: its box and its handle.
struct Item {
    mins: [f32; 2],
    maxs: [f32; 2],
    handle: ColliderHandle,
    /// The collider is an axis-aligned cuboid equal to this box.
    exact_box: bool,
    /// Its surface's reflectivity (scenario key `reflectivity`).
    reflectivity: f32,
}

/// The first surface a ray meets.
#[derive(Clone, Copy, Debug)]
pub struct RayHit {
    /// Distance along the (unit) ray, metres.
    pub range_m: f32,
    /// |cos| of the angle between the ray and the surface normal.
    pub cos_incidence: f32,
    /// The reflectivity of the surface hit (1 = a painted wall).
    pub reflectivity: f32,
}

/// A snapshot of the colliders' boxes for one sweep.
pub struct SweepScene<'a> {
    colliders: &'a ColliderSet,
    items: Vec<Item>,
}

impl<'a> SweepScene<'a> {
    /// Every collider of `colliders` except `exclude` (the robot's own footprint).
    pub fn new(colliders: &'a ColliderSet, exclude: ColliderHandle) -> Self {
        let mut items: Vec<Item> = colliders
            .iter()
            .filter(|(h, _)| *h != exclude)
            .map(|(handle, c)| {
                let b = c.compute_aabb();
                let exact_box =
                    c.shape().as_cuboid().is_some() && c.rotation().angle().abs() < 1e-7;
                Item {
                    mins: [b.mins.x, b.mins.y],
                    maxs: [b.maxs.x, b.maxs.y],
                    handle,
                    exact_box,
                    reflectivity: crate::world::reflectivity_of(c),
                }
            })
            .collect();
        // Small boxes (objects) before large ones (walls): an early near hit clips the rest.
        items.sort_by(|a, b| {
            let area = |i: &Item| (i.maxs[0] - i.mins[0]) * (i.maxs[1] - i.mins[1]);
            area(a).total_cmp(&area(b))
        });
        Self { colliders, items }
    }

    /// The first hit of the ray from `origin` along the unit vector `dir` within `max_m`.
    pub fn cast(&self, origin: Vector, dir: Vector, max_m: f32) -> Option<RayHit> {
        let inv = [1.0 / dir.x, 1.0 / dir.y];
        let ray = Ray::new(origin, dir);
        let mut best: Option<RayHit> = None;
        let mut best_t = max_m;
        for it in &self.items {
            // Slab test against the box, clipped to the best hit so far.
            let tx1 = (it.mins[0] - origin.x) * inv[0];
            let tx2 = (it.maxs[0] - origin.x) * inv[0];
            let ty1 = (it.mins[1] - origin.y) * inv[1];
            let ty2 = (it.maxs[1] - origin.y) * inv[1];
            let enter = tx1.min(tx2).max(ty1.min(ty2)).max(0.0);
            let leave = tx1.max(tx2).min(ty1.max(ty2)).min(best_t);
            // A NaN (a ray along a slab boundary) falls through to the exact cast.
            if enter > leave {
                continue;
            }
            if it.exact_box && enter <= leave {
                // The ray enters through the face of the later slab entry.
                let x_face = tx1.min(tx2) >= ty1.min(ty2);
                best_t = enter;
                best = Some(RayHit {
                    range_m: enter,
                    cos_incidence: if x_face { dir.x.abs() } else { dir.y.abs() }.min(1.0),
                    reflectivity: it.reflectivity,
                });
                continue;
            }
            self.cast_one(it, &ray, &mut best, &mut best_t);
        }
        best
    }

    /// parry2d's exact ray cast on one collider; keeps the hit when it is the nearest so far.
    fn cast_one(&self, it: &Item, ray: &Ray, best: &mut Option<RayHit>, best_t: &mut f32) {
        let c = &self.colliders[it.handle];
        if let Some(hit) = c
            .shape()
            .cast_ray_and_get_normal(c.position(), ray, *best_t, true)
            && hit.time_of_impact <= *best_t
        {
            *best_t = hit.time_of_impact;
            *best = Some(RayHit {
                range_m: hit.time_of_impact,
                cos_incidence: ray.dir.dot(hit.normal).abs().min(1.0),
                reflectivity: it.reflectivity,
            });
        }
    }

    /// The same cast without the box pre-test: every collider's exact ray cast, for tests.
    pub fn cast_exhaustive(&self, origin: Vector, dir: Vector, max_m: f32) -> Option<RayHit> {
        let ray = Ray::new(origin, dir);
        let mut best: Option<RayHit> = None;
        let mut best_t = max_m;
        for it in &self.items {
            self.cast_one(it, &ray, &mut best, &mut best_t);
        }
        best
    }
}
