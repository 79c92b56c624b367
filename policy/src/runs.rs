//! A trained run folder as every model reads it: which model its `config.json` names
//! (`format`), its checked configuration, its `model.safetensors`, and the frozen
//! sentence encoder it was trained on. The models' loaders (`models/*/run.rs`) use these;
//! the folder's checkpoints and log are [`nrvlm_nn::RunFolder`]'s.

use std::path::Path;

use candle_nn::VarMap;
use nrvlm_nn::text::TextEncoder;

use crate::error::{read_json, PolicyError, Result};

/// The `format` a run folder's `config.json` names (which model it holds), if readable.
pub fn run_format(run: &Path) -> Option<String> {
    #[derive(serde::Deserialize)]
    struct Tag {
        format: String,
    }
    read_json::<Tag>(&run.join("config.json")).ok().map(|t| t.format)
}

/// Loads a run folder's `model.safetensors` into `varmap` (any trained model's weights).
pub fn load_run_weights(varmap: &mut VarMap, run: &Path) -> Result<()> {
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
pub fn read_run_config<C: serde::de::DeserializeOwned>(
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
pub fn load_frozen_encoder(run: &Path, text_encoder: &Path, language: usize) -> Result<TextEncoder> {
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
