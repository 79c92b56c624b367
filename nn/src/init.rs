//! Seeded weight initialisation. candle's CPU random numbers come from an unseeded thread RNG,
//! so every model nrvlm creates (the captioner and the policy before training, the tiny random models)
//! is built through a `VarMap` and then overwritten here from an explicit seed: the same seed
//! gives the same bytes. Each tensor's stream depends on the seed and its name only.

use candle_core::{Tensor, Var};
use candle_nn::VarMap;

use nrvlm_core::rng::Rng;

use crate::error::Result;

/// How a tensor is filled, by its name and shape.
fn fill(name: &str, dims: &[usize], rng: &mut Rng) -> Vec<f32> {
    let n: usize = dims.iter().product();
    let last = name.rsplit('.').next().unwrap_or(name);
    let is_norm = name.contains("norm") || name.contains("ln") || name.contains("layernorm");
    if dims.len() <= 1 {
        if last == "bias" || last == "beta" {
            return vec![0.0; n];
        }
        if is_norm || last == "gamma" {
            return vec![1.0; n];
        }
        // Other vectors (image_newline, class embeddings): small normal.
        return (0..n).map(|_| (rng.normal() * 0.02) as f32).collect();
    }
    if name.contains("emb") || name.contains("wte") || name.contains("embd") {
        return (0..n).map(|_| (rng.normal() * 0.02) as f32).collect();
    }
    // Linear / conv weights: uniform(+-1/sqrt(fan_in)), as PyTorch's default.
    let fan_in: usize = dims[1..].iter().product::<usize>().max(1);
    let bound = 1.0 / (fan_in as f64).sqrt();
    (0..n)
        .map(|_| ((rng.unit() * 2.0 - 1.0) * bound) as f32)
        .collect()
}

/// Overwrites every variable of `varmap` from `seed`.
pub fn init_varmap(varmap: &VarMap, seed: u64) -> Result<()> {
    let data = varmap.data().lock().expect("varmap lock");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var: &Var = &data[name];
        let dims = var.dims().to_vec();
        let mut rng = Rng::named(seed, name);
        let values = fill(name, &dims, &mut rng);
        let t = Tensor::from_vec(values, dims.as_slice(), var.device())?.to_dtype(var.dtype())?;
        var.set(&t)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn norms_are_ones_and_biases_zero() {
        let mut rng = Rng::new(1);
        assert_eq!(fill("blocks.0.ln1.weight", &[3], &mut rng), vec![1.0; 3]);
        assert_eq!(fill("fc.bias", &[2], &mut rng), vec![0.0; 2]);
        let w = fill("fc.weight", &[4, 16], &mut rng);
        assert!(w.iter().all(|x| x.abs() <= 0.25));
    }
}
