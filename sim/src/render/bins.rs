//! Which colliders a ray can hit, found without walking the physics world's BVH.
//!
//! A frame's rays are very regular: every camera ray leaves the same eye, and every
//! shadow ray travels the same direction (a directional light). So each collider's
//! bounding box is projected once per render ([`Coverage`]): onto the image, binned
//! into 8 x 8 pixel tiles, and onto the plane across the light, binned into a grid. A
//! camera ray then tests only the colliders of its pixel's tile, nearest box first, and
//! a shadow ray only those of its grid cell that reach toward the light. The shape
//! tests themselves are the ones rapier's query pipeline runs (`cast_ray_and_get_normal`
//! / `cast_ray` on the collider's shape at its pose, `best so far` as the limit), so
//! every hit, normal and shadow is the same number; only the search for candidates
//! changed.

use nalgebra::{Isometry3, Point3, Vector3};
use rapier3d::parry::bounding_volume::Aabb;
use rapier3d::prelude::*;

use super::footprint::{hull_pixel_rect, TILE};
use super::{Caster, Nearest};
use crate::camera::Camera;
use crate::convert::from_vector;

/// Cells per side of the shadow grid.
const LIGHT_GRID: usize = 32;
/// Growth of the broad phase's boxes (m): rays are cast in f32, boxes are tested in f64.
const BOX_MARGIN: f64 = 1e-4;
/// Growth of the shape's own box and of the segment-and-radius bounds of capsules and
/// balls (m), for the same reason.
const CORE_MARGIN: f64 = 2e-3;

/// Where a collider can be met: a box (the shape's own, or the one the broad phase holds
/// for it, which the query pipeline tests a ray against before the shape) and, for
/// capsules and balls, a segment with a radius around it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Bounds {
    min: Vector3<f64>,
    max: Vector3<f64>,
    core: Option<Core>,
    /// A convex shape parry casts rays on analytically (box, ball, capsule).
    analytic: bool,
}

impl Bounds {
    pub(super) fn of(collider: &Collider, broad_phase_box: &Aabb) -> Self {
        // parry casts rays on boxes, balls and capsules analytically: every hit lies in
        // the shape's own box. Its GJK cast (cylinders, cones, ...) can report a hit a
        // few millimetres outside, which the pipeline keeps when the ray passes the
        // broad phase's (looser) box: those shapes take that box.
        let shape = collider.shape();
        let analytic =
            shape.as_cuboid().is_some() || shape.as_ball().is_some() || shape.as_capsule().is_some();
        let (aabb, margin) = if analytic {
            (collider.compute_aabb(), CORE_MARGIN)
        } else {
            (*broad_phase_box, BOX_MARGIN)
        };
        let grow = Vector3::repeat(margin);
        Bounds {
            min: from_vector(aabb.mins) - grow,
            max: from_vector(aabb.maxs) + grow,
            core: Core::of(collider),
            analytic,
        }
    }

    /// Whether a ray from `origin` along the unit `dir` (`inv_dir` = 1 / `dir`) may meet
    /// the collider: it passes through the box and near the core.
    fn ray_may_meet(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, inv_dir: &Vector3<f64>) -> bool {
        self.entry(origin, inv_dir).is_some() && self.core.is_none_or(|c| c.line_passes_near(origin, dir))
    }

    /// Where a ray from `origin` along the unit `dir` may first meet the collider: the
    /// distance at which it enters the box, if it passes through the box and near the
    /// core. An analytic shape's hit lies in its own box, so not nearer than that.
    fn ray_entry(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, inv_dir: &Vector3<f64>) -> Option<f64> {
        self.entry(origin, inv_dir)
            .filter(|_| self.core.is_none_or(|c| c.line_passes_near(origin, dir)))
    }

