//! `reloc world generate`: render a built-in world as a dataset.

use std::path::PathBuf;

use anyhow::{anyhow, bail, Result};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use reloc_world::{generate, GenerateSummary, OutputFormat, WorldConfig, WriteOptions};

#[derive(Subcommand, Debug)]
pub enum WorldCommand {
    /// Render a built-in world (`street`: the Cambridge Street bias; `room`: 7-Scenes-like).
    Generate(GenerateArgs),
}

#[derive(Args, Debug, Clone)]
pub struct GenerateArgs {
    #[arg(long, default_value = "street")]
    pub preset: String,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Image size `WxH` (default: the preset's, 320x180 street, 320x240 room).
    #[arg(long)]
    pub size: Option<String>,
    /// Frames per training and per test sequence, `TRAIN,TEST` (default: the preset's).
    #[arg(long)]
    pub frames: Option<String>,
    /// `reloc` (default), `cambridge` (also dataset_train/test.txt) or `7scenes` (also the
    /// seq-NN layout).
    #[arg(long, default_value = "reloc")]
    pub format: String,
    #[arg(long)]
    pub out: PathBuf,
    /// Overwrite an existing dataset in `--out`.
    #[arg(long)]
    pub overwrite: bool,
}

pub fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| anyhow!("--size `{s}`: expected WxH, e.g. 320x180"))?;
    let (w, h): (u32, u32) = (w.trim().parse()?, h.trim().parse()?);
    if w < 8 || h < 8 {
        bail!("--size `{s}`: at least 8x8");
    }
    Ok((w, h))
}

/// The world config the arguments describe.
pub fn config_for(args: &GenerateArgs) -> Result<WorldConfig> {
    let mut cfg = WorldConfig::preset(&args.preset)
        .ok_or_else(|| {
            anyhow!(
                "unknown preset `{}`: one of {:?}",
                args.preset,
                WorldConfig::PRESETS
            )
        })?
        .with_seed(args.seed);
    if let Some(s) = &args.size {
        let (w, h) = parse_size(s)?;
        cfg = cfg.with_size(w, h);
    }
    if let Some(f) = &args.frames {
        let (a, b) = f
            .split_once(',')
            .ok_or_else(|| anyhow!("--frames `{f}`: expected TRAIN,TEST"))?;
        cfg = cfg.with_frames_per_sequence(a.trim().parse()?, b.trim().parse()?);
    }
    Ok(cfg)
}

pub fn run_generate(args: &GenerateArgs) -> Result<GenerateSummary> {
    let cfg = config_for(args)?;
    let format = OutputFormat::parse(&args.format)
        .ok_or_else(|| anyhow!("--format `{}`: reloc, cambridge or 7scenes", args.format))?;
    let (tr, te) = cfg.frame_counts();
    let bar = ProgressBar::new((tr + te) as u64).with_message(format!("rendering {}", cfg.name));
    bar.set_style(
        ProgressStyle::with_template(
            "{msg} {bar:40} {pos}/{len} frames [{elapsed} < {eta}, {per_sec}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let progress = |done: usize, _total: usize| bar.set_position(done as u64);
    let summary = generate(
        &cfg,
        &args.out,
        &WriteOptions {
            format,
            overwrite: args.overwrite,
        },
        &progress,
    )?;
    bar.finish_and_clear();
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
