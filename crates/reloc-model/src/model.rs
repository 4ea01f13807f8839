//! The Pose Regression Module: backbone + relative-pose head, plus retrieval descriptors.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::backbone::{global_avg_pool, Backbone, BackboneConfig};
use crate::correlation::{CorrelationConfig, CorrelationHead};
use crate::correspondence::{CorrespondenceConfig, CorrespondenceHead, GEOMETRY_CHANNELS};
use crate::mlp::{MlpHead, MlpHeadConfig};
use crate::pooling::{l2_normalize, Gem, GemConfig};
use crate::rpr::{RprConfig, RprTransformer};
use crate::ModelError;

/// Which relative-pose head sits on the backbone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum HeadConfig {
    /// The Relative Pose Regression Transformer (the paper's model).
    Transformer(RprConfig),
    /// The MLP baseline of the ablation.
    Mlp(MlpHeadConfig),
    /// Beyond the paper: an MLP on the correlation volume of the two feature maps
    /// ([`CorrelationConfig`]); reads the backbone's map pooled to its own grid.
    Correlation(CorrelationConfig),
    /// Beyond the paper: the pose solved from soft correspondences of dense descriptors and
    /// the NN's metric depth ([`CorrespondenceConfig`]); reads the backbone's map (XFeat's)
    /// pooled to its grid and the NN's cell geometry.
    Correspondence(CorrespondenceConfig),
}

impl HeadConfig {
    /// Size of the embedding the head expects.
    pub fn embed_dim(&self) -> usize {
        match self {
            HeadConfig::Transformer(c) => c.embed_dim,
            HeadConfig::Mlp(c) => c.embed_dim,
            HeadConfig::Correlation(c) => c.embed_dim,
            HeadConfig::Correspondence(c) => c.embed_dim,
        }
    }

    /// Whether the head reads the NN's cell geometry (its depth): the correspondence head.
    pub fn needs_nn_geometry(&self) -> bool {
        matches!(self, HeadConfig::Correspondence(_))
    }

    /// Builds the head on `device`.
    pub fn init(&self, device: &Device) -> Result<PoseHead, ModelError> {
        Ok(match self {
            HeadConfig::Transformer(c) => PoseHead::Transformer(c.init(device)?),
            HeadConfig::Mlp(c) => PoseHead::Mlp(c.init(device)?),
            HeadConfig::Correlation(c) => PoseHead::Correlation(c.init(device)?),
            HeadConfig::Correspondence(c) => PoseHead::Correspondence(c.init(device)?),
        })
    }
}

/// Full model configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// The CNN backbone.
    pub backbone: BackboneConfig,
    /// The relative-pose head; its `embed_dim` must equal the backbone's embedding size.
    pub head: HeadConfig,
    /// GeM pooling for [`RelativePoseModel::descriptor`].
    #[serde(default)]
    pub gem: GemConfig,
    /// How the last feature map becomes the head's embedding: `[1, 1]` (default) is the
    /// paper's global average pooling; `[gh, gw]` average-pools to a `gh x gw` grid and
    /// flattens it (`C·gh·gw`-d), which keeps where things are in the image. Beyond the paper:
    /// a global average is nearly invariant to the horizontal image shift that a yaw rotation
    /// causes, so the relative yaw is only visible to a GAP network through border effects and
    /// warping holes — fine for the paper's 1200 GPU epochs, too slow to learn in a CPU budget
    /// (see docs/experiments/retrieval-and-regressor.md for the measurement behind the `cpu` preset's choice).
    #[serde(default = "gap_grid")]
    pub embedding_grid: [usize; 2],
    /// Spatial tokens instead of one embedding per image ([`TokenConfig`]); `None` = the
    /// paper's pooled embedding.
    #[serde(default)]
    pub tokens: Option<TokenConfig>,
}

fn gap_grid() -> [usize; 2] {
    [1, 1]
}

