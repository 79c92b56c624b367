//! nrvlm-policy: the NaturalVLM policy, trained on the simulator's demos and evaluated
//! by rollouts, with the instruction source as a plain input.
//!
//! - the text encoder (frozen MiniLM with an optional soft prompt) is [`nrvlm_nn::text`]
//! - [`config`]: a run's `config.json`; [`policy`]: build / load / save / loss in one place
//! - [`pointnet`]: PointNet++ (SSG) per-point and global features
//! - [`selection`], [`affordance`], [`actor`], [`prompt`]: the networks; [`model`] wires them
//! - [`losses`]: spatial-softmax CE, Euler-bin CE, masked CE, pairwise L1; [`rotation`]: the bins
//! - [`observe`]: point clouds from recorded or rendered cameras; [`data`]: samples, instruction sources
//! - [`batch`]: the task-balanced sampler, augmentation, the text cache
//! - the Table I baselines (`train --method ibc|ibc-f|peract|peract-f`), one model per file:
//!   [`ibc`] (I-BC, [`images`] its RGB-D observations) and [`peract`] (PerAct,
//!   [`peract_config`] its voxel grid); [`ibc_train`] / [`peract_train`] their samples and
//!   batches for the shared trainer [`baseline_train`]; [`ibc_run`] / [`peract_run`] a
//!   trained run for evaluation
//! - [`train`] (with [`train_batch`], [`validation`]), [`eval`], [`table`] (with [`step_errors`]): the
//!   commands' work; [`controls`] and [`degrade`]: control and degraded instruction files;
//!   [`video`]: rollout GIFs; [`cli`]: `nrvlm-policy`

pub mod actor;
pub mod affordance;
pub mod baseline_train;
pub mod batch;
pub mod cli;
pub mod config;
pub mod controls;
pub mod data;
pub mod decode;
pub mod degrade;
pub mod error;
pub mod eval;
pub mod ibc;
pub mod ibc_run;
pub mod ibc_train;
pub mod images;
pub mod losses;
pub mod model;
pub mod observe;
pub mod peract;
pub mod peract_config;
pub mod peract_run;
pub mod peract_train;
pub mod pointnet;
pub mod policy;
pub mod prompt;
pub mod rotation;
pub mod selection;
pub mod step_errors;
pub mod table;
pub mod train;
pub mod train_batch;
pub mod validation;
pub mod video;

pub use error::{PolicyError, Result};
