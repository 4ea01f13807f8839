//! Training the relative pose regressor on real and synthetic pairs (paper Sec. 3.3): the
//! config that the options describe ([`config_for`]), the run itself ([`run`]: training views,
//! synthesis engine, scene-preset loss weights, `reloc_train::train`) and its curves.

use std::path::{Path, PathBuf};

use reloc_data::Scene;
use reloc_model::Freeze;
use reloc_synth::ScenePreset;
use reloc_train::{train, Placement, SynthMode, TrainConfig, TrainOutcome};
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::options::{BackboneName, HeadKind, TrainPreset, ViewMode};
use crate::synth::{engine_for, load_training_views};
use crate::Progress;

/// Options of the training stage: a preset and what the user overrides (`None`: the preset's).
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Synthetic pairs: none (real only), In-, Out-of-Distribution, auto.
    pub synth: SynthMode,
    pub preset: TrainPreset,
    pub backbone: Option<BackboneName>,
    /// torchvision ImageNet weights of the backbone (default: searched).
    pub backbone_weights: Option<PathBuf>,
    /// Start from random weights even where the preset loads ImageNet weights.
    pub no_pretrained: bool,
    pub freeze_backbone: Option<Freeze>,
    pub lr: Option<f64>,
    /// With a frozen backbone: redraw the pool of synthetic views every N epochs.
    pub pool_refresh: Option<usize>,
    pub input_scale: Option<f64>,
    /// With a frozen backbone: the real views' features are kept (and found again) here.
    pub feature_cache: Option<PathBuf>,
    /// Grid of the spatial tokens or of the correlation head.
    pub token_grid: Option<[usize; 2]>,
    pub fill_holes: Option<bool>,
    pub epochs: Option<usize>,
    pub steps: Option<usize>,
    pub head: Option<HeadKind>,
    /// Synthesis values and loss weights (default: detected from the scene's extent).
    pub scene_preset: Option<ScenePreset>,
    /// Continue from the last completed epoch in the output folder.
    pub resume: bool,
    pub seed: u64,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            synth: SynthMode::Out,
            preset: TrainPreset::Named("cpu".into()),
            backbone: None,
            backbone_weights: None,
            no_pretrained: false,
            freeze_backbone: None,
            lr: None,
            pool_refresh: None,
            input_scale: None,
            feature_cache: None,
            token_grid: None,
            fill_holes: None,
            epochs: None,
            steps: None,
            head: None,
            scene_preset: None,
            resume: false,
            seed: 0,
        }
    }
}

/// The name of a synthesis mode as the command line writes it.
/// Data-parallel replicas a training preset takes on the CPU by default in `reloc demo` and
/// `reloc run`: 2 for `cpu-xfeat`, whose correspondence head's many small solver operations
/// leave a core idle (measured on 2 cores: 11.0 s an epoch of 100 steps against 17.7 s with
/// one, BENCHMARKS.md), 1 for the others (the `cpu` correlation head: 3.1 s against 2.5 s).
pub fn cpu_replicas(preset: &str) -> usize {
    if preset == "cpu-xfeat" {
        2
    } else {
        1
    }
}

pub fn synth_mode_name(mode: SynthMode) -> &'static str {
    match mode {
        SynthMode::None => "none",
        SynthMode::In => "in",
        SynthMode::Out => "out",
        SynthMode::Auto => "auto",
    }
}

