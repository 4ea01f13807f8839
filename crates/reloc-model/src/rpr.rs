//! The Relative Pose Regression Transformer (supplementary, "Detailed architecture").

use burn::module::Module;
use burn::nn::activation::ActivationConfig;
use burn::nn::transformer::{
    TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput,
};
use burn::nn::{
    BatchNorm, BatchNormConfig, Embedding, EmbeddingConfig, Linear, LinearConfig, Relu,
};
use burn::tensor::{Device, Int, Tensor};
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Sizes of the Relative Pose Regression Transformer.
///
/// Architecture (paper supplementary):
/// * pre-processing `[Linear(embed_dim, pre_hidden), ReLU, BatchNorm1d(pre_hidden),
///   Linear(pre_hidden, embed_dim)]`, **one module shared by the query and NN embeddings**
///   (applied to the stacked `[2B, embed_dim]` batch, so BatchNorm's batch statistics cover both);
/// * a learnt positional encoding: an embedding table of 2 entries (query = 0, NN = 1) of size
///   `pos_dim`, concatenated to each token → `d_model = embed_dim + pos_dim` (640 in the paper);
/// * a Transformer encoder of `layers` layers with `heads` heads, feed-forward width `ff_dim`,
///   dropout `dropout`, ReLU, post-norm (PyTorch's `nn.TransformerEncoderLayer` defaults,
///   `norm_first = False`, LayerNorm eps 1e-5) — burn's built-in `TransformerEncoder`;
/// * the output at the NN position → translation regressor `[Linear(d, head_hidden), ReLU,
///   Linear(head_hidden, 3)]` and quaternion regressor `[Linear(d, head_hidden), ReLU,
///   Linear(head_hidden, 4)]`.
///
/// **Head dimensionality.** The paper says "8 heads, where each head has a dimensionality of
/// 128", which does not fit `d_model = 640` with standard multi-head attention (640 / 8 = 80).
/// We use standard heads of size `d_model / heads` (80 in the paper preset), as
/// `nn.TransformerEncoderLayer(d_model=640, nhead=8)` would; `d_model` must be divisible by
/// `heads`. The predicted quaternion is returned unnormalised (normalise before converting it
/// to a rotation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RprConfig {
    /// Size of each backbone embedding (512 for ResNet-34).
    pub embed_dim: usize,
    /// Hidden width of the pre-processing MLP (2048).
    pub pre_hidden: usize,
    /// Size of the learnt positional encoding (128).
    pub pos_dim: usize,
    /// Encoder layers (6).
    pub layers: usize,
    /// Attention heads (8); each of size `(embed_dim + pos_dim) / heads`.
    pub heads: usize,
    /// Feed-forward width of each encoder layer (2048, PyTorch's default).
    pub ff_dim: usize,
    /// Dropout in attention and feed-forward sub-layers (0.1).
    pub dropout: f64,
    /// Hidden width of the translation / quaternion regressors (640).
    pub head_hidden: usize,
    /// Tokens per image (1: the paper's pooled embedding; more with
    /// [`crate::model::TokenConfig`]): the positional encoding has `2·tokens_per_image` entries.
    #[serde(default = "one_token")]
    pub tokens_per_image: usize,
}

fn one_token() -> usize {
    1
}

impl RprConfig {
    /// The paper's sizes: 512 + 128 = 640-d tokens, 6 layers, 8 heads (80-d), ff 2048,
    /// dropout 0.1, regressors 640.
    pub fn paper() -> Self {
        Self {
            embed_dim: 512,
            pre_hidden: 2048,
            pos_dim: 128,
            layers: 6,
            heads: 8,
            ff_dim: 2048,
            dropout: 0.1,
            head_hidden: 640,
            tokens_per_image: 1,
        }
    }

    /// Small CPU preset for a 128-d embedding (ResNet-18 at width 0.25): pre-hidden 512,
    /// pos 32 → 160-d tokens, 2 layers, 4 heads (40-d), ff 256, regressors 160.
    pub fn cpu() -> Self {
        Self {
            embed_dim: 128,
            pre_hidden: 512,
            pos_dim: 32,
            layers: 2,
            heads: 4,
            ff_dim: 256,
            dropout: 0.1,
            head_hidden: 160,
            tokens_per_image: 1,
        }
    }

    /// Token size `embed_dim + pos_dim`.
    pub fn d_model(&self) -> usize {
        self.embed_dim + self.pos_dim
    }

    /// Checks the sizes (non-zero, `d_model` divisible by `heads`, dropout in `[0, 1)`).
    pub fn validate(&self) -> Result<(), ModelError> {
        let sizes = [
            self.embed_dim,
            self.pre_hidden,
            self.pos_dim,
            self.layers,
            self.heads,
            self.ff_dim,
            self.head_hidden,
            self.tokens_per_image,
        ];
        if sizes.contains(&0) {
            return Err(ModelError::Config(format!(
                "RprConfig sizes must be > 0: {self:?}"
            )));
        }
        if (self.d_model() / self.heads) * self.heads != self.d_model() {
            return Err(ModelError::Config(format!(
                "d_model = embed_dim + pos_dim = {} is not divisible by heads = {}",
                self.d_model(),
                self.heads
            )));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(ModelError::Config(format!(
                "dropout must be in [0, 1), got {}",
                self.dropout
            )));
        }
        Ok(())
    }

