//! Where a box can be seen: the pixels whose rays may meet a convex hull
//! ([`hull_pixel_rect`]), and the image tiles where a surface may lie in a box's shadow
//! ([`shadow_tiles`]). Both are
//! conservative: they may name pixels the box does not reach, never miss one it does.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::camera::Camera;

/// Pixels per tile side (the bins' and a reused frame's unit of work).
pub(crate) const TILE: u32 = 8;

/// The pixels (min u, min v, max u, max v, inclusive) whose rays may meet the convex hull
/// of `points` (world frame), `distance` or more from the eye (0: the eye may be inside,
/// and every pixel is returned).
///
/// A hull that reaches behind the camera is clipped to the part at camera depth `z >=
/// eps` first. `eps` is small enough that a point of the hull nearer than that (at
/// least `distance` from the optical centre) lies outside the view of every pixel.
pub(super) fn hull_pixel_rect(
    extrinsics: &Isometry3<f64>,
    camera: &Camera,
    points: &[Vector3<f64>],
    distance: f64,
) -> Option<[u32; 4]> {
    let k = &camera.intrinsics;
    let (w, h) = (k.width, k.height);
    let corners: Vec<Point3<f64>> = points.iter().map(|c| extrinsics * Point3::from(*c)).collect();
    let mut projected = corners.clone();
    if corners.iter().any(|c| c.z <= 1e-3) {
        // Widest slope of a pixel ray off the optical axis, x / z and y / z.
        let slope_x = k.cx.abs().max((f64::from(w) - k.cx).abs()) / k.fx.abs();
        let slope_y = k.cy.abs().max((f64::from(h) - k.cy).abs()) / k.fy.abs();
        // A point with z < eps at `distance` or more from the eye has |x| or |y| >=
        // distance / 2, so |x| / z or |y| / z > 2 (1 + slope_x + slope_y): outside
        // every pixel's ray.
        let eps = distance / (4.0 * (1.0 + slope_x + slope_y));
        if eps.is_nan() || eps <= 0.0 {
            return Some([0, 0, w - 1, h - 1]);
        }
        projected.retain(|c| c.z >= eps);
        // Every vertex of the clipped hull is a point or lies on a segment between two
        // of them that crosses z = eps.
        for (i, p) in corners.iter().enumerate() {
            for q in &corners[i + 1..] {
                if (p.z - eps) * (q.z - eps) < 0.0 {
                    let s = (eps - p.z) / (q.z - p.z);
                    projected.push(Point3::from(p.coords + (q.coords - p.coords) * s));
                }
            }
        }
        if projected.is_empty() {
            return None;
        }
    }
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for c in &projected {
        let x = [k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy];
        for i in 0..2 {
            lo[i] = lo[i].min(x[i]);
            hi[i] = hi[i].max(x[i]);
        }
    }
    // One pixel of slack on each side.
    let (u0, v0) = ((lo[0] - 1.0).floor(), (lo[1] - 1.0).floor());
    let (u1, v1) = ((hi[0] + 1.0).floor(), (hi[1] + 1.0).floor());
    if u1 < 0.0 || v1 < 0.0 || u0 >= f64::from(w) || v0 >= f64::from(h) {
        return None;
    }
    let clamp = |x: f64, n: u32| x.clamp(0.0, f64::from(n - 1)) as u32;
    Some([clamp(u0, w), clamp(v0, h), clamp(u1, w), clamp(v1, h)])
}

/// Growth of a box before its shadow is swept (m): the shadow ray starts 1 mm off the
/// surface, and rays are cast in f32.
const SHADOW_MARGIN: f64 = 3e-3;

/// Per image tile (numbered row by row, [`TILE`] pixels a side), whether a surface seen
/// there may fall in the shadow of one of the `changed` boxes (min, max corners): its
/// shadow test may meet the box. Those are the tiles the box's shadow volume covers:
/// the box swept against the light (`light_direction`, the way the light travels) as
/// far as a shadow ray reaches, cut where it leaves the box of the `scene` boxes
/// (surfaces that take shadow tests lie on colliders).
pub(super) fn shadow_tiles(
    changed: &[(Vector3<f64>, Vector3<f64>)],
    scene: &[(Vector3<f64>, Vector3<f64>)],
    camera: &Camera,
    light_direction: &Vector3<f64>,
    reach: f64,
) -> Vec<bool> {
    let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
    let tiles_x = w.div_ceil(TILE);
    let mut tiles = vec![false; (tiles_x * h.div_ceil(TILE)) as usize];
    let grow = Vector3::repeat(SHADOW_MARGIN);
    let Some((scene_min, scene_max)) = scene
        .iter()
        .map(|(min, max)| (min - grow, max + grow))
        .reduce(|a, b| (a.0.inf(&b.0), a.1.sup(&b.1)))
    else {
        return tiles;
    };
    let down = light_direction.normalize();
    let extrinsics = camera.extrinsics();
    let eye = camera.pose.translation.vector;
    for (min, max) in changed {
        let (low, high) = (min - grow, max + grow);
        let grown: Vec<Vector3<f64>> = (0..8)
            .map(|i| {
                Vector3::new(
                    if i & 1 == 0 { low.x } else { high.x },
                    if i & 2 == 0 { low.y } else { high.y },
                    if i & 4 == 0 { low.z } else { high.z },
                )
            })
            .collect();
        // Past `sweep` every corner, so the whole box, has left the scene on some axis.
        let mut sweep = reach;
        for i in 0..3 {
            if down[i].abs() > 1e-9 {
                let wall = if down[i] > 0.0 { scene_max[i] } else { scene_min[i] };
                let leave = grown
                    .iter()
                    .map(|c| (wall - c[i]) / down[i])
                    .fold(f64::NEG_INFINITY, f64::max);
                sweep = sweep.min(leave.max(0.0));
            }
        }
        let mut points = grown.clone();
        points.extend(grown.iter().map(|c| c + down * sweep));
        // The hull lies in its points' box: no nearer to the eye than that box.
        let low = points
            .iter()
            .fold(Vector3::repeat(f64::INFINITY), |m, p| m.inf(p));
        let high = points
            .iter()
            .fold(Vector3::repeat(f64::NEG_INFINITY), |m, p| m.sup(p));
        let distance = (0..3)
            .map(|i| (low[i] - eye[i]).max(eye[i] - high[i]).max(0.0).powi(2))
            .sum::<f64>()
            .sqrt();
        let Some([u0, v0, u1, v1]) = hull_pixel_rect(&extrinsics, camera, &points, distance) else {
            continue;
        };
        for ty in v0 / TILE..=v1 / TILE {
            for tx in u0 / TILE..=u1 / TILE {
                tiles[(ty * tiles_x + tx) as usize] = true;
            }
        }
    }
    tiles
}
