//! Training of the relative pose regressor (paper Sec. 3.3–3.4, supplementary "Pairs
//! Selection" and "Extended implementation details").
//!
//! * [`config`]: one documented config with the `paper` and `cpu` presets (`configs/*.toml`).
//! * [`pairs`]: real pairs from retrieval neighbours; the In-/Out-of-Distribution mixing.
//! * [`loss`]: Eq. 3.
//! * [`train`]: the loop (Adam, step decay, BatchNorm to eval mode after the first drop),
//!   validation, metrics log, checkpoints written atomically from the eval-mode model.
//! * [`predict`]: relative poses for (query, NN) image pairs with a trained model.

pub mod config;
pub mod loss;
pub mod pairs;
pub mod predict;
pub mod tensor;
pub mod train;

pub use config::{SynthMode, TrainConfig};
pub use predict::{descriptors, predict_relative, GemNetwork, Predictor};
pub use train::{load_predictor, train, EpochMetrics, TrainOutcome};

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