    /// Builds the head on `device`.
    pub fn init(&self, device: &Device) -> Result<RprTransformer, ModelError> {
        self.validate()?;
        let d = self.d_model();
        let encoder = TransformerEncoderConfig::new(d, self.ff_dim, self.heads, self.layers)
            .with_dropout(self.dropout)
            .with_norm_first(false)
            .with_activation(ActivationConfig::Relu)
            .init(device);
        Ok(RprTransformer {
            pre: PreProcessing {
                linear1: LinearConfig::new(self.embed_dim, self.pre_hidden).init(device),
                relu: Relu::new(),
                bn: BatchNormConfig::new(self.pre_hidden).init(device),
                linear2: LinearConfig::new(self.pre_hidden, self.embed_dim).init(device),
            },
            pos_encoding: EmbeddingConfig::new(2 * self.tokens_per_image, self.pos_dim)
                .init(device),
            encoder,
            translation: Regressor::new(d, self.head_hidden, 3, device),
            rotation: Regressor::new(d, self.head_hidden, 4, device),
        })
    }
}

/// `[Linear(c, h), ReLU, BatchNorm1d(h), Linear(h, c)]`.
#[derive(Module, Debug)]
pub struct PreProcessing {
    /// `Linear(embed_dim, pre_hidden)`.
    pub linear1: Linear,
    /// ReLU.
    pub relu: Relu,
    /// `BatchNorm1d(pre_hidden)`.
    pub bn: BatchNorm,
    /// `Linear(pre_hidden, embed_dim)`.
    pub linear2: Linear,
}

impl PreProcessing {
    /// `[N, C] -> [N, C]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let x = self.relu.forward(self.linear1.forward(x)); // [N, H]
        self.linear2.forward(self.bn.forward(x)) // [N, C]
    }
}

/// `[Linear(d, h), ReLU, Linear(h, out)]`.
#[derive(Module, Debug)]
pub struct Regressor {
    /// First layer.
    pub linear1: Linear,
    /// ReLU.
    pub relu: Relu,
    /// Output layer.
    pub linear2: Linear,
}

impl Regressor {
    fn new(d_in: usize, hidden: usize, d_out: usize, device: &Device) -> Self {
        Self {
            linear1: LinearConfig::new(d_in, hidden).init(device),
            relu: Relu::new(),
            linear2: LinearConfig::new(hidden, d_out).init(device),
        }
    }

    /// `[B, d_in] -> [B, d_out]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.linear2
            .forward(self.relu.forward(self.linear1.forward(x)))
    }
}

/// The Relative Pose Regression Transformer; see [`RprConfig`] for the architecture.
#[derive(Module, Debug)]
pub struct RprTransformer {
    /// Shared pre-processing MLP.
    pub pre: PreProcessing,
    /// Learnt positional encoding, 2 entries (query = 0, NN = 1).
    pub pos_encoding: Embedding,
    /// Post-norm Transformer encoder.
    pub encoder: TransformerEncoder,
    /// Translation regressor (3 outputs).
    pub translation: Regressor,
    /// Quaternion regressor (4 outputs, unnormalised).
    pub rotation: Regressor,
}

impl RprTransformer {
    /// Relative pose from the two embeddings.
    ///
    /// `query [B, C]`, `nn [B, C]` → `(t [B, 3], q [B, 4])`.
    pub fn forward(&self, query: Tensor<2>, nn: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let both = Tensor::cat(vec![query, nn], 0); // [2B, C]: queries, then NNs
        self.forward_stacked(both)
    }

    /// As [`forward`](Self::forward) with the embeddings already stacked as
    /// `[query_0..query_{B-1}, nn_0..nn_{B-1}]`: `[2B, C] -> (t [B, 3], q [B, 4])`.
    ///
    /// # Panics
    ///
    /// If the number of rows is odd.
    pub fn forward_stacked(&self, both: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let [n, c] = both.dims();
        self.forward_tokens(both.reshape([n, 1, c]))
    }

    /// Relative pose from `T` tokens per image, stacked as in
    /// [`forward_stacked`](Self::forward_stacked): `[2B, T, C] -> (t [B, 3], q [B, 4])`.
    /// With one token per image this is the paper's model (the output at the NN position is
    /// regressed); with more, the mean of all `2T` outputs is.
    ///
    /// # Panics
    ///
    /// If the number of rows is odd.
    pub fn forward_tokens(&self, tokens: Tensor<3>) -> (Tensor<2>, Tensor<2>) {
        let [n, t, c] = tokens.dims();
        assert!(n % 2 == 0, "forward_tokens needs [2B, T, C] rows, got {n}");
        let b = n / 2;
        let device = tokens.device();
        let x = self.pre.forward(tokens.reshape([n * t, c])); // [2B·T, C]
        let x = x
            .reshape([2, b, t, c])
            .swap_dims(0, 1)
            .reshape([b, 2 * t, c]); // [B, 2T, C]: query tokens, then NN tokens
        let ids = Tensor::<1, Int>::arange(0..(2 * t) as i64, &device)
            .reshape([1, 2 * t])
            .repeat_dim(0, b); // [B, 2T]: 0..T = query cells, T..2T = NN cells
        let pos = self.pos_encoding.forward(ids); // [B, 2T, P]
        let tokens = Tensor::cat(vec![x, pos], 2); // [B, 2T, C + P]
        let out = self.encoder.forward(TransformerEncoderInput::new(tokens)); // [B, 2T, D]
        let d = out.dims()[2];
        let pooled = if t == 1 {
            out.narrow(1, 1, 1).reshape([b, d]) // [B, D]: NN position
        } else {
            out.mean_dim(1).reshape([b, d]) // [B, D]: all positions
        };
        let tr = self.translation.forward(pooled.clone()); // [B, 3]
        let q = self.rotation.forward(pooled); // [B, 4]
        (tr, q)
    }
}
