//! Broadcast addition, subtraction and multiplication by a tensor that keeps the last
//! dimension (a bias, a layer norm's scale, a per-cloud context, a per-group centre).

use std::sync::Arc;

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};

use super::{contiguous_f32, fast_path};

/// `x + y`, `y` broadcast to `x`'s shape (candle's `x.broadcast_add(y)`), with a
/// one-pass backward on f32 CPU tensors when `y` keeps `x`'s last dimension.
pub fn broadcast_add(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    broadcast(x, y, Sign::Add)
}

/// `x - y`, `y` broadcast to `x`'s shape (candle's `x.broadcast_sub(y)`), as
/// [`broadcast_add`].
pub fn broadcast_sub(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    broadcast(x, y, Sign::Sub)
}

/// `x * y`, `y` broadcast to `x`'s shape (candle's `x.broadcast_mul(y)`), as
/// [`broadcast_add`].
pub fn broadcast_mul(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    broadcast(x, y, Sign::Mul)
}

#[derive(Clone, Copy, Debug)]
enum Sign {
    Add,
    Sub,
    Mul,
}

fn broadcast(x: &Tensor, y: &Tensor, sign: Sign) -> Result<Tensor> {
    let rows = (fast_path(x) && fast_path(y))
        .then(|| RowMap::new(x.dims(), y.dims()))
        .flatten();
    let Some(rows) = rows else {
        return match sign {
            Sign::Add => x.broadcast_add(y),
            Sign::Sub => x.broadcast_sub(y),
            Sign::Mul => x.broadcast_mul(y),
        };
    };
    x.contiguous()?.apply_op2(
        &y.contiguous()?,
        Broadcast {
            rows: Arc::new(rows),
            sign,
        },
    )
}

/// For every row (last dimension) of `x`, the row of `y` broadcast onto it.
#[derive(Debug)]
struct RowMap {
    cols: usize,
    y_rows: usize,
    y_shape: Shape,
    of_x_row: Vec<usize>,
}

impl RowMap {
    /// `None` unless `y` broadcasts to exactly `x`'s shape and keeps its last dimension
    /// (of at least one element).
    fn new(x: &[usize], y: &[usize]) -> Option<RowMap> {
        let (&cols, x_lead) = x.split_last()?;
        let (&y_cols, y_lead) = y.split_last()?;
        if cols == 0 || y_cols != cols || y_lead.len() > x_lead.len() {
            return None;
        }
        let pad = x_lead.len() - y_lead.len();
        // y's row strides over x's leading dimensions: 0 where y is broadcast.
        let mut strides = vec![0usize; x_lead.len()];
        let mut stride = 1;
        for d in (0..x_lead.len()).rev() {
            let size = if d < pad { 1 } else { y_lead[d - pad] };
            if size != x_lead[d] && size != 1 {
                return None;
            }
            if size != 1 {
                strides[d] = stride;
            }
            stride *= size;
        }
        let x_rows: usize = x_lead.iter().product();
        let mut of_x_row = Vec::with_capacity(x_rows);
        let mut index = vec![0usize; x_lead.len()];
        let mut offset = 0usize;
        for _ in 0..x_rows {
            of_x_row.push(offset);
            // Odometer over x's leading dimensions, last fastest.
            for d in (0..x_lead.len()).rev() {
                index[d] += 1;
                offset += strides[d];
                if index[d] < x_lead[d] {
                    break;
                }
                offset -= strides[d] * index[d];
                index[d] = 0;
            }
        }
        Some(RowMap {
            cols,
            y_rows: stride,
            y_shape: Shape::from(y),
            of_x_row,
        })
    }
}

struct Broadcast {
    rows: Arc<RowMap>,
    sign: Sign,
}

impl CustomOp2 for Broadcast {
    fn name(&self) -> &'static str {
        "nrvlm-broadcast-add"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(s1, l1, self.name())?;
        let y = contiguous_f32(s2, l2, self.name())?;
        let c = self.rows.cols;
        let mut out = Vec::with_capacity(x.len());
        for (x_row, &r) in x.chunks_exact(c).zip(&self.rows.of_x_row) {
            let y_row = &y[r * c..(r + 1) * c];
            match self.sign {
                Sign::Add => out.extend(x_row.iter().zip(y_row).map(|(a, b)| a + b)),
                Sign::Sub => out.extend(x_row.iter().zip(y_row).map(|(a, b)| a - b)),
                Sign::Mul => out.extend(x_row.iter().zip(y_row).map(|(a, b)| a * b)),
            }
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        y: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad_res.contiguous()?;
        let y_grad = if y.track_op() {
            let sum = SumRows {
                rows: self.rows.clone(),
                sign: self.sign,
            };
            Some(match self.sign {
                Sign::Mul => grad.apply_op2_no_bwd(x, &sum)?,
                _ => grad.apply_op1_no_bwd(&sum)?,
            })
        } else {
            None
        };
        // x's gradient is the result's for a sum (candle's addition passes it on), the
        // result's times the broadcast y for a product.
        let x_grad = match self.sign {
            Sign::Mul => grad.apply_op2_no_bwd(
                y,
                &Broadcast {
                    rows: self.rows.clone(),
                    sign: Sign::Mul,
                },
            )?,
            _ => grad_res.clone(),
        };
        Ok((Some(x_grad), y_grad))
    }
}

