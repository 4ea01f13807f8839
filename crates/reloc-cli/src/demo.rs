//! `reloc demo`: the whole method on a built-in world, resumable stage by stage, with a report
//! (the runner is `reloc_pipeline::demo`; here: its flags, the weights, and the messages).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_pipeline::demo::{self, DemoOptions};
use reloc_pipeline::options::WorldPreset;

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Built-in world: `street` (Cambridge Street bias) or `room` (7-Scenes-like).
    #[arg(long = "world", value_enum, default_value_t = WorldPreset::Street)]
    pub preset: WorldPreset,
    /// Smoke-test size: tiny images and few frames, the refinement at most 256 keypoints an
    /// image (about a minute after the build).
    #[arg(long, conflicts_with = "paper")]
    pub quick: bool,
    /// The paper's sizes (for a GPU): full-size images and frame counts.
    #[arg(long)]
    pub paper: bool,
    /// Output folder: every stage's artefacts and `report.md` / `report.html`.
    #[arg(long, default_value = "reloc-out/demo")]
    pub out: PathBuf,
    /// Seed of every random choice: the same seed gives the same output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also train the MLP head of the ablation (paper Table 3) on Out-of-Distribution pairs.
    #[arg(long)]
    pub mlp: bool,
    /// Training device: `cpu` (default), `cuda[:N]` or `wgpu` (needs `--features cuda|wgpu`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Never download weights: without torchvision's ImageNet MobileNetV2 on this machine the
    /// demo runs the weight-free `cpu-scratch` preset and colour-histogram retrieval.
    #[arg(long)]
    pub offline: bool,
    /// Run the weight-free variant (`cpu-scratch` preset, colour-histogram retrieval) even where
    /// ImageNet weights are present.
    #[arg(long)]
    pub weight_free: bool,
}

/// The ImageNet MobileNetV2 of the demo: found where `reloc train` looks, else fetched into
/// reloc's cache (unless `offline`); `None` with a printed reason when neither works.
fn demo_weights(args: &DemoArgs) -> Option<PathBuf> {
    if args.paper {
        return None;
    }
    if args.weight_free {
        eprintln!("[demo] --weight-free: cpu-scratch preset, colour-histogram retrieval");
        return None;
    }
    imagenet_mobilenet(args.offline)
}

/// XFeat's `xfeat.pt` for the demo's models (the `cpu-xfeat` preset), found where `reloc
/// weights` puts it; `None` (the `cpu` preset) without it, saying so.
fn demo_xfeat(args: &DemoArgs) -> Option<PathBuf> {
    if args.paper || args.weight_free || args.quick {
        return None;
    }
    match reloc_model::weights::find("xfeat", None, &reloc_model::weights::process_env) {
        Ok(p) => {
            eprintln!("[weights] XFeat: {} (the cpu-xfeat models)", p.display());
            Some(p)
        }
        Err(e) => {
            eprintln!("[weights] {e}\n[weights] no XFeat: the demo trains the cpu preset's models");
            None
        }
    }
}

/// torchvision's ImageNet MobileNetV2: found where `reloc train` looks, else fetched into
/// reloc's cache (unless `offline`); `None` with a printed reason when neither works.
pub fn imagenet_mobilenet(offline: bool) -> Option<PathBuf> {
    match reloc_model::weights::find("mobilenet_v2", None, &reloc_model::weights::process_env) {
        Ok(p) => {
            eprintln!("[weights] ImageNet MobileNetV2: {}", p.display());
            Some(p)
        }
        Err(e) if offline => {
            eprintln!("[weights] {e}\n[weights] --offline: no ImageNet MobileNetV2 (the weight-free variant runs)");
            None
        }
        Err(_) => {
            eprintln!("[weights] torchvision's mobilenet_v2-b0353104.pth is not on this machine; fetching it (once) into reloc's cache (--offline forbids this)");
            match crate::weights_cmd::fetch("mobilenet_v2", None) {
                Ok(p) => Some(p),
                Err(e) => {
                    eprintln!(
                        "[weights] fetching failed: {e:#}\n[weights] the weight-free variant runs"
                    );
                    None
                }
            }
        }
    }
}

pub fn run(args: &DemoArgs) -> Result<()> {
    // Flags and device first, before any work.
    let device = reloc_train::select_device(&args.device)?;
    let options = DemoOptions {
        preset: args.preset,
        quick: args.quick,
        paper: args.paper,
        seed: args.seed,
        mlp: args.mlp,
        imagenet_weights: demo_weights(args),
        xfeat_weights: demo_xfeat(args),
    };
    let report = demo::run(
        &options,
        &args.out,
        &device,
        &crate::progress::Bars::default(),
    )?;
    eprintln!("[demo] report: {}", report.display());
    Ok(())
}
