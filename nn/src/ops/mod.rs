//! Ops whose backward passes are one loop over the data on the CPU, with the numbers of
//! the candle compositions they replace: ReLU, GELU, a masked max-pool, broadcast
//! addition, subtraction and multiplication, and a weighted gather (PointNet++'s interpolation).
//!
//! candle's backward of `relu` builds a zero tensor, a comparison, a dtype cast and a
//! product (five passes over the activations); that of `max` over a dimension
//! broadcasts the result back, compares, casts and multiplies through strided views;
//! that of a broadcast sums the gradient with a division and a remainder per element
//! and per summed dimension (a Linear's bias took a quarter of a PointNet++ training
//! step); a gather-multiply-sum materialises every gathered row. These ops compute the
//! same forward values and, bit for bit, the same gradients (the same products and the
//! same sums in the same order, into candle's zero-initialised gradients), in one pass
//! each; the tests compare them with candle's compositions. On other devices and dtypes
//! they are candle's compositions.

use candle_core::{CpuStorage, DType, Device, Layout, Result, Shape, Tensor};

mod broadcast;
mod gelu;
mod interpolate;
mod masked_max;
mod relu;

pub use broadcast::{broadcast_add, broadcast_mul, broadcast_sub};
pub use gelu::gelu_erf;
pub use interpolate::weighted_gather;
pub use masked_max::masked_max_over_slots;
pub use relu::relu;

fn contiguous_f32<'a>(storage: &'a CpuStorage, layout: &Layout, op: &'static str) -> Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        candle_core::bail!("{op}: f32 only");
    };
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("{op}: the input must be contiguous"),
    }
}

/// `f` of every element of a contiguous f32 tensor, in its shape.
fn map_f32(
    storage: &CpuStorage,
    layout: &Layout,
    op: &'static str,
    f: impl Fn(f32) -> f32,
) -> Result<(CpuStorage, Shape)> {
    let x = contiguous_f32(storage, layout, op)?;
    Ok((
        CpuStorage::F32(x.iter().map(|&v| f(v)).collect()),
        layout.shape().clone(),
    ))
}

/// `f(a, b)` of the elements of two contiguous f32 tensors of one shape, in it.
fn zip_f32(
    (s1, l1): (&CpuStorage, &Layout),
    (s2, l2): (&CpuStorage, &Layout),
    op: &'static str,
    f: impl Fn(f32, f32) -> f32,
) -> Result<(CpuStorage, Shape)> {
    let a = contiguous_f32(s1, l1, op)?;
    let b = contiguous_f32(s2, l2, op)?;
    if a.len() != b.len() {
        candle_core::bail!("{op}: {} and {} elements", a.len(), b.len());
    }
    let out = a.iter().zip(b).map(|(&a, &b)| f(a, b)).collect();
    Ok((CpuStorage::F32(out), l1.shape().clone()))
}

fn fast_path(x: &Tensor) -> bool {
    matches!(x.device(), Device::Cpu) && x.dtype() == DType::F32
}

#[cfg(test)]
pub(crate) mod test_support {
    use candle_core::Tensor;

    pub fn bits(t: &Tensor) -> Vec<u32> {
        t.flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
            .iter()
            .map(|v| v.to_bits())
            .collect()
    }

    /// Values with ties, zeros of both signs and negatives, so both the forward and the
    /// backward meet every branch.
    pub fn data(n: usize) -> Vec<f32> {
        (0..n)
            .map(|i| match i % 7 {
                0 => 0.0,
                1 => -0.0,
                2 => 0.5,
                3 => -1.25,
                _ => ((i * 37 % 11) as f32 - 5.0) * 0.25 + (i % 13) as f32 * 1e-3,
            })
            .collect()
    }
}
