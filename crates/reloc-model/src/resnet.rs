//! torchvision's ResNet (18/34/50) without its classifier: its residual blocks, the stem and
//! four stages, the features and the freezing of stages. Built from a
//! [`crate::BackboneConfig`]; folded for inference in [`crate::fold`].

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::MaxPool2d;
use burn::nn::{BatchNorm, Initializer, PaddingConfig2d, Relu};
use burn::tensor::{Device, Tensor};

use crate::pooling::global_avg_pool;

/// The residual block type of a ResNet depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BlockKind {
    /// Two 3x3 convolutions (ResNet-18/34), expansion 1.
    Basic,
    /// 1x1 → 3x3 (strided, torchvision "v1.5") → 1x1 convolutions (ResNet-50), expansion 4.
    Bottleneck,
}

impl BlockKind {
    /// Output channels of a block relative to its `planes`.
    pub fn expansion(self) -> usize {
        match self {
            BlockKind::Basic => 1,
            BlockKind::Bottleneck => 4,
        }
    }
}

/// Bias-free convolution with torchvision's `kaiming_normal_(mode="fan_out", relu)` init.
pub(crate) fn conv(
    c_in: usize,
    c_out: usize,
    kernel: usize,
    stride: usize,
    padding: usize,
    device: &Device,
) -> Conv2d {
    Conv2dConfig::new([c_in, c_out], [kernel, kernel])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(
            padding, padding, padding, padding,
        ))
        .with_bias(false)
        .with_initializer(Initializer::KaimingNormal {
            gain: std::f64::consts::SQRT_2,
            fan_out_only: true,
        })
        .init(device)
}

/// Projection shortcut: 1x1 strided convolution + BatchNorm (torchvision `downsample.0/1`).
#[derive(Module, Debug)]
pub struct Downsample {
    /// torchvision `downsample.0`.
    pub conv: Conv2d,
    /// torchvision `downsample.1`.
    pub bn: BatchNorm,
}

/// One residual block: a torchvision `BasicBlock` (no `conv3`/`bn3`) or `Bottleneck`.
///
/// A single struct for both keeps state-dict paths identical to torchvision's
/// (`layerN.i.conv1.weight`, ...) without enum-variant path segments.
#[derive(Module, Debug)]
pub struct ResBlock {
    /// 3x3 (strided) for Basic, 1x1 for Bottleneck.
    pub conv1: Conv2d,
    /// BatchNorm after `conv1`.
    pub bn1: BatchNorm,
    /// 3x3; strided in a Bottleneck.
    pub conv2: Conv2d,
    /// BatchNorm after `conv2`.
    pub bn2: BatchNorm,
    /// 1x1 expansion (Bottleneck only).
    pub conv3: Option<Conv2d>,
    /// BatchNorm after `conv3` (Bottleneck only).
    pub bn3: Option<BatchNorm>,
    /// Projection shortcut where the stride or channel count changes.
    pub downsample: Option<Downsample>,
    /// ReLU (stateless).
    pub relu: Relu,
}

impl ResBlock {
    pub(crate) fn new(
        kind: BlockKind,
        in_ch: usize,
        planes: usize,
        stride: usize,
        bn: &impl Fn(usize) -> BatchNorm,
        device: &Device,
    ) -> Self {
        let out_ch = planes * kind.expansion();
        let downsample = (stride != 1 || in_ch != out_ch).then(|| Downsample {
            conv: conv(in_ch, out_ch, 1, stride, 0, device),
            bn: bn(out_ch),
        });
        match kind {
            BlockKind::Basic => Self {
                conv1: conv(in_ch, planes, 3, stride, 1, device),
                bn1: bn(planes),
                conv2: conv(planes, planes, 3, 1, 1, device),
                bn2: bn(planes),
                conv3: None,
                bn3: None,
                downsample,
                relu: Relu::new(),
            },
            BlockKind::Bottleneck => Self {
                conv1: conv(in_ch, planes, 1, 1, 0, device),
                bn1: bn(planes),
                conv2: conv(planes, planes, 3, stride, 1, device),
                bn2: bn(planes),
                conv3: Some(conv(planes, out_ch, 1, 1, 0, device)),
                bn3: Some(bn(out_ch)),
                downsample,
                relu: Relu::new(),
            },
        }
    }

    /// `[B, C_in, H, W] -> [B, C_out, H/stride, W/stride]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let identity = match &self.downsample {
            Some(ds) => ds.bn.forward(ds.conv.forward(x.clone())),
            None => x.clone(),
        };
        let out = self.relu.forward(self.bn1.forward(self.conv1.forward(x)));
        let mut out = self.bn2.forward(self.conv2.forward(out));
        if let (Some(conv3), Some(bn3)) = (&self.conv3, &self.bn3) {
            out = bn3.forward(conv3.forward(self.relu.forward(out)));
        }
        self.relu.forward(out + identity)
    }
}

/// torchvision ResNet without its classifier (`fc`): stem, four stages, global average pool.
#[derive(Module, Debug)]
pub struct ResNet {
    /// 7x7/2 stem convolution.
    pub conv1: Conv2d,
    /// Stem BatchNorm.
    pub bn1: BatchNorm,
    /// Stem ReLU.
    pub relu: Relu,
    /// 3x3/2 max pool (padding 1).
    pub maxpool: MaxPool2d,
    /// Stage 1 (stride 1).
    pub layer1: Vec<ResBlock>,
    /// Stage 2 (stride 2).
    pub layer2: Vec<ResBlock>,
    /// Stage 3 (stride 2).
    pub layer3: Vec<ResBlock>,
    /// Stage 4 (stride 2).
    pub layer4: Vec<ResBlock>,
}

impl ResNet {
    /// Last feature map: `[B, 3, H, W] -> [B, C, ~H/32, ~W/32]`.
    pub fn features(&self, images: Tensor<4>) -> Tensor<4> {
        let x = self.conv1.forward(images); // [B, c0, H/2, W/2]
        let x = self.relu.forward(self.bn1.forward(x));
        let mut x = self.maxpool.forward(x); // [B, c0, H/4, W/4]
        for block in self
            .layer1
            .iter()
            .chain(&self.layer2)
            .chain(&self.layer3)
            .chain(&self.layer4)
        {
            x = block.forward(x);
        }
        x // [B, C, H/32, W/32]
    }

    /// Global-average-pooled embedding: `[B, 3, H, W] -> [B, C]`.
    pub fn forward(&self, images: Tensor<4>) -> Tensor<2> {
        global_avg_pool(self.features(images))
    }

    /// Channels of the embedding (`layer4` output channels).
    pub fn embedding_dim(&self) -> usize {
        self.layer4
            .last()
            .map(|b| match (&b.bn3, &b.bn2) {
                (Some(bn3), _) => bn3.gamma.shape().dims::<1>()[0],
                (None, bn2) => bn2.gamma.shape().dims::<1>()[0],
            })
            .unwrap_or(0)
    }
}

impl ResNet {
    /// The network with its stem and `layer1`..`layerK` frozen (K ≥ 4: all of it).
    pub fn freeze_stages(mut self, stages: usize) -> Self {
        if stages == 0 {
            return self;
        }
        self.conv1 = self.conv1.freeze();
        self.bn1 = self.bn1.freeze();
        let f = |v: Vec<ResBlock>| v.into_iter().map(Module::freeze).collect();
        self.layer1 = f(self.layer1);
        if stages >= 2 {
            self.layer2 = f(self.layer2);
        }
        if stages >= 3 {
            self.layer3 = f(self.layer3);
        }
        if stages >= 4 {
            self.layer4 = f(self.layer4);
        }
        self
    }
}
