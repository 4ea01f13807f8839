//! ResNet-18/34/50 and MobileNetV2 backbones in the torchvision layout, with a width
//! multiplier, behind one [`Backbone`] module.
//!
//! Module field names follow torchvision exactly (`conv1`, `bn1`, `layer1.0.conv1`, ...), so a
//! torchvision state dict maps onto this module with a single rename: torchvision's
//! `downsample.0.*` / `downsample.1.*` (an `nn.Sequential`) become `downsample.conv.*` /
//! `downsample.bn.*` here (see [`crate::import`]).

use burn::module::Module;
use burn::nn::pool::MaxPool2dConfig;
use burn::nn::{BatchNormConfig, PaddingConfig2d, Relu};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

pub use crate::pooling::global_avg_pool;
use crate::resnet::conv;
pub use crate::resnet::{BlockKind, Downsample, ResBlock, ResNet};
use crate::ModelError;

/// Configuration of a torchvision-style ResNet backbone.
///
/// `depth` selects the topology: 18 and 34 use `BasicBlock` (expansion 1, blocks
/// `[2,2,2,2]` / `[3,4,6,3]`), 50 uses `Bottleneck` (expansion 4, blocks `[3,4,6,3]`).
/// `width_multiplier` scales every channel count: stage widths are
/// `round(64·2^i·width_multiplier)` (at least 1), so `1.0` is the torchvision network and
/// `0.25` gives 16/32/64/128 channels (a 128-d embedding for ResNet-18/34).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackboneConfig {
    /// The network family (default `resnet`; configs from before MobileNetV2 have no field).
    #[serde(default)]
    pub arch: Arch,
    /// ResNet depth: 18, 34 or 50 (ignored for MobileNetV2).
    pub depth: u32,
    /// Channel multiplier; 1.0 is the torchvision network (and the only width that can load
    /// ImageNet weights).
    #[serde(default = "one")]
    pub width_multiplier: f64,
    /// Overrides the blocks per stage of `depth` (keeping its block type), e.g. `[1, 1, 1, 1]`
    /// for tiny test models; `None` for the standard network.
    #[serde(default)]
    pub blocks: Option<[usize; 4]>,
    /// BatchNorm epsilon (torchvision: 1e-5).
    #[serde(default = "bn_eps")]
    pub bn_eps: f64,
    /// BatchNorm running-statistics momentum (torchvision/PyTorch: 0.1).
    #[serde(default = "bn_momentum")]
    pub bn_momentum: f64,
}

fn one() -> f64 {
    1.0
}
fn bn_eps() -> f64 {
    1e-5
}
fn bn_momentum() -> f64 {
    0.1
}

/// The network family of a backbone.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Arch {
    /// torchvision ResNet (`depth` 18, 34, 50).
    #[default]
    Resnet,
    /// torchvision MobileNetV2 (`mobilenet_v2`).
    MobilenetV2,
    /// XFeat's network (`xfeat`, [`crate::xfeat`]): its dense 64-d descriptor map at 1/8 of
    /// the input, for the correspondence head ([`crate::correspondence`]). Loads `xfeat.pt`.
    Xfeat,
}

impl BackboneConfig {
    /// ResNet of the given depth at full torchvision width.
    pub fn resnet(depth: u32) -> Self {
        Self {
            arch: Arch::Resnet,
            depth,
            width_multiplier: 1.0,
            blocks: None,
            bn_eps: bn_eps(),
            bn_momentum: bn_momentum(),
        }
    }

    /// torchvision's MobileNetV2 at full width (1280-d last feature map): the ImageNet network
    /// of `../shared/weights`.
    pub fn mobilenet_v2() -> Self {
        Self {
            arch: Arch::MobilenetV2,
            ..Self::resnet(0)
        }
    }

    /// XFeat's network (the file `xfeat.pt`): dense 64-d descriptors at 1/8 of the input.
    pub fn xfeat() -> Self {
        Self {
            arch: Arch::Xfeat,
            ..Self::resnet(0)
        }
    }