    /// The box's corners (min, max).
    pub(super) fn extent(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.min, self.max)
    }

    fn corners(&self) -> impl Iterator<Item = Vector3<f64>> + '_ {
        (0..8).map(|i| {
            Vector3::new(
                if i & 1 == 0 { self.min.x } else { self.max.x },
                if i & 2 == 0 { self.min.y } else { self.max.y },
                if i & 4 == 0 { self.min.z } else { self.max.z },
            )
        })
    }

    /// Distance from `p` to the box (0 inside).
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        (0..3)
            .map(|i| (self.min[i] - p[i]).max(p[i] - self.max[i]).max(0.0).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    /// Where the ray (origin, 1 / direction) enters the box, if it passes through it
    /// (slab test; 0 from inside).
    #[inline]
    fn entry(&self, origin: &Vector3<f64>, inv_dir: &Vector3<f64>) -> Option<f64> {
        let (mut near, mut far) = (0.0f64, f64::INFINITY);
        for i in 0..3 {
            let a = (self.min[i] - origin[i]) * inv_dir[i];
            let b = (self.max[i] - origin[i]) * inv_dir[i];
            // A NaN (a zero direction component with the origin on a slab plane) fails
            // every comparison, so it never narrows the interval: the box is kept.
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            if lo > near {
                near = lo;
            }
            if hi < far {
                far = hi;
            }
        }
        (near <= far).then_some(near)
    }
}

/// A segment and a radius around it that hold the whole shape, for capsules and balls:
/// a much tighter test than the box for the arm's slanted links. Only for the shapes
/// parry casts rays on analytically: its GJK cast (cylinders, cones) reports hits some
/// millimetres outside the shape, which the query pipeline keeps within the box.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Core {
    a: Vector3<f64>,
    b: Vector3<f64>,
    radius: f64,
}

impl Core {
    fn of(collider: &Collider) -> Option<Core> {
        let shape = collider.shape();
        let ((a, b), radius) = if let Some(c) = shape.as_capsule() {
            ((from_vector(c.segment.a), from_vector(c.segment.b)), c.radius)
        } else if let Some(c) = shape.as_ball() {
            ((Vector3::zeros(), Vector3::zeros()), c.radius)
        } else {
            return None;
        };
        let pose = crate::convert::from_pose(collider.position());
        Some(Core {
            a: (pose * Point3::from(a)).coords,
            b: (pose * Point3::from(b)).coords,
            radius: f64::from(radius) + CORE_MARGIN,
        })
    }