/// Beyond the paper: the head sees spatial tokens instead of one pooled embedding per image.
///
/// The last feature map `[B, C, h, w]` goes through a learnt 1x1 convolution to `channels`,
/// is average-pooled to a `grid` (rows, columns) and read as `grid[0]·grid[1]` tokens per image
/// (`[B, T, channels]`); the Transformer's learnt position encoding has one entry per (image,
/// cell), a 2-D position encoding of query and NN tokens, and the regressors read the mean of
/// the encoder's outputs. A pooled embedding is nearly invariant to the image shift a relative
/// rotation causes; tokens keep where things are (docs/experiments/retrieval-and-regressor.md has the measurement).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TokenConfig {
    /// Channels of each token (the head's `embed_dim`).
    pub channels: usize,
    /// Token grid `[rows, columns]`.
    pub grid: [usize; 2],
}

impl TokenConfig {
    /// Tokens per image.
    pub fn count(&self) -> usize {
        self.grid[0] * self.grid[1]
    }
}

impl ModelConfig {
    /// The paper's model: ResNet-34 (512-d) + RPR Transformer ([`RprConfig::paper`]).
    pub fn paper() -> Self {
        Self {
            backbone: BackboneConfig::paper(),
            head: HeadConfig::Transformer(RprConfig::paper()),
            gem: GemConfig::default(),
            embedding_grid: gap_grid(),
            tokens: None,
        }
    }

    /// The CPU model on ImageNet features: torchvision's MobileNetV2 (load its ImageNet
    /// weights), its 1280-channel last feature map as a 3x5 grid of 128-d spatial tokens
    /// ([`TokenConfig`]), and the small Transformer of [`RprConfig::cpu`] over the 30 tokens of
    /// a pair.
    pub fn cpu_imagenet() -> Self {
        let tokens = TokenConfig {
            channels: 128,
            grid: [3, 5],
        };
        Self {
            backbone: BackboneConfig::mobilenet_v2(),
            head: HeadConfig::Transformer(RprConfig {
                tokens_per_image: tokens.count(),
                ..RprConfig::cpu()
            }),
            gem: GemConfig::default(),
            embedding_grid: gap_grid(),
            tokens: Some(tokens),
        }
    }

    /// The CPU model on ImageNet features with the correlation head: torchvision's
    /// MobileNetV2 (load its ImageNet weights) and [`CorrelationConfig::cpu`] on its
    /// 1280-channel last feature map (pooled to 3x5, the whole map of a 160x90 image).
    pub fn cpu_correlation() -> Self {
        Self {
            backbone: BackboneConfig::mobilenet_v2(),
            head: HeadConfig::Correlation(CorrelationConfig::cpu()),
            gem: GemConfig::default(),
            embedding_grid: gap_grid(),
            tokens: None,
        }
    }

    /// Beyond the paper, the CPU model that reads the pose from correspondences: XFeat's
    /// network (load `xfeat.pt`) for dense 64-d descriptors at 1/8 of the input, pooled to
    /// 20x12, and the correspondence head of [`CorrespondenceConfig::cpu`] with the NN's metric
    /// cell depth.
    pub fn cpu_xfeat() -> Self {
        Self {
            backbone: BackboneConfig::xfeat(),
            head: HeadConfig::Correspondence(CorrespondenceConfig::cpu()),
            gem: GemConfig::default(),
            embedding_grid: gap_grid(),
            tokens: None,
        }
    }

    /// Small CPU model: ResNet-18 at width 0.25 (128-d) + [`RprConfig::cpu`].
    pub fn cpu() -> Self {
        Self {
            backbone: BackboneConfig::cpu(),
            head: HeadConfig::Transformer(RprConfig::cpu()),
            gem: GemConfig::default(),
            embedding_grid: gap_grid(),
            tokens: None,
        }
    }

    /// The paper's MLP ablation: ResNet-34 + [`MlpHeadConfig::paper`].
    pub fn paper_mlp() -> Self {
        Self {
            head: HeadConfig::Mlp(MlpHeadConfig::paper()),
            ..Self::paper()
        }
    }

