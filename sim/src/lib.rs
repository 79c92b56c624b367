//! nrvlm-sim: the tabletop manipulation simulator behind nrvlm's episodes.
//!
//! In place so far: the Franka Panda's kinematics ([`panda`]), PerAct's keyframe
//! discovery ([`keyframes`]) and camera geometry with point-cloud fusion
//! ([`camera`]). The rapier3d world, the renderer, the tasks, the episode writer
//! and the `nrvlm-sim` binary come with the rest of the simulator issue.

pub mod camera;
pub mod keyframes;
pub mod panda;
