//! FabricNet: two convolutional branches, one per view, and a shared head.
//!
//! - `whole` (the whole photo, 128²) keeps spatial layout to the end: where the highlight sits
//!   across the cylinder tells roughness, blend and heightfield scale.
//! - `crop` (full resolution, 128²) ends in translation-invariant statistics (the mean and the
//!   standard deviation of each feature map over the image), since a weave's phase carries no
//!   information while its texture does: pattern, densities, noise.
//!
//! Outputs: five pattern logits and the `TARGET_COUNT` normalised targets (through a
//! sigmoid, since every target lies in [0, 1]). Inputs are linear RGB; the network sees
//! √x − ½, which spreads dark values as a display encoding does.

use crate::conv::{Conv, GroupNorm};
use candle_core::{Module, Result, Tensor, D};
use candle_nn::{linear, Linear, VarBuilder};
use fabric_data::targets::TARGET_COUNT;
use serde::{Deserialize, Serialize};

pub const PATTERN_COUNT: usize = 5;

/// The architecture's size; stored beside the weights so that a mismatch is refused.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Channels of the four convolution stages of each branch.
    pub channels: [usize; 4],
    /// Channels of the whole view's last 1×1 reduction (kept spatially).
    pub whole_reduce: usize,
    /// Width of the hidden layer of the head.
    pub hidden: usize,
    /// Side of the views (square).
    pub view_size: usize,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            channels: [32, 64, 96, 128],
            whole_reduce: 16,
            hidden: 256,
            view_size: 128,
        }
    }
}

impl NetConfig {
    /// A very small configuration for tests.
    pub fn tiny() -> Self {
        Self {
            channels: [8, 8, 16, 16],
            whole_reduce: 4,
            hidden: 32,
            view_size: 32,
        }
    }
}

struct Stage {
    conv: Conv,
    norm: GroupNorm,
}

impl Stage {
    fn new(
        vb: VarBuilder,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        pad: usize,
    ) -> Result<Self> {
        Ok(Self {
            conv: Conv::new(vb.pp("conv"), cin, cout, k, stride, pad)?,
            norm: GroupNorm::new(vb.pp("norm"), cout, (cout / 8).max(1))?,
        })
    }
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.norm.forward(&self.conv.forward(x)?)?.relu()
    }
}

/// One branch: a 4×4 stride-4 stem (non-overlapping patches: im2col is a reshape there),
/// then two 3×3 stride-2 stages and a 3×3 stride-1 stage. 128² → 32² → 16² → 8² → 8².
struct Branch {
    stages: Vec<Stage>,
}

impl Branch {
    fn new(vb: VarBuilder, c: [usize; 4]) -> Result<Self> {
        Ok(Self {
            stages: vec![
                Stage::new(vb.pp("s0"), 3, c[0], 4, 4, 0)?,
                Stage::new(vb.pp("s1"), c[0], c[1], 3, 2, 1)?,
                Stage::new(vb.pp("s2"), c[1], c[2], 3, 2, 1)?,
                Stage::new(vb.pp("s3"), c[2], c[3], 3, 1, 1)?,
            ],
        })
    }
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for s in &self.stages {
            h = s.forward(&h)?;
        }
        Ok(h)
    }
}

pub struct FabricNet {
    pub config: NetConfig,
    whole: Branch,
    whole_reduce: Conv,
    crop: Branch,
    hidden: Linear,
    out: Linear,
}

/// What the network says about a batch.
pub struct NetOutput {
    /// (B, 5) pattern logits.
    pub logits: Tensor,
    /// (B, TARGET_COUNT) normalised targets in [0, 1].
    pub targets: Tensor,
}

impl FabricNet {
    pub fn new(vb: VarBuilder, config: &NetConfig) -> Result<Self> {
        let c = config.channels;
        let side = config.view_size / 16;
        let whole_features = config.whole_reduce * side * side;
        let crop_features = 2 * c[3];
        Ok(Self {
            config: config.clone(),
            whole: Branch::new(vb.pp("whole"), c)?,
            whole_reduce: Conv::new(vb.pp("whole.reduce"), c[3], config.whole_reduce, 1, 1, 0)?,
            crop: Branch::new(vb.pp("crop"), c)?,
            hidden: linear(
                whole_features + crop_features,
                config.hidden,
                vb.pp("head.hidden"),
            )?,
            out: linear(
                config.hidden,
                PATTERN_COUNT + TARGET_COUNT,
                vb.pp("head.out"),
            )?,
        })
    }

    /// `whole` and `crop`: (B, 3, S, S) linear RGB.
    pub fn forward(&self, whole: &Tensor, crop: &Tensor) -> Result<NetOutput> {
        let prep = |x: &Tensor| -> Result<Tensor> { x.clamp(0f32, 4f32)?.sqrt()? - 0.5 };
        let b = whole.dim(0)?;
        let w = self.whole.forward(&prep(whole)?)?;
        let w = self.whole_reduce.forward(&w)?.relu()?.reshape((b, ()))?;
        let c = self.crop.forward(&prep(crop)?)?;
        let c = c.flatten_from(2)?;
        let mean = c.mean_keepdim(D::Minus1)?;
        let std = (c.broadcast_sub(&mean)?.sqr()?.mean(D::Minus1)? + 1e-6)?.sqrt()?;
        let c = Tensor::cat(&[mean.squeeze(D::Minus1)?, std], 1)?;
        let h = self.hidden.forward(&Tensor::cat(&[w, c], 1)?)?.relu()?;
        let y = self.out.forward(&h)?;
        Ok(NetOutput {
            logits: y.narrow(1, 0, PATTERN_COUNT)?,
            targets: candle_nn::ops::sigmoid(&y.narrow(1, PATTERN_COUNT, TARGET_COUNT)?)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn tiny_forward_has_the_right_shapes() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let cfg = NetConfig::tiny();
        let net = FabricNet::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), &cfg).unwrap();
        let x = Tensor::rand(0f32, 1.0, (3, 3, 32, 32), &dev).unwrap();
        let out = net.forward(&x, &x).unwrap();
        assert_eq!(out.logits.dims(), &[3, PATTERN_COUNT]);
        assert_eq!(out.targets.dims(), &[3, TARGET_COUNT]);
        let t: Vec<Vec<f32>> = out.targets.to_vec2().unwrap();
        assert!(t.iter().flatten().all(|v| (0.0..=1.0).contains(v)));
    }
}
