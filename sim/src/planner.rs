//! Collision checking of arm configurations against the scene, and RRT-Connect
//! (Kuffner and LaValle 2000) in joint space for when a straight path collides.
//!
//! A configuration is checked by placing every robot collider (links, hand, fingers at
//! their current opening, and a grasped body) where forward kinematics puts it and
//! asking the scene's query pipeline for intersections with anything else, the arm's
//! shapes grown by [`CLEARANCE`]. Contacts
//! present at the start of a plan (fingers around a handle) are allowed for the whole
//! plan, so a grasping arm can leave its grasp. The planner is bounded by iterations,
//! not wall time, so its answer depends only on the seed.

use nalgebra::Isometry3;
use rapier3d::prelude::*;
use rustc_hash::FxHashSet;

use crate::convert::{from_pose, to_pose};
use crate::panda::{self, Joints, DOF, LOWER_LIMITS, UPPER_LIMITS};
use crate::rng::Rng;
use crate::robot::ROBOT_GROUP;
use crate::scene::Scene;

/// One robot-side shape: the link it rides on (None for fingers and a grasped body,
/// which ride on link 7 at `offset`) and its pose relative to that link's frame.
struct RobotShape {
    shape: SharedShape,
    link: usize,
    offset: Isometry3<f64>,
}

/// Clearance the planner keeps between the arm and the scene (m): the force-limited arm
/// lags its commanded path by up to about a centimetre.
pub const CLEARANCE: f32 = 0.01;

/// `shape` grown by `margin` (the arm's shapes are capsules and boxes).
fn inflated(shape: &SharedShape, margin: f32) -> SharedShape {
    if margin > 0.0 {
        if let Some(c) = shape.as_capsule() {
            return SharedShape::capsule(c.segment.a, c.segment.b, c.radius + margin);
        }
        if let Some(c) = shape.as_cuboid() {
            let h = c.half_extents + Vector::splat(margin);
            return SharedShape::cuboid(h.x, h.y, h.z);
        }
    }
    shape.clone()
}

/// Checks arm configurations against the scene as it is now.
pub struct CollisionChecker<'a> {
    scene: &'a Scene,
    shapes: Vec<RobotShape>,
    excluded: FxHashSet<ColliderHandle>,
}

impl<'a> CollisionChecker<'a> {
    pub fn new(scene: &'a Scene) -> Self {
        let world = &scene.world;
        let robot = &scene.robot;
        let mut shapes = Vec::new();
        let mut excluded = FxHashSet::default();
        // Offsets from the link frames by construction, not from the bodies' current
        // poses: after a set-up teleport, bodies and colliders catch up only at the
        // next physics step.
        let mut add = |body: RigidBodyHandle, link: usize, frame_offset: Isometry3<f64>, margin: f32| {
            for &c in world.bodies[body].colliders() {
                let collider = &world.colliders[c];
                shapes.push(RobotShape {
                    shape: inflated(collider.shared_shape(), margin),
                    link,
                    offset: frame_offset * parent_offset(collider),
                });
            }
        };
        for (i, &link) in robot.links.iter().enumerate() {
            add(link, i, Isometry3::identity(), CLEARANCE);
        }
        let openings = robot.finger_openings(world);
        for (i, &finger) in robot.fingers.iter().enumerate() {
            add(finger, DOF - 1, robot.finger_in_link7(i, openings[i]), CLEARANCE);
        }
        if let Some(g) = scene.grasp {
            let link7 = from_pose(world.bodies[robot.links[DOF - 1]].position());
            let held = from_pose(world.bodies[g.body].position());
            add(g.body, DOF - 1, link7.inverse() * held, 0.0);
            excluded.extend(world.bodies[g.body].colliders().iter().copied());
        }
        CollisionChecker {
            scene,
            shapes,
            excluded,
        }
    }

