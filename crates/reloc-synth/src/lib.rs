//! View selection and view synthesis (paper Sec. 3.1 "Projecting to a novel view", Eq. 1;
//! Sec. 3.2; supplementary "View selection and synthesis"). Pure: images, depth maps and poses
//! in, images, masks and poses out; no file I/O.
//!
//! * [`sampler`]: the In-Distribution and Out-of-Distribution pose samplers and the `auto`
//!   estimate of the Out-of-Distribution spreads from the training poses.
//! * [`warp`]: forward warping with a z-buffer (Eq. 1), multi-source filling.
//! * [`select`]: choice of source images for a target pose.
//! * [`homography`]: rotation-only augmentation `K R K⁻¹` (no depth needed).

pub mod config;
pub mod engine;
pub mod homography;
pub mod metrics;
pub mod sampler;
pub mod select;
pub mod warp;

pub use config::{InDistConfig, OodConfig, ScenePreset, SynthConfig};
pub use engine::{SynthEngine, SyntheticView, TrainingView};
pub use sampler::{estimate_ood_config, sample_in_distribution, sample_query_rotation, OodSampler};
pub use select::select_sources;
pub use warp::{fill_holes_nearest, synthesize, warp_into, SourceView, WarpBuffers, WarpedView};
