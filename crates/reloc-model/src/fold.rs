//! Inference networks with every BatchNorm folded into the convolution before it.
//!
//! In evaluation mode a BatchNorm is a per-channel affine map, so a convolution followed by
//! one is a single convolution with a bias ([`fold_conv_bn`]). The folded networks compute
//! the evaluation-mode function of the ResNet or MobileNetV2 they come from (to rounding)
//! without a normalisation pass per layer; the flex backend writes the bias before its GEMMs
//! accumulate, so the bias costs no pass either. They cannot train (there is no BatchNorm left
//! to train) and are never saved: build one from the trained or imported network when it is
//! loaded for inference ([`crate::Backbone::fold_batchnorm`],
//! [`crate::RelativePoseModel::fold_batchnorm`]).

use burn::module::{Module, Param};
use burn::nn::conv::Conv2d;
use burn::nn::pool::MaxPool2d;
use burn::nn::{BatchNorm, Relu};
use burn::tensor::Tensor;

use crate::mobilenet::{inverted_residual, relu6_if, ConvBn, InvertedResidual, MobileNetV2};
use crate::resnet::{ResBlock, ResNet};

/// `conv` followed by `bn` in evaluation mode as one convolution with a bias:
/// `W' = W·s`, `b' = (b − μ)·s + β`, with `s = γ / √(σ² + ε)` per output channel (γ, β the
/// BatchNorm's affine parameters, μ, σ² its running statistics, `b` the convolution's bias or
/// 0). The result holds plain (non-autodiff) tensors that need no gradient.
pub fn fold_conv_bn(conv: &Conv2d, bn: &BatchNorm) -> Conv2d {
    let conv = conv.valid();
    let bn = bn.valid();
    let scale = bn.gamma.val() / bn.running_var.value().add_scalar(bn.epsilon).sqrt(); // [C]
    let c = scale.dims()[0];
    let weight = conv.weight.val() * scale.clone().reshape([c, 1, 1, 1]); // [C, C_in/g, kh, kw]
    let shifted = match &conv.bias {
        Some(b) => b.val() - bn.running_mean.value(),
        None => bn.running_mean.value().neg(),
    }; // [C]
    let bias = shifted * scale + bn.beta.val(); // [C]
    Conv2d {
        weight: Param::from_tensor(weight).set_require_grad(false),
        bias: Some(Param::from_tensor(bias).set_require_grad(false)),
        stride: conv.stride,
        kernel_size: conv.kernel_size,
        dilation: conv.dilation,
        groups: conv.groups,
        padding: conv.padding.clone(),
    }
}

/// A [`ResBlock`] with its BatchNorms folded in.
#[derive(Module, Debug)]
pub struct FoldedResBlock {
    /// `conv1` + `bn1`.
    pub conv1: Conv2d,
    /// `conv2` + `bn2`.
    pub conv2: Conv2d,
    /// `conv3` + `bn3` (Bottleneck only).
    pub conv3: Option<Conv2d>,
    /// The projection shortcut's convolution + BatchNorm.
    pub downsample: Option<Conv2d>,
    /// ReLU (stateless).
    pub relu: Relu,
}

impl FoldedResBlock {
    fn new(b: &ResBlock) -> Self {
        Self {
            conv1: fold_conv_bn(&b.conv1, &b.bn1),
            conv2: fold_conv_bn(&b.conv2, &b.bn2),
            conv3: match (&b.conv3, &b.bn3) {
                (Some(c), Some(bn)) => Some(fold_conv_bn(c, bn)),
                _ => None,
            },
            downsample: b.downsample.as_ref().map(|d| fold_conv_bn(&d.conv, &d.bn)),
            relu: Relu::new(),
        }
    }

    /// [`ResBlock::forward`] in evaluation mode: `[B, C_in, H, W] -> [B, C_out, H/s, W/s]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let identity = match &self.downsample {
            Some(ds) => ds.forward(x.clone()),
            None => x.clone(),
        };
        let out = self.relu.forward(self.conv1.forward(x));
        let mut out = self.conv2.forward(out);
        if let Some(conv3) = &self.conv3 {
            out = conv3.forward(self.relu.forward(out));
        }
        self.relu.forward(out + identity)
    }
}

/// A [`ResNet`] with its BatchNorms folded in.
#[derive(Module, Debug)]
pub struct FoldedResNet {
    /// The stem convolution + BatchNorm.
    pub conv1: Conv2d,
    /// Stem ReLU.
    pub relu: Relu,
    /// 3x3/2 max pool.
    pub maxpool: MaxPool2d,
    /// `layer1` to `layer4`, in order.
    pub blocks: Vec<FoldedResBlock>,
}

impl FoldedResNet {
    /// The folded evaluation-mode network of `net`.
    pub fn new(net: &ResNet) -> Self {
        let stages = [&net.layer1, &net.layer2, &net.layer3, &net.layer4];
        Self {
            conv1: fold_conv_bn(&net.conv1, &net.bn1),
            relu: Relu::new(),
            maxpool: net.maxpool.clone(),
            blocks: stages
                .into_iter()
                .flatten()
                .map(FoldedResBlock::new)
                .collect(),
        }
    }

    /// [`ResNet::features`] in evaluation mode: `[B, 3, H, W] -> [B, C, ~H/32, ~W/32]`.
    pub fn features(&self, images: Tensor<4>) -> Tensor<4> {
        let x = self.relu.forward(self.conv1.forward(images)); // [B, c0, H/2, W/2]
        let mut x = self.maxpool.forward(x); // [B, c0, H/4, W/4]
        for block in &self.blocks {
            x = block.forward(x);
        }
        x // [B, C, H/32, W/32]
    }

