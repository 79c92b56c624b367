//! The NaturalVLM policy's training loss: every head's of a teacher-forced forward,
//! weighted by the configuration, and their values for the log.

use candle_core::Tensor;

use super::{Forward, Policy};
use crate::data::StepSample;
use crate::error::Result;
use crate::losses::{cross_entropy, l1, pairwise_l1, rotation_cross_entropy, soft_cross_entropy};
use crate::training::{LogLine, Terms};

/// The losses of one forward, weighted, and their values (the log line's `loss` and
/// terms).
pub struct Losses {
    pub total: Tensor,
    pub line: LogLine,
}

impl Policy {
    /// Computes every loss of a teacher-forced forward.
    pub fn loss(&self, fwd: &Forward, samples: &[&StepSample]) -> Result<Losses> {
        let policy = self;
        let w = &policy.config.weights;
        let device = policy.device();
        let b = samples.len();
        let steps: Vec<u32> = samples.iter().map(|s| s.step as u32).collect();
        let selection = cross_entropy(&fwd.selection.logits, &steps, None)?;
        let sigma = policy.config.affordance_sigma;
        let n = samples[0].observation.cloud.len();
        let mut targets = Vec::with_capacity(b * n);
        for s in samples {
            let xyz: Vec<[f32; 3]> = s.observation.cloud.iter().map(|p| [p[0], p[1], p[2]]).collect();
            targets.extend(super::affordance::gaussian_targets(&xyz, &s.contact, sigma));
        }
        let targets = Tensor::from_vec(targets, (b, n), device)?;
        let affordance = soft_cross_entropy(&fwd.affordance.logits, &targets)?;
        let offset_target: Vec<f32> = samples
            .iter()
            .zip(&fwd.contact_xyz)
            .flat_map(|(s, c)| [s.position[0] - c[0], s.position[1] - c[1], s.position[2] - c[2]])
            .collect();
        let offset = l1(
            &fwd.actor.offset,
            &Tensor::from_vec(offset_target, (b, 3), device)?,
        )?;
        let euler = policy.config.euler_bins();
        let bins: Vec<[u32; 3]> = samples
            .iter()
            .map(|s| euler.encode(&crate::rotation::unit(s.quaternion)))
            .collect();
        let rotation = rotation_cross_entropy(&fwd.actor.rotation, &bins)?;
        let open: Vec<u32> = samples.iter().map(|s| u32::from(s.gripper_open)).collect();
        let gripper = cross_entropy(&fwd.actor.gripper, &open, None)?;
        let ignore: Vec<u32> = samples.iter().map(|s| u32::from(s.ignore_collisions)).collect();
        let collision = cross_entropy(&fwd.actor.collision, &ignore, None)?;

        let mut total = ((selection.clone() * w.selection)? + (affordance.clone() * w.affordance)?)?;
        total = (total + (offset.clone() * w.offset)?)?;
        total = (total + (rotation.clone() * w.rotation)?)?;
        total = (total + (gripper.clone() * w.gripper)?)?;
        total = (total + (collision.clone() * w.collision)?)?;
        let (mut alignment_v, mut consistency_v) = (0.0, 0.0);
        if let (Some(prompt), Some(labels)) = (&policy.prompt, &fwd.labels) {
            let verbs: Vec<u32> = labels.iter().map(|((v, _), _)| *v as u32).collect();
            let nouns: Vec<usize> = labels.iter().map(|(_, (n, _))| *n).collect();
            let alignment = prompt.alignment_loss(
                &fwd.actor.features,
                &fwd.global,
                &policy.verb_feature_tensor()?,
                &verbs,
            )?;
            let same_verb: Vec<Vec<bool>> = verbs
                .iter()
                .map(|a| verbs.iter().map(|b| a == b).collect())
                .collect();
            let same_noun: Vec<Vec<bool>> = nouns
                .iter()
                .map(|a| nouns.iter().map(|b| a == b).collect())
                .collect();
            let idx: Vec<u32> = fwd.contact_index.iter().map(|&k| k as u32).collect();
            let afford_at = crate::pointnet::gather_rows(&fwd.affordance.features, &idx, 1)?.squeeze(1)?;
            let consistency = ((pairwise_l1(&fwd.actor.features, &same_verb)?
                + pairwise_l1(&fwd.weighted, &same_noun)?)?
                + pairwise_l1(&afford_at, &same_noun)?)?;
            alignment_v = f64::from(alignment.to_scalar::<f32>()?);
            consistency_v = f64::from(consistency.to_scalar::<f32>()?);
            total = (total + (alignment * w.alignment)?)?;
            total = (total + (consistency * w.consistency)?)?;
        }
        let chosen = fwd.selection.logits.argmax(1)?.to_vec1::<u32>()?;
        let correct = chosen.iter().zip(&steps).filter(|(a, b)| a == b).count();
        let v = |t: &Tensor| -> Result<f64> { Ok(f64::from(t.to_scalar::<f32>()?)) };
        let terms = Terms::new(&[
            ("selection", v(&selection)?),
            ("affordance", v(&affordance)?),
            ("offset", v(&offset)?),
            ("rotation", v(&rotation)?),
            ("gripper", v(&gripper)?),
            ("collision", v(&collision)?),
            ("alignment", alignment_v),
            ("consistency", consistency_v),
            ("selection_accuracy", correct as f64 / b as f64),
        ]);
        let line = LogLine::losses(v(&total)?, terms);
        Ok(Losses { total, line })
    }
}