/// The training config the options describe.
pub fn config_for(args: &TrainOptions) -> Result<TrainConfig> {
    let mut cfg = args.preset.load()?;
    if let Some(e) = args.epochs {
        cfg.epochs = e;
    }
    if let Some(s) = args.steps {
        cfg.steps_per_epoch = s;
    }
    if let Some(name) = args.backbone {
        cfg.model = with_backbone(cfg.model, name)?;
    }
    if let Some(lr) = args.lr {
        cfg.learning_rate = lr;
    }
    if let Some(x) = args.input_scale {
        cfg.input_scale = x;
    }
    if let Some(h) = args.head {
        cfg.model = with_head(cfg.model, h)?;
    }
    if let Some(grid) = args.token_grid {
        if let Some(t) = cfg.model.tokens.as_mut() {
            t.grid = grid;
        }
        let count = cfg.model.tokens_per_image();
        let flat = cfg.model.flat_embedding_dim()?;
        match &mut cfg.model.head {
            reloc_model::HeadConfig::Transformer(r) => r.tokens_per_image = count,
            reloc_model::HeadConfig::Mlp(m) => m.embed_dim = flat,
            reloc_model::HeadConfig::Correlation(c) => c.grid = grid,
            reloc_model::HeadConfig::Correspondence(c) => c.grid = grid,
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
    if let Some(f) = args.freeze_backbone {
        cfg.freeze_backbone = f;
    }
    cfg.seed = args.seed;
    Ok(cfg)
}

/// The model with the head `name` in place of the
/// preset's; a preset's head of that kind is kept as it is. A new Transformer or MLP takes the
/// CPU sizes on the model's embedding; a correlation head replaces spatial tokens (it reads the
/// feature map itself) and takes their grid when there were tokens.
pub fn with_head(
    mut model: reloc_model::ModelConfig,
    name: HeadKind,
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
        (HeadKind::Transformer, h @ HeadConfig::Transformer(_))
        | (HeadKind::Mlp, h @ HeadConfig::Mlp(_))
        | (HeadKind::Correlation, h @ HeadConfig::Correlation(_)) => h,
        (HeadKind::Transformer, _) => HeadConfig::Transformer(reloc_model::RprConfig {
            embed_dim: embedding,
            tokens_per_image: tokens,
            ..reloc_model::RprConfig::cpu()
        }),
        (HeadKind::Mlp, _) => HeadConfig::Mlp(reloc_model::MlpHeadConfig {
            embed_dim: flat,
            ..reloc_model::MlpHeadConfig::cpu()
        }),
        (HeadKind::Correlation, _) => {
            let defaults = reloc_model::CorrelationConfig::cpu();
            let grid = model.tokens.take().map_or(defaults.grid, |t| t.grid);
            HeadConfig::Correlation(reloc_model::CorrelationConfig {
                embed_dim: channels,
                grid,
                ..defaults
            })
        }
    };
    Ok(model)
}

/// The model with the torchvision backbone `name` in place of the preset's; the head's input
/// size follows (pooled embeddings: the backbone's channels; spatial tokens: unchanged).
pub fn with_backbone(
    mut model: reloc_model::ModelConfig,
    name: BackboneName,
) -> Result<reloc_model::ModelConfig> {
    model.backbone = name.config();
    let channels = model.backbone.embedding_dim()?;
    if let reloc_model::HeadConfig::Correlation(c) = &mut model.head {
        c.embed_dim = channels;
    } else if let reloc_model::HeadConfig::Correspondence(c) = &mut model.head {
        c.embed_dim = channels;
    } else if model.tokens.is_none() {
        let e = channels * model.embedding_grid[0] * model.embedding_grid[1];
        match &mut model.head {
            reloc_model::HeadConfig::Transformer(r) => r.embed_dim = e,
            reloc_model::HeadConfig::Mlp(m) => m.embed_dim = e,
            reloc_model::HeadConfig::Correlation(_)
            | reloc_model::HeadConfig::Correspondence(_) => {}
        }
    }
    Ok(model)
}

/// The ImageNet weights file of a config's backbone (`explicit`, else the search of
/// `reloc_model::weights::find`), or `None` when the config does not start from weights.
pub fn backbone_weights(cfg: &TrainConfig, explicit: Option<&Path>) -> Result<Option<PathBuf>> {
    if !cfg.pretrained {
        return Ok(None);
    }
    let name = cfg.model.backbone.torchvision_name();
    let path = reloc_model::weights::find(&name, explicit, &reloc_model::weights::process_env)?;
    Ok(Some(path))
}

/// Trains on the training views of `scene` with fused depth from `depth_dir` into `out`
/// (checkpoint, `state.json`, `metrics.jsonl`, `config.json`, curves); resumes when
/// `args.resume` and `out` holds a run.
pub fn run(
    scene: &Scene,
    depth_dir: &Path,
    args: &TrainOptions,
    out: &Path,
    placement: &Placement,
    progress: &dyn Progress,
) -> Result<TrainOutcome> {
    let mut cfg = config_for(args)?;
    let weights = backbone_weights(&cfg, args.backbone_weights.as_deref())?;
    let views = load_training_views(scene, depth_dir, progress)?;
    let mode = if args.synth == SynthMode::Auto {
        ViewMode::Auto
    } else {
        ViewMode::Out
    };
    let (engine, scene_preset) = engine_for(views, mode, args.scene_preset)?;
    // Outdoor/indoor loss weights (Eq. 3): (β, γ) = (3, 0) outdoor, (0, 0) indoor; outdoors
    // the config's own β stands.
    if scene_preset == ScenePreset::Indoor {
        (cfg.beta, cfg.gamma) = ScenePreset::Indoor.loss_weights();
    }
    let total = cfg.epochs.saturating_mul(cfg.steps_per_epoch.max(1)) as u64;
    progress.start(
        &format!("training ({})", synth_mode_name(args.synth)),
        total,
    );
    let epochs = cfg.epochs;
    let on_step = |epoch: usize, step: usize, steps: usize, loss: f64| {
        progress.set_total(epochs.saturating_mul(steps) as u64);
        progress.set((epoch * steps + step) as u64);
        progress.status(&format!("epoch {} loss {loss:.3}", epoch + 1));
    };
    let outcome = train(
        &engine,
        &cfg,
        args.synth,
        out,
        args.resume,
        placement,
        weights.as_deref(),
        args.feature_cache.as_deref(),
        &on_step,
    )?;
    progress.finish();
    for w in &outcome.warnings {
        progress.message(&format!("warning: {w}"));
    }
    write_curves(out, &outcome.metrics)?;
    Ok(outcome)
}

/// `loss_curve.png` (Eq. 3 loss and its two terms per epoch) and `val_curve.png` (validation
/// median errors per epoch) beside the checkpoint.
pub fn write_curves(out: &Path, metrics: &[reloc_train::EpochMetrics]) -> Result<()> {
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

/// A training time estimate from a short timed probe ([`estimate`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Estimate {
    /// Optimiser steps of the whole run (epochs × steps per epoch).
    pub steps: usize,
    /// Measured time of one step.
    pub secs_per_step: f64,
    /// Steps the probe ran.
    pub probe_steps: usize,
    /// Time of a model's set-up (loading the views, the real views' features of a frozen
    /// backbone).
    pub overhead_secs: f64,
    /// With a frozen backbone: pools of synthetic views the run draws, and the probe's time for
    /// one (its views synthesised and their features computed).
    pub pools: usize,
    pub secs_per_pool: f64,
    /// The estimate for one model.
    pub total_secs: f64,
}

/// Estimates the time of training one model with `args` by training it for a few steps into
/// `probe_dir` (removed afterwards): set-up time + all steps at the probe's time per step.
pub fn estimate(
    scene: &Scene,
    depth_dir: &Path,
    args: &TrainOptions,
    probe_dir: &Path,
    placement: &Placement,
) -> Result<Estimate> {
    let cfg = config_for(args)?;
    let probe_steps = 5;
    let probe = TrainOptions {
        epochs: Some(1),
        steps: Some(probe_steps),
        resume: false,
        // A step takes as long from random weights: the probe needs no weights file.
        no_pretrained: true,
        // The real views' features of a frozen backbone are found again by the run.
        ..args.clone()
    };
    let clock = StepClock::default();
    let t = std::time::Instant::now();
    let outcome = run(scene, depth_dir, &probe, probe_dir, placement, &clock)?;
    let wall = t.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(probe_dir);
    let times = clock.times.into_inner().unwrap_or_default();
    let train_start = clock.train_start.into_inner().ok().flatten().unwrap_or(0.0);
    // Time per step between the first and the last step's report; before the first step: the
    // set-up (views, real features) up to the training's start, then the first pool.
    let (first, last) = match (times.first(), times.last()) {
        (Some(f), Some(l)) if times.len() > 1 => (*f, *l),
        _ => (wall, wall),
    };
    let secs_per_step = ((last - first) / (times.len().max(2) - 1) as f64).max(1e-9);
    let steps = cfg.epochs.saturating_mul(cfg.steps_for(outcome.real_pairs));
    let frozen = cfg.freeze_backbone == reloc_model::Freeze::All;
    let (pools, secs_per_pool) = if frozen {
        (
            cfg.epochs.div_ceil(cfg.pool_refresh_epochs.max(1)),
            (first - secs_per_step - train_start).max(0.0),
        )
    } else {
        (0, 0.0)
    };
    let overhead_secs = if frozen {
        train_start
    } else {
        (first - secs_per_step).max(0.0)
    };
    Ok(Estimate {
        steps,
        secs_per_step,
        probe_steps,
        overhead_secs,
        pools,
        secs_per_pool,
        total_secs: overhead_secs + pools as f64 * secs_per_pool + steps as f64 * secs_per_step,
    })
}

/// Records when the training began and when each step was reported (seconds since it was
/// made).
struct StepClock {
    start: std::time::Instant,
    train_start: std::sync::Mutex<Option<f64>>,
    times: std::sync::Mutex<Vec<f64>>,
}

impl Default for StepClock {
    fn default() -> Self {
        Self {
            start: std::time::Instant::now(),
            train_start: std::sync::Mutex::new(None),
            times: std::sync::Mutex::new(Vec::new()),
        }
    }
}

impl Progress for StepClock {
    fn start(&self, what: &str, _total: u64) {
        if what.starts_with("training") {
            if let Ok(mut t) = self.train_start.lock() {
                *t = Some(self.start.elapsed().as_secs_f64());
            }
        }
    }
    fn set(&self, _done: u64) {
        if let Ok(mut t) = self.times.lock() {
            t.push(self.start.elapsed().as_secs_f64());
        }
    }
    fn inc(&self) {}
    fn finish(&self) {}
    fn message(&self, _text: &str) {}
}

/// A duration in words: `40 s`, `12 min`, `3.5 h`, `4.2 days`.
pub fn human_duration(secs: f64) -> String {
    if secs < 90.0 {
        format!("{secs:.0} s")
    } else if secs < 5400.0 {
        format!("{:.0} min", secs / 60.0)
    } else if secs < 2.0 * 86400.0 {
        format!("{:.1} h", secs / 3600.0)
    } else {
        format!("{:.1} days", secs / 86400.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_in_words() {
        assert_eq!(human_duration(40.0), "40 s");
        assert_eq!(human_duration(720.0), "12 min");
        assert_eq!(human_duration(3.5 * 3600.0), "3.5 h");
        assert_eq!(human_duration(4.2 * 86400.0), "4.2 days");
    }
}
