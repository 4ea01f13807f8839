//! `reloc run`: the method on the user's own dataset — the demo's stages ([`crate::runner`])
//! with defaults read from the dataset: the sparse depth it has (RGB-D or rendered depth, an
//! NVM or COLMAP model beside it), the built-in densifier as the dense prior, the scene preset
//! from its extent, and a training time estimate before a long run.

use std::path::{Path, PathBuf};

use reloc_data::Scene;
use serde::{Deserialize, Serialize};

use crate::check::CheckOptions;
use crate::depth::DepthOptions;
use crate::error::{bail, Result};
use crate::options::{DenseSource, FrameSplit, SevenScenesReading, SparseSource};
use crate::runner::{Confirm, RunPlan};

/// The training preset of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum RunPreset {
    /// torchvision's ImageNet MobileNetV2 frozen, the correlation head (CPU-sized).
    Cpu,
    /// The same backbone, spatial tokens into the paper's Transformer.
    CpuTokens,
    /// No weights: the whole small network trained from random weights.
    CpuScratch,
    /// The paper's: ResNet-34 fine-tuned, 1200 epochs (a GPU's work).
    Paper,
    /// XFeat frozen (its `xfeat.pt`), the correspondence head: the relative pose solved from
    /// soft matches and the NN's metric depth (beyond the paper; the best measured on the
    /// built-in street and on real redkitchen, BENCHMARKS.md). GeM retrieval on the ImageNet
    /// MobileNetV2.
    CpuXfeat,
}

impl RunPreset {
    pub fn name(self) -> &'static str {
        match self {
            Self::Cpu => "cpu",
            Self::CpuTokens => "cpu-tokens",
            Self::CpuScratch => "cpu-scratch",
            Self::Paper => "paper",
            Self::CpuXfeat => "cpu-xfeat",
        }
    }
    /// Whether the run needs torchvision's ImageNet MobileNetV2: as the frozen backbone
    /// (`cpu`, `cpu-tokens`) or for GeM retrieval beside another backbone (`cpu-xfeat`).
    pub fn uses_mobilenet(self) -> bool {
        matches!(self, Self::Cpu | Self::CpuTokens | Self::CpuXfeat)
    }
    /// Whether the preset's backbone is XFeat (its weights `xfeat.pt`).
    pub fn uses_xfeat(self) -> bool {
        self == Self::CpuXfeat
    }
}

/// Options of `reloc run` (`None`: read from the dataset or the preset).
#[derive(Clone, Debug)]
pub struct DatasetRunOptions {
    pub preset: RunPreset,
    pub scene_preset: Option<reloc_synth::ScenePreset>,
    pub sparse: Option<SparseSource>,
    pub dense: Option<DenseSource>,
    /// Working resolution (default 90 px, the CPU presets' size; 180 for `paper`).
    pub short_side: Option<u32>,
    pub epochs: Option<usize>,
    pub steps: Option<usize>,
    pub token_grid: Option<[usize; 2]>,
    pub mlp: bool,
    pub seed: u64,
    /// torchvision's ImageNet MobileNetV2 (found by the caller) for the `cpu*` presets and GeM
    /// retrieval.
    pub imagenet_weights: Option<PathBuf>,
    /// XFeat's `xfeat.pt` (found by the caller) for the `cpu-xfeat` preset.
    pub xfeat_weights: Option<PathBuf>,
    /// Smoke-test sizes: 2 epochs of 4 steps, the refinement's keypoints capped
    /// ([`reloc_refine::RefineConfig::smoke`]).
    pub quick: bool,
    /// Run even when the training estimate exceeds `confirm_above_secs`.
    pub yes: bool,
    pub confirm_above_secs: f64,
    pub reader: SevenScenesReading,
}

impl Default for DatasetRunOptions {
    fn default() -> Self {
        Self {
            preset: RunPreset::Cpu,
            scene_preset: None,
            sparse: None,
            dense: None,
            short_side: None,
            epochs: None,
            steps: None,
            token_grid: None,
            mlp: false,
            seed: 0,
            imagenet_weights: None,
            xfeat_weights: None,
            quick: false,
            yes: false,
            confirm_above_secs: 3.0 * 3600.0,
            reader: SevenScenesReading::File,
        }
    }
}