    /// Channels of the last feature map.
    pub fn embedding_dim(&self) -> usize {
        self.blocks
            .last()
            .map(|b| {
                b.conv3
                    .as_ref()
                    .unwrap_or(&b.conv2)
                    .weight
                    .shape()
                    .dims::<4>()[0]
            })
            .unwrap_or(0)
    }
}

/// A [`ConvBn`] with its BatchNorm folded in.
#[derive(Module, Debug)]
pub struct FoldedConv {
    /// The convolution + BatchNorm.
    pub conv: Conv2d,
    /// Whether ReLU6 follows.
    pub relu6: bool,
}

impl FoldedConv {
    fn new(c: &ConvBn) -> Self {
        Self {
            conv: fold_conv_bn(&c.conv, &c.bn),
            relu6: c.relu6,
        }
    }

    /// [`ConvBn::forward`] in evaluation mode.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        relu6_if(self.conv.forward(x), self.relu6)
    }
}

/// An [`InvertedResidual`] with its BatchNorms folded in.
#[derive(Module, Debug)]
pub struct FoldedInvertedResidual {
    /// 1x1 expansion (absent where t = 1).
    pub expand: Option<FoldedConv>,
    /// 3x3 depthwise convolution.
    pub dw: FoldedConv,
    /// 1x1 linear projection.
    pub project: FoldedConv,
    /// Residual connection.
    pub residual: bool,
}

impl FoldedInvertedResidual {
    fn new(b: &InvertedResidual) -> Self {
        Self {
            expand: b.expand.as_ref().map(FoldedConv::new),
            dw: FoldedConv::new(&b.dw),
            project: FoldedConv::new(&b.project),
            residual: b.residual,
        }
    }

    /// [`InvertedResidual::forward`] in evaluation mode.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let layers = [self.expand.as_ref(), Some(&self.dw), Some(&self.project)];
        inverted_residual(x, self.residual, layers, FoldedConv::forward)
    }
}

/// A [`MobileNetV2`] with its BatchNorms folded in.
#[derive(Module, Debug)]
pub struct FoldedMobileNetV2 {
    /// `features.0`.
    pub stem: FoldedConv,
    /// `features.1` to `features.17`.
    pub blocks: Vec<FoldedInvertedResidual>,
    /// `features.18`.
    pub last: FoldedConv,
}

impl FoldedMobileNetV2 {
    /// The folded evaluation-mode network of `net`.
    pub fn new(net: &MobileNetV2) -> Self {
        Self {
            stem: FoldedConv::new(&net.stem),
            blocks: net.blocks.iter().map(FoldedInvertedResidual::new).collect(),
            last: FoldedConv::new(&net.last),
        }
    }

    /// [`MobileNetV2::features`] in evaluation mode: `[B, 3, H, W] -> [B, 1280, ~H/32, ~W/32]`.
    pub fn features(&self, images: Tensor<4>) -> Tensor<4> {
        let mut x = self.stem.forward(images);
        for b in &self.blocks {
            x = b.forward(x);
        }
        self.last.forward(x)
    }

    /// Channels of the last feature map.
    pub fn embedding_dim(&self) -> usize {
        self.last.conv.weight.shape().dims::<4>()[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::conv::Conv2dConfig;
    use burn::nn::BatchNormConfig;
    use burn::tensor::{Device, TensorData};

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap_or_default()
    }

    /// One output channel worked by hand: a 1x1 convolution with weight 2 and bias 1 after
    /// which BatchNorm has γ = 3, β = 0.5, μ = 4, σ² = 0.25 − ε (so √(σ² + ε) = 0.5):
    /// s = 3 / 0.5 = 6, W' = 2·6 = 12, b' = (1 − 4)·6 + 0.5 = −17.5. On the input 1.5 the
    /// convolution gives 2·1.5 + 1 = 4 and BatchNorm (4 − 4)·6 + 0.5 = 0.5; the folded
    /// convolution 12·1.5 − 17.5 = 0.5. Tolerance 1e-4 (f32).
    #[test]
    fn folding_one_channel_by_hand() {
        let device = Device::flex();
        let mut conv = Conv2dConfig::new([1, 1], [1, 1]).init(&device);
        conv.weight = Param::from_tensor(Tensor::from_data(
            TensorData::new(vec![2.0f32], [1, 1, 1, 1]),
            &device,
        ));
        conv.bias = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(vec![1.0f32], [1]),
            &device,
        )));
        let eps = 1e-5;
        let mut bn = BatchNormConfig::new(1).with_epsilon(eps).init(&device);
        let one = |v: f32| Tensor::<1>::from_data(TensorData::new(vec![v], [1]), &device);
        bn.gamma = Param::from_tensor(one(3.0));
        bn.beta = Param::from_tensor(one(0.5));
        bn.running_mean = burn::module::RunningState::new(one(4.0));
        bn.running_var = burn::module::RunningState::new(one(0.25 - eps as f32));
        let folded = fold_conv_bn(&conv, &bn);
        let w = values(folded.weight.val());
        let b = values(
            folded
                .bias
                .as_ref()
                .map(|b| b.val())
                .unwrap_or_else(|| one(f32::NAN)),
        );
        assert!((w[0] - 12.0).abs() < 1e-4, "W' = {}", w[0]);
        assert!((b[0] + 17.5).abs() < 1e-4, "b' = {}", b[0]);
        let x = Tensor::<4>::from_data(TensorData::new(vec![1.5f32], [1, 1, 1, 1]), &device);
        let y = values(folded.forward(x.clone()))[0];
        let y_ref = values(bn.valid().forward(conv.forward(x)))[0];
        assert!(
            (y - 0.5).abs() < 1e-4 && (y_ref - 0.5).abs() < 1e-4,
            "{y} vs {y_ref}"
        );
    }
}
