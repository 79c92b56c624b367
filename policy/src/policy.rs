//! The policy's lifecycle in one place (LeRobot's policy class, in small): build it
//! around a text encoder, load a trained run, save its configuration and lexicon, and
//! the training loss of a teacher-forced forward. `train.rs` and `eval.rs` only drive it;
//! the network itself is `model.rs`.

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use nrvlm_nn::RunFolder;

use crate::config::PolicyConfig;
use crate::data::StepSample;
use crate::error::{read_json, PolicyError, Result};
use crate::losses::{cross_entropy, l1, pairwise_l1, rotation_cross_entropy, soft_cross_entropy};
use crate::model::{Forward, Policy};
use crate::prompt::Lexicon;
use crate::train::LogLine;
use nrvlm_nn::text::TextEncoder;

/// The losses of one forward, weighted, and their values.
pub struct Losses {
    pub total: Tensor,
    pub line: LogLine,
}

/// The `format` a run folder's `config.json` names (which model it holds), if readable.
pub(crate) fn run_format(run: &Path) -> Option<String> {
    #[derive(serde::Deserialize)]
    struct Tag {
        format: String,
    }
    read_json::<Tag>(&run.join("config.json")).ok().map(|t| t.format)
}

/// Loads a run folder's `model.safetensors` into `varmap` (any trained model's weights).
pub(crate) fn load_run_weights(varmap: &mut VarMap, run: &Path) -> Result<()> {
    let weights = run.join("model.safetensors");
    if !weights.is_file() {
        return Err(PolicyError::File {
            path: weights,
            message: "no such file (train the run first)".into(),
        });
    }
    varmap.load(&weights).map_err(|e| PolicyError::File {
        path: weights.clone(),
        message: nrvlm_nn::candle_message(&e),
    })
}

/// A baseline run's `config.json` (I-BC, PerAct), checked by `validate`.
pub(crate) fn read_run_config<C: serde::de::DeserializeOwned>(
    run: &Path,
    validate: impl FnOnce(&C) -> std::result::Result<(), String>,
) -> Result<C> {
    let path = run.join("config.json");
    let cfg: C = read_json(&path)?;
    validate(&cfg).map_err(|message| PolicyError::File { path, message })?;
    Ok(cfg)
}

/// The frozen sentence encoder at `text_encoder`, checked to give the `language`-wide
/// features the baseline run at `run` was trained on.
pub(crate) fn load_frozen_encoder(run: &Path, text_encoder: &Path, language: usize) -> Result<TextEncoder> {
    let encoder = TextEncoder::load_frozen(text_encoder)?;
    if encoder.hidden_size() != language {
        return Err(PolicyError::Invalid(format!(
            "{}: the run reads {language}-wide sentence features, the encoder {} gives {}",
            run.display(),
            text_encoder.display(),
            encoder.hidden_size()
        )));
    }
    Ok(encoder)
}

impl Policy {
    /// Builds a policy: text encoder from `encoder_dir`, the rest from `varmap` (fresh, or
    /// to be overwritten by loaded weights).
    pub fn build(
        config: &PolicyConfig,
        encoder_dir: &Path,
        lexicon: Lexicon,
        varmap: &VarMap,
        device: &Device,
    ) -> Result<Policy> {
        let vb = VarBuilder::from_varmap(varmap, DType::F32, device);
        let text = TextEncoder::load(encoder_dir, config.soft_prompt, vb.pp("text"))?;
        Policy::new(config, text, lexicon, vb)
    }

    /// Loads a trained run (`config.json`, `lexicon.json`, `model.safetensors`) onto `device`.
    pub fn load(run: &Path, text_encoder: Option<&Path>, device: &Device) -> Result<Policy> {
        let config: PolicyConfig = read_json(&run.join("config.json"))?;
        if config.format != crate::config::FORMAT {
            return Err(PolicyError::File {
                path: run.join("config.json"),
                message: format!("format {:?}, expected {:?}", config.format, crate::config::FORMAT),
            });
        }
        config.validate().map_err(|message| PolicyError::File {
            path: run.join("config.json"),
            message,
        })?;
        let lexicon: Lexicon = read_json(&run.join("lexicon.json"))?;
        let encoder = nrvlm_nn::text::locate(text_encoder)?;
        let mut varmap = VarMap::new();
        let policy = Policy::build(&config, &encoder, lexicon, &varmap, device)?;
        load_run_weights(&mut varmap, run)?;
        Ok(policy)
    }

    /// Writes the run's `config.json` and `lexicon.json` (the weights go with the run
    /// folder's checkpoints).
    pub fn save_config(&self, run: &RunFolder) -> Result<()> {
        run.write_json("config.json", &self.config)?;
        run.write_json("lexicon.json", &self.lexicon)?;
        Ok(())
    }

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
            targets.extend(crate::affordance::gaussian_targets(&xyz, &s.contact, sigma));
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
        let line = LogLine {
            step: 0,
            loss: v(&total)?,
            selection: v(&selection)?,
            affordance: v(&affordance)?,
            offset: v(&offset)?,
            rotation: v(&rotation)?,
            gripper: v(&gripper)?,
            collision: v(&collision)?,
            alignment: alignment_v,
            consistency: consistency_v,
            selection_accuracy: correct as f64 / b as f64,
            samples_per_s: 0.0,
            learning_rate: 0.0,
            val: None,
        };
        Ok(Losses { total, line })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize)]
    struct Cfg {
        voxels: usize,
    }

    fn at_least_8(c: &Cfg) -> std::result::Result<(), String> {
        if c.voxels >= 8 {
            Ok(())
        } else {
            Err(format!("voxels {} < 8", c.voxels))
        }
    }

    #[test]
    fn a_run_config_that_fails_its_check_names_the_file_and_the_field() {
        let dir = tempfile::TempDir::new().unwrap();
        std::fs::write(dir.path().join("config.json"), r#"{"voxels": 32}"#).unwrap();
        assert_eq!(read_run_config(dir.path(), at_least_8).unwrap().voxels, 32);
        std::fs::write(dir.path().join("config.json"), r#"{"voxels": 4}"#).unwrap();
        let err = read_run_config(dir.path(), at_least_8).err().unwrap().to_string();
        assert!(
            err.contains("config.json") && err.contains("voxels 4 < 8"),
            "{err}"
        );
    }
}
