//! What open_drawer and close_drawer share: the cabinet's spawn range, its parts'
//! names and colours, and the gripper orientation that faces a drawer's handle.

use nalgebra::{Isometry3, Vector3};

use crate::objects::cabinet::HandleStyle;
use crate::objects::cabinet::PLINTH_HEIGHT;
use crate::objects::{build_cabinet, Cabinet, Drawer};
use crate::panda::{self, IkParams, Joints};
use crate::planner::CollisionChecker;
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::gripper_pose;

/// Drawer names, bottom to top.
pub const DRAWERS: [&str; 3] = ["bottom", "middle", "top"];

/// Variations of both drawer tasks: which drawer, times the cabinet style.
pub const VARIATIONS: usize = DRAWERS.len() * HandleStyle::ALL.len();

/// A cabinet style: its handles and its colours (frame, fronts, handles).
struct CabinetStyle {
    handle: HandleStyle,
    name: &'static str,
    colors: [[u8; 3]; 3],
}

const STYLES: [CabinetStyle; 3] = [
    CabinetStyle {
        handle: HandleStyle::Bar,
        name: "wooden",
        colors: [[150, 104, 70], [196, 150, 104], [200, 200, 210]],
    },
    CabinetStyle {
        handle: HandleStyle::LongBar,
        name: "white",
        colors: [[225, 225, 220], [240, 240, 236], [90, 90, 100]],
    },
    CabinetStyle {
        handle: HandleStyle::Knob,
        name: "grey",
        colors: [[110, 115, 125], [150, 155, 165], [200, 170, 60]],
    },
];

/// The drawer (0 bottom, 1 middle, 2 top) and style of a variation.
pub fn variation(v: usize) -> (usize, usize) {
    (v % DRAWERS.len(), v / DRAWERS.len())
}

/// "the top drawer of the white cabinet", "its long bar handle": words for descriptions.
pub fn style_words(v: usize) -> (&'static str, &'static str) {
    let (_, s) = variation(v);
    (STYLES[s].name, STYLES[s].handle.name())
}

/// Downward tilts of the approach tried in order (rad): a fully horizontal hand at a
/// low handle needs joint 6 past its limit, as on the real Panda.
const TILTS: [f64; 7] = [0.0, 0.15, 0.3, 0.5, 0.7, 0.9, 1.1];

/// Spawns the cabinet of variation `v` facing the robot (RLBench: rotation +-pi/8)
/// with `openings`.
/// Where the drawer tasks place the cabinet: x range and |y| bound (m). Wider than the
/// earlier 0.92-1.0 / 0.10; the experts still solve every variation there (`nrvlm-sim
/// check`); out to x 1.05, |y| 0.2 the top drawer's pull fails 4-6% of the episodes.
pub const CABINET_RANGE: ([f64; 2], f64) = ([0.88, 1.02], 0.16);

pub fn spawn_cabinet(
    scene: &mut Scene,
    rng: &mut Rng,
    openings: [f64; 3],
    v: usize,
    range: ([f64; 2], f64),
) -> Cabinet {
    let style = &STYLES[variation(v).1];
    let x = rng.uniform(range.0[0], range.0[1]);
    let y = rng.uniform(-range.1, range.1);
    let yaw = std::f64::consts::PI + rng.uniform(-std::f64::consts::FRAC_PI_8, std::f64::consts::FRAC_PI_8);
    let cabinet = build_cabinet(
        &mut scene.world,
        &placed(x, y, f64::from(PLINTH_HEIGHT), yaw),
        openings,
        style.handle,
    );
    let [frame, front, handle] = style.colors;
    scene.label_body(cabinet.frame, "cabinet", "frame", frame);
    let part = if style.handle == HandleStyle::Knob {
        "knob"
    } else {
        "handle"
    };
    for (drawer, name) in cabinet.drawers.iter().zip(DRAWERS) {
        let object = format!("{name} drawer");
        scene.label(drawer.front, &object, "front", front);
        scene.label(
            drawer.tray,
            &object,
            "tray",
            front.map(|c| (f32::from(c) * 0.85) as u8),
        );
        scene.label(drawer.handle, &object, part, handle);
        for &p in &drawer.posts {
            scene.label(p, &object, part, handle);
        }
    }
    cabinet
}

/// The part name of the variation's handle ("handle" or "knob").
pub fn handle_part(v: usize) -> &'static str {
    if STYLES[variation(v).1].handle == HandleStyle::Knob {
        "knob"
    } else {
        "handle"
    }
}

/// The handle's centre (world frame).
pub fn handle_position(scene: &Scene, drawer: &Drawer) -> Vector3<f64> {
    let c = scene.world.colliders[drawer.handle].position().translation;
    Vector3::new(f64::from(c.x), f64::from(c.y), f64::from(c.z))
}

/// The direction from the gripper into the cabinet, tilted down by `tilt`.
pub fn approach(drawer: &Drawer, tilt: f64) -> Vector3<f64> {
    -drawer.axis() * tilt.cos() - Vector3::z() * tilt.sin()
}

/// A TCP pose at `p` facing the drawer's front with the fingers closing horizontally
/// across the vertical handle bar.
pub fn facing(drawer: &Drawer, tilt: f64, p: Vector3<f64>) -> Isometry3<f64> {
    gripper_pose(p, approach(drawer, tilt), Vector3::z().cross(&drawer.axis()))
}

/// The smallest tilt at which every point of `points` can be reached facing the drawer,
/// solving IK in order from home, with the arm touching nothing but this drawer there
/// (the expert's approach is then a straight line that clears the other handles).
pub fn feasible_tilt(scene: &Scene, drawer: &Drawer, points: impl Fn(f64) -> Vec<Vector3<f64>>) -> f64 {
    let params = IkParams::default();
    let checker = CollisionChecker::new(scene);
    let own = scene.world.bodies[drawer.body].colliders();
    let reachable = |tilt: f64| {
        let mut q: Joints = panda::home();
        points(tilt).into_iter().all(|p| {
            match panda::inverse_kinematics(&facing(drawer, tilt, p), &q, &params) {
                Ok(next) => {
                    q = next;
                    checker.contacts(&q).iter().all(|c| own.contains(c))
                }
                Err(_) => false,
            }
        })
    };
    TILTS.into_iter().find(|&t| reachable(t)).unwrap_or(TILTS[2])
}