    /// Scene colliders the arm intersects at `q`.
    pub fn contacts(&self, q: &Joints) -> Vec<ColliderHandle> {
        let world = &self.scene.world;
        let is_scene = |h: ColliderHandle, c: &Collider| {
            c.collision_groups().memberships != ROBOT_GROUP && !self.excluded.contains(&h)
        };
        let query = world.broad_phase.as_query_pipeline(
            world.narrow_phase.query_dispatcher(),
            &world.bodies,
            &world.colliders,
            QueryFilter::default().exclude_sensors().predicate(&is_scene),
        );
        let base = self.scene.robot.base_pose();
        let frames = panda::link_frames(q);
        let mut hits = Vec::new();
        for s in &self.shapes {
            let pose = base * frames[s.link] * s.offset;
            for (h, _) in query.intersect_shape(to_pose(&pose), s.shape.as_ref()) {
                if !hits.contains(&h) {
                    hits.push(h);
                }
            }
        }
        hits
    }

    /// [`Self::contacts`] without the broad phase: every scene collider is tested where
    /// its body is now. For freshly built scenes, whose broad phase is not up to date.
    pub fn contacts_exhaustive(&self, q: &Joints) -> Vec<ColliderHandle> {
        let world = &self.scene.world;
        let dispatcher = world.narrow_phase.query_dispatcher();
        let base = self.scene.robot.base_pose();
        let frames = panda::link_frames(q);
        let placed: Vec<(Isometry3<f64>, &SharedShape)> = self
            .shapes
            .iter()
            .map(|s| (base * frames[s.link] * s.offset, &s.shape))
            .collect();
        let mut hits = Vec::new();
        for (h, c) in world.colliders.iter() {
            if c.collision_groups().memberships == ROBOT_GROUP || self.excluded.contains(&h) || c.is_sensor()
            {
                continue;
            }
            let Some(parent) = c.parent() else { continue };
            let pose = from_pose(world.bodies[parent].position()) * parent_offset(c);
            let hit = placed.iter().any(|(robot_pose, shape)| {
                let rel = to_pose(&(robot_pose.inverse() * pose));
                dispatcher
                    .intersection_test(&rel, shape.as_ref(), c.shape())
                    .is_ok_and(|r| r.intersecting)
            });
            if hit {
                hits.push(h);
            }
        }
        hits
    }

    /// Allows the contacts the arm has at `q` for the rest of this checker's life.
    pub fn allow_contacts_at(&mut self, q: &Joints) {
        let touching = self.contacts(q);
        self.excluded.extend(touching);
    }

    pub fn collides(&self, q: &Joints) -> bool {
        !self.contacts(q).is_empty()
    }

    /// Whether the straight joint-space segment `a -> b` is free, checked every
    /// `resolution` rad of the largest joint change.
    pub fn segment_free(&self, a: &Joints, b: &Joints, resolution: f64) -> bool {
        let n = (((b - a).amax() / resolution).ceil() as usize).max(1);
        (1..=n).all(|k| !self.collides(&(a + (b - a) * (k as f64 / n as f64))))
    }
}

/// A collider's pose relative to its parent body (identity for a free collider).
fn parent_offset(c: &Collider) -> Isometry3<f64> {
    c.position_wrt_parent()
        .map_or_else(Isometry3::identity, from_pose)
}

/// RRT-Connect settings.
#[derive(Clone, Debug, PartialEq)]
pub struct RrtParams {
    /// Largest joint-space step of one extension (rad, Euclidean).
    pub step: f64,
    /// Collision-check spacing along edges (rad, largest joint change).
    pub resolution: f64,
    /// Extensions before giving up.
    pub max_iterations: usize,
    /// Random shortcut attempts on the found path.
    pub shortcuts: usize,
}

impl Default for RrtParams {
    fn default() -> Self {
        RrtParams {
            step: 0.2,
            resolution: 0.03,
            max_iterations: 3000,
            shortcuts: 60,
        }
    }
}

struct Tree {
    nodes: Vec<Joints>,
    parents: Vec<usize>,
}

