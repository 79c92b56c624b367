//! A weighted sum of gathered rows: PointNet++'s feature interpolation, every fine point
//! a weighted mean of its nearest coarse points' features.

use std::sync::Arc;

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

use super::{contiguous_f32, fast_path};

/// For `table` (B, M, C) and, per batch element, `n * k` row indices into 0..M with a
/// weight each (`idx` and `weights` of length B * n * k), the (B, n, C) weighted sums of
/// each group of `k` rows: candle's `table.index_select(rows).reshape((B, n, k, C))
/// .broadcast_mul(weights (B, n, k, 1)).sum(2)`, without materialising the gathered
/// rows, and with a one-pass backward on f32 CPU tensors.
pub fn weighted_gather(table: &Tensor, idx: &[u32], weights: &[f32], k: usize) -> Result<Tensor> {
    let (b, m, c) = table.dims3()?;
    if b * k == 0 || idx.len() != weights.len() || !idx.len().is_multiple_of(b * k) {
        candle_core::bail!(
            "weighted gather: {} indices and {} weights for {b} batch elements in groups of {k}",
            idx.len(),
            weights.len()
        );
    }
    if let Some(&bad) = idx.iter().find(|&&i| i as usize >= m) {
        candle_core::bail!("weighted gather: row {bad} of a table of {m}");
    }
    let n = idx.len() / (b * k);
    // Indices into the flattened (B * M, C) table.
    let rows: Vec<u32> = idx
        .iter()
        .enumerate()
        .map(|(j, &i)| i + (j / (n * k) * m) as u32)
        .collect();
    if !fast_path(table) || c == 0 {
        let rows_t = Tensor::from_vec(rows, idx.len(), table.device())?;
        let w_t =
            Tensor::from_vec(weights.to_vec(), (b, n, k, 1), table.device())?.to_dtype(table.dtype())?;
        return table
            .reshape((b * m, c))?
            .index_select(&rows_t, 0)?
            .reshape((b, n, k, c))?
            .broadcast_mul(&w_t)?
            .sum(2);
    }
    table.contiguous()?.apply_op1(WeightedGather {
        rows: Arc::new(rows),
        weights: Arc::new(weights.to_vec()),
        k,
        out_shape: Shape::from((b, n, c)),
    })
}

struct WeightedGather {
    rows: Arc<Vec<u32>>,
    weights: Arc<Vec<f32>>,
    k: usize,
    out_shape: Shape,
}

impl CustomOp1 for WeightedGather {
    fn name(&self) -> &'static str {
        "nrvlm-weighted-gather"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let table = contiguous_f32(storage, layout, self.name())?;
        let c = layout.shape().dims()[2];
        let mut out = vec![0f32; self.out_shape.elem_count()];
        let groups = self
            .rows
            .chunks_exact(self.k)
            .zip(self.weights.chunks_exact(self.k));
        for (acc, (rows, weights)) in out.chunks_exact_mut(c).zip(groups) {
            // candle's sum over the group: from 0, each weighted row in turn.
            for (&r, &w) in rows.iter().zip(weights) {
                let row = &table[r as usize * c..(r as usize + 1) * c];
                acc.iter_mut().zip(row).for_each(|(a, &t)| *a += t * w);
            }
        }
        Ok((CpuStorage::F32(out), self.out_shape.clone()))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad_res.contiguous()?.apply_op1_no_bwd(
            &WeightedScatter {
                rows: self.rows.clone(),
                weights: self.weights.clone(),
                k: self.k,
                table_shape: arg.shape().clone(),
            },
        )?))
    }
}

/// candle's gradient of the table: each group's gradient times each weight, added into
/// a zero table row by row in the gather's order, as `index_add` adds them.
struct WeightedScatter {
    rows: Arc<Vec<u32>>,
    weights: Arc<Vec<f32>>,
    k: usize,
    table_shape: Shape,
}

impl CustomOp1 for WeightedScatter {
    fn name(&self) -> &'static str {
        "nrvlm-weighted-gather-grad"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = contiguous_f32(storage, layout, self.name())?;
        let c = self.table_shape.dims()[2];
        let mut out = vec![0f32; self.table_shape.elem_count()];
        let groups = self
            .rows
            .chunks_exact(self.k)
            .zip(self.weights.chunks_exact(self.k));
        for (g_row, (rows, weights)) in g.chunks_exact(c).zip(groups) {
            for (&r, &w) in rows.iter().zip(weights) {
                let o = &mut out[r as usize * c..(r as usize + 1) * c];
                o.iter_mut().zip(g_row).for_each(|(o, &g)| *o += g * w);
            }
        }
        Ok((CpuStorage::F32(out), self.table_shape.clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{bits, data};
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn matches_candle_bit_for_bit() {
        let (b, m, c, n, k) = (2, 5, 4, 6, 3);
        let table = Var::from_vec(data(b * m * c), (b, m, c), &Device::Cpu).unwrap();
        // Repeated rows, so the backward adds several terms into one row.
        let idx: Vec<u32> = (0..b * n * k).map(|i| (i * 7 % m) as u32).collect();
        let weights: Vec<f32> = (0..b * n * k).map(|i| 0.1 + (i % 5) as f32 * 0.37).collect();
        let ours = weighted_gather(&table, &idx, &weights, k).unwrap();
        let rows: Vec<u32> = idx
            .iter()
            .enumerate()
            .map(|(j, &i)| i + (j / (n * k) * m) as u32)
            .collect();
        let rows_t = Tensor::from_vec(rows, b * n * k, &Device::Cpu).unwrap();
        let w_t = Tensor::from_vec(weights.clone(), (b, n, k, 1), &Device::Cpu).unwrap();
        let theirs = table
            .reshape((b * m, c))
            .unwrap()
            .index_select(&rows_t, 0)
            .unwrap()
            .reshape((b, n, k, c))
            .unwrap()
            .broadcast_mul(&w_t)
            .unwrap()
            .sum(2)
            .unwrap();
        assert_eq!(bits(&ours), bits(&theirs));
        let w = Tensor::from_vec(
            data(b * n * c).iter().map(|v| v - 0.2).collect::<Vec<_>>(),
            (b, n, c),
            &Device::Cpu,
        )
        .unwrap();
        let g_ours = (ours * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let g_theirs = (theirs * &w).unwrap().sum_all().unwrap().backward().unwrap();
        assert_eq!(
            bits(g_ours.get(&table).unwrap()),
            bits(g_theirs.get(&table).unwrap())
        );
    }

    #[test]
    fn bad_indices_are_errors() {
        let table = Tensor::zeros((1, 3, 2), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert!(weighted_gather(&table, &[0, 1, 3], &[1.0; 3], 3).is_err());
        assert!(weighted_gather(&table, &[0, 1], &[1.0; 2], 3).is_err());
        assert!(weighted_gather(&table, &[0, 1, 2], &[1.0; 2], 3).is_err());
        // Rows of no channels: candle's composition, an empty result.
        let empty = Tensor::zeros((1, 3, 0), candle_core::DType::F32, &Device::Cpu).unwrap();
        let out = weighted_gather(&empty, &[0, 1, 2], &[1.0; 3], 3).unwrap();
        assert_eq!(out.dims(), &[1, 1, 0]);
    }
}
