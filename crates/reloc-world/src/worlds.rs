//! The built-in worlds behind one interface, and the one dispatch on [`WorldKind`].
//!
//! Each world (`street`, `room`) implements [`World`] on its own config type; [`Scene::build`]
//! and [`plan_frames`] pick the world a [`WorldConfig`] names. The shared types the worlds
//! produce live below this module ([`crate::scene`], [`crate::plan`]) and know no world, so the
//! module dependencies run one way: `worlds` → `street`, `room` → `scene`, `plan`.

use crate::config::{WorldConfig, WorldKind};
use crate::plan::PlannedFrame;
use crate::scene::Scene;

/// A built-in world: its scene and its camera trajectories, both pure and deterministic from
/// [`WorldConfig::seed`]. Implemented by each world's own config type.
pub(crate) trait World {
    /// The scene (boxes, materials, ground, sky, default light) of this world.
    fn build(&self, config: &WorldConfig) -> Scene;

    /// All frames of this world, training sequences first, in a fixed order.
    fn plan(&self, config: &WorldConfig) -> Vec<PlannedFrame>;
}

/// The world a config names.
fn world_of(kind: &WorldKind) -> &dyn World {
    match kind {
        WorldKind::Street(s) => s,
        WorldKind::Room(r) => r,
    }
}

impl Scene {
    /// Build the world a config describes (pure, deterministic from the seed).
    pub fn build(config: &WorldConfig) -> Scene {
        world_of(&config.world).build(config)
    }
}

/// All frames of a world, training sequences first, in a fixed order.
pub fn plan_frames(config: &WorldConfig) -> Vec<PlannedFrame> {
    world_of(&config.world).plan(config)
}
