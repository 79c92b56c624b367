//! A max-pool over the slots of ball-query groups, padded slots masked.

use std::sync::Arc;

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};

use super::{contiguous_f32, fast_path};

/// The max over dimension 2 of `x` (B, S, K, C) of `x + pad`, where `pad` (B * S * K
/// values, one per slot, 0 or a large negative number) masks padded slots: candle's
/// `x.broadcast_add(pad (B, S, K, 1))?.max(2)`, with a one-pass backward on f32 CPU
/// tensors. Returns (B, S, C).
pub fn masked_max_over_slots(x: &Tensor, pad: Arc<Vec<f32>>) -> Result<Tensor> {
    let (b, s, k, _) = x.dims4()?;
    if pad.len() != b * s * k {
        candle_core::bail!("masked max: {} pad values for {b} x {s} x {k} slots", pad.len());
    }
    if !fast_path(x) || b * s * k * x.dim(3)? == 0 {
        let pad_t = Tensor::from_vec(pad.to_vec(), (b, s, k, 1), x.device())?.to_dtype(x.dtype())?;
        return x.broadcast_add(&pad_t)?.max(2);
    }
    x.contiguous()?.apply_op1(MaskedMax { pad })
}

struct MaskedMax {
    pad: Arc<Vec<f32>>,
}

impl MaskedMax {
    /// (B, S, K, C) of the input.
    fn dims(layout: &Layout) -> Result<(usize, usize, usize, usize)> {
        layout.shape().dims4()
    }
}

impl CustomOp1 for MaskedMax {
    fn name(&self) -> &'static str {
        "nrvlm-masked-max"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(storage, layout, self.name())?;
        let (b, s, k, c) = Self::dims(layout)?;
        let mut out = vec![0f32; b * s * c];
        for (row, (block, max)) in x.chunks_exact(k * c).zip(out.chunks_exact_mut(c)).enumerate() {
            let pad = &self.pad[row * k..(row + 1) * k];
            // candle's fold: start from slot 0, take a later slot when it is larger.
            for (m, &v) in max.iter_mut().zip(&block[..c]) {
                *m = v + pad[0];
            }
            for (slot, &p) in pad.iter().enumerate().skip(1) {
                for (m, &v) in max.iter_mut().zip(&block[slot * c..(slot + 1) * c]) {
                    let v = v + p;
                    if *m < v {
                        *m = v;
                    }
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((b, s, c))))
    }

    fn bwd(&self, arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let grad = arg.contiguous()?.apply_op2_no_bwd(
            &Tensor::stack(&[res.contiguous()?, grad_res.contiguous()?], 0)?,
            &MaskedMaxGrad {
                pad: self.pad.clone(),
            },
        )?;
        Ok(Some(grad))
    }
}

/// candle's gradient of `max(x + pad)` with respect to `x`: `0 + 0 + g * (x + pad ==
/// max ? 1 : 0)` (every slot that equals the max gets the gradient), as its backward
/// sums it through the addition into zero gradients. The second input stacks the
/// forward's result and its gradient (2, B, S, C).
struct MaskedMaxGrad {
    pad: Arc<Vec<f32>>,
}

impl CustomOp2 for MaskedMaxGrad {
    fn name(&self) -> &'static str {
        "nrvlm-masked-max-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(s1, l1, self.name())?;
        let res_and_grad = contiguous_f32(s2, l2, self.name())?;
        let (b, s, k, c) = MaskedMax::dims(l1)?;
        let (res, grad) = res_and_grad.split_at(b * s * c);
        let mut out = vec![0f32; x.len()];
        for (row, (block, out_block)) in x.chunks_exact(k * c).zip(out.chunks_exact_mut(k * c)).enumerate() {
            let (max, g) = (&res[row * c..(row + 1) * c], &grad[row * c..(row + 1) * c]);
            let pad = &self.pad[row * k..(row + 1) * k];
            for (slot, &p) in pad.iter().enumerate() {
                let range = slot * c..(slot + 1) * c;
                for (((o, &v), &m), &g) in out_block[range.clone()]
                    .iter_mut()
                    .zip(&block[range])
                    .zip(max)
                    .zip(g)
                {
                    let hit = if v + p == m { 1f32 } else { 0f32 };
                    *o = 0f32 + (0f32 + hit * g);
                }
            }
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{bits, data};
    use super::*;
    use candle_core::{DType, Device, Var};

    #[test]
    fn masked_max_matches_candle_bit_for_bit() {
        let (b, s, k, c) = (2, 3, 4, 5);
        let x = Var::from_vec(data(b * s * k * c), (b, s, k, c), &Device::Cpu).unwrap();
        // Slot 0 of every row is valid, as ball query guarantees.
        let pad: Vec<f32> = (0..b * s * k)
            .map(|i| if i % k != 0 && i % 3 == 0 { -1e4 } else { 0.0 })
            .collect();
        let pad_t = Tensor::from_vec(pad.clone(), (b, s, k, 1), &Device::Cpu).unwrap();
        let w = Tensor::from_vec(
            data(b * s * c).iter().map(|v| v - 0.7).collect::<Vec<_>>(),
            (b, s, c),
            &Device::Cpu,
        )
        .unwrap();
        let ours = masked_max_over_slots(x.as_tensor(), Arc::new(pad)).unwrap();
        let theirs = x.as_tensor().broadcast_add(&pad_t).unwrap().max(2).unwrap();
        assert_eq!(bits(&ours), bits(&theirs));
        let g_ours = (ours * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let g_theirs = (theirs * &w).unwrap().sum_all().unwrap().backward().unwrap();
        assert_eq!(bits(g_ours.get(&x).unwrap()), bits(g_theirs.get(&x).unwrap()));
    }

    #[test]
    fn pad_of_the_wrong_size_is_an_error() {
        let x = Tensor::zeros((1, 2, 3, 4), DType::F32, &Device::Cpu).unwrap();
        assert!(masked_max_over_slots(&x, Arc::new(vec![0.0; 5])).is_err());
    }
}