    /// This config as inference builds it: a correspondence head's solver runs its
    /// `eval_iterations` ([`CorrespondenceConfig::for_inference`]); every other config as it is.
    /// A checkpoint loads into either (the steps have no weights).
    pub fn for_inference(&self) -> Self {
        let mut c = self.clone();
        if let HeadConfig::Correspondence(h) = &c.head {
            c.head = HeadConfig::Correspondence(h.for_inference());
        }
        c
    }

    /// The head's input size per token: backbone channels × grid cells, or the token channels.
    pub fn embedding_dim(&self) -> Result<usize, ModelError> {
        if let Some(t) = &self.tokens {
            return Ok(t.channels);
        }
        Ok(self.backbone.embedding_dim()? * self.embedding_grid[0] * self.embedding_grid[1])
    }

    /// The grid the head reads the last feature map at ([`RelativePoseModel::pool_for_head`]):
    /// the correlation head's, else the token grid, else the embedding grid.
    pub fn head_grid(&self) -> [usize; 2] {
        match (&self.head, &self.tokens) {
            (HeadConfig::Correlation(c), _) => c.grid,
            (HeadConfig::Correspondence(c), _) => c.grid,
            (_, Some(t)) => t.grid,
            (_, None) => self.embedding_grid,
        }
    }

    /// Tokens per image the head sees (1 for a pooled embedding).
    pub fn tokens_per_image(&self) -> usize {
        self.tokens.as_ref().map_or(1, TokenConfig::count)
    }

    /// The size of an MLP head's per-image input (all tokens flattened).
    pub fn flat_embedding_dim(&self) -> Result<usize, ModelError> {
        Ok(self.embedding_dim()? * self.tokens_per_image())
    }

    /// Builds the model on `device` (randomly initialised; see [`crate::import`] for weights).
    pub fn init(&self, device: &Device) -> Result<RelativePoseModel, ModelError> {
        let [gh, gw] = self.embedding_grid;
        if gh == 0 || gw == 0 {
            return Err(ModelError::Config(format!(
                "embedding_grid must be at least [1, 1], got [{gh}, {gw}]"
            )));
        }
        let (emb, what) = match &self.head {
            HeadConfig::Mlp(_) => (self.flat_embedding_dim()?, "flattened embedding"),
            HeadConfig::Transformer(_) => (self.embedding_dim()?, "embedding"),
            head @ (HeadConfig::Correlation(_) | HeadConfig::Correspondence(_)) => {
                let kind = if matches!(head, HeadConfig::Correlation(_)) {
                    "correlation"
                } else {
                    "correspondence"
                };
                if self.tokens.is_some() {
                    return Err(ModelError::Config(format!(
                        "a {kind} head reads the feature map itself: set tokens to none"
                    )));
                }
                (self.backbone.embedding_dim()?, "backbone's feature map")
            }
        };
        if emb != self.head.embed_dim() {
            return Err(ModelError::Config(format!(
                "the {what} is {emb}-d but the head expects {}",
                self.head.embed_dim()
            )));
        }
        if let HeadConfig::Transformer(r) = &self.head {
            if r.tokens_per_image != self.tokens_per_image() {
                return Err(ModelError::Config(format!(
                    "the head expects {} tokens per image but the model makes {}",
                    r.tokens_per_image,
                    self.tokens_per_image()
                )));
            }
        }
        let tokens = match &self.tokens {
            Some(t) => {
                if t.channels == 0 || t.grid.contains(&0) {
                    return Err(ModelError::Config(format!(
                        "tokens need channels > 0 and a grid of at least [1, 1], got {t:?}"
                    )));
                }
                Some(TokenProjection {
                    conv: Conv2dConfig::new([self.backbone.embedding_dim()?, t.channels], [1, 1])
                        .init(device),
                    grid_h: t.grid[0],
                    grid_w: t.grid[1],
                })
            }
            None => None,
        };
        Ok(RelativePoseModel {
            backbone: self.backbone.build(device)?,
            head: self.head.init(device)?,
            gem: self.gem.init(device),
            grid_h: gh,
            grid_w: gw,
            tokens,
        })
    }
}

