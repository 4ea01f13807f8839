//! ResNet and MobileNetV2 backbones, GeM pooling, the Relative Pose Regression Transformer and the MLP
//! baseline of Ng et al., "Reassessing the Limitations of CNN Methods for Camera Pose
//! Regression" (Sec. 3.3 and the supplementary "Detailed architecture").
//!
//! Everything is backend-agnostic burn 0.22 code: modules are built on a
//! [`burn::tensor::Device`] (`Device::flex()` for the default pure-Rust CPU backend,
//! `Device::cuda(0)` / `Device::wgpu(..)` with the `cuda` / `wgpu` features, and
//! `device.autodiff()` for training).

//!
//! ```no_run
//! use burn::tensor::{Device, Distribution, Tensor};
//! use reloc_model::{import, ModelConfig};
//!
//! # fn main() -> Result<(), reloc_model::ModelError> {
//! let device = Device::flex();
//! let mut model = ModelConfig::paper().init(&device)?;
//! import::load_torchvision_backbone(&mut model.backbone, "resnet34-b627a593.pth")?;
//! let query = Tensor::<4>::random([2, 3, 180, 240], Distribution::Default, &device);
//! let nn = Tensor::<4>::random([2, 3, 180, 240], Distribution::Default, &device);
//! let (t, q) = model.forward(
//!     reloc_model::imagenet_normalize(query),
//!     reloc_model::imagenet_normalize(nn),
//! ); // [2, 3], [2, 4]
//! # let _ = (t, q);
//! # Ok(())
//! # }
//! ```
//!
//! Training vs. inference follows burn: BatchNorm uses batch statistics and dropout is active
//! only for modules on an autodiff device (`device.autodiff()`) in training mode; use
//! `model.valid()` (or a plain device) for evaluation, and [`eval_mode_training`] for the
//! paper's "evaluation mode" while still training.

pub mod backbone;
pub mod correlation;
pub mod correspondence;
pub mod fold;
pub mod import;
pub mod mlp;
pub mod mobilenet;
pub mod model;
pub mod normalize;
pub mod optim;
pub mod pooling;
pub mod resnet;
pub mod rpr;
pub mod weights;
pub mod xfeat;

pub use backbone::{
    global_avg_pool, Arch, Backbone, BackboneConfig, BlockKind, Downsample, Freeze, ResBlock,
    ResNet,
};
pub use correlation::{CorrelationConfig, CorrelationHead};
pub use fold::{fold_conv_bn, FoldedMobileNetV2, FoldedResNet};
pub use import::{load_torchvision, ImportReport};
pub use mlp::{MlpHead, MlpHeadConfig};
pub use mobilenet::MobileNetV2;
pub use model::{
    eval_mode_training, HeadConfig, ModelConfig, PoseHead, RelativePoseModel, TokenConfig,
    TokenProjection,
};
pub use normalize::{imagenet_denormalize, imagenet_normalize, IMAGENET_MEAN, IMAGENET_STD};
pub use pooling::{gem, l2_normalize, Gem, GemConfig};
pub use rpr::{PreProcessing, Regressor, RprConfig, RprTransformer};

/// Errors of model construction and weight import.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// An invalid configuration.
    #[error("invalid model config: {0}")]
    Config(String),
    /// Weight import failed.
    #[error("weight import from {path}: {message}")]
    Import {
        /// The weights file.
        path: String,
        /// What went wrong.
        message: String,
    },
}
