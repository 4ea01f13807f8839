//! MobileNetV2 exactly as torchvision builds it (`torchvision.models.mobilenet_v2`): a 3x3/2
//! stem, 17 inverted residual blocks (1x1 expansion, 3x3 depthwise, 1x1 linear projection,
//! ReLU6, residual where the stride is 1 and the width stays) and a 1x1 convolution to 1280
//! channels, all bias-free convolutions followed by BatchNorm (eps 1e-5, momentum 0.1).
//!
//! torchvision state-dict names → this module (see [`crate::import::mobilenet_remapper`]):
//! * `features.0.0` / `features.0.1` → `stem.conv` / `stem.bn`;
//! * `features.1.conv.{0.0, 0.1, 1, 2}` (expansion 1) → `blocks.0.{dw.conv, dw.bn, project.conv,
//!   project.bn}`;
//! * `features.N.conv.{0.0, 0.1, 1.0, 1.1, 2, 3}` (N = 2..17) → `blocks.(N-1).{expand.conv,
//!   expand.bn, dw.conv, dw.bn, project.conv, project.bn}`;
//! * `features.18.0` / `features.18.1` → `last.conv` / `last.bn`;
//! * `classifier.1.*` (the ImageNet classifier) is dropped.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Initializer, PaddingConfig2d};
use burn::tensor::{Device, Tensor};

use crate::ModelError;

/// torchvision's inverted residual settings `(t, c, n, s)`: expansion, output channels, repeats,
/// first stride.
pub const INVERTED_RESIDUAL_SETTING: [(usize, usize, usize, usize); 7] = [
    (1, 16, 1, 1),
    (6, 24, 2, 2),
    (6, 32, 3, 2),
    (6, 64, 4, 2),
    (6, 96, 3, 1),
    (6, 160, 3, 2),
    (6, 320, 1, 1),
];

/// torchvision's `_make_divisible(v, 8)`: the nearest multiple of 8, never more than 10% below
/// `v`.
pub fn make_divisible(v: f64, divisor: usize) -> usize {
    let d = divisor as f64;
    let mut new_v = (((v + d / 2.0) as usize) / divisor * divisor).max(divisor);
    if (new_v as f64) < 0.9 * v {
        new_v += divisor;
    }
    new_v
}

/// Output channels of the last feature map (1280 at width 1).
pub fn last_channels(width_multiplier: f64) -> usize {
    make_divisible(1280.0 * width_multiplier.max(1.0), 8)
}

/// Resolution stages of the network, as indices into [`MobileNetV2::blocks`]: stage 1 ends at
/// stride 2, stage 2 at 4, stage 3 at 8, stage 4 at 16, stage 5 at 32 (with the last 1x1
/// convolution). Used to freeze "the first K stages".
pub const STAGE_BLOCKS: [std::ops::Range<usize>; 5] = [0..1, 1..3, 3..6, 6..13, 13..17];

/// Convolution + BatchNorm (+ ReLU6 where `relu6`): torchvision's `Conv2dNormActivation`, or
/// the linear projection `Conv2d, BatchNorm2d` of an inverted residual.
#[derive(Module, Debug)]
pub struct ConvBn {
    /// Bias-free convolution.
    pub conv: Conv2d,
    /// BatchNorm after it.
    pub bn: BatchNorm,
    /// Whether ReLU6 follows (false for the linear projection).
    pub relu6: bool,
}

impl ConvBn {
    #[allow(clippy::too_many_arguments)]
    fn new(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        groups: usize,
        relu6: bool,
        bn: &impl Fn(usize) -> BatchNorm,
        device: &Device,
    ) -> Self {
        let pad = (kernel - 1) / 2;
        Self {
            conv: Conv2dConfig::new([c_in, c_out], [kernel, kernel])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .with_groups(groups)
                .with_bias(false)
                .with_initializer(Initializer::KaimingNormal {
                    gain: std::f64::consts::SQRT_2,
                    fan_out_only: true,
                })
                .init(device),
            bn: bn(c_out),
            relu6,
        }
    }

    /// `[B, C_in, H, W] -> [B, C_out, H/s, W/s]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        relu6_if(self.bn.forward(self.conv.forward(x)), self.relu6)
    }
}

/// ReLU6 (`clamp(0, 6)`) where `on`, else `y` itself.
pub(crate) fn relu6_if(y: Tensor<4>, on: bool) -> Tensor<4> {
    if on {
        y.clamp(0.0, 6.0)
    } else {
        y
    }
}

/// An inverted residual's data flow, for MobileNetV2 and its folded copy: `expand` (where
/// present), `dw` and `project` (each run by `forward`) on `x`, plus `x` where `residual`.
pub(crate) fn inverted_residual<L>(
    x: Tensor<4>,
    residual: bool,
    [expand, dw, project]: [Option<&L>; 3],
    forward: impl Fn(&L, Tensor<4>) -> Tensor<4>,
) -> Tensor<4> {
    let mut y = x.clone();
    for layer in [expand, dw, project].into_iter().flatten() {
        y = forward(layer, y);
    }
    if residual {
        y + x
    } else {
        y
    }
}

/// torchvision's `InvertedResidual`.
#[derive(Module, Debug)]
pub struct InvertedResidual {
    /// 1x1 expansion to `t·C_in` channels (absent where t = 1).
    pub expand: Option<ConvBn>,
    /// 3x3 depthwise convolution (strided).
    pub dw: ConvBn,
    /// 1x1 linear projection.
    pub project: ConvBn,
    /// Residual connection (stride 1 and `C_in == C_out`).
    pub residual: bool,
}