    /// The torchvision model name of this backbone (`resnet34`, `mobilenet_v2`), the name of
    /// its ImageNet weights.
    pub fn torchvision_name(&self) -> String {
        match self.arch {
            Arch::Resnet => format!("resnet{}", self.depth),
            Arch::MobilenetV2 => "mobilenet_v2".into(),
            Arch::Xfeat => "xfeat".into(),
        }
    }

    /// The paper's backbone: ResNet-34, full width (512-d embedding).
    pub fn paper() -> Self {
        Self::resnet(34)
    }

    /// Small CPU backbone: ResNet-18 at width 0.25 (16/32/64/128 channels, 128-d embedding).
    pub fn cpu() -> Self {
        Self::resnet(18).with_width(0.25)
    }

    /// Same config with another width multiplier.
    pub fn with_width(mut self, width_multiplier: f64) -> Self {
        self.width_multiplier = width_multiplier;
        self
    }

    /// Same config with other blocks per stage (see [`BackboneConfig::blocks`]).
    pub fn with_blocks(mut self, blocks: [usize; 4]) -> Self {
        self.blocks = Some(blocks);
        self
    }

    /// Blocks per stage and block type for this depth (and `blocks` override).
    pub fn layout(&self) -> Result<([usize; 4], BlockKind), ModelError> {
        let (blocks, kind) = self.standard_layout()?;
        match self.blocks {
            Some(b) if b.contains(&0) => Err(ModelError::Config(format!(
                "every stage needs at least one block, got {b:?}"
            ))),
            Some(b) => Ok((b, kind)),
            None => Ok((blocks, kind)),
        }
    }

    fn standard_layout(&self) -> Result<([usize; 4], BlockKind), ModelError> {
        match self.depth {
            18 => Ok(([2, 2, 2, 2], BlockKind::Basic)),
            34 => Ok(([3, 4, 6, 3], BlockKind::Basic)),
            50 => Ok(([3, 4, 6, 3], BlockKind::Bottleneck)),
            d => Err(ModelError::Config(format!(
                "unsupported ResNet depth {d} (expected 18, 34 or 50)"
            ))),
        }
    }

    /// Channel count after scaling by the width multiplier (at least 1).
    fn scaled(&self, channels: usize) -> usize {
        ((channels as f64 * self.width_multiplier).round() as usize).max(1)
    }

    /// Stem width (`conv1` output channels): 64 at width 1.
    pub fn stem_channels(&self) -> usize {
        self.scaled(64)
    }

    /// `planes` of the four stages: 64/128/256/512 at width 1.
    pub fn stage_planes(&self) -> [usize; 4] {
        [64, 128, 256, 512].map(|c| self.scaled(c))
    }

    /// Embedding size after global average pooling (channels of `layer4`): 512 for
    /// ResNet-18/34 and 2048 for ResNet-50 at width 1.
    pub fn embedding_dim(&self) -> Result<usize, ModelError> {
        match self.arch {
            Arch::MobilenetV2 => return Ok(crate::mobilenet::last_channels(self.width_multiplier)),
            Arch::Xfeat => return Ok(crate::xfeat::DESCRIPTOR_DIM),
            Arch::Resnet => {}
        }
        let (_, kind) = self.layout()?;
        Ok(self.stage_planes()[3] * kind.expansion())
    }

    fn validate(&self) -> Result<(), ModelError> {
        self.layout()?;
        if !(self.width_multiplier.is_finite() && self.width_multiplier > 0.0) {
            return Err(ModelError::Config(format!(
                "width_multiplier must be finite and > 0, got {}",
                self.width_multiplier
            )));
        }
        Ok(())
    }

    /// Builds the backbone of either family on `device` (see [`BackboneConfig::init`] and
    /// [`crate::mobilenet::init`]).
    pub fn build(&self, device: &Device) -> Result<Backbone, ModelError> {
        Ok(match self.arch {
            Arch::Resnet => Backbone::Resnet(self.init(device)?),
            Arch::MobilenetV2 => Backbone::MobilenetV2(crate::mobilenet::init(
                self.width_multiplier,
                self.bn_eps,
                self.bn_momentum,
                device,
            )?),
            Arch::Xfeat => Backbone::Xfeat(crate::xfeat::XFeatModel::new(device)),
        })
    }

