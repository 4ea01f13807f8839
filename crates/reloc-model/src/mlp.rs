//! The MLP baseline of the ablation (paper Table 3, "MLP vs. Transformer"): the two embeddings
//! concatenated, an MLP, and linear translation / quaternion outputs (as in prior RPR methods,
//! CamNet / AnchorNet).

use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, Linear, LinearConfig, Relu};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Sizes of the MLP head: `[q ‖ nn] (2·embed_dim) → (Linear, ReLU, Dropout)* → Linear(·, 3) and
/// Linear(·, 4)`.
///
/// The paper does not give the baseline's sizes; [`MlpHeadConfig::paper`] uses hidden widths
/// `[1024, 640]` so its last hidden layer matches the Transformer regressors' 640.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpHeadConfig {
    /// Size of each backbone embedding.
    pub embed_dim: usize,
    /// Hidden layer widths (at least one).
    pub hidden: Vec<usize>,
    /// Dropout after each hidden ReLU (active only on an autodiff device in training mode).
    #[serde(default)]
    pub dropout: f64,
}

impl MlpHeadConfig {
    /// 512-d embeddings, hidden `[1024, 640]`, dropout 0.1.
    pub fn paper() -> Self {
        Self {
            embed_dim: 512,
            hidden: vec![1024, 640],
            dropout: 0.1,
        }
    }

    /// 128-d embeddings, hidden `[256, 160]`, dropout 0.1.
    pub fn cpu() -> Self {
        Self {
            embed_dim: 128,
            hidden: vec![256, 160],
            dropout: 0.1,
        }
    }

    /// Builds the head on `device` (input `[q ‖ nn]`, `2·embed_dim`).
    pub fn init(&self, device: &Device) -> Result<MlpHead, ModelError> {
        self.init_with_input(2 * self.embed_dim, device)
    }

    /// Builds the layers on `device` for an input of `d_in` features (`embed_dim` unused): the
    /// MLP of heads whose input is not two concatenated embeddings
    /// ([`crate::CorrelationHead`]).
    pub fn init_with_input(&self, d_in: usize, device: &Device) -> Result<MlpHead, ModelError> {
        if d_in == 0 || self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(ModelError::Config(format!(
                "MlpHeadConfig needs embed_dim > 0 and non-empty non-zero hidden: {self:?}"
            )));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(ModelError::Config(format!(
                "dropout must be in [0, 1), got {}",
                self.dropout
            )));
        }
        let mut d_in = d_in;
        let layers = self
            .hidden
            .iter()
            .map(|&h| {
                let l = LinearConfig::new(d_in, h).init(device);
                d_in = h;
                l
            })
            .collect();
        Ok(MlpHead {
            layers,
            relu: Relu::new(),
            dropout: DropoutConfig::new(self.dropout).init(),
            translation: LinearConfig::new(d_in, 3).init(device),
            rotation: LinearConfig::new(d_in, 4).init(device),
        })
    }
}

/// The MLP baseline head; see [`MlpHeadConfig`].
#[derive(Module, Debug)]
pub struct MlpHead {
    /// Hidden layers.
    pub layers: Vec<Linear>,
    /// ReLU.
    pub relu: Relu,
    /// Dropout after each hidden layer.
    pub dropout: Dropout,
    /// Translation output (3).
    pub translation: Linear,
    /// Quaternion output (4, unnormalised).
    pub rotation: Linear,
}

impl MlpHead {
    /// `query [B, C]`, `nn [B, C]` → `(t [B, 3], q [B, 4])`.
    pub fn forward(&self, query: Tensor<2>, nn: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        self.forward_flat(Tensor::cat(vec![query, nn], 1)) // [B, 2C]
    }

    /// `x [B, D_in]` → `(t [B, 3], q [B, 4])`.
    pub fn forward_flat(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let mut x = x;
        for layer in &self.layers {
            x = self.dropout.forward(self.relu.forward(layer.forward(x))); // [B, H]
        }
        (
            self.translation.forward(x.clone()),
            self.rotation.forward(x),
        ) // [B, 3], [B, 4]
    }
}