impl Tree {
    fn new(root: Joints) -> Self {
        Tree {
            nodes: vec![root],
            parents: vec![0],
        }
    }

    fn nearest(&self, q: &Joints) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (i, n) in self.nodes.iter().enumerate() {
            let d = (n - q).norm_squared();
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }

    fn path_to_root(&self, mut i: usize) -> Vec<Joints> {
        let mut path = vec![self.nodes[i]];
        while i != 0 {
            i = self.parents[i];
            path.push(self.nodes[i]);
        }
        path
    }
}

enum Extend {
    Reached(usize),
    Advanced(usize),
    Trapped,
}

fn extend(tree: &mut Tree, target: &Joints, checker: &CollisionChecker<'_>, p: &RrtParams) -> Extend {
    let near = tree.nearest(target);
    let from = tree.nodes[near];
    let delta = target - from;
    let dist = delta.norm();
    let (to, reached) = if dist <= p.step {
        (*target, true)
    } else {
        (from + delta * (p.step / dist), false)
    };
    if !checker.segment_free(&from, &to, p.resolution) {
        return Extend::Trapped;
    }
    tree.nodes.push(to);
    tree.parents.push(near);
    let i = tree.nodes.len() - 1;
    if reached {
        Extend::Reached(i)
    } else {
        Extend::Advanced(i)
    }
}

fn connect(tree: &mut Tree, target: &Joints, checker: &CollisionChecker<'_>, p: &RrtParams) -> Option<usize> {
    loop {
        match extend(tree, target, checker, p) {
            Extend::Reached(i) => return Some(i),
            Extend::Advanced(_) => continue,
            Extend::Trapped => return None,
        }
    }
}

fn random_configuration(rng: &mut Rng) -> Joints {
    Joints::from_fn(|i, _| rng.uniform(LOWER_LIMITS[i], UPPER_LIMITS[i]))
}

/// A collision-free joint path from `start` to `goal` (both included), or None.
pub fn rrt_connect(
    start: &Joints,
    goal: &Joints,
    checker: &CollisionChecker<'_>,
    params: &RrtParams,
    rng: &mut Rng,
) -> Option<Vec<Joints>> {
    if checker.collides(goal) {
        return None;
    }
    if checker.segment_free(start, goal, params.resolution) {
        return Some(vec![*start, *goal]);
    }
    let mut a = Tree::new(*start);
    let mut b = Tree::new(*goal);
    let mut a_is_start = true;
    for _ in 0..params.max_iterations {
        let sample = random_configuration(rng);
        if let Extend::Advanced(i) | Extend::Reached(i) = extend(&mut a, &sample, checker, params) {
            let q = a.nodes[i];
            if let Some(j) = connect(&mut b, &q, checker, params) {
                let (mut from_start, to_goal) = if a_is_start {
                    (a.path_to_root(i), b.path_to_root(j))
                } else {
                    (b.path_to_root(j), a.path_to_root(i))
                };
                from_start.reverse();
                // The meeting node is in both halves.
                from_start.extend(to_goal.into_iter().skip(1));
                return Some(shortcut(from_start, checker, params, rng));
            }
        }
        std::mem::swap(&mut a, &mut b);
        a_is_start = !a_is_start;
    }
    None
}

/// Random shortcutting: replace a stretch between two path points by a straight
/// segment when that segment is free.
fn shortcut(
    mut path: Vec<Joints>,
    checker: &CollisionChecker<'_>,
    p: &RrtParams,
    rng: &mut Rng,
) -> Vec<Joints> {
    for _ in 0..p.shortcuts {
        if path.len() < 3 {
            break;
        }
        let i = rng.below_scaled(path.len() - 2);
        let j = i + 2 + rng.below_scaled(path.len() - i - 2);
        if checker.segment_free(&path[i], &path[j], p.resolution) {
            path.drain(i + 1..j);
        }
    }
    path
}