/// PyTorch's `model.eval()` in the middle of training, for any module: BatchNorm switches to
/// (and stops updating) its running statistics and dropout turns off, while every float
/// parameter keeps (or gets) gradients. The paper does this after the first learning-rate drop
/// ("Due to issues with batch normalisation, we switch the networks to evaluation mode").
///
/// burn 0.22 has no `eval()` that keeps gradients: this is `freeze()` (flags off, gradients
/// off) followed by `set_require_grad(true)` (gradients back on, flags untouched) and, on an
/// autodiff device, `train()`, which also folds BatchNorm's pending running-statistics update
/// into the value used for inference (burn's `RunningState` lags one update behind otherwise).
/// It makes *every* float parameter trainable; [`RelativePoseModel::into_eval_mode_training`]
/// keeps a fixed GeM exponent fixed. Undo with `unfreeze()`.
pub fn eval_mode_training<M: Module>(module: M) -> M {
    let autodiff = module.devices().iter().any(|d| d.is_autodiff());
    let module = module.freeze().set_require_grad(true);
    if autodiff {
        module.train()
    } else {
        module
    }
}

/// A relative-pose head.
// One per model: the size difference between the variants does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum PoseHead {
    /// The Relative Pose Regression Transformer.
    Transformer(RprTransformer),
    /// The MLP baseline.
    Mlp(MlpHead),
    /// The correlation-volume head.
    Correlation(CorrelationHead),
    /// The correspondence head.
    Correspondence(CorrespondenceHead),
}

impl PoseHead {
    /// `query [B, C]`, `nn [B, C]` → `(t [B, 3], q [B, 4])` (correlation head: `C` is the
    /// flattened pooled map, `channels·gh·gw`).
    pub fn forward(&self, query: Tensor<2>, nn: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        match self {
            PoseHead::Transformer(h) => h.forward(query, nn),
            PoseHead::Mlp(h) => h.forward(query, nn),
            PoseHead::Correlation(h) => h.forward(query, nn),
            PoseHead::Correspondence(h) => {
                let [b, flat] = query.dims();
                let [gh, gw] = h.grid();
                let shape = [b, flat / (gh * gw).max(1), gh, gw];
                let geometry = Tensor::zeros([b, GEOMETRY_CHANNELS, gh, gw], &query.device());
                h.forward(query.reshape(shape), nn.reshape(shape), geometry)
            }
        }
    }
}

/// The learnt 1x1 convolution and grid of [`TokenConfig`].
#[derive(Module, Debug)]
pub struct TokenProjection {
    /// 1x1 convolution from the backbone's channels to the token channels.
    pub conv: Conv2d,
    /// Token grid rows.
    pub grid_h: usize,
    /// Token grid columns.
    pub grid_w: usize,
}

impl TokenProjection {
    /// `[B, C, h, w] -> [B, T, D]` (T = rows·columns, row-major): average-pooled to the grid,
    /// then the 1x1 convolution (the two commute: both are linear per pixel, pooling weights
    /// sum to 1), so a cached pooled map gives the same tokens.
    pub fn forward(&self, features: Tensor<4>) -> Tensor<3> {
        let pooled =
            burn::tensor::module::adaptive_avg_pool2d(features, [self.grid_h, self.grid_w]); // [B, C, gh, gw]
        self.forward_pooled(pooled)
    }

    /// Tokens from a feature map already pooled to the grid: `[B, C, gh, gw] -> [B, T, D]`.
    pub fn forward_pooled(&self, pooled: Tensor<4>) -> Tensor<3> {
        let x = self.conv.forward(pooled); // [B, D, gh, gw]
        let [b, d, gh, gw] = x.dims();
        x.reshape([b, d, gh * gw]).swap_dims(1, 2) // [B, T, D]
    }
}

