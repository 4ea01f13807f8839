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
    /// `cpu`, `paper`, or a TOML/JSON file with a full `TrainConfig`.
    #[arg(long, default_value = "cpu")]
    pub preset: String,
    /// Override the number of epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Override the steps per epoch.
    #[arg(long)]
    pub steps: Option<usize>,
    /// Use the MLP head of the ablation instead of the Transformer.
    #[arg(long)]
    pub mlp: bool,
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
                    "--preset `{}`: not cpu/paper and not a readable file",
                    args.preset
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
    if args.mlp {
        let embed_dim = cfg.model.embedding_dim()?;
        cfg.model = reloc_model::ModelConfig {
            head: reloc_model::HeadConfig::Mlp(reloc_model::MlpHeadConfig {
                embed_dim,
                ..reloc_model::MlpHeadConfig::cpu()
            }),
            ..cfg.model
        };
    }
    cfg.seed = args.seed;
    Ok(cfg)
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
        });
    }
    let (_scene, views) = load_training_views(&args.dataset, &args.depth)?;
    let engine = engine_for(
        views,
        if mode == SynthMode::Auto {
            "auto"
        } else {
            "out"
        },
        args.scene_preset.as_deref(),
    )?;
    let mut cfg = cfg;
    // Outdoor/indoor loss weights (Eq. 3): (β, γ) = (3, 0) outdoor, (0, 0) indoor.
    if engine.synth.source_max_rotation_deg < 20.0 {
        cfg.beta = 0.0;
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
    let outcome = train(
        &engine,
        &cfg,
        mode,
        &args.out,
        args.resume,
        &device,
        &progress,
    )?;
    bar.finish_and_clear();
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
