//! `reloc train`: train the relative pose regressor on real and synthetic pairs.

use std::path::PathBuf;

use anyhow::{anyhow, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use reloc_train::{train, SynthMode, TrainConfig, TrainOutcome};

use crate::synth_cmd::{engine_for, load_training_views};

#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    #[arg(long)]
    pub dataset: PathBuf,
    /// Fused depth folder from `reloc depth` (its maps fix the working resolution).
    #[arg(long)]
    pub depth: PathBuf,
    /// Synthetic pairs: none (real only), in, out, auto.
    #[arg(long, default_value = "out")]
    pub synth: String,
    /// `cpu` (MobileNetV2 ImageNet, frozen, correlation head), `cpu-tokens` (the same backbone,
    /// spatial tokens into the Transformer), `cpu-scratch` (no weights needed), `paper`, or a
    /// TOML/JSON file with a full `TrainConfig`.
    #[arg(long, default_value = "cpu")]
    pub preset: String,
    /// Backbone: `mobilenet_v2`, `resnet18`, `resnet34`, `resnet50` (torchvision's networks;
    /// default: the preset's). Changing it keeps the preset's head, resized to the backbone.
    #[arg(long)]
    pub backbone: Option<String>,
    /// torchvision ImageNet weights of the backbone (`.pth` zip or legacy pickle,
    /// `.safetensors`); default: found in `$RELOC_WEIGHTS`, torch's hub cache, reloc's cache.
    #[arg(long)]
    pub backbone_weights: Option<PathBuf>,
    /// Start from random weights even where the preset loads ImageNet weights.
    #[arg(long)]
    pub no_pretrained: bool,
    /// Backbone layers kept fixed: `all`, `none` or K (the stem and the first K stages).
    #[arg(long)]
    pub freeze_backbone: Option<String>,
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
    #[arg(long)]
    pub token_grid: Option<String>,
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
    #[arg(long)]
    pub mlp: bool,
    /// The head: `transformer` (the paper's), `mlp` (the ablation's) or `correlation` (beyond
    /// the paper: an MLP on the correlation volume of the two feature maps). Default: the
    /// preset's.
    #[arg(long)]
    pub head: Option<String>,
    /// `outdoor` or `indoor` synthesis values (default by scene size).
    #[arg(long)]
    pub scene_preset: Option<String>,
    #[arg(long)]
    pub out: PathBuf,
    /// Continue from the last completed epoch in `--out`.
    #[arg(long)]
    pub resume: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the resolved training config as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// `cpu` (default), `cuda[:N]` or `wgpu` (GPU backends need `--features cuda|wgpu`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// The training config the arguments describe.
pub fn config_for(args: &TrainArgs) -> Result<TrainConfig> {
    let mut cfg = match TrainConfig::preset(&args.preset) {
        Some(c) => c,
        None => {
            let text = std::fs::read_to_string(&args.preset).with_context(|| {
                format!(
                    "--preset `{}`: not a preset ({}) and not a readable file",
                    args.preset,
                    TrainConfig::PRESETS.join(", ")
                )
            })?;
            if args.preset.ends_with(".json") {
                serde_json::from_str(&text)?
            } else {
                toml::from_str(&text).with_context(|| format!("parsing {}", args.preset))?
            }
        }
    };
    if let Some(e) = args.epochs {
        cfg.epochs = e;
    }
    if let Some(s) = args.steps {
        cfg.steps_per_epoch = s;
    }
    if let Some(name) = &args.backbone {
        cfg.model = with_backbone(cfg.model, name)?;
    }
    if let Some(lr) = args.lr {
        cfg.learning_rate = lr;
    }
    if let Some(x) = args.input_scale {
        cfg.input_scale = x;
    }
    let head = if args.mlp {
        Some("mlp")
    } else {
        args.head.as_deref()
    };
    if let Some(h) = head {
        cfg.model = with_head(cfg.model, h)?;
    }
    if let Some(g) = args.token_grid.as_deref() {
        let grid = g
            .split_once('x')
            .and_then(|(h, w)| Some([h.parse().ok()?, w.parse().ok()?]))
            .filter(|grid: &[usize; 2]| grid[0] > 0 && grid[1] > 0)
            .ok_or_else(|| anyhow!("--token-grid `{g}`: ROWSxCOLS, e.g. 3x5"))?;
        if let Some(t) = cfg.model.tokens.as_mut() {
            t.grid = grid;
        }
        let count = cfg.model.tokens_per_image();
        let flat = cfg.model.flat_embedding_dim()?;
        match &mut cfg.model.head {
            reloc_model::HeadConfig::Transformer(r) => r.tokens_per_image = count,
            reloc_model::HeadConfig::Mlp(m) => m.embed_dim = flat,
            reloc_model::HeadConfig::Correlation(c) => c.grid = grid,
        }
    }
    if let Some(f) = args.fill_holes {
        cfg.fill_holes = f;
    }
    if let Some(k) = args.pool_refresh {
        cfg.pool_refresh_epochs = k;
    }
    if args.no_pretrained {
        cfg.pretrained = false;
    }
    if let Some(f) = &args.freeze_backbone {
        cfg.freeze_backbone = reloc_model::Freeze::parse(f)
            .ok_or_else(|| anyhow!("--freeze-backbone `{f}`: all, none or a stage count"))?;
    }
    cfg.seed = args.seed;
    Ok(cfg)
}

/// The model with the head `name` (`transformer`, `mlp`, `correlation`) in place of the
/// preset's; a preset's head of that kind is kept as it is. A new Transformer or MLP takes the
/// CPU sizes on the model's embedding; a correlation head replaces spatial tokens (it reads the
/// feature map itself) and takes their grid when there were tokens.
pub fn with_head(
    mut model: reloc_model::ModelConfig,
    name: &str,
) -> Result<reloc_model::ModelConfig> {
    use reloc_model::HeadConfig;
    let (embedding, tokens, flat) = (
        model.embedding_dim()?,
        model.tokens_per_image(),
        model.flat_embedding_dim()?,
    );
    let channels = model.backbone.embedding_dim()?;
    let head = model.head.clone();
    model.head = match (name, head) {
        ("transformer", h @ HeadConfig::Transformer(_))
        | ("mlp", h @ HeadConfig::Mlp(_))
        | ("correlation", h @ HeadConfig::Correlation(_)) => h,
        ("transformer", _) => HeadConfig::Transformer(reloc_model::RprConfig {
            embed_dim: embedding,
            tokens_per_image: tokens,
            ..reloc_model::RprConfig::cpu()
        }),
        ("mlp", _) => HeadConfig::Mlp(reloc_model::MlpHeadConfig {
            embed_dim: flat,
            ..reloc_model::MlpHeadConfig::cpu()
        }),
        ("correlation", _) => {
            let defaults = reloc_model::CorrelationConfig::cpu();
            let grid = model.tokens.take().map_or(defaults.grid, |t| t.grid);
            HeadConfig::Correlation(reloc_model::CorrelationConfig {
                embed_dim: channels,
                grid,
                ..defaults
            })
        }
        (other, _) => return Err(anyhow!("--head `{other}`: transformer, mlp or correlation")),
    };
    Ok(model)
}

/// The model with the torchvision backbone `name` in place of the preset's; the head's input
/// size follows (pooled embeddings: the backbone's channels; spatial tokens: unchanged).
pub fn with_backbone(
    mut model: reloc_model::ModelConfig,
    name: &str,
) -> Result<reloc_model::ModelConfig> {
    model.backbone = match name {
        "mobilenet_v2" => reloc_model::BackboneConfig::mobilenet_v2(),
        n => match n.strip_prefix("resnet").and_then(|d| d.parse::<u32>().ok()) {
            Some(d @ (18 | 34 | 50)) => reloc_model::BackboneConfig::resnet(d),
            _ => {
                return Err(anyhow!(
                    "--backbone `{name}`: mobilenet_v2, resnet18, resnet34 or resnet50"
                ))
            }
        },
    };
    let channels = model.backbone.embedding_dim()?;
    if let reloc_model::HeadConfig::Correlation(c) = &mut model.head {
        c.embed_dim = channels;
    } else if model.tokens.is_none() {
        let e = channels * model.embedding_grid[0] * model.embedding_grid[1];
        match &mut model.head {
            reloc_model::HeadConfig::Transformer(r) => r.embed_dim = e,
            reloc_model::HeadConfig::Mlp(m) => m.embed_dim = e,
            reloc_model::HeadConfig::Correlation(_) => {}
        }
    }
    Ok(model)
}

/// The ImageNet weights file of a config's backbone (`explicit`, else the search of
/// `reloc_model::weights::find`), or `None` when the config does not start from weights.
pub fn backbone_weights(
    cfg: &TrainConfig,
    explicit: Option<&std::path::Path>,
) -> Result<Option<PathBuf>> {
    if !cfg.pretrained {
        return Ok(None);
    }
    let name = cfg.model.backbone.torchvision_name();
    let path = reloc_model::weights::find(&name, explicit, &reloc_model::weights::process_env)?;
    Ok(Some(path))
}

pub fn run(args: &TrainArgs) -> Result<TrainOutcome> {
    let mode = SynthMode::parse(&args.synth)
        .ok_or_else(|| anyhow!("--synth `{}`: none, in, out or auto", args.synth))?;
    let cfg = config_for(args)?;
    if args.print_config {
        println!("{}", toml::to_string_pretty(&cfg)?);
        return Ok(TrainOutcome {
            checkpoint: PathBuf::new(),
            metrics: Vec::new(),
            real_pairs: 0,
            features_from_cache: false,
        });
    }
    let (_scene, views) = load_training_views(&args.dataset, &args.depth)?;
    let (engine, scene_preset) = engine_for(
        views,
        if mode == SynthMode::Auto {
            "auto"
        } else {
            "out"
        },
        args.scene_preset.as_deref(),
    )?;
    let mut cfg = cfg;
    // Outdoor/indoor loss weights (Eq. 3): (β, γ) = (3, 0) outdoor, (0, 0) indoor; outdoors
    // the config's own β stands.
    if scene_preset == reloc_synth::ScenePreset::Indoor {
        (cfg.beta, cfg.gamma) = reloc_synth::ScenePreset::Indoor.loss_weights();
    }
    let total = cfg.epochs.saturating_mul(cfg.steps_per_epoch.max(1)) as u64;
    let bar = ProgressBar::new(total).with_message(format!("training ({})", args.synth));
    bar.set_style(
        ProgressStyle::with_template(
            "{msg} {bar:30} {pos}/{len} steps [{elapsed} < {eta}] {prefix}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let progress = |epoch: usize, step: usize, steps: usize, loss: f64| {
        bar.set_length(cfg.epochs.saturating_mul(steps) as u64);
        bar.set_position((epoch * steps + step) as u64);
        bar.set_prefix(format!("epoch {} loss {loss:.3}", epoch + 1));
    };
    let device = reloc_train::select_device(&args.device)?;
    let weights = backbone_weights(&cfg, args.backbone_weights.as_deref())?;
    let outcome = train(
        &engine,
        &cfg,
        mode,
        &args.out,
        args.resume,
        &device,
        weights.as_deref(),
        args.feature_cache.as_deref(),
        &progress,
    )?;
    bar.finish_and_clear();
    if let (true, Some(dir)) = (outcome.features_from_cache, &args.feature_cache) {
        eprintln!("train: real views' features read from {}", dir.display());
    }
    write_curves(&args.out, &outcome.metrics)?;
    if let (Some(first), Some(last)) = (outcome.metrics.first(), outcome.metrics.last()) {
        eprintln!(
            "train ({}): {} real pairs; loss {:.3} -> {:.3}; validation median {:.2} m / {:.1} deg -> {:.2} m / {:.1} deg; {:.1} pairs/s; checkpoint {}",
            args.synth, outcome.real_pairs, first.loss, last.loss, first.val_median_translation_m, first.val_median_rotation_deg,
            last.val_median_translation_m, last.val_median_rotation_deg, last.pairs_per_second, outcome.checkpoint.display()
        );
    }
    Ok(outcome)
}

/// `loss_curve.png` (Eq. 3 loss and its two terms per epoch) and `val_curve.png` (validation
/// median errors per epoch) beside the checkpoint.
pub fn write_curves(out: &std::path::Path, metrics: &[reloc_train::EpochMetrics]) -> Result<()> {
    let series = |f: &dyn Fn(&reloc_train::EpochMetrics) -> f64| -> Vec<(f64, f64)> {
        metrics
            .iter()
            .map(|m| (m.epoch as f64 + 1.0, f(m)))
            .collect()
    };
    crate::plots::lines_png(
        &out.join("loss_curve.png"),
        "Training loss (Eq. 3) per epoch",
        "epoch",
        "loss",
        &[
            ("total (weighted)".to_string(), series(&|m| m.loss)),
            ("quaternion L1".to_string(), series(&|m| m.loss_quaternion)),
            (
                "translation L1 (m)".to_string(),
                series(&|m| m.loss_translation_m),
            ),
        ],
    )?;
    crate::plots::lines_png(
        &out.join("val_curve.png"),
        "Validation median error per epoch (held-out real pairs)",
        "epoch",
        "m / deg",
        &[
            (
                "translation (m)".to_string(),
                series(&|m| m.val_median_translation_m),
            ),
            (
                "rotation (deg)".to_string(),
                series(&|m| m.val_median_rotation_deg),
            ),
        ],
    )
}