impl InvertedResidual {
    /// `[B, C_in, H, W] -> [B, C_out, H/s, W/s]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let layers = [self.expand.as_ref(), Some(&self.dw), Some(&self.project)];
        inverted_residual(x, self.residual, layers, ConvBn::forward)
    }
}

/// MobileNetV2 without its classifier.
#[derive(Module, Debug)]
pub struct MobileNetV2 {
    /// `features.0`: 3x3/2 convolution to 32 channels, BatchNorm, ReLU6.
    pub stem: ConvBn,
    /// `features.1` … `features.17`.
    pub blocks: Vec<InvertedResidual>,
    /// `features.18`: 1x1 convolution to 1280 channels, BatchNorm, ReLU6.
    pub last: ConvBn,
}

/// Builds torchvision's MobileNetV2 at `width_multiplier` (1.0 = the ImageNet network) with its
/// initialisation (Kaiming-normal fan-out convolutions, BatchNorm γ = 1, β = 0).
pub fn init(
    width_multiplier: f64,
    bn_eps: f64,
    bn_momentum: f64,
    device: &Device,
) -> Result<MobileNetV2, ModelError> {
    if !(width_multiplier.is_finite() && width_multiplier > 0.0) {
        return Err(ModelError::Config(format!(
            "width_multiplier must be finite and > 0, got {width_multiplier}"
        )));
    }
    let bn = |c: usize| {
        BatchNormConfig::new(c)
            .with_epsilon(bn_eps)
            .with_momentum(bn_momentum)
            .init(device)
    };
    let mut c_in = make_divisible(32.0 * width_multiplier, 8);
    let stem = ConvBn::new(3, c_in, 3, 2, 1, true, &bn, device);
    let mut blocks = Vec::new();
    for (t, c, n, s) in INVERTED_RESIDUAL_SETTING {
        let c_out = make_divisible(c as f64 * width_multiplier, 8);
        for i in 0..n {
            let stride = if i == 0 { s } else { 1 };
            let hidden = ((c_in * t) as f64).round() as usize;
            let expand = (t != 1).then(|| ConvBn::new(c_in, hidden, 1, 1, 1, true, &bn, device));
            blocks.push(InvertedResidual {
                expand,
                dw: ConvBn::new(hidden, hidden, 3, stride, hidden, true, &bn, device),
                project: ConvBn::new(hidden, c_out, 1, 1, 1, false, &bn, device),
                residual: stride == 1 && c_in == c_out,
            });
            c_in = c_out;
        }
    }
    let last = ConvBn::new(
        c_in,
        last_channels(width_multiplier),
        1,
        1,
        1,
        true,
        &bn,
        device,
    );
    Ok(MobileNetV2 { stem, blocks, last })
}

impl MobileNetV2 {
    /// Last feature map: `[B, 3, H, W] -> [B, 1280, ~H/32, ~W/32]`.
    pub fn features(&self, images: Tensor<4>) -> Tensor<4> {
        let mut x = self.stem.forward(images); // [B, 32, H/2, W/2]
        for b in &self.blocks {
            x = b.forward(x);
        }
        self.last.forward(x) // [B, 1280, H/32, W/32]
    }

    /// Channels of the last feature map.
    pub fn embedding_dim(&self) -> usize {
        self.last.bn.gamma.shape().dims::<1>()[0]
    }

    /// The network with its stem and first `stages` resolution stages ([`STAGE_BLOCKS`]; 5 also
    /// freezes the last 1x1 convolution) frozen: BatchNorm in evaluation mode, no gradients.
    pub fn freeze_stages(mut self, stages: usize) -> Self {
        if stages == 0 {
            return self;
        }
        self.stem = self.stem.freeze();
        let upto = STAGE_BLOCKS[stages.min(5) - 1].end;
        self.blocks = self
            .blocks
            .into_iter()
            .enumerate()
            .map(|(i, b)| if i < upto { b.freeze() } else { b })
            .collect();
        if stages >= 5 {
            self.last = self.last.freeze();
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// torchvision's published count: 3,504,872 parameters with the 1000-class classifier
    /// (1280·1000 + 1000 = 1,281,000 of them), so 2,223,872 in the features; burn's
    /// `num_params` also counts the BatchNorm running mean and variance, 34,112 values in
    /// torchvision's features (2 × 17,056 BatchNorm channels, read off torchvision).
    #[test]
    fn parameter_count_is_torchvisions() {
        let device = Device::flex();
        let net = init(1.0, 1e-5, 0.1, &device).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(net.num_params(), 3_504_872 - 1_281_000 + 34_112);
        assert_eq!(net.blocks.len(), 17);
        assert_eq!(net.embedding_dim(), 1280);
        let x = Tensor::<4>::zeros([1, 3, 90, 160], &device);
        assert_eq!(net.features(x).dims(), [1, 1280, 3, 5]);
    }

    #[test]
    fn make_divisible_matches_torchvision() {
        // torchvision: _make_divisible(32 * 0.5, 8) = 16, (24*0.75) = 24 (18 -> 16 < 16.2 -> 24),
        // (1280 * 1.0) = 1280, (96 * 1.4) = 136 (134.4 -> 136).
        assert_eq!(make_divisible(16.0, 8), 16);
        assert_eq!(make_divisible(18.0, 8), 24);
        assert_eq!(make_divisible(1280.0, 8), 1280);
        assert_eq!(make_divisible(134.4, 8), 136);
    }
}
