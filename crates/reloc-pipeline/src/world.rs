//! Built-in procedural worlds rendered with exact depth, written as a dataset.

use std::path::Path;

use reloc_world::{GenerateSummary, OutputFormat, WorldConfig, WriteOptions};

use crate::error::{Context, Result};
use crate::options::WorldPreset;
use crate::Progress;

/// Options of a built-in world.
#[derive(Clone, Debug)]
pub struct WorldOptions {
    pub preset: WorldPreset,
    pub seed: u64,
    /// Image size (default: the preset's, 320x180 street, 320x240 room).
    pub size: Option<(u32, u32)>,
    /// Frames per training and per test sequence (default: the preset's).
    pub frames: Option<(usize, usize)>,
    pub format: OutputFormat,
    /// Write into a folder that already holds a dataset.
    pub overwrite: bool,
}

/// The world config the options describe.
pub fn config_for(args: &WorldOptions) -> Result<WorldConfig> {
    let mut cfg = WorldConfig::preset(args.preset.name())
        .with_context(|| format!("unknown world preset `{}`", args.preset.name()))?
        .with_seed(args.seed);
    if let Some((w, h)) = args.size {
        cfg = cfg.with_size(w, h);
    }
    if let Some((a, b)) = args.frames {
        cfg = cfg.with_frames_per_sequence(a, b);
    }
    Ok(cfg)
}

/// Renders the world into `out` (its `world_config.json` beside `dataset.json`).
pub fn generate(
    args: &WorldOptions,
    out: &Path,
    progress: &dyn Progress,
) -> Result<GenerateSummary> {
    let cfg = config_for(args)?;
    let (tr, te) = cfg.frame_counts();
    progress.start(&format!("rendering {}", cfg.name), (tr + te) as u64);
    let on_frame = |done: usize, _total: usize| progress.set(done as u64);
    let summary = reloc_world::generate(
        &cfg,
        out,
        &WriteOptions {
            format: args.format,
            overwrite: args.overwrite,
        },
        &on_frame,
    )?;
    progress.finish();
    Ok(summary)
}
