//! Validation during training: the val split's first episodes of each training task,
//! without augmentation, prompts keyed by the selected instruction (as at inference),
//! the actor at the true contact point; the losses and the errors behind them
//! (position, rotation, affordance peak, gripper and collision flags).

use nrvlm_core::Rng;
use nrvlm_sim::dataset::reader::RecordedEpisode;

use super::{BatchInput, Forward, Policy, Teacher};
use crate::batch::{batch_texts, TextTable};
use crate::data::{InstructionSource, StepSample};
use crate::decode::{arg_max_bins, arg_max_flags};
use crate::error::Result;
use crate::observe::Observation;
use crate::training::{LogLine, Validation};

/// The validation samples in chunks, each with its fixed texts (one reference per step
/// drawn once, the episode's own goal) encoded once; evaluated without gradients.
pub struct ValSet {
    samples: Vec<StepSample>,
    chunks: Vec<ValChunk>,
}

struct ValChunk {
    range: (usize, usize),
    texts: TextTable,
    goal: Vec<usize>,
    instructions: Vec<Vec<usize>>,
    encoded: candle_core::Tensor,
}

impl ValSet {
    pub fn new(
        policy: &Policy,
        episodes: &[RecordedEpisode],
        refs: &InstructionSource,
        samples: Vec<StepSample>,
        seed: u64,
    ) -> Result<ValSet> {
        let mut rng = Rng::named(seed, "validation");
        let mut chunks = Vec::new();
        for lo in (0..samples.len()).step_by(32) {
            let hi = (lo + 32).min(samples.len());
            let part: Vec<&StepSample> = samples[lo..hi].iter().collect();
            let (texts, goal, instructions) = batch_texts(&part, episodes, refs, 0.0, &mut rng)?;
            let encoded = policy.text.encode_plain(&texts.texts)?;
            chunks.push(ValChunk {
                range: (lo, hi),
                texts,
                goal,
                instructions,
                encoded,
            });
        }
        Ok(ValSet { samples, chunks })
    }

    pub fn run(&self, policy: &Policy) -> Result<Validation> {
        let mut acc = ValAcc::default();
        for c in &self.chunks {
            let samples: Vec<&StepSample> = self.samples[c.range.0..c.range.1].iter().collect();
            let observations: Vec<&Observation> = samples.iter().map(|s| &s.observation).collect();
            let steps: Vec<usize> = samples.iter().map(|s| s.step).collect();
            let contacts: Vec<[f32; 3]> = samples.iter().map(|s| s.contact).collect();
            let no_teacher = vec![false; samples.len()];
            let fwd = policy.forward(&BatchInput {
                observations: &observations,
                texts: &c.texts.texts,
                goal: &c.goal,
                instructions: &c.instructions,
                progress: &steps,
                encoded: Some(&c.encoded),
                teacher: Some(Teacher {
                    step: &steps,
                    contact: &contacts,
                    true_prompt: &no_teacher,
                }),
            })?;
            let l = policy.loss(&fwd, &samples)?;
            acc.add(policy, &fwd, &samples, &l.line)?;
        }
        Ok(acc.finish())
    }
}

#[derive(Default)]
struct ValAcc {
    n: usize,
    loss: f64,
    selected: usize,
    position: f64,
    rotation: f64,
    affordance: f64,
    gripper: usize,
    collision: usize,
}

impl ValAcc {
    fn add(&mut self, policy: &Policy, fwd: &Forward, samples: &[&StepSample], line: &LogLine) -> Result<()> {
        let b = samples.len();
        self.loss += line.loss * b as f64;
        let chosen = fwd.selection.logits.argmax(1)?.to_vec1::<u32>()?;
        let offset = fwd.actor.offset.to_vec2::<f32>()?;
        let bins = arg_max_bins(&fwd.actor.rotation)?;
        let gripper = arg_max_flags(&fwd.actor.gripper)?;
        let collision = arg_max_flags(&fwd.actor.collision)?;
        let logits = fwd.affordance.logits.to_vec2::<f32>()?;
        for (i, s) in samples.iter().enumerate() {
            self.selected += usize::from(chosen[i] as usize == s.step);
            let c = fwd.contact_xyz[i];
            let p = [c[0] + offset[i][0], c[1] + offset[i][1], c[2] + offset[i][2]];
            self.position += dist(p, s.position);
            let q = policy.config.euler_bins().decode(bins[i]);
            self.rotation += q.angle_to(&crate::rotation::unit(s.quaternion)).to_degrees();
            let k = super::affordance::best_point(&logits[i]);
            let bp = s.observation.cloud[k];
            self.affordance += dist([bp[0], bp[1], bp[2]], s.contact);
            self.gripper += usize::from(gripper[i] == s.gripper_open);
            self.collision += usize::from(collision[i] == s.ignore_collisions);
        }
        self.n += b;
        Ok(())
    }

    fn finish(self) -> Validation {
        let n = self.n.max(1) as f64;
        Validation {
            samples: self.n,
            loss: self.loss / n,
            selection_accuracy: self.selected as f64 / n,
            position_error_m: self.position / n,
            rotation_error_deg: self.rotation / n,
            affordance_error_m: Some(self.affordance / n),
            gripper_accuracy: self.gripper as f64 / n,
            collision_accuracy: self.collision as f64 / n,
        }
    }
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f64 {
    f64::from(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt())
}
