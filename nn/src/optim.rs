//! AdamW with its moments kept where a checkpoint can save them (candle-nn's keeps them
//! private, which would make resumed training differ from uninterrupted training), and
//! the learning-rate schedule the trainers share.

use std::collections::HashMap;
use std::path::Path;

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use candle_nn::VarMap;

use crate::error::Result;

/// The learning rate of optimizer step `step` (0-based) of `steps`: a linear warmup from
/// 0 to `peak` over the first `warmup` steps, then a cosine decay to `peak * final_fraction`
/// at the last step (the usual transformer recipe; a function of the step alone, so a
/// resumed run follows the uninterrupted run's schedule).
pub fn warmup_cosine(peak: f64, step: u64, steps: u64, warmup: u64, final_fraction: f64) -> f64 {
    if step < warmup {
        return peak * (step + 1) as f64 / warmup as f64;
    }
    let span = steps.saturating_sub(warmup).max(1) as f64;
    let t = ((step - warmup) as f64 / span).min(1.0);
    let floor = peak * final_fraction;
    floor + (peak - floor) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
}

pub struct AdamW {
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    pub step: u64,
    pub lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    weight_decay: f64,
}

impl AdamW {
    pub fn new(varmap: &VarMap, lr: f64) -> Result<AdamW> {
        let data = varmap.data().lock().expect("varmap lock");
        let mut vars: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let zeros = |v: &Var| v.as_tensor().zeros_like();
        let m = vars
            .iter()
            .map(|(_, v)| zeros(v))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let v = vars
            .iter()
            .map(|(_, v)| zeros(v))
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(AdamW {
            vars,
            m,
            v,
            step: 0,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.01,
        })
    }

    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let grads = loss.backward()?;
        self.apply(&grads)
    }

    /// One step on the sum of several gradients (data-parallel shards of one batch,
    /// each loss already scaled by its shard's share).
    pub fn step_sum(&mut self, shards: &[GradStore]) -> Result<()> {
        let mut sum = GradStore::default();
        for (_, var) in &self.vars {
            let mut total: Option<Tensor> = None;
            for g in shards.iter().filter_map(|s| s.get(var.as_tensor())) {
                total = Some(match total {
                    None => g.clone(),
                    Some(t) => (t + g)?,
                });
            }
            if let Some(t) = total {
                sum.insert(var.as_tensor(), t);
            }
        }
        self.apply(&sum)
    }

    fn apply(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let t = self.step as i32;
        let (b1, b2) = (self.beta1, self.beta2);
        let c1 = 1.0 - b1.powi(t);
        let c2 = 1.0 - b2.powi(t);
        for (i, (_, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            // candle leaves a variable's gradient attached to the forward graph (products
            // with activations); moments built on it would keep every step's graph alive.
            let g = g.detach();
            let m = ((&self.m[i] * b1)? + (&g * (1.0 - b1))?)?.detach();
            let v = ((&self.v[i] * b2)? + (g.sqr()? * (1.0 - b2))?)?.detach();
            let update = ((&m / c1)? / ((&v / c2)?.sqrt()? + self.eps)?)?;
            let decayed = (var.as_tensor() * (1.0 - self.lr * self.weight_decay))?;
            var.set(&(decayed - (update * self.lr)?)?)?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let mut map: HashMap<String, Tensor> = HashMap::new();
        for (i, (name, _)) in self.vars.iter().enumerate() {
            map.insert(format!("m.{name}"), self.m[i].clone());
            map.insert(format!("v.{name}"), self.v[i].clone());
        }
        nrvlm_core::fs::write_atomic_via(path, |tmp| -> Result<()> {
            Ok(candle_core::safetensors::save(&map, tmp)?)
        })
    }

    pub fn load(&mut self, path: &Path, step: u64) -> Result<()> {
        let map = candle_core::safetensors::load(path, &candle_core::Device::Cpu)?;
        for (i, (name, var)) in self.vars.iter().enumerate() {
            let get = |k: String| {
                map.get(&k).cloned().ok_or_else(|| nrvlm_core::CoreError::Json {
                    path: path.to_path_buf(),
                    message: format!("optimizer state lacks {k}"),
                })
            };
            // The moments live where their parameter does.
            self.m[i] = get(format!("m.{name}"))?.to_device(var.device())?;
            self.v[i] = get(format!("v.{name}"))?.to_device(var.device())?;
        }
        self.step = step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::warmup_cosine;

    #[test]
    fn warmup_rises_linearly_then_cosine_falls_to_the_floor() {
        let lr = |step| warmup_cosine(1e-3, step, 1000, 100, 0.02);
        assert!((lr(0) - 1e-5).abs() < 1e-15, "first warmup step {}", lr(0));
        assert!((lr(49) - 5e-4).abs() < 1e-15);
        assert!((lr(100) - 1e-3).abs() < 1e-15, "peak right after warmup");
        let falling: Vec<f64> = (100..=1000).map(lr).collect();
        assert!(falling.windows(2).all(|w| w[1] <= w[0]), "monotone decay");
        assert!((lr(550) - (2e-5 + (1e-3 - 2e-5) * 0.5)).abs() < 1e-15, "half-way");
        assert!((lr(1000) - 2e-5).abs() < 1e-15 && (lr(5000) - 2e-5).abs() < 1e-15);
        // No warmup: the peak at step 0.
        assert_eq!(warmup_cosine(1e-3, 0, 10, 0, 0.0), 1e-3);
    }
}
