//! The demo: the whole method on a built-in world (world generation, then the [`RunPlan`] of
//! the runner with simulated sparse MVS depth and a simulated dense prior), resumable, with a
//! report.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::check::CheckOptions;
use crate::depth::DepthOptions;
use crate::error::{fs, Result};
use crate::options::{DenseSource, FrameSplit, SparseSource, WorldPreset};
use crate::runner::{run_plan, run_stage, RunPlan};
use crate::world::{self, WorldOptions};
use crate::Progress;

/// Options of the demo.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DemoOptions {
    pub preset: WorldPreset,
    /// Smoke-test size: tiny images and few frames.
    pub quick: bool,
    /// The paper's sizes (for a GPU): full-size images and frame counts, the `paper` preset.
    pub paper: bool,
    pub seed: u64,
    /// Also train the MLP head of the ablation (paper Table 3) on Out-of-Distribution pairs.
    pub mlp: bool,
    /// torchvision's ImageNet MobileNetV2 (found or fetched by the caller): the `cpu` preset and
    /// GeM retrieval; `None`: the weight-free `cpu-scratch` preset and colour-histogram
    /// retrieval.
    pub imagenet_weights: Option<PathBuf>,
    /// XFeat's `xfeat.pt` (found by the caller): with the ImageNet weights, the models are the
    /// `cpu-xfeat` preset's (the correspondence head, which reads the pose from XFeat's
    /// matches and the map's depth); without it the `cpu` preset's.
    #[serde(default)]
    pub xfeat_weights: Option<PathBuf>,
}

/// XFeat's `xfeat.pt` where `reloc weights` looks for it (`$RELOC_WEIGHTS`, reloc's cache):
/// the demo's [`DemoOptions::xfeat_weights`] when it is there.
pub fn xfeat_weights_found() -> Option<PathBuf> {
    reloc_model::weights::find("xfeat", None, &reloc_model::weights::process_env).ok()
}

/// Runs the demo into `out` and returns the path of `report.md`. The training device is
/// `device`; messages and progress go to `progress`.
pub fn run(
    args: &DemoOptions,
    out: &Path,
    device: &burn::tensor::Device,
    progress: &dyn Progress,
) -> Result<PathBuf> {
    fs::create_dir_all(out)?;
    let (size, frames) = match (args.quick, args.paper, args.preset) {
        (true, _, WorldPreset::Room) => (Some((128, 96)), Some((60, 60))),
        (true, _, _) => (Some((128, 72)), Some((60, 90))),
        (_, true, _) => (None, None),
        (_, _, WorldPreset::Room) => (Some((160, 120)), None),
        _ => (Some((160, 90)), None),
    };
    let world_dir = out.join("world");
    let dataset = world_dir.join("dataset");
    let mut timings = Vec::new();
    let gen = WorldOptions {
        preset: args.preset,
        seed: args.seed,
        size,
        frames,
        format: reloc_world::OutputFormat::Reloc,
        overwrite: true,
    };
    run_stage(out, "world", &mut timings, progress, |_| {
        let s = world::generate(&gen, &dataset, progress)?;
        fs::write_json(
            &world_dir.join("world_config.json"),
            &world::config_for(&gen)?,
        )?;
        Ok(s)
    })?;
    let scene = reloc_data::open(&dataset)?;
    let weights = if args.paper {
        None
    } else {
        args.imagenet_weights.clone()
    };
    let xfeat = if weights.is_some() && !args.quick {
        args.xfeat_weights.clone()
    } else {
        None
    };
    // With ImageNet weights the backbone is frozen and a step runs the correlation head on
    // cached features (~0.03 s), so the run affords 1,600 steps on one pool of synthetic views
    // (rotation keeps improving with steps: docs/experiments/retrieval-and-regressor.md); the weight-free preset trains the
    // whole network on images (~0.7 s a step).
    let (epochs, steps) = if args.quick {
        (2, 4)
    } else if args.paper {
        (1200, 0)
    } else if weights.is_some() {
        (4, 400)
    } else {
        (6, 25)
    };
    let train_preset: String = if args.paper {
        "paper"
    } else if weights.is_some() && xfeat.is_some() {
        "cpu-xfeat"
    } else if weights.is_some() {
        "cpu"
    } else {
        "cpu-scratch"
    }
    .into();
    let plan = RunPlan {
        cpu_replicas: crate::train::cpu_replicas(&train_preset),
        train_preset,
        title: format!("reloc demo: built-in `{}` world", args.preset.name()),
        depth: DepthOptions {
            sparse: SparseSource::Simulate,
            dense: DenseSource::Simulate,
            short_side: None,
            split: FrameSplit::Train,
            seed: args.seed,
            skip_bad: false,
        },
        check: CheckOptions {
            k: vec![2, 5, 10],
            stride: 4,
            short_side: 0,
            splat_radius_px: 0,
        },
        epochs: Some(epochs),
        steps: Some(steps),
        pool_refresh: (weights.is_some() && !args.paper).then_some(4),
        token_grid: None,
        scene_preset: None,
        imagenet_weights: weights,
        train_weights: xfeat,
        mlp: args.mlp,
        seed: args.seed,
        confirm: None,
        reader: Default::default(),
        refine: Some(demo_refine_config(&scene, args)?),
        skipped: None,
    };
    run_plan(&scene, &plan, out, device, progress, timings)
}

/// The demo's refinement: the scene's preset; the weight-free variant (no ImageNet weights, not
/// `--paper`) takes the preset's non-learned fallback (SIFT outdoors, ORB indoors), so that it
/// reads no weights at all and gives the same answer on every machine. `--quick` caps the
/// keypoints ([`reloc_refine::RefineConfig::smoke`]).
fn demo_refine_config(
    scene: &reloc_data::Scene,
    args: &DemoOptions,
) -> Result<reloc_refine::RefineConfig> {
    let preset = reloc_refine::RefineConfig {
        seed: args.seed,
        ..crate::refine::config_for(scene, None)?
    };
    let cfg = if args.imagenet_weights.is_none() && !args.paper {
        preset.fallen_back().unwrap_or(preset)
    } else {
        preset
    };
    Ok(if args.quick { cfg.smoke() } else { cfg })
}