    /// Builds the ResNet on `device` with torchvision's initialisation (Kaiming-normal,
    /// fan-out, for convolutions; BatchNorm γ = 1, β = 0). An error for another family.
    pub fn init(&self, device: &Device) -> Result<ResNet, ModelError> {
        if self.arch != Arch::Resnet {
            return Err(ModelError::Config(format!(
                "{} is not a ResNet (use BackboneConfig::build)",
                self.torchvision_name()
            )));
        }
        self.validate()?;
        let (blocks, kind) = self.layout()?;
        let planes = self.stage_planes();
        let stem = self.stem_channels();
        let bn = |c: usize| {
            BatchNormConfig::new(c)
                .with_epsilon(self.bn_eps)
                .with_momentum(self.bn_momentum)
                .init(device)
        };

        let mut in_ch = stem;
        let mut make_stage = |stage: usize| -> Vec<ResBlock> {
            let stride = if stage == 0 { 1 } else { 2 };
            (0..blocks[stage])
                .map(|i| {
                    let s = if i == 0 { stride } else { 1 };
                    let block = ResBlock::new(kind, in_ch, planes[stage], s, &bn, device);
                    in_ch = planes[stage] * kind.expansion();
                    block
                })
                .collect()
        };
        let layer1 = make_stage(0);
        let layer2 = make_stage(1);
        let layer3 = make_stage(2);
        let layer4 = make_stage(3);

        Ok(ResNet {
            conv1: conv(3, stem, 7, 2, 3, device),
            bn1: bn(stem),
            relu: Relu::new(),
            maxpool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            layer1,
            layer2,
            layer3,
            layer4,
        })
    }
}

/// A backbone of either family: `features` gives the last feature map `[B, C, h, w]`.
// One per model: the size difference between the variants does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Backbone {
    /// torchvision ResNet.
    Resnet(ResNet),
    /// torchvision MobileNetV2.
    MobilenetV2(crate::mobilenet::MobileNetV2),
    /// A ResNet for inference only, its BatchNorms folded into its convolutions
    /// ([`Backbone::fold_batchnorm`]).
    ResnetFolded(crate::fold::FoldedResNet),
    /// A MobileNetV2 for inference only, its BatchNorms folded into its convolutions.
    MobilenetV2Folded(crate::fold::FoldedMobileNetV2),
    /// XFeat's network (folded or not: [`crate::xfeat::XFeatModel::fold_batchnorm`]).
    Xfeat(crate::xfeat::XFeatModel),
}

impl Backbone {
    /// Last feature map: `[B, 3, H, W] -> [B, C, ~H/32, ~W/32]`.
    pub fn features(&self, images: Tensor<4>) -> Tensor<4> {
        match self {
            Backbone::Resnet(r) => r.features(images),
            Backbone::MobilenetV2(m) => m.features(images),
            Backbone::ResnetFolded(r) => r.features(images),
            Backbone::MobilenetV2Folded(m) => m.features(images),
            Backbone::Xfeat(x) => xfeat_features(x, images),
        }
    }

    /// The evaluation-mode network with every BatchNorm folded into the convolution before it
    /// ([`crate::fold`]): the same features (to rounding) without a normalisation pass per
    /// layer. For inference only: a folded backbone has no BatchNorm to train, cannot load
    /// weights and is not meant to be saved. A folded backbone is returned as it is.
    pub fn fold_batchnorm(&self) -> Self {
        match self {
            Backbone::Resnet(r) => Backbone::ResnetFolded(crate::fold::FoldedResNet::new(r)),
            Backbone::MobilenetV2(m) => {
                Backbone::MobilenetV2Folded(crate::fold::FoldedMobileNetV2::new(m))
            }
            Backbone::Xfeat(x) if !x.is_folded() => Backbone::Xfeat(x.clone().fold_batchnorm()),
            folded => folded.clone(),
        }
    }

    /// Whether this is a folded inference network ([`Backbone::fold_batchnorm`]).
    pub fn is_folded(&self) -> bool {
        match self {
            Backbone::ResnetFolded(_) | Backbone::MobilenetV2Folded(_) => true,
            Backbone::Xfeat(x) => x.is_folded(),
            _ => false,
        }
    }

