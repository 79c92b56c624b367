//! nrvlm-sim: the tabletop manipulation simulator behind nrvlm's episodes.
//!
//! A Franka Panda ([`panda`]: kinematics and IK; [`robot`]: force-limited rapier3d
//! multibody links) on a table with articulated objects ([`objects`]), in a
//! [`scene::Scene`] that also names every part, holds the graspable bodies and the
//! four cameras. Actions run through [`motion`] (Cartesian paths, RRT-Connect from
//! [`planner`] when collisions count, the gripper with RLBench's grasp attachment).
//! Tasks implement [`task::Task`], one file each under [`tasks`]; [`rollout`] spawns
//! (task, variation, seed) and executes actions; [`record`] writes expert demos with
//! PerAct's [`keyframes`] in the RLBench layout of [`episode`], rendered by [`render`]
//! through the [`camera`] models; [`references`] writes synthetic step instructions
//! and [`dataset`] builds the NrVLM-style benchmark from all of it; [`sanity`] runs
//! perturbed random episodes; [`cli`] is the `nrvlm-sim` command line. nalgebra <-> glam conversions live in [`convert`]
//! only; every random choice comes from [`rng`] seeded by the caller.

pub mod camera;
pub mod cli;
pub mod convert;
pub mod dataset;
pub mod episode;
pub mod export;
pub mod keyframes;
pub mod motion;
pub mod objects;
pub mod panda;
pub mod planner;
pub mod record;
pub mod references;
pub mod render;
/// The seeded RNG (nrvlm-core's), under the name the simulator's modules use.
pub use nrvlm_core::rng;
pub mod robot;
pub mod rollout;
pub mod sanity;
pub mod scene;
pub mod task;
pub mod tasks;
pub mod visibility;
