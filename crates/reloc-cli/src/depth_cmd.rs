//! `reloc depth`: sparse metric depth + dense relative prior → fused depth per training image.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_pipeline::depth::{self, DepthOptions, DepthOutcome};
use reloc_pipeline::options::{DenseSource, FrameSplit, SparseSource};
use reloc_pipeline::screen::Needs;

#[derive(Args, Debug, Clone)]
pub struct DepthArgs {
    /// Dataset folder.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Sparse metric depth: `dataset` (the frames' own depth: RGB-D, COLMAP dense maps, exact
    /// rendered depth), `simulate` (MVS-like sparsification of the frames' exact depth),
    /// `nvm:PATH`, `colmap:DIR` or `kapture:DIR` (SfM points observed by each image; a
    /// kapture's `reconstruction/`).
    #[arg(long, default_value = "dataset")]
    pub sparse: SparseSource,
    /// Dense relative prior: `densify` (built-in edge-aware densification), `simulate` (affine
    /// map of the exact inverse depth, blurred and noisy), `files:DIR` or `files:DIR:depth`
    /// (MiDaS/DPT outputs; inverse depth unless `:depth`), `onnx:MODEL.onnx[:WxH][:depth]` (run
    /// a user-supplied ONNX depth network in-process; needs the `onnx` cargo feature; input
    /// 384x384 and ImageNet normalisation unless given), `none` (sparse only).
    #[arg(long, default_value = "densify")]
    pub dense: DenseSource,
    /// Output folder: the fused depth maps and their manifest.
    #[arg(long)]
    pub out: PathBuf,
    /// Working resolution: short side in pixels (default: the images' own).
    #[arg(long)]
    pub short_side: Option<u32>,
    /// Which frames: `train` (default: what synthesis and training read), `test` or `all`.
    #[arg(long, value_enum, default_value_t = FrameSplit::Train)]
    pub split: FrameSplit,
    /// Seed of every random choice: the same seed gives the same output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(args: &DepthArgs) -> Result<DepthOutcome> {
    let opened = crate::dataset::open_for(&args.dataset, Needs::images_and_depth(args.split))?;
    let scene = &opened.scene;
    let options = DepthOptions {
        sparse: args.sparse.clone(),
        dense: args.dense.clone(),
        short_side: args.short_side,
        split: args.split,
        seed: args.seed,
        skip_bad: crate::dataset::skip_bad(),
    };
    let o = depth::run(
        scene,
        &options,
        &args.out,
        &crate::progress::Bars::default(),
    )?;
    for f in o.failures.iter().take(10) {
        eprintln!("error: {f}");
    }
    for f in &o.skipped {
        eprintln!("skipped: {f}");
    }
    opened.finish(
        &args.out,
        false,
        &crate::dataset::stage_skipped(&args.dataset, &o.skipped),
    )?;
    eprintln!(
        "depth: {} maps written to {} ({} failed, {} skipped); mean sparse fraction {:.3}; mean median relative error vs dataset depth {:.4}",
        o.maps,
        args.out.display(),
        o.failures.len(),
        o.skipped.len(),
        o.mean_sparse_fraction,
        o.mean_median_rel_error
    );
    Ok(o)
}
