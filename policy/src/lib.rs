//! nrvlm-policy: the NaturalVLM policy, trained on the simulator's demos and evaluated
//! by rollouts, with the instruction source as a plain input.
//!
//! - [`text_encoder`]: frozen MiniLM with a learnable soft prompt; [`bert`]: its encoder
//! - [`pointnet`]: PointNet++ (SSG) per-point and global features
//! - [`selection`], [`affordance`], [`actor`], [`prompt`]: the networks; [`model`] wires them
//! - [`losses`]: stable BCE, quaternion distance, masked CE, pairwise L1
//! - [`observe`]: point clouds from recorded or rendered cameras; [`data`]: samples, instruction sources
//! - [`train`], [`eval`], [`table`]: the commands' work; [`cli`]: `nrvlm-policy`
//! - [`tiny`]: a tiny random BERT for tests

pub mod actor;
pub mod affordance;
pub mod bert;
pub mod cli;
pub mod config;
pub mod data;
pub mod error;
pub mod eval;
pub mod losses;
pub mod model;
pub mod observe;
pub mod pointnet;
pub mod policy;
pub mod prompt;
pub mod selection;
pub mod table;
pub mod text_encoder;
pub mod tiny;
pub mod train;

pub use error::{PolicyError, Result};
