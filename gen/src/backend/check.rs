//! Checks a VLM's config against itself and its weights before candle-transformers builds
//! the model: candle-transformers `unwrap`s missing tensors and divides by head counts,
//! so a wrong config would panic there, or fail with no file or field named.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::error::{GenError, Result};

/// A config file's sizes, checked one field at a time; errors name the file and field.
pub struct ConfigCheck<'a> {
    path: &'a Path,
    tensors: BTreeSet<String>,
}

/// A named size of the config (`("text_config.num_hidden_layers", 2)`).
pub type Field<'a> = (&'a str, usize);

impl<'a> ConfigCheck<'a> {
    pub fn new(path: &'a Path, weights: &[PathBuf]) -> Result<Self> {
        Ok(ConfigCheck {
            path,
            tensors: nrvlm_nn::hub::tensor_names(weights)?,
        })
    }

    fn fail(&self, field: &str, message: String) -> GenError {
        nrvlm_core::CoreError::Json {
            path: self.path.to_path_buf(),
            message: format!("{field}: {message}"),
        }
        .into()
    }

    /// Every field is at least 1.
    pub fn positive(&self, fields: &[Field<'_>]) -> Result<()> {
        match fields.iter().find(|(_, v)| *v == 0) {
            Some((name, _)) => Err(self.fail(name, "must be at least 1".into())),
            None => Ok(()),
        }
    }

    /// `num` (a width) is a multiple of `den` (a head count, at least 1).
    pub fn divisible(&self, num: Field<'_>, den: Field<'_>) -> Result<()> {
        self.positive(&[num, den])?;
        if !num.1.is_multiple_of(den.1) {
            return Err(self.fail(den.0, format!("{} does not divide {} ({})", den.1, num.0, num.1)));
        }
        Ok(())
    }

    /// `value` is even (and at least 2).
    pub fn even(&self, value: Field<'_>) -> Result<()> {
        if value.1 == 0 || !value.1.is_multiple_of(2) {
            return Err(self.fail(value.0, format!("{} must be an even number", value.1)));
        }
        Ok(())
    }

    /// `value` is at most `limit`.
    pub fn at_most(&self, value: Field<'_>, limit: Field<'_>) -> Result<()> {
        if value.1 > limit.1 {
            return Err(self.fail(
                value.0,
                format!("{} is more than {} ({})", value.1, limit.0, limit.1),
            ));
        }
        Ok(())
    }

    /// The weights hold every layer `count` says: `{prefix}.{k}.*` tensors for each k
    /// below it.
    pub fn layers(&self, count: Field<'_>, prefix: &str) -> Result<()> {
        self.positive(&[count])?;
        let held = (0..)
            .take_while(|k| {
                let p = format!("{prefix}.{k}.");
                self.tensors
                    .range(p.clone()..)
                    .next()
                    .is_some_and(|t| t.starts_with(&p))
            })
            .count();
        if held < count.1 {
            return Err(self.fail(
                count.0,
                format!("{} layers, but the weights hold {held} ({prefix}.N.*)", count.1),
            ));
        }
        Ok(())
    }
}

/// The model `build` makes from `config`'s sizes fits `weights`: every tensor it asks for
/// is there, in the shape it asks for. Run before the real build, which would panic
/// inside candle-transformers on the first misfit.
pub fn weights_fit<T>(
    config: &Path,
    weights: &[PathBuf],
    build: impl FnOnce(candle_nn::VarBuilder<'_>) -> candle_core::Result<T>,
) -> Result<()> {
    let held = nrvlm_nn::hub::tensor_shapes(weights)?;
    match nrvlm_nn::hub::first_misfit(&held, build) {
        None => Ok(()),
        Some(misfit) => Err(nrvlm_core::CoreError::Json {
            path: config.to_path_buf(),
            message: format!("does not fit the weights: {misfit}"),
        }
        .into()),
    }
}