    /// Whether the line through `origin` along the unit `dir` passes within the radius
    /// of the segment (a ray that meets the shape does).
    fn line_passes_near(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> bool {
        let across = |v: Vector3<f64>| v - dir * v.dot(dir);
        let (w, u) = (across(self.a - origin), across(self.b - self.a));
        let uu = u.dot(&u);
        let s = if uu > 1e-18 {
            (-w.dot(&u) / uu).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (w + u * s).norm_squared() <= self.radius * self.radius
    }
}

/// Where a set of colliders can be met: the image tiles their boxes' projections cover,
/// and the cells of the shadow grid.
pub(super) struct Coverage {
    bounds: Vec<Bounds>,
    tiles_x: u32,
    /// Per image tile, the boxes whose projection covers part of it.
    tiles: Vec<Vec<u32>>,
    light: LightGrid,
}

impl Coverage {
    pub(super) fn new(bounds: Vec<Bounds>, camera: &Camera, light_direction: &Vector3<f64>) -> Self {
        let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
        let tiles_x = w.div_ceil(TILE);
        let tiles_y = h.div_ceil(TILE);
        let mut tiles = vec![Vec::new(); (tiles_x * tiles_y) as usize];
        let extrinsics = camera.extrinsics();
        for (i, b) in bounds.iter().enumerate() {
            let Some([u0, v0, u1, v1]) = pixel_rect(&extrinsics, camera, b) else {
                continue;
            };
            for ty in v0 / TILE..=v1 / TILE {
                for tx in u0 / TILE..=u1 / TILE {
                    tiles[(ty * tiles_x + tx) as usize].push(i as u32);
                }
            }
        }
        Coverage {
            light: LightGrid::new(&bounds, &(-light_direction.normalize())),
            bounds,
            tiles_x,
            tiles,
        }
    }

    fn tile(&self, (u, v): (u32, u32)) -> &[u32] {
        &self.tiles[((v / TILE) * self.tiles_x + u / TILE) as usize]
    }

    /// Whether no collider's box reaches pixel (u, v)'s tile.
    pub(super) fn tile_is_empty(&self, pixel: (u32, u32)) -> bool {
        self.tile(pixel).is_empty()
    }

    /// Per tile (row by row, `TILE` pixels a side), whether some collider's box reaches it.
    pub(super) fn reached_tiles(&self) -> Vec<bool> {
        self.tiles.iter().map(|t| !t.is_empty()).collect()
    }

    /// Whether a camera ray through pixel (u, v) from `eye` along the unit `dir` may
    /// meet one of the colliders.
    pub(super) fn ray_may_meet(&self, pixel: (u32, u32), eye: &Vector3<f64>, dir: &Vector3<f64>) -> bool {
        let tile = self.tile(pixel);
        if tile.is_empty() {
            return false;
        }
        let inv_dir = dir.map(|d| 1.0 / d);
        tile.iter()
            .any(|&i| self.bounds[i as usize].ray_may_meet(eye, dir, &inv_dir))
    }

    /// Whether a ray toward the light from `from` may meet one of the colliders.
    pub(super) fn may_shade(&self, from: &Vector3<f64>) -> bool {
        let along = &self.light.along;
        let inv_dir = along.map(|d| 1.0 / d);
        self.light
            .candidates(from)
            .any(|i| self.bounds[i as usize].ray_may_meet(from, along, &inv_dir))
    }
}

/// The colliders of one frame, binned for one camera and one light direction.
pub(super) struct Bins<'a> {
    world: &'a PhysicsWorld,
    colliders: Vec<(ColliderHandle, &'a Collider)>,
    eye_distance: Vec<f64>,
    /// Per tile nearest box first.
    coverage: Coverage,
    eye: Vector3<f64>,
    /// The eye as camera rays carry it (f32), and per collider that eye in the
    /// collider's frame with the rotation into it: the part of parry's
    /// `Ray::inverse_transform_by` every camera ray shares, computed once.
    ray_eye: Vector,
    local: Vec<(Vector, Rotation)>,
}

/// `world`'s query pipeline over every collider: what the renderer cast its rays
/// through before its bins, and still does for ties.
pub(super) fn query_pipeline(world: &PhysicsWorld) -> QueryPipeline<'_> {
    world.broad_phase.as_query_pipeline(
        world.narrow_phase.query_dispatcher(),
        &world.bodies,
        &world.colliders,
        QueryFilter::default(),
    )
}

/// The colliders the query pipeline of `world` holds (the broad phase's, as of the last
/// step) with the broad phase's box of each, oldest handle first.
pub(super) fn pipeline_colliders(world: &PhysicsWorld) -> Vec<(ColliderHandle, &Collider, Aabb)> {
    let query = query_pipeline(world);
    let mut found: Vec<(ColliderHandle, &Collider, Aabb)> = query
        .bvh
        .leaves(|_| true)
        .filter_map(|leaf| {
            let (collider, handle) = world.colliders.get_unknown_gen(leaf)?;
            Some((handle, collider, query.bvh.leaf_node(leaf)?.aabb()))
        })
        .collect();
    found.sort_by_key(|(handle, _, _)| handle.into_raw_parts());
    found
}

impl<'a> Bins<'a> {
    /// Bins `colliders` (with their bounds) for `camera` and light travelling along
    /// `light_direction`.
    pub(super) fn new(
        world: &'a PhysicsWorld,
        colliders: Vec<(ColliderHandle, &'a Collider)>,
        bounds: Vec<Bounds>,
        camera: &Camera,
        light_direction: &Vector3<f64>,
    ) -> Self {
        let eye = camera.pose.translation.vector;
        let eye_distance: Vec<f64> = bounds.iter().map(|b| b.distance(&eye)).collect();
        let mut coverage = Coverage::new(bounds, camera, light_direction);
        let order = |i: u32| (eye_distance[i as usize], colliders[i as usize].0.into_raw_parts());
        for tile in &mut coverage.tiles {
            tile.sort_by(|&a, &b| {
                let (a, b) = (order(a), order(b));
                a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
            });
        }
        let ray_eye = crate::convert::to_vector(&eye);
        let local = colliders
            .iter()
            .map(|(_, c)| {
                let pose = c.position();
                (pose.inverse_transform_point(ray_eye), pose.rotation.inverse())
            })
            .collect();
        Bins {
            world,
            colliders,
            eye_distance,
            coverage,
            eye,
            ray_eye,
            local,
        }
    }

    /// Every collider of `world`'s query pipeline.
    pub(super) fn of_world(world: &'a PhysicsWorld, camera: &Camera, light_direction: &Vector3<f64>) -> Self {
        let found = pipeline_colliders(world);
        let bounds = found.iter().map(|(_, c, aabb)| Bounds::of(c, aabb)).collect();
        let colliders = found.into_iter().map(|(h, c, _)| (h, c)).collect();
        Bins::new(world, colliders, bounds, camera, light_direction)
    }
}

impl Bins<'_> {
    /// `c.shape().cast_ray_and_get_normal(c.position(), ray, max_toi, true)` (collider
    /// `i`), the same numbers, with the eye's part of the ray's transform precomputed.
    #[inline]
    fn cast_camera_ray(&self, i: usize, c: &Collider, ray: &Ray, max_toi: f32) -> Option<RayIntersection> {
        if ray.origin != self.ray_eye {
            return c
                .shape()
                .cast_ray_and_get_normal(c.position(), ray, max_toi, true);
        }
        let (origin, rotation) = self.local[i];
        let local = Ray::new(origin, rotation * ray.dir);
        c.shape()
            .cast_local_ray_and_get_normal(&local, max_toi, true)
            .map(|hit| hit.transform_by(c.position()))
    }
}

impl Caster for Bins<'_> {
    /// The nearest collider along a camera ray through pixel (u, v) (subpixel rays
    /// belong to the pixel they pass through), as the query pipeline's
    /// `cast_ray_and_get_normal(ray, max_toi, true)` finds it. When two colliders are
    /// met at exactly the nearest distance (overlapping links of the arm share the
    /// sphere of their joint), which one the pipeline returns depends on the order its
    /// tree walk tests them in: such a ray is cast through the pipeline itself.
    fn nearest(&self, pixel: (u32, u32), ray: &Ray, dir: &Vector3<f64>, max_toi: f32) -> Nearest {
        let inv_dir = dir.map(|d| 1.0 / d);
        let mut best: Option<(ColliderHandle, RayIntersection)> = None;
        let mut best_toi = max_toi;
        let mut tied = false;
        for &i in self.coverage.tile(pixel) {
            let i = i as usize;
            // Boxes come nearest first: past the best hit, nothing can be nearer.
            if self.eye_distance[i] > f64::from(best_toi) {
                break;
            }
            let bounds = &self.coverage.bounds[i];
            let Some(entry) = bounds.ray_entry(&self.eye, dir, &inv_dir) else {
                continue;
            };
            // An analytic shape met past the best hit cannot be nearer nor tie with it.
            if bounds.analytic && entry > f64::from(best_toi) {
                continue;
            }
            let (handle, c) = self.colliders[i];
            if let Some(hit) = self.cast_camera_ray(i, c, ray, best_toi) {
                if hit.time_of_impact < best_toi {
                    best_toi = hit.time_of_impact;
                    best = Some((handle, hit));
                    tied = false;
                } else if hit.time_of_impact == best_toi && best.is_some() {
                    tied = true;
                }
            }
        }
        if tied {
            best = query_pipeline(self.world).cast_ray_and_get_normal(ray, max_toi, true);
        }
        Nearest { hit: best, tied }
    }