    /// Global-average-pooled embedding: `[B, 3, H, W] -> [B, C]`.
    pub fn forward(&self, images: Tensor<4>) -> Tensor<2> {
        global_avg_pool(self.features(images))
    }

    /// The ResNet, if this is one (not folded).
    pub fn as_resnet(&self) -> Option<&ResNet> {
        match self {
            Backbone::Resnet(r) => Some(r),
            _ => None,
        }
    }

    /// The MobileNetV2, if this is one (not folded).
    pub fn as_mobilenet(&self) -> Option<&crate::mobilenet::MobileNetV2> {
        match self {
            Backbone::MobilenetV2(m) => Some(m),
            _ => None,
        }
    }

    /// Channels of the last feature map.
    pub fn embedding_dim(&self) -> usize {
        match self {
            Backbone::Resnet(r) => r.embedding_dim(),
            Backbone::MobilenetV2(m) => m.embedding_dim(),
            Backbone::ResnetFolded(r) => r.embedding_dim(),
            Backbone::MobilenetV2Folded(m) => m.embedding_dim(),
            Backbone::Xfeat(_) => crate::xfeat::DESCRIPTOR_DIM,
        }
    }

    /// Freezes (BatchNorm in evaluation mode, no gradients) what `freeze` names; see
    /// [`Freeze`].
    pub fn apply_freeze(self, freeze: Freeze) -> Self {
        match freeze {
            Freeze::None => self,
            Freeze::All => self.freeze(),
            Freeze::Stages(k) => match self {
                Backbone::Resnet(r) => Backbone::Resnet(r.freeze_stages(k)),
                Backbone::MobilenetV2(m) => Backbone::MobilenetV2(m.freeze_stages(k)),
                folded => folded.freeze(),
            },
        }
    }
}

/// XFeat's L2-normalised dense descriptor map of ImageNet-normalised RGB images:
/// `[B, 3, H, W] -> [B, 64, H'/8, W'/8]`, the images turned grey as the reference does (the mean
/// of the channels in `[0, 1]`) and resized bilinearly to `H' x W'`, the nearest multiples of 32
/// (at least 32), that the network needs.
fn xfeat_features(net: &crate::xfeat::XFeatModel, images: Tensor<4>) -> Tensor<4> {
    use burn::tensor::module::interpolate;
    use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
    let [_, _, h, w] = images.dims();
    let grey = crate::normalize::imagenet_denormalize(images).mean_dim(1); // [B, 1, H, W]
    let m = crate::xfeat::INPUT_MULTIPLE_PX;
    let round = |v: usize| (((v + m / 2) / m) * m).max(m);
    let (h2, w2) = (round(h), round(w));
    let grey = if (h2, w2) == (h, w) {
        grey
    } else {
        interpolate(
            grey,
            InterpolateOptions::new(InterpolateMode::Bilinear)
                .with_align_corners(false)
                .with_output_size([h2, w2]),
        )
    };
    crate::xfeat::l2_normalize_channels(net.forward(grey).descriptors) // [B, 64, H'/8, W'/8]
}

/// Which backbone layers stay fixed during training (`--freeze-backbone all|none|K`).
///
/// Frozen layers keep their (ImageNet) weights and BatchNorm statistics: they run in evaluation
/// mode and get no gradients. `Stages(K)` freezes the stem and the first K resolution stages
/// (ResNet: `layer1`..`layerK`; MobileNetV2: the blocks up to stride 2, 4, 8, 16, 32, the
/// fifth with the last 1x1 convolution): `Stages(4)` of a ResNet or `Stages(5)` of a
/// MobileNetV2 is `All`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Freeze {
    /// Train everything (the paper: fine-tuned end to end).
    #[default]
    None,
    /// The whole backbone fixed.
    All,
    /// The stem and the first K stages fixed.
    Stages(usize),
}

impl Freeze {
    /// Parses `all`, `none` or a stage count.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "all" => Some(Self::All),
            "none" => Some(Self::None),
            n => n
                .parse()
                .ok()
                .map(|k: usize| if k == 0 { Self::None } else { Self::Stages(k) }),
        }
    }
}
