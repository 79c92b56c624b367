//! Seeded weight initialisation. candle's CPU random numbers come from an unseeded thread RNG,
//! so every model this crate creates (the captioner before training, the tiny random models)
//! is built through a `VarMap` and then overwritten here from an explicit seed: the same seed
//! gives the same bytes. Each tensor's stream depends on the seed and its name only.

use candle_core::{Tensor, Var};
use candle_nn::VarMap;

use crate::error::Result;

/// SplitMix64: small, seedable, and the same everywhere.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.next_f64().max(1e-300);
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Fisher-Yates.
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            items.swap(i, self.below(i + 1));
        }
    }
}

/// FNV-1a of a string, to derive per-name streams.
pub fn fnv1a(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Mixes a seed with a name.
pub fn derive_seed(seed: u64, name: &str) -> u64 {
    SplitMix64::new(seed ^ fnv1a(name)).next_u64()
}

/// How a tensor is filled, by its name and shape.
fn fill(name: &str, dims: &[usize], rng: &mut SplitMix64) -> Vec<f32> {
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
        .map(|_| ((rng.next_f64() * 2.0 - 1.0) * bound) as f32)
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
        let mut rng = SplitMix64::new(derive_seed(seed, name));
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
    fn splitmix_is_reproducible_and_shuffles() {
        let mut a = SplitMix64::new(7);
        let mut b = SplitMix64::new(7);
        assert_eq!(a.next_u64(), b.next_u64());
        let mut v: Vec<u32> = (0..10).collect();
        a.shuffle(&mut v);
        let mut w: Vec<u32> = (0..10).collect();
        b.shuffle(&mut w);
        assert_eq!(v, w);
        let mut sorted = v.clone();
        sorted.sort();
        assert_eq!(sorted, (0..10).collect::<Vec<_>>());
    }

    #[test]
    fn norms_are_ones_and_biases_zero() {
        let mut rng = SplitMix64::new(1);
        assert_eq!(fill("blocks.0.ln1.weight", &[3], &mut rng), vec![1.0; 3]);
        assert_eq!(fill("fc.bias", &[2], &mut rng), vec![0.0; 2]);
        let w = fill("fc.weight", &[4, 16], &mut rng);
        assert!(w.iter().all(|x| x.abs() <= 0.25));
    }
}
