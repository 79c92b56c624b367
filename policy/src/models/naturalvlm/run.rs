//! A trained NaturalVLM run as an [`Agent`]: the episode's texts encoded once, the
//! decision from an observation (the affordance's best point plus the actor's offset,
//! the rotation bins, the flags), and offline Instruction Selection over the recorded
//! steps in one batch.

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use nalgebra::{Isometry3, Translation3};
use nrvlm_sim::dataset::reader::RecordedEpisode;
use nrvlm_sim::motion::{Action, Frame};
use nrvlm_sim::scene::Scene;

use super::{BatchInput, Policy};
use crate::batch::TextTable;
use crate::data::{cloud_seed, observation_frame};
use crate::decode::{arg_max_bins, arg_max_flags};
use crate::error::Result;
use crate::models::{Agent, AgentDecision, EpisodeAgent};
use crate::observe::{observe_recorded, observe_scene, read_low_dim, Observation};

/// Loads a run for the registry ([`super::MODEL`]).
pub fn open(
    run: &Path,
    text_encoder: Option<&Path>,
    device: &Device,
    dtype: DType,
) -> Result<Box<dyn Agent>> {
    let mut policy = Policy::load(run, text_encoder, device)?;
    policy.set_compute_dtype(dtype);
    Ok(Box::new(policy))
}

impl Agent for Policy {
    fn method(&self) -> &'static str {
        "naturalvlm"
    }

    fn prompt_module(&self) -> bool {
        self.config.prompt_module
    }

    fn episode<'a>(&'a self, goal: &str, instructions: &[String]) -> Result<Box<dyn EpisodeAgent + 'a>> {
        Ok(Box::new(PolicyEpisode {
            policy: self,
            texts: encode_episode(self, goal, instructions)?,
        }))
    }
}

struct PolicyEpisode<'a> {
    policy: &'a Policy,
    texts: EpisodeTexts,
}

impl EpisodeAgent for PolicyEpisode<'_> {
    fn selection_accuracy(&self, ep: &RecordedEpisode, seed: u64) -> Result<(usize, usize)> {
        selection_accuracy(self.policy, ep, &self.texts, seed)
    }

    fn decide(
        &self,
        scene: &Scene,
        frame: &Frame,
        i: usize,
        rollout_seed: (u64, &str),
    ) -> Result<AgentDecision> {
        let p = self.policy;
        let seed = cloud_seed(rollout_seed.0, &format!("{}#rollout", rollout_seed.1), i);
        let obs = observe_scene(
            scene,
            frame.gripper_open,
            p.config.pointnet.points,
            p.config.min_height,
            seed,
        )?;
        let d = decide(p, &self.texts, &[&obs], &[i])?.remove(0);
        Ok(AgentDecision {
            action: d.action,
            selected: Some(d.selected),
            contact: Some(d.contact),
        })
    }
}

/// An episode's texts encoded once: the goal and the step instructions.
pub struct EpisodeTexts {
    pub table: TextTable,
    pub goal: usize,
    pub instructions: Vec<usize>,
    pub encoded: Tensor,
}

pub fn encode_episode(policy: &Policy, goal: &str, instructions: &[String]) -> Result<EpisodeTexts> {
    let mut table = TextTable::default();
    let goal = table.add(goal);
    let instructions: Vec<usize> = instructions.iter().map(|t| table.add(t)).collect();
    let encoded = policy.text.encode(&table.texts)?.detach();
    Ok(EpisodeTexts {
        table,
        goal,
        instructions,
        encoded,
    })
}

/// The policy's decision for each observation (one episode's texts).
pub struct Decision {
    pub action: Action,
    pub selected: usize,
    pub contact: [f32; 3],
}

/// `progress`: per observation, the actions taken before it.
pub fn decide(
    policy: &Policy,
    texts: &EpisodeTexts,
    observations: &[&Observation],
    progress: &[usize],
) -> Result<Vec<Decision>> {
    let b = observations.len();
    let goal = vec![texts.goal; b];
    let instructions = vec![texts.instructions.clone(); b];
    let fwd = policy.forward(&BatchInput {
        observations,
        texts: &texts.table.texts,
        goal: &goal,
        instructions: &instructions,
        progress,
        encoded: Some(&texts.encoded),
        teacher: None,
    })?;
    let offset = fwd.actor.offset.to_vec2::<f32>()?;
    let bins = arg_max_bins(&fwd.actor.rotation)?;
    let euler = policy.config.euler_bins();
    let gripper = arg_max_flags(&fwd.actor.gripper)?;
    let collision = arg_max_flags(&fwd.actor.collision)?;
    Ok((0..b)
        .map(|i| {
            let c = fwd.contact_xyz[i];
            let p = [
                f64::from(c[0] + offset[i][0]),
                f64::from(c[1] + offset[i][1]),
                f64::from(c[2] + offset[i][2]),
            ];
            let rot = euler.decode(bins[i]);
            Decision {
                action: Action {
                    pose: Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rot),
                    gripper_open: gripper[i],
                    ignore_collisions: collision[i],
                },
                selected: fwd.labelled_instruction[i],
                contact: c,
            }
        })
        .collect())
}

/// Offline Instruction Selection over an episode's recorded steps: (steps, correct).
pub fn selection_accuracy(
    policy: &Policy,
    ep: &RecordedEpisode,
    texts: &EpisodeTexts,
    seed: u64,
) -> Result<(usize, usize)> {
    let low_dim = read_low_dim(ep)?;
    let cfg = &policy.config;
    let steps = &ep.meta.steps;
    let obs: Vec<Observation> = (0..steps.len())
        .map(|k| {
            observe_recorded(
                ep,
                &low_dim,
                observation_frame(steps, k),
                cfg.pointnet.points,
                cfg.min_height,
                cloud_seed(seed, &ep.id, k),
            )
        })
        .collect::<Result<_>>()?;
    let refs: Vec<&Observation> = obs.iter().collect();
    let progress: Vec<usize> = (0..steps.len()).collect();
    let decisions = decide(policy, texts, &refs, &progress)?;
    let correct = decisions
        .iter()
        .enumerate()
        .filter(|(k, d)| d.selected == *k)
        .count();
    Ok((steps.len(), correct))
}
