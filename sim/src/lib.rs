//! nrvlm-sim: the tabletop manipulation simulator behind nrvlm's episodes.
//!
//! In place so far: the Franka Panda's kinematics ([`panda`]) and PerAct's keyframe
//! discovery ([`keyframes`]). The rapier3d world, the renderer, the tasks, the
//! episode writer and the `nrvlm-sim` binary come with the rest of the simulator
//! issue.

pub mod keyframes;
pub mod panda;
