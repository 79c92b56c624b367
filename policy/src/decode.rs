//! Reading the action heads that every method shares (the NaturalVLM actor, I-BC,
//! PerAct): the arg-max Euler bins of a rotation head and the arg-max of a two-way flag
//! head (gripper open, collisions ignored), per sample.

use candle_core::{Tensor, D};

use crate::error::Result;

/// `(B, 3, bins)` rotation logits: each sample's arg-max roll, pitch and yaw bins.
pub fn arg_max_bins(logits: &Tensor) -> Result<Vec<[usize; 3]>> {
    Ok(logits
        .argmax(D::Minus1)?
        .to_vec2::<u32>()?
        .into_iter()
        .map(|r| [r[0] as usize, r[1] as usize, r[2] as usize])
        .collect())
}

/// `(B, 2)` logits of a two-way head whose class 1 is "yes" (gripper open, collisions
/// ignored): each sample's arg-max as a flag.
pub fn arg_max_flags(logits: &Tensor) -> Result<Vec<bool>> {
    Ok(logits
        .argmax(D::Minus1)?
        .to_vec1::<u32>()?
        .into_iter()
        .map(|c| c == 1)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn the_arg_max_of_each_sample_is_read() {
        let dev = Device::Cpu;
        let bins = Tensor::from_vec(
            vec![
                0.0f32, 2.0, 1.0, 5.0, 0.0, 0.0, 0.0, 0.0, 3.0, /* sample 2 */ 1.0, 0.0, 0.0, 0.0, 1.0,
                0.0, 0.0, 1.0, 0.0,
            ],
            (2, 3, 3),
            &dev,
        )
        .unwrap();
        assert_eq!(arg_max_bins(&bins).unwrap(), vec![[1, 0, 2], [0, 1, 1]]);
        let flags = Tensor::from_vec(vec![0.2f32, 0.9, 1.0, -1.0], (2, 2), &dev).unwrap();
        assert_eq!(arg_max_flags(&flags).unwrap(), vec![true, false]);
    }
}
