//! Training of the relative pose regressor (paper Sec. 3.3–3.4, supplementary "Pairs
//! Selection" and "Extended implementation details").
//!
//! * [`config`]: one documented config with the `paper` and `cpu` presets (`configs/*.toml`).
//! * [`pairs`]: real pairs from retrieval neighbours; the In-/Out-of-Distribution mixing.
//! * [`loss`]: Eq. 3.
//! * [`train`]: the loop (Adam, step decay, BatchNorm to eval mode after the first drop),
//!   validation, metrics log, checkpoints written atomically from the eval-mode model.
//! * [`parallel`]: data-parallel training over several devices and machines
//!   (burn-collective's all-reduce).
//! * [`predict`]: relative poses for (query, NN) image pairs with a trained model.

pub mod cached;
pub mod cells;
pub mod config;
pub mod loss;
pub mod pairs;
pub mod parallel;
pub mod predict;
pub mod tensor;
pub mod train;

pub use config::{SynthMode, TrainConfig, TranslationFrame};
pub use parallel::{serve_orchestrator, NodeSetup, Placement};
pub use predict::{
    compose_prediction, descriptors, frozen_features_key, predict_relative,
    predict_relative_pooled, GemNetwork, Predictor, Take,
};
pub use train::{
    load_predictor, load_predictor_on, load_trained, read_metrics, read_state, train, EpochMetrics,
    TrainOutcome, TrainState, WeightsUsed,
};

use thiserror::Error;

#[derive(Debug, Error)]
pub enum TrainError {
    #[error(transparent)]
    Model(#[from] reloc_model::ModelError),
    #[error(transparent)]
    Data(#[from] reloc_data::DataError),
    #[error("{path}: {message}")]
    Io { path: String, message: String },
    #[error("invalid training setup: {0}")]
    Invalid(String),
}

/// The device named on a command line: `cpu` (burn's pure-Rust `flex` backend, always built),
/// `cuda` or `cuda:N` (with the `cuda` feature), `wgpu` (with the `wgpu` feature; the adapter
/// `wgpu` prefers, overridable with `CUBECL_WGPU_DEFAULT_DEVICE`).
pub fn select_device(name: &str) -> Result<burn::tensor::Device, TrainError> {
    let built = [
        "cpu",
        #[cfg(feature = "cuda")]
        "cuda[:N]",
        #[cfg(feature = "wgpu")]
        "wgpu",
    ];
    match name {
        "cpu" | "flex" => return Ok(burn::tensor::Device::flex()),
        #[cfg(feature = "cuda")]
        n if n == "cuda" || n.starts_with("cuda:") => {
            let index: usize = match n.strip_prefix("cuda:") {
                Some(i) => i
                    .parse()
                    .map_err(|_| TrainError::Invalid(format!("device `{n}`: bad CUDA index")))?,
                None => 0,
            };
            return Ok(burn::tensor::Device::cuda(index));
        }
        #[cfg(feature = "wgpu")]
        "wgpu" => {
            return Ok(burn::tensor::Device::wgpu(
                burn::tensor::DeviceKind::DefaultDevice,
            ))
        }
        _ => {}
    }
    Err(TrainError::Invalid(format!(
        "device `{name}` is not available in this build (built: {}); GPU backends are cargo features: --features cuda or --features wgpu",
        built.join(", ")
    )))
}
