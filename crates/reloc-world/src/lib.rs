//! Built-in procedural worlds for reloc: scenes in which the paper's claim can be tested.
//!
//! * `street`: the Cambridge "Street" situation (paper Sec. 3.1): a 300 m straight street lined
//!   with distinct buildings; four training walks each facing one direction (yaw 0°, 90°, 180°,
//!   270°) so the training yaw histogram has four sharp modes, and test walks whose heading
//!   sweeps the full circle.
//! * `room`: the 7-Scenes situation: a furnished 6 × 5 × 3 m room, hand-held-like sequences.
//!
//! The scene description ([`Scene::build`]) and the renderer ([`render`]) are pure and
//! deterministic from [`WorldConfig::seed`]; [`generate`] (module [`write`]) is the I/O edge that
//! writes a dataset via `reloc-data`. World up is `+z`. Camera axes follow `reloc-geometry`
//! (x right, y down, z forward); depth is metric along the optical axis and exact by
//! construction (the ray parameter of a hit is its depth). See `docs/world.md`.
//!
//! Modules depend one way: `worlds` (the one dispatch on [`WorldKind`]) → `street`, `room` (each
//! implements the `World` trait) → `scene`, `plan` (shared types, no world named) → `bvh`,
//! `material`, `tex`, `config`; `render` needs only `scene`, and `write` sits on top.

pub mod bvh;
pub mod config;
pub mod material;
pub mod plan;
mod render;
mod room;
pub mod scene;
mod street;
pub mod tex;
mod worlds;
pub mod write;

use std::path::PathBuf;

use thiserror::Error;

pub use config::{
    LightingConfig, RenderConfig, RoomConfig, StreetConfig, StreetTestSequence,
    StreetTrainSequence, WorldConfig, WorldKind,
};
pub use plan::PlannedFrame;
pub use render::{depth_at, render, render_ray_cast, render_with_light};
pub use scene::{Light, Scene};
pub use street::END_EXTENSION_M;
pub use worlds::plan_frames;
pub use write::{generate, GenerateSummary, OutputFormat, WriteOptions};

/// World up of both worlds.
pub const UP_WORLD: [f64; 3] = [0.0, 0.0, 1.0];

/// Errors of world generation.
#[derive(Debug, Error)]
pub enum WorldError {
    #[error("invalid world config: {0}")]
    InvalidConfig(String),
    #[error(transparent)]
    Data(#[from] reloc_data::DataError),
    #[error("{}: cannot encode image: {message}", path.display())]
    Encode { path: PathBuf, message: String },
    #[error("{}: already holds a dataset (dataset.json); choose another folder or overwrite", path.display())]
    OutputExists { path: PathBuf },
}
