//! GeM pooling and L2 normalisation for retrieval descriptors (Radenović et al.).

use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// Configuration of [`Gem`] pooling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GemConfig {
    /// Initial (or fixed) exponent p; 3 in GeM. p = 1 is average pooling, p → ∞ max pooling.
    #[serde(default = "three")]
    pub p: f64,
    /// Whether p is a trained parameter (GeM learns it) or a fixed constant.
    #[serde(default)]
    pub learnable: bool,
    /// Features are clamped to at least `eps` before the power (1e-6).
    #[serde(default = "gem_eps")]
    pub eps: f64,
}

fn three() -> f64 {
    3.0
}
fn gem_eps() -> f64 {
    1e-6
}

impl Default for GemConfig {
    fn default() -> Self {
        Self {
            p: three(),
            learnable: false,
            eps: gem_eps(),
        }
    }
}

impl GemConfig {
    /// Builds the pooling layer on `device`.
    pub fn init(&self, device: &Device) -> Gem {
        let p = Param::from_tensor(Tensor::<1>::from_floats([self.p as f32], device))
            .set_require_grad(self.learnable);
        Gem { p, eps: self.eps }
    }
}

/// Generalised-mean pooling `(mean_hw clamp(x, eps)^p)^(1/p)`, p stored as a one-element
/// parameter (trainable only when [`GemConfig::learnable`]).
#[derive(Module, Debug)]
pub struct Gem {
    /// The exponent, shape `[1]`.
    pub p: Param<Tensor<1>>,
    /// Clamp floor.
    pub eps: f64,
}

impl Gem {
    /// `[B, C, H, W] -> [B, C]`.
    pub fn forward(&self, features: Tensor<4>) -> Tensor<2> {
        let [b, c, h, w] = features.dims();
        let p = self.p.val(); // [1]
        let x = features
            .clamp_min(self.eps)
            .reshape([b, c, h * w]) // [B, C, HW]
            .powf(p.clone().reshape([1, 1, 1]))
            .mean_dim(2) // [B, C, 1]
            .reshape([b, c]); // [B, C]
        x.powf(p.recip().reshape([1, 1])) // [B, C]
    }
}

/// Global average pooling: `[B, C, H, W] -> [B, C]`.
pub fn global_avg_pool(features: Tensor<4>) -> Tensor<2> {
    let [b, c, _, _] = features.dims();
    features.flatten::<3>(2, 3).mean_dim(2).reshape([b, c]) // [B, C]
}

/// GeM with a fixed exponent: `[B, C, H, W] -> [B, C]`.
pub fn gem(features: Tensor<4>, p: f64, eps: f64) -> Tensor<2> {
    let [b, c, h, w] = features.dims();
    features
        .clamp_min(eps)
        .reshape([b, c, h * w]) // [B, C, HW]
        .powf_scalar(p)
        .mean_dim(2)
        .reshape([b, c]) // [B, C]
        .powf_scalar(1.0 / p)
}

/// Row-wise L2 normalisation `x / max(‖x‖₂, eps)` (eps = 1e-12, as `F.normalize`):
/// `[B, C] -> [B, C]`.
pub fn l2_normalize(x: Tensor<2>) -> Tensor<2> {
    let norm = x
        .clone()
        .powf_scalar(2.0)
        .sum_dim(1)
        .sqrt()
        .clamp_min(1e-12); // [B, 1]
    x / norm
}
