//! nrvlm-policy: the NaturalVLM policy and the paper's baselines, trained on the
//! simulator's demos and evaluated by rollouts, with the instruction source as a plain
//! input.
//!
//! - [`models`]: every policy, one folder each (`naturalvlm`, `ibc`, `peract`: the
//!   network, its `config.json`, its training, a trained run that acts), the [`models::Agent`]
//!   trait they share and the registry that `train --method` and a run's `config.json`
//!   key into
//! - [`training`]: the one trainer loop, log line and report every model trains under
//!   (and the keyframe baselines' shared trainer); [`runs`]: a run folder as every model
//!   reads it
//! - shared by the models: [`data`] (samples, instruction sources, choosing episodes),
//!   [`observe`] (point clouds from recorded or rendered cameras), [`batch`] (the
//!   task-balanced sampler, augmentation, the text cache), [`pointnet`] and [`selection`]
//!   (PointNet++ and Instruction Selection), [`losses`], [`rotation`] (the Euler bins),
//!   [`decode`]; the text encoder is [`nrvlm_nn::text`]
//! - [`eval`] (rollouts), [`table`] (with [`step_errors`]): the commands' work;
//!   [`controls`] and [`degrade`]: control and degraded instruction files; [`video`]:
//!   rollout GIFs; [`cli`]: `nrvlm-policy`

pub mod batch;
pub mod cli;
pub mod controls;
pub mod data;
pub mod decode;
pub mod degrade;
pub mod error;
pub mod eval;
pub mod losses;
pub mod models;
pub mod observe;
pub mod pointnet;
pub mod rotation;
pub mod runs;
pub mod selection;
pub mod step_errors;
pub mod table;
pub mod training;
pub mod video;

pub use error::{PolicyError, Result};
