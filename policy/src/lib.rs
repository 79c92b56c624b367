//! nrvlm-policy: the NaturalVLM policy, trained on the simulator's demos and evaluated
//! by rollouts, with the instruction source as a plain input.
//!
//! - the text encoder (frozen MiniLM with an optional soft prompt) is [`nrvlm_nn::text`]
//! - [`pointnet`]: PointNet++ (SSG) per-point and global features
//! - [`selection`], [`affordance`], [`actor`], [`prompt`]: the networks; [`model`] wires them
//! - [`losses`]: spatial-softmax CE, Euler-bin CE, masked CE, pairwise L1; [`rotation`]: the bins
//! - [`observe`]: point clouds from recorded or rendered cameras; [`data`]: samples, instruction sources
//! - [`batch`]: the task-balanced sampler, augmentation, the text cache
//! - [`ibc`]: the I-BC (+ F) baseline model, [`images`] its RGB-D observations, [`ibc_train`]
//!   its training, [`ibc_run`] a trained run for evaluation (`train --method ibc|ibc-f`)
//! - [`train`] (with [`validation`]), [`eval`], [`table`]: the commands' work; [`controls`]: control
//!   instruction files; [`cli`]: `nrvlm-policy`

pub mod actor;
pub mod affordance;
pub mod baseline_train;
pub mod batch;
pub mod cli;
pub mod config;
pub mod controls;
pub mod data;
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
pub mod validation;
pub mod video;

pub use error::{PolicyError, Result};