/// The Pose Regression Module (Sec. 3.3): a CNN embedding both images, then a head that
/// regresses the relative pose of the query w.r.t. its nearest neighbour (NN).
#[derive(Module, Debug)]
pub struct RelativePoseModel {
    /// ResNet or MobileNetV2 backbone.
    pub backbone: Backbone,
    /// Transformer or MLP head.
    pub head: PoseHead,
    /// GeM pooling for retrieval descriptors.
    pub gem: Gem,
    /// Embedding grid rows and columns ([`ModelConfig::embedding_grid`]; 1 x 1 = GAP).
    pub grid_h: usize,
    pub grid_w: usize,
    /// Spatial tokens ([`TokenConfig`]); `None` = pooled embeddings.
    pub tokens: Option<TokenProjection>,
}

impl RelativePoseModel {
    /// Relative pose `(t_rel [B, 3], q_rel [B, 4])` of each query w.r.t. its NN, from
    /// `query_images [B, 3, H, W]` and `nn_images [B, 3, H, W]` (ImageNet-normalised, see
    /// [`crate::imagenet_normalize`]). Both are embedded in one backbone pass over the
    /// concatenated `[2B, 3, H, W]` batch, so BatchNorm (in training) sees both.
    /// `q_rel` is unnormalised.
    pub fn forward(&self, query_images: Tensor<4>, nn_images: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        let b = query_images.dims()[0];
        let images = Tensor::cat(vec![query_images, nn_images], 0); // [2B, 3, H, W]
        let pooled = self.pool_for_head(self.backbone.features(images)); // [2B, C, gh, gw]
        self.forward_pooled(pooled.clone().narrow(0, 0, b), pooled.narrow(0, b, b))
    }

    /// The backbone's output reduced to what the head reads, for a cache of frozen-backbone
    /// features: the last feature map average-pooled to the token grid (spatial tokens) or to
    /// the embedding grid (`[1, 1]`: global average pooling): `[B, C, h, w] -> [B, C, gh, gw]`.
    pub fn pool_for_head(&self, features: Tensor<4>) -> Tensor<4> {
        let grid = match (&self.head, &self.tokens) {
            (PoseHead::Correlation(h), _) => h.grid(),
            (PoseHead::Correspondence(h), _) => h.grid(),
            (_, Some(tp)) => [tp.grid_h, tp.grid_w],
            (_, None) => [self.grid_h, self.grid_w],
        };
        burn::tensor::module::adaptive_avg_pool2d(features, grid)
    }

    /// [`RelativePoseModel::forward`] from cached [`pool_for_head`](Self::pool_for_head)
    /// outputs of both images (`[B, C, gh, gw]` each): what training with a frozen backbone
    /// runs. Equal to `forward` on the images the features came from. For the correspondence
    /// head the rows carry the cell geometry after the descriptors (`[C + 6, gh, gw]`,
    /// [`crate::correspondence::GEOMETRY_CHANNELS`]; the NN's is read); rows without it mean
    /// no NN depth, and its answer is then the identity (the NN's pose).
    pub fn forward_pooled(&self, query: Tensor<4>, nn: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        let b = query.dims()[0];
        let flat = |x: Tensor<4>| -> Tensor<2> {
            let [n, c, gh, gw] = x.dims();
            x.reshape([n, c * gh * gw]) // [N, C·gh·gw]
        };
        match (&self.head, &self.tokens) {
            (PoseHead::Correlation(h), _) => h.forward_maps(query, nn), // [B, 3], [B, 4]
            (PoseHead::Correspondence(h), _) => {
                // Rows may carry the cell geometry after the descriptors ([C + 6, gh, gw]):
                // the NN's is read, the query's never.
                let c = h.embed_dim();
                let [_, channels, gh, gw] = nn.dims();
                let geometry = if channels == c + GEOMETRY_CHANNELS {
                    nn.clone().narrow(1, c, GEOMETRY_CHANNELS)
                } else {
                    Tensor::zeros([b, GEOMETRY_CHANNELS, gh, gw], &nn.device())
                };
                h.forward(query.narrow(1, 0, c), nn.narrow(1, 0, c), geometry) // [B, 3], [B, 4]
            }
            (PoseHead::Transformer(h), Some(tp)) => {
                h.forward_tokens(tp.forward_pooled(Tensor::cat(vec![query, nn], 0)))
                // [2B, T, D] in
            }
            (PoseHead::Mlp(h), Some(tp)) => {
                let tokens = tp.forward_pooled(Tensor::cat(vec![query, nn], 0)); // [2B, T, D]
                let [n, t, d] = tokens.dims();
                let all = tokens.reshape([n, t * d]); // [2B, T·D]
                h.forward(all.clone().narrow(0, 0, b), all.narrow(0, b, b))
            }
            (PoseHead::Transformer(h), None) => {
                h.forward_stacked(flat(Tensor::cat(vec![query, nn], 0))) // [2B, C·gh·gw] in
            }
            (PoseHead::Mlp(h), None) => h.forward(flat(query), flat(nn)),
        }
    }

