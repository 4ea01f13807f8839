//! `reloc synth`: write synthetic training views (In- or Out-of-Distribution) with masks, poses
//! and source lists in reloc's layout, plus a contact sheet (paper Fig. 6).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_pipeline::options::{FrameSplit, ViewMode};
use reloc_pipeline::screen::Needs;
use reloc_pipeline::synth::{self, SynthOptions};
use reloc_synth::ScenePreset;

#[derive(Args, Debug, Clone)]
pub struct SynthArgs {
    /// Dataset folder: views are synthesised around its training frames.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Folder written by `reloc depth`.
    #[arg(long)]
    pub depth: PathBuf,
    /// `in` (In-Distribution), `out` (Out-of-Distribution, paper values), `auto`
    /// (Out-of-Distribution with spreads estimated from the training poses).
    #[arg(long = "synth", value_enum, default_value_t = ViewMode::Out)]
    pub mode: ViewMode,
    /// Synthetic views per training image.
    #[arg(long, default_value_t = 1)]
    pub per_image: usize,
    /// `outdoor` or `indoor` paper values (default: outdoor when the scene spans > 20 m).
    #[arg(long = "scene", value_parser = crate::scene_preset_parser())]
    pub preset: Option<ScenePreset>,
    /// Output folder: the synthetic views, masks, poses and a contact sheet.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of every random choice: the same seed gives the same output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(args: &SynthArgs) -> Result<()> {
    let opened = crate::dataset::open_for(&args.dataset, Needs::images(FrameSplit::Train))?;
    let scene = &opened.scene;
    let options = SynthOptions {
        mode: args.mode,
        per_image: args.per_image,
        preset: args.preset,
        seed: args.seed,
        skip_bad: crate::dataset::skip_bad(),
    };
    let o = synth::write_views(
        scene,
        &args.depth,
        &options,
        &args.out,
        &crate::progress::Bars::default(),
    )?;
    for f in &o.skipped {
        eprintln!("skipped: {f}");
    }
    opened.finish(
        &args.out,
        false,
        &crate::dataset::stage_skipped(&args.dataset, &o.skipped),
    )?;
    eprintln!(
        "synth: {} views ({} usable, mean filled {:.1}%; {} preset) written to {}; contact sheet {}/contact_sheet.png (real | synthetic | mask)",
        o.views, o.usable, 100.0 * o.mean_filled_fraction, o.preset.name(), args.out.display(), args.out.display()
    );
    Ok(())
}
