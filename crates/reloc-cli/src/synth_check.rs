//! `reloc synth-check`: proof on real data that geometry, conventions and intrinsics are right
//! (frame i warped into frame i+k with its own depth vs copying frame i).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_pipeline::check::{self, CheckOptions};

#[derive(Args, Debug)]
pub struct SynthCheckArgs {
    /// Dataset with per-frame depth (7-Scenes, reloc layout, ...).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Frame offsets k to test.
    #[arg(long, value_delimiter = ',', default_values_t = vec![5, 10, 20, 40])]
    pub k: Vec<usize>,
    /// Use every `stride`-th frame as a source.
    #[arg(long, default_value_t = 10)]
    pub stride: usize,
    /// Resize images (and depth, nearest) to this short side first.
    #[arg(long, default_value_t = 240)]
    pub short_side: u32,
    /// Splat radius in pixels (0 = single pixel, the paper's).
    #[arg(long, default_value_t = 0)]
    pub splat_radius_px: u32,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Use the fused depth maps of this `reloc depth` folder for the source frames instead of
    /// the frames' own depth (frames without a map are skipped).
    #[arg(long)]
    pub depth: Option<PathBuf>,
}

pub fn run(args: &SynthCheckArgs) -> Result<()> {
    // The skipped frames are printed (this command writes no folder).
    let scene = crate::dataset::open_for(
        &args.dataset,
        reloc_pipeline::screen::Needs::images_and_depth(reloc_pipeline::options::FrameSplit::All),
    )?
    .scene;
    let options = CheckOptions {
        k: args.k.clone(),
        stride: args.stride,
        short_side: args.short_side,
        splat_radius_px: args.splat_radius_px,
    };
    let out = check::check(
        &scene,
        &options,
        args.depth.as_deref(),
        &crate::progress::Bars::default(),
    )?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print!("{}", check::table(&out));
    }
    Ok(())
}
