//! `reloc train`: train the relative pose regressor on real and synthetic pairs.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_model::Freeze;
use reloc_pipeline::options::{BackboneName, HeadKind, TrainPreset};
use reloc_pipeline::train::{self, synth_mode_name, TrainOptions};
use reloc_synth::ScenePreset;
use reloc_train::{SynthMode, TrainOutcome};

#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// Dataset folder: its training split is the training set.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Fused depth folder from `reloc depth` (its maps fix the working resolution).
    #[arg(long)]
    pub depth: PathBuf,
    /// Synthetic pairs: none (real only), in, out, auto.
    #[arg(long, default_value = "out", value_parser = crate::synth_mode_parser())]
    pub synth: SynthMode,
    /// `cpu` (MobileNetV2 ImageNet, frozen, correlation head), `cpu-xfeat` (XFeat frozen, its
    /// weights `xfeat.pt`; the correspondence head, which solves the pose from soft matches and
    /// the NN's metric depth), `cpu-tokens` (the same backbone as `cpu`,
    /// spatial tokens into the Transformer), `cpu-scratch` (no weights needed), `paper`, or a
    /// TOML/JSON file with a full `TrainConfig`.
    #[arg(long, default_value = "cpu")]
    pub preset: TrainPreset,
    /// Backbone (torchvision's networks; default: the preset's). Changing it keeps the preset's
    /// head, resized to the backbone.
    #[arg(long, value_enum)]
    pub backbone: Option<BackboneName>,
    /// torchvision ImageNet weights of the backbone (`.pth` zip or legacy pickle,
    /// `.safetensors`); default: found in `$RELOC_WEIGHTS`, torch's hub cache, reloc's cache.
    #[arg(long)]
    pub backbone_weights: Option<PathBuf>,
    /// Start from random weights even where the preset loads ImageNet weights.
    #[arg(long)]
    pub no_pretrained: bool,
    /// Backbone layers kept fixed: `all`, `none` or K (the stem and the first K stages).
    #[arg(long, value_parser = parse_freeze)]
    pub freeze_backbone: Option<Freeze>,
    /// Override the learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// With a frozen backbone: redraw the pool of synthetic views every N epochs.
    #[arg(long)]
    pub pool_refresh: Option<usize>,
    /// The network sees the views resized by this factor (default: the preset's).
    #[arg(long)]
    pub input_scale: Option<f64>,
    /// With a frozen backbone: keep the real views' features in this folder and reuse them when
    /// the same images, weights, backbone, grid and input size come again (e.g. the same
    /// dataset trained with another `--synth`).
    #[arg(long)]
    pub feature_cache: Option<PathBuf>,
    /// Grid `ROWSxCOLS` of the spatial tokens or of the correlation head (default: the
    /// preset's; the correlation grid is best the whole feature map, 1/32 of the image).
    #[arg(long, value_parser = reloc_pipeline::options::parse_grid)]
    pub token_grid: Option<[usize; 2]>,
    /// Fill the holes of synthetic views with the nearest projected pixel (`true`/`false`;
    /// default: the preset's).
    #[arg(long)]
    pub fill_holes: Option<bool>,
    /// Override the number of epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Override the steps per epoch.
    #[arg(long)]
    pub steps: Option<usize>,
    /// Use the MLP head of the ablation instead of the Transformer (= `--head mlp`).
    #[arg(long, conflicts_with = "head")]
    pub mlp: bool,
    /// The head: `transformer` (the paper's), `mlp` (the ablation's) or `correlation` (beyond
    /// the paper: an MLP on the correlation volume of the two feature maps). Default: the
    /// preset's.
    #[arg(long, value_enum)]
    pub head: Option<HeadKind>,
    /// `outdoor` or `indoor` synthesis values (default by scene size).
    #[arg(long = "scene", value_parser = crate::scene_preset_parser())]
    pub scene_preset: Option<ScenePreset>,
    /// Output folder: the checkpoint, `state.json`, the training config and curves.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue from the last completed epoch in `--out`.
    #[arg(long)]
    pub resume: bool,
    /// Seed of every random choice: the same seed gives the same output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the resolved training config as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// `cpu` (default), `cuda[:N]` or `wgpu` (GPU backends need `--features cuda|wgpu`).
    #[arg(long)]
    pub device: Option<String>,
    /// Data-parallel training on several devices, e.g. `cuda:0,cuda:1`: one replica each, every
    /// batch split between them, gradients all-reduced each step (burn-collective). Replaces
    /// `--device`.
    #[arg(long, value_delimiter = ',', num_args = 1.., conflicts_with = "device")]
    pub devices: Vec<String>,
    /// Data-parallel training across this many machines: each runs `reloc train` with the same
    /// data, config and seed, its own `--node-rank`, the same `--orchestrator` (started with
    /// `reloc orchestrator`), and its own `--node-address`.
    #[arg(long, requires_all = ["node_rank", "orchestrator", "node_address"])]
    pub nodes: Option<u32>,
    /// This machine's index in `0..nodes`.
    #[arg(long, requires = "nodes")]
    pub node_rank: Option<u32>,
    /// The orchestrator, `ws://HOST:PORT` (`reloc orchestrator --port PORT` on one machine).
    #[arg(long, requires = "nodes")]
    pub orchestrator: Option<String>,
    /// Where the other machines reach this one, `ws://HOST:PORT` (this process listens on PORT).
    #[arg(long, requires = "nodes")]
    pub node_address: Option<String>,
}

