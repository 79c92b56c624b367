//! ReLU.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};

use super::{fast_path, map_f32, zip_f32};

/// `max(x, 0)` (candle's `relu`), with a one-pass backward on f32 CPU tensors.
pub fn relu(x: &Tensor) -> Result<Tensor> {
    if !fast_path(x) {
        return x.relu();
    }
    x.contiguous()?.apply_op1(Relu)
}

struct Relu;

impl CustomOp1 for Relu {
    fn name(&self) -> &'static str {
        "nrvlm-relu"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        map_f32(storage, layout, self.name(), |v| v.max(0f32))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(
            grad_res
                .contiguous()?
                .apply_op2_no_bwd(&arg.contiguous()?, &ReluGrad)?,
        ))
    }
}

/// candle's ReLU gradient `0 + g * (x >= 0 ? 1 : 0)`, as it sums it into a zero gradient.
struct ReluGrad;

impl CustomOp2 for ReluGrad {
    fn name(&self) -> &'static str {
        "nrvlm-relu-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        zip_f32((s1, l1), (s2, l2), self.name(), |g, x| {
            0f32 + g * if x >= 0f32 { 1f32 } else { 0f32 }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{bits, data};
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn relu_matches_candle_bit_for_bit() {
        let x = Var::from_vec(data(60), (3, 4, 5), &Device::Cpu).unwrap();
        let w = Tensor::from_vec(
            data(60).iter().map(|v| v + 0.3).collect::<Vec<_>>(),
            (3, 4, 5),
            &Device::Cpu,
        )
        .unwrap();
        let ours = relu(x.as_tensor()).unwrap();
        let theirs = x.as_tensor().relu().unwrap();
        assert_eq!(bits(&ours), bits(&theirs));
        let g_ours = (ours * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let g_theirs = (theirs * &w).unwrap().sum_all().unwrap().backward().unwrap();
        assert_eq!(bits(g_ours.get(&x).unwrap()), bits(g_theirs.get(&x).unwrap()));
    }
}