    /// Whether a ray toward the light from `from` hits any collider within `max_toi`, as
    /// the query pipeline's `cast_ray(ray, max_toi, true).is_some()` decides it. The
    /// collider the ray is `leaving` is not tested when it is analytic: the plane of the
    /// surface it left holds the convex shape on its far side, and the ray starts 1 mm
    /// out and moves away, so parry's exact cast cannot meet it.
    fn occluded(
        &self,
        from: &Vector3<f64>,
        ray: &Ray,
        max_toi: f32,
        leaving: Option<ColliderHandle>,
    ) -> bool {
        let to_light = &self.coverage.light.along;
        let inv_dir = to_light.map(|d| 1.0 / d);
        self.coverage.light.candidates(from).any(|i| {
            let bounds = &self.coverage.bounds[i as usize];
            if (bounds.analytic && leaving == Some(self.colliders[i as usize].0))
                || !bounds.ray_may_meet(from, to_light, &inv_dir)
            {
                return false;
            }
            let c = self.colliders[i as usize].1;
            c.shape()
                .cast_ray(c.position(), ray, max_toi, true)
                .is_some_and(|toi| toi < max_toi)
        })
    }
}

/// The pixels (min u, min v, max u, max v, inclusive) whose rays may meet the box; the
/// whole image when the eye is inside it.
fn pixel_rect(extrinsics: &Isometry3<f64>, camera: &Camera, b: &Bounds) -> Option<[u32; 4]> {
    let corners: Vec<Vector3<f64>> = b.corners().collect();
    hull_pixel_rect(
        extrinsics,
        camera,
        &corners,
        b.distance(&camera.pose.translation.vector),
    )
}