impl TrainArgs {
    /// The devices (and node) this process trains on.
    pub fn placement(&self) -> Result<reloc_train::Placement> {
        let names: Vec<&str> = if self.devices.is_empty() {
            vec![self.device.as_deref().unwrap_or("cpu")]
        } else {
            self.devices.iter().map(|d| d.as_str()).collect()
        };
        let devices = names
            .iter()
            .map(|n| reloc_train::select_device(n))
            .collect::<Result<Vec<_>, _>>()?;
        let node = match (
            self.nodes,
            self.node_rank,
            &self.orchestrator,
            &self.node_address,
        ) {
            (Some(nodes), Some(rank), Some(orchestrator), Some(address)) => {
                Some(reloc_train::NodeSetup {
                    nodes,
                    rank,
                    orchestrator: orchestrator.clone(),
                    address: address.clone(),
                })
            }
            _ => None,
        };
        Ok(reloc_train::Placement { devices, node })
    }
}

fn parse_freeze(s: &str) -> Result<Freeze, String> {
    Freeze::parse(s).ok_or_else(|| format!("`{s}`: all, none or a stage count"))
}

impl TrainArgs {
    /// The pipeline's options.
    pub fn options(&self) -> TrainOptions {
        TrainOptions {
            synth: self.synth,
            preset: self.preset.clone(),
            backbone: self.backbone,
            backbone_weights: self.backbone_weights.clone(),
            no_pretrained: self.no_pretrained,
            freeze_backbone: self.freeze_backbone,
            lr: self.lr,
            pool_refresh: self.pool_refresh,
            input_scale: self.input_scale,
            feature_cache: self.feature_cache.clone(),
            token_grid: self.token_grid,
            fill_holes: self.fill_holes,
            epochs: self.epochs,
            steps: self.steps,
            head: if self.mlp {
                Some(HeadKind::Mlp)
            } else {
                self.head
            },
            scene_preset: self.scene_preset,
            resume: self.resume,
            seed: self.seed,
        }
    }
}

pub fn run(args: &TrainArgs) -> Result<Option<TrainOutcome>> {
    let options = args.options();
    if args.print_config {
        println!("{}", toml::to_string_pretty(&train::config_for(&options)?)?);
        return Ok(None);
    }
    let placement = args.placement()?;
    let opened = crate::dataset::open_for(
        &args.dataset,
        reloc_pipeline::screen::Needs::images(reloc_pipeline::options::FrameSplit::All),
    )?;
    let outcome = train::run(
        &opened.scene,
        &args.depth,
        &options,
        &args.out,
        &placement,
        &crate::progress::Bars::default(),
    )?;
    opened.finish(&args.out, false, &[])?;
    if let (true, Some(dir)) = (outcome.features_from_cache, &args.feature_cache) {
        eprintln!("train: real views' features read from {}", dir.display());
    }
    if let (Some(first), Some(last)) = (outcome.metrics.first(), outcome.metrics.last()) {
        eprintln!(
            "train ({}): {} real pairs; loss {:.3} -> {:.3}; validation median {:.2} m / {:.1} deg -> {:.2} m / {:.1} deg; {:.1} pairs/s; checkpoint {}",
            synth_mode_name(args.synth), outcome.real_pairs, first.loss, last.loss, first.val_median_translation_m, first.val_median_rotation_deg,
            last.val_median_translation_m, last.val_median_rotation_deg, last.pairs_per_second, outcome.checkpoint.display()
        );
    }
    Ok(Some(outcome))
}
