//! `reloc world generate`: render a built-in world as a dataset.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use reloc_pipeline::options::{parse_frame_counts, parse_size, WorldPreset};
use reloc_pipeline::world::{self, WorldOptions};
use reloc_world::{GenerateSummary, OutputFormat};

#[derive(Subcommand, Debug)]
pub enum WorldCommand {
    /// Render a built-in world (`street`: the Cambridge Street bias; `room`: 7-Scenes-like).
    Generate(GenerateArgs),
}

#[derive(Args, Debug, Clone)]
pub struct GenerateArgs {
    /// Built-in world: `street` (Cambridge Street bias) or `room` (7-Scenes-like).
    #[arg(long = "world", value_enum, default_value_t = WorldPreset::Street)]
    pub preset: WorldPreset,
    /// Seed of every random choice: the same seed gives the same output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Image size `WxH` (default: the preset's, 320x180 street, 320x240 room).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Frames per training and per test sequence, `TRAIN,TEST` (default: the preset's).
    #[arg(long, value_parser = parse_frame_counts)]
    pub frames: Option<(usize, usize)>,
    /// `reloc` (default), `cambridge` (also dataset_train/test.txt) or `7scenes` (also the
    /// seq-NN layout).
    #[arg(long, default_value = "reloc", value_parser = crate::output_format_parser())]
    pub format: OutputFormat,
    /// Output folder: the dataset (reloc's layout, or the format of `--format`).
    #[arg(long)]
    pub out: PathBuf,
    /// Overwrite an existing dataset in `--out`.
    #[arg(long)]
    pub overwrite: bool,
}

pub fn run_generate(args: &GenerateArgs) -> Result<GenerateSummary> {
    let options = WorldOptions {
        preset: args.preset,
        seed: args.seed,
        size: args.size,
        frames: args.frames,
        format: args.format,
        overwrite: args.overwrite,
    };
    let cfg = world::config_for(&options)?;
    let summary = world::generate(&options, &args.out, &crate::progress::Bars::default())?;
    eprintln!(
        "world {}: {} train + {} test frames {}x{} written to {} in {:.1} s ({:.0} frames/s)",
        cfg.name,
        summary.train_frames,
        summary.test_frames,
        cfg.width,
        cfg.height,
        summary.out.display(),
        summary.seconds,
        (summary.train_frames + summary.test_frames) as f64 / summary.seconds.max(1e-9)
    );
    Ok(summary)
}
