//! GELU (the erf form).

use candle_core::cpu::erf::erf_f32;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};

use super::{fast_path, map_f32, zip_f32};

/// candle's `gelu_erf`, with a one-pass backward on f32 CPU tensors (candle's builds
/// the derivative from eleven element-wise ops).
pub fn gelu_erf(x: &Tensor) -> Result<Tensor> {
    if !fast_path(x) {
        return x.gelu_erf();
    }
    x.contiguous()?.apply_op1(GeluErf)
}

struct GeluErf;

impl CustomOp1 for GeluErf {
    fn name(&self) -> &'static str {
        "nrvlm-gelu-erf"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        map_f32(storage, layout, self.name(), |v| {
            (erf_f32(v * std::f32::consts::FRAC_1_SQRT_2) + 1.) * 0.5 * v
        })
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(
            grad_res
                .contiguous()?
                .apply_op2_no_bwd(&arg.contiguous()?, &GeluErfGrad)?,
        ))
    }
}

/// `g * d gelu_erf(x) / dx`, each step as candle's backward computes it:
/// `0.5 + 0.398942 * exp(-x^2 / 2) * x + 0.5 * erf(x / sqrt 2)` with its scalar
/// factors applied as `affine` does (`v * mul + add` in f32).
struct GeluErfGrad;

impl CustomOp2 for GeluErfGrad {
    fn name(&self) -> &'static str {
        "nrvlm-gelu-erf-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (half, coef, inv_sqrt2) = (0.5f64 as f32, 0.398942f64 as f32, (1. / 2f64.sqrt()) as f32);
        zip_f32((s1, l1), (s2, l2), self.name(), |g, x| {
            let neg_half_square = -(x * x) * half + 0.;
            let scaled_exp_arg = (neg_half_square.exp() * coef + 0.) * x;
            let erf_scaled_sqrt = erf_f32(x * inv_sqrt2 + 0.) * half + 0.;
            let grad = (scaled_exp_arg * 1. + half) + erf_scaled_sqrt;
            g * grad
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{bits, data};
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn gelu_matches_candle_bit_for_bit() {
        let mut values = data(200);
        values.extend([-6.5, -3.0, 3.0, 9.0, 1e-20, -1e-20, 40.0]);
        let n = values.len();
        let x = Var::from_vec(
            values.iter().map(|v| v * 2.3).collect::<Vec<_>>(),
            n,
            &Device::Cpu,
        )
        .unwrap();
        let w = Tensor::from_vec(
            data(n).iter().map(|v| v - 0.4).collect::<Vec<_>>(),
            n,
            &Device::Cpu,
        )
        .unwrap();
        let ours = gelu_erf(x.as_tensor()).unwrap();
        let theirs = x.as_tensor().gelu_erf().unwrap();
        assert_eq!(bits(&ours), bits(&theirs));
        let g_ours = (ours * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let g_theirs = (theirs * &w).unwrap().sum_all().unwrap().backward().unwrap();
        assert_eq!(bits(g_ours.get(&x).unwrap()), bits(g_theirs.get(&x).unwrap()));
    }
}