/// The sparse metric depth a dataset offers: its frames' own depth when every training frame
/// has it (RGB-D, rendered worlds, COLMAP dense maps), else an NVM model (`*.nvm`, Cambridge's
/// `reconstruction.nvm`) or a COLMAP model (`sparse/0`, `sparse`, or the folder itself) in
/// the dataset folder.
pub fn default_sparse(scene: &Scene) -> Result<SparseSource> {
    if scene.train_frames_have_depth() {
        return Ok(SparseSource::Dataset);
    }
    let root = if scene.root.is_dir() {
        scene.root.clone()
    } else {
        scene
            .root
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default()
    };
    let nvm = root.join("reconstruction.nvm");
    if nvm.is_file() {
        return Ok(SparseSource::Nvm(nvm));
    }
    if let Ok(entries) = std::fs::read_dir(&root) {
        let mut nvms: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("nvm")))
            .collect();
        nvms.sort();
        if let Some(p) = nvms.into_iter().next() {
            return Ok(SparseSource::Nvm(p));
        }
    }
    for dir in [root.join("sparse/0"), root.join("sparse"), root.clone()] {
        if ["cameras.txt", "cameras.bin"]
            .iter()
            .any(|f| dir.join(f).is_file())
        {
            return Ok(SparseSource::Colmap(dir));
        }
    }
    bail!(
        "{}: its training frames have no depth and there is no NVM or COLMAP model beside them; give the sparse depth with --sparse nvm:PATH or colmap:DIR",
        scene.root.display()
    )
}

/// The plan of `reloc run` on `scene`.
pub fn plan_for(scene: &Scene, opts: &DatasetRunOptions) -> Result<RunPlan> {
    let sparse = match &opts.sparse {
        Some(s) => s.clone(),
        None => default_sparse(scene)?,
    };
    let short_side = opts.short_side.unwrap_or(match opts.preset {
        RunPreset::Paper => 180,
        _ => 90,
    });
    let (epochs, steps) = if opts.quick {
        (
            Some(opts.epochs.unwrap_or(2)),
            Some(opts.steps.unwrap_or(4)),
        )
    } else {
        (opts.epochs, opts.steps)
    };
    if opts.preset.uses_xfeat() && opts.xfeat_weights.is_none() {
        bail!("the cpu-xfeat preset needs XFeat's xfeat.pt (`reloc weights fetch xfeat`, or RELOC_WEIGHTS); without it use --preset cpu");
    }
    Ok(RunPlan {
        train_weights: if opts.preset.uses_xfeat() {
            opts.xfeat_weights.clone()
        } else {
            None
        },
        title: format!("reloc run: {}", scene.name),
        depth: DepthOptions {
            sparse,
            dense: opts.dense.clone().unwrap_or(DenseSource::Densify),
            short_side: Some(short_side),
            split: FrameSplit::Train,
            seed: opts.seed,
            skip_bad: false,
        },
        check: CheckOptions {
            k: vec![2, 5, 10],
            stride: 10,
            short_side,
            splat_radius_px: 0,
        },
        train_preset: opts.preset.name().into(),
        cpu_replicas: crate::train::cpu_replicas(opts.preset.name()),
        epochs,
        steps,
        pool_refresh: None,
        token_grid: opts.token_grid,
        scene_preset: opts.scene_preset,
        imagenet_weights: if opts.preset.uses_mobilenet() {
            opts.imagenet_weights.clone()
        } else {
            None
        },
        mlp: opts.mlp,
        seed: opts.seed,
        confirm: Some(Confirm {
            above_secs: opts.confirm_above_secs,
            yes: opts.yes,
        }),
        reader: opts.reader,
        refine: Some({
            let cfg = reloc_refine::RefineConfig {
                seed: opts.seed,
                ..crate::refine::config_for(scene, opts.scene_preset)?
            };
            if opts.quick {
                cfg.smoke()
            } else {
                cfg
            }
        }),
        skipped: None,
    })
}
