//! The actor net: from the contact point's feature and coordinates and the context
//! (global feature, state, instructions, and with the prompt module the action prompt)
//! to the action: position offset from the contact point, rotation as Euler-angle bins
//! ([`crate::rotation`]), gripper open, collision flag.

use candle_core::Tensor;
use candle_nn::{Module, VarBuilder};
use nrvlm_nn::layers::{linear, Linear};

use crate::error::Result;
use crate::pointnet::Mlp;

pub struct ActorConfig {
    pub input: usize,
    pub hidden: usize,
    pub rotation_bins: usize,
}

pub struct ActorNet {
    encoder: Mlp,
    offset: Linear,
    rotation: Linear,
    gripper: Linear,
    collision: Linear,
    bins: usize,
}

pub struct ActorOutput {
    /// (B, hidden): the encoded action feature (aligned with the verb by InfoNCE).
    pub features: Tensor,
    /// (B, 3) metres from the contact point.
    pub offset: Tensor,
    /// (B, 3, bins) logits of the roll, pitch and yaw bins.
    pub rotation: Tensor,
    /// (B, 2) logits: closed, open.
    pub gripper: Tensor,
    /// (B, 2) logits: collisions checked, ignored.
    pub collision: Tensor,
}

impl ActorNet {
    pub fn new(cfg: &ActorConfig, vb: VarBuilder) -> Result<Self> {
        Ok(ActorNet {
            encoder: Mlp::new(cfg.input, &[cfg.hidden, cfg.hidden], vb.pp("encoder"))?,
            offset: linear(cfg.hidden, 3, vb.pp("offset"))?,
            rotation: linear(cfg.hidden, 3 * cfg.rotation_bins, vb.pp("rotation"))?,
            gripper: linear(cfg.hidden, 2, vb.pp("gripper"))?,
            collision: linear(cfg.hidden, 2, vb.pp("collision"))?,
            bins: cfg.rotation_bins,
        })
    }

    pub fn forward(&self, input: &Tensor) -> Result<ActorOutput> {
        let features = self.encoder.forward(input)?;
        let b = features.dim(0)?;
        Ok(ActorOutput {
            offset: self.offset.forward(&features)?,
            rotation: self.rotation.forward(&features)?.reshape((b, 3, self.bins))?,
            gripper: self.gripper.forward(&features)?,
            collision: self.collision.forward(&features)?,
            features,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn heads_have_the_action_shapes() {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let net = ActorNet::new(
            &ActorConfig {
                input: 6,
                hidden: 16,
                rotation_bins: 72,
            },
            vb,
        )
        .unwrap();
        let out = net
            .forward(&Tensor::ones((3, 6), DType::F32, &Device::Cpu).unwrap())
            .unwrap();
        assert_eq!(out.features.dims(), &[3, 16]);
        assert_eq!(out.offset.dims(), &[3, 3]);
        assert_eq!(out.rotation.dims(), &[3, 3, 72]);
        assert_eq!(out.gripper.dims(), &[3, 2]);
        assert_eq!(out.collision.dims(), &[3, 2]);
    }
}
