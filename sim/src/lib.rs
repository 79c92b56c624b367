//! nrvlm-sim: the tabletop manipulation simulator behind nrvlm's episodes.
//!
//! In place so far: the Franka Panda's kinematics ([`panda`]), PerAct's keyframe
//! discovery ([`keyframes`]), camera geometry with point-cloud fusion
//! ([`camera`]), the first articulated objects in rapier3d 0.36 ([`objects`]) and the
//! Panda as force-limited multibody links ([`robot`]) executing RLBench-style actions
//! ([`motion`]), and a ray-cast renderer ([`render`]); nalgebra <-> glam conversions
//! live in [`convert`] only. The collision-aware planner, the grasp attachment, the
//! tasks, the episode writer and the `nrvlm-sim` binary come with the rest of the
//! simulator issue.

pub mod camera;
pub mod cli;
pub mod convert;
pub mod episode;
pub mod keyframes;
pub mod motion;
pub mod objects;
pub mod panda;
pub mod planner;
pub mod record;
pub mod render;
pub mod rng;
pub mod robot;
pub mod rollout;
pub mod sanity;
pub mod scene;
pub mod task;
pub mod tasks;