/// Shadow-ray candidates: boxes projected along the light onto a plane across it.
struct LightGrid {
    /// Unit direction toward the light and two unit axes across it.
    along: Vector3<f64>,
    across: [Vector3<f64>; 2],
    /// The grid's corners and cell size in the across coordinates.
    origin: [f64; 2],
    end: [f64; 2],
    cell: [f64; 2],
    /// Per cell, the boxes whose projection covers it.
    cells: Vec<Vec<u32>>,
    /// Per box: its projected rectangle (min a, min b, max a, max b) and its farthest
    /// extent toward the light.
    rects: Vec<([f64; 4], f64)>,
}

impl LightGrid {
    fn new(boxes: &[Bounds], along: &Vector3<f64>) -> Self {
        // Any two unit axes across the light.
        let helper = if along.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let a = along.cross(&helper).normalize();
        let b = along.cross(&a);
        let rects: Vec<([f64; 4], f64)> = boxes
            .iter()
            .map(|bx| {
                let mut r = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
                let mut reach = f64::NEG_INFINITY;
                for c in bx.corners() {
                    let (x, y) = (c.dot(&a), c.dot(&b));
                    r = [r[0].min(x), r[1].min(y), r[2].max(x), r[3].max(y)];
                    reach = reach.max(c.dot(along));
                }
                (r, reach)
            })
            .collect();
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for (r, _) in &rects {
            lo = [lo[0].min(r[0]), lo[1].min(r[1])];
            hi = [hi[0].max(r[2]), hi[1].max(r[3])];
        }
        let n = LIGHT_GRID as f64;
        let cell = [((hi[0] - lo[0]) / n).max(1e-6), ((hi[1] - lo[1]) / n).max(1e-6)];
        let mut cells = vec![Vec::new(); LIGHT_GRID * LIGHT_GRID];
        let index = |x: f64, axis: usize| {
            (((x - lo[axis]) / cell[axis]).floor().max(0.0) as usize).min(LIGHT_GRID - 1)
        };
        for (i, (r, _)) in rects.iter().enumerate() {
            for cy in index(r[1], 1)..=index(r[3], 1) {
                for cx in index(r[0], 0)..=index(r[2], 0) {
                    cells[cy * LIGHT_GRID + cx].push(i as u32);
                }
            }
        }
        LightGrid {
            along: *along,
            across: [a, b],
            origin: lo,
            end: hi,
            cell,
            cells,
            rects,
        }
    }

    /// The boxes a ray from `from` toward the light may meet.
    fn candidates<'s>(&'s self, from: &Vector3<f64>) -> impl Iterator<Item = u32> + 's {
        let (x, y) = (from.dot(&self.across[0]), from.dot(&self.across[1]));
        let s = from.dot(&self.along);
        let index = |v: f64, axis: usize| {
            let c = ((v - self.origin[axis]) / self.cell[axis]).floor();
            (v >= self.origin[axis] && v <= self.end[axis]).then(|| (c as usize).min(LIGHT_GRID - 1))
        };
        let cell: &[u32] = match (index(x, 0), index(y, 1)) {
            (Some(cx), Some(cy)) => &self.cells[cy * LIGHT_GRID + cx],
            _ => &[],
        };
        cell.iter().copied().filter(move |&i| {
            let (r, reach) = &self.rects[i as usize];
            x >= r[0] && x <= r[2] && y >= r[1] && y <= r[3] && *reach >= s
        })
    }
}