    /// Whether the head reads the NN's cell geometry from its rows (the correspondence head).
    pub fn needs_nn_geometry(&self) -> bool {
        matches!(self.head, PoseHead::Correspondence(_))
    }

    /// The inference network of this model: evaluation mode ([`Module::valid`]) with the
    /// backbone's BatchNorms folded into its convolutions ([`Backbone::fold_batchnorm`]). The
    /// same outputs as `self.valid()` to rounding, faster; it cannot train, load weights or be
    /// saved as a checkpoint of this configuration.
    pub fn fold_batchnorm(&self) -> Self {
        let mut m = self.valid();
        m.backbone = m.backbone.fold_batchnorm();
        m
    }

    /// [`eval_mode_training`] for this model, keeping a non-learnable GeM exponent fixed.
    pub fn into_eval_mode_training(self) -> Self {
        let gem_trainable = self.gem.p.is_require_grad();
        let mut model = eval_mode_training(self);
        if !gem_trainable {
            model.gem.p = model.gem.p.set_require_grad(false);
        }
        model
    }

    /// Relative pose from precomputed embeddings (e.g. cached NN embeddings):
    /// `query [B, C]`, `nn [B, C]` → `(t [B, 3], q [B, 4])`.
    pub fn forward_embeddings(&self, query: Tensor<2>, nn: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        self.head.forward(query, nn)
    }

    /// The head's input: the backbone's last feature map global-average-pooled (`[B, C]`) or
    /// pooled to the embedding grid and flattened (`[B, C·gh·gw]`): `[B, 3, H, W] -> [B, E]`.
    pub fn embed(&self, images: Tensor<4>) -> Tensor<2> {
        self.pool_embedding(self.backbone.features(images))
    }

    fn pool_embedding(&self, features: Tensor<4>) -> Tensor<2> {
        if let Some(tp) = &self.tokens {
            let tokens = tp.forward(features); // [B, T, D]
            let [b, t, d] = tokens.dims();
            return tokens.reshape([b, t * d]); // [B, T·D]
        }
        if self.grid_h * self.grid_w <= 1 {
            return global_avg_pool(features); // [B, C]
        }
        let [b, c, _, _] = features.dims();
        burn::tensor::module::adaptive_avg_pool2d(features, [self.grid_h, self.grid_w]) // [B, C, gh, gw]
            .reshape([b, c * self.grid_h * self.grid_w]) // [B, C·gh·gw]
    }

    /// Retrieval descriptor: GeM over the last feature map, then L2 normalisation:
    /// `[B, 3, H, W] -> [B, C]` with unit rows (compare by dot product).
    pub fn descriptor(&self, images: Tensor<4>) -> Tensor<2> {
        let features = self.backbone.features(images); // [B, C, h, w]
        l2_normalize(self.gem.forward(features)) // [B, C]
    }

    /// Both the embedding and the descriptor from one backbone pass:
    /// `[B, 3, H, W] -> ([B, E], [B, C])`.
    pub fn embed_and_descriptor(&self, images: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        let features = self.backbone.features(images); // [B, C, h, w]
        let emb = self.pool_embedding(features.clone()); // [B, E]
        (emb, l2_normalize(self.gem.forward(features)))
    }
}