/// candle's gradient of the broadcast `y`: the result's gradient (negated for a
/// subtraction, `0 - g`, as candle's backward of `sub` gives it; times x for a
/// product, the second input) summed over the broadcast dimensions, each of y's
/// elements from 0 in x's row order, as candle's `sum_keepdim` adds them.
struct SumRows {
    rows: Arc<RowMap>,
    sign: Sign,
}

impl SumRows {
    fn sum(&self, g: &[f32], x: Option<&[f32]>) -> Vec<f32> {
        let c = self.rows.cols;
        let mut out = vec![0f32; self.rows.y_rows * c];
        for (i, (g_row, &r)) in g.chunks_exact(c).zip(&self.rows.of_x_row).enumerate() {
            let o = &mut out[r * c..(r + 1) * c];
            match (self.sign, x) {
                (Sign::Add, _) => o.iter_mut().zip(g_row).for_each(|(o, g)| *o += g),
                (Sign::Sub, _) => o.iter_mut().zip(g_row).for_each(|(o, g)| *o += 0f32 - g),
                (Sign::Mul, Some(x)) => o
                    .iter_mut()
                    .zip(g_row)
                    .zip(&x[i * c..(i + 1) * c])
                    .for_each(|((o, g), x)| *o += g * x),
                (Sign::Mul, None) => unreachable!("a product's y gradient reads x"),
            }
        }
        out
    }
}

impl CustomOp1 for SumRows {
    fn name(&self) -> &'static str {
        "nrvlm-broadcast-grad"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = contiguous_f32(storage, layout, CustomOp1::name(self))?;
        Ok((CpuStorage::F32(self.sum(g, None)), self.rows.y_shape.clone()))
    }
}

impl CustomOp2 for SumRows {
    fn name(&self) -> &'static str {
        "nrvlm-broadcast-mul-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = contiguous_f32(s1, l1, CustomOp1::name(self))?;
        let x = contiguous_f32(s2, l2, CustomOp1::name(self))?;
        Ok((CpuStorage::F32(self.sum(g, Some(x))), self.rows.y_shape.clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{bits, data};
    use super::*;
    use candle_core::{Device, Var};

    /// Forward values and both gradients against candle's, for `x` of shape `xs`
    /// and `y` of shape `ys`.
    fn check(xs: &[usize], ys: &[usize]) {
        let n: usize = xs.iter().product();
        let m: usize = ys.iter().product();
        let x = Var::from_vec(data(n), xs, &Device::Cpu).unwrap();
        let y = Var::from_vec(data(m + 3)[3..].to_vec(), ys, &Device::Cpu).unwrap();
        let w = Tensor::from_vec(
            data(n).iter().map(|v| v * 1.7 - 0.3).collect::<Vec<_>>(),
            xs,
            &Device::Cpu,
        )
        .unwrap();
        for op in ["add", "sub", "mul"] {
            let (ours, theirs) = match op {
                "add" => (broadcast_add(&x, &y).unwrap(), x.broadcast_add(&y).unwrap()),
                "sub" => (broadcast_sub(&x, &y).unwrap(), x.broadcast_sub(&y).unwrap()),
                _ => (broadcast_mul(&x, &y).unwrap(), x.broadcast_mul(&y).unwrap()),
            };
            assert_eq!(bits(&ours), bits(&theirs), "{xs:?} {ys:?} {op}");
            let g_ours = (ours * &w).unwrap().sum_all().unwrap().backward().unwrap();
            let g_theirs = (theirs * &w).unwrap().sum_all().unwrap().backward().unwrap();
            for v in [&x, &y] {
                assert_eq!(
                    bits(g_ours.get(v).unwrap()),
                    bits(g_theirs.get(v).unwrap()),
                    "{xs:?} {ys:?} {op}"
                );
            }
        }
    }

    #[test]
    fn matches_candle_bit_for_bit() {
        check(&[2, 3, 5], &[5]); // a bias
        check(&[2, 3, 5], &[2, 1, 5]); // a per-batch context
        check(&[2, 3, 4, 5], &[2, 3, 1, 5]); // a per-group centre
        check(&[2, 3, 4, 5], &[3, 1, 5]);
        check(&[4, 5], &[4, 5]); // no broadcast
    }

    #[test]
    fn other_broadcasts_are_candles() {
        // The last dimension broadcast, or x smaller than the result: candle's op.
        let x = Tensor::from_vec(data(6), (2, 3), &Device::Cpu).unwrap();
        let y = Tensor::from_vec(data(2), (2, 1), &Device::Cpu).unwrap();
        assert_eq!(
            bits(&broadcast_add(&x, &y).unwrap()),
            bits(&x.broadcast_add(&y).unwrap())
        );
        assert_eq!(
            bits(&broadcast_sub(&y, &x).unwrap()),
            bits(&y.broadcast_sub(&x).unwrap())
        );
        assert!(RowMap::new(&[2, 3], &[4, 3]).is_none());
    }

    #[test]
    fn empty_rows_are_candles() {
        let x = Tensor::zeros((2, 3, 0), candle_core::DType::F32, &Device::Cpu).unwrap();
        let y = Tensor::zeros(0, candle_core::DType::F32, &Device::Cpu).unwrap();
        assert_eq!(broadcast_add(&x, &y).unwrap().dims(), &[2, 3, 0]);
        assert_eq!(broadcast_mul(&x, &y).unwrap().dims(), &[2, 3, 0]);
    }
}
