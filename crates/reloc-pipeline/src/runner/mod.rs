//! The runner: the whole method on a dataset, stage by stage, resumable (a stage whose
//! `stage.json` holds its typed result is not run again), ending in `report.md`. The demo
//! ([`crate::demo`]) and `reloc run` ([`crate::dataset_run`]) build a [`RunPlan`] and call
//! [`run_plan`].
//!
//! Stages: pose-bias analysis → depth (sparse metric + dense prior, fused) →
//! Out-of-Distribution synthesis → synthesis check (warp vs copy, own vs fused depth) →
//! training (real only, In-Distribution, Out-of-Distribution, and the MLP ablation on request)
//! → localisation and evaluation of the test split → report. Each stage calls the pipeline's
//! typed entry points; its result is kept in `<stage>/stage.json` and read back as that type.
//!
//! | module | its job |
//! |---|---|
//! | [`stage`] | the resumable stage engine |
//! | [`rows`] | the typed rows of the results table: labels, colours, roles |
//! | [`results`] | the results stage: every row localised, refined, evaluated |
//! | [`figures`] | error curves, bird's-eye view, gallery, training curves, trajectory |
//! | [`report`] | `report.md` |
//! | [`commands`] | `commands.txt`: the run as single `reloc` commands |

pub mod commands;
mod figures;
pub mod report;
pub mod results;
pub mod rows;
pub mod stage;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::check::{CheckOptions, SynthCheck};
use crate::depth::{DepthOptions, DepthOutcome};
use crate::error::{fs, Result};
use crate::options::{TrainPreset, ViewMode};
use crate::synth::{SynthOptions, SynthOutcome};
use crate::train::TrainOptions;
use crate::{analyze, check, depth, synth, train, Progress};

pub use commands::commands_txt;
pub use results::{GalleryRow, ResultRow, Results};
pub use rows::{Model, Nn, RefineDepth, Row};
pub use stage::{run_stage, Timing};

/// The synthesis check with exact and with fused depth.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CheckPair {
    /// With the frames' own depth (`None`: the dataset has none).
    pub exact_depth: Option<SynthCheck>,
    pub fused_depth: SynthCheck,
}

/// One trained model's stage result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainStage {
    pub real_pairs: usize,
    pub metrics: Vec<reloc_train::EpochMetrics>,
}

/// Above what estimated training time a [`RunPlan`] stops and asks (`RunPlan::confirm`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Confirm {
    /// Stop before training when the estimate exceeds this many seconds...
    pub above_secs: f64,
    /// ...unless the user said yes.
    pub yes: bool,
}

/// The stages after the dataset exists, as the demo and `reloc run` run them.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunPlan {
    /// The report's heading.
    pub title: String,
    pub depth: DepthOptions,
    /// The synthesis check (with the frames' own depth where they have it, and the fused).
    pub check: CheckOptions,
    /// The training preset of the three models (`cpu`, `cpu-tokens`, `cpu-scratch`, `paper`).
    pub train_preset: String,
    pub epochs: Option<usize>,
    pub steps: Option<usize>,
    pub pool_refresh: Option<usize>,
    pub token_grid: Option<[usize; 2]>,
    /// Synthesis values, loss weights and the oracle's rotation limit (default: detected).
    pub scene_preset: Option<reloc_synth::ScenePreset>,
    /// torchvision's ImageNet MobileNetV2: the backbone's weights and GeM retrieval; `None`:
    /// colour-histogram retrieval.
    pub imagenet_weights: Option<PathBuf>,
    /// The training preset's backbone weights where they are not `imagenet_weights` (the
    /// `cpu-xfeat` preset: XFeat's `xfeat.pt`).
    #[serde(default)]
    pub train_weights: Option<PathBuf>,
    /// Also the MLP head of the ablation (paper Table 3).
    pub mlp: bool,
    pub seed: u64,
    /// Estimate the training time from a short timed probe first and stop above a limit.
    pub confirm: Option<Confirm>,
    /// How the dataset was read (for `commands.txt`).
    #[serde(default)]
    pub reader: crate::options::SevenScenesReading,
    /// Geometric refinement rows (beyond the paper): PnP against the top-K retrieved map images
    /// with the frames' own depth (where they have it) and with the fused depth. `None`: none.
    /// (The plan's builder resolves the features first, [`crate::refine::resolve_features`],
    /// so that `plan.json` says what runs.)
    #[serde(default)]
    pub refine: Option<reloc_refine::RefineConfig>,
    /// `Some` when `--skip-bad` was given: the frames left out before the run
    /// ([`crate::screen`]), listed in the report and `skipped.json`; the commands in
    /// `commands.txt` then carry the flag.
    #[serde(default)]
    pub skipped: Option<Vec<reloc_data::Skipped>>,
    /// Data-parallel replicas of each model's training on the CPU (`reloc train --devices
    /// cpu,cpu`; [`crate::train::cpu_replicas`]: 2 for `cpu-xfeat`, 1 otherwise). A run on
    /// another device trains on that one device ([`run_plan`] sets 1 in `plan.json`).
    #[serde(default = "one_replica")]
    pub cpu_replicas: usize,
}

fn one_replica() -> usize {
    1
}

impl RunPlan {
    /// The training options of one model.
    pub fn train_options(&self, model: Model, out: &Path) -> TrainOptions {
        TrainOptions {
            synth: model.synth(),
            preset: TrainPreset::Named(self.train_preset.clone()),
            epochs: self.epochs,
            steps: self.steps,
            backbone_weights: self
                .train_weights
                .clone()
                .or_else(|| self.imagenet_weights.clone()),
            pool_refresh: self.pool_refresh,
            token_grid: self.token_grid,
            feature_cache: Some(out.join("feature-cache")),
            head: model.mlp().then_some(crate::options::HeadKind::Mlp),
            scene_preset: self.scene_preset,
            resume: true,
            seed: self.seed,
            ..TrainOptions::default()
        }
    }

    /// Where each model trains: `cpu_replicas` replicas of `device` when it is the CPU, else
    /// `device` alone.
    pub fn placement(&self, device: &burn::tensor::Device) -> reloc_train::Placement {
        let n = if *device == burn::tensor::Device::flex() {
            self.cpu_replicas.max(1)
        } else {
            1
        };
        reloc_train::Placement {
            devices: vec![device.clone(); n],
            node: None,
        }
    }

    /// The models of the run: real only, In-Distribution, Out-of-Distribution (and the MLP
    /// ablation).
    pub fn models(&self) -> Vec<Model> {
        let mut models = Model::PAPER.to_vec();
        if self.mlp {
            models.push(Model::OutMlp);
        }
        models
    }
}

/// The oracle NN's rotation limit: the synthesis source rule of the scene's preset (30°
/// outdoor, 15° indoor), decided as synthesis decides it.
fn oracle_max_rotation_deg(scene: &reloc_data::Scene, plan: &RunPlan) -> Result<f64> {
    let poses: Vec<reloc_geometry::Pose> = scene
        .split(reloc_data::Split::Train)
        .map(|f| f.pose)
        .collect();
    let up = reloc_geometry::estimate_up(&poses)?.up_world;
    Ok(plan
        .scene_preset
        .unwrap_or_else(|| reloc_synth::ScenePreset::detect(&poses, &up))
        .configs()
        .2
        .source_max_rotation_deg)
}

/// `plan` with its refinement's features resolved ([`crate::refine::resolve_features`]: a
/// learned detector whose weights are missing gives way to its fallback), so that `plan.json`
/// and `commands.txt` say what runs.
fn resolve_refinement(plan: &RunPlan, out: &Path, progress: &dyn Progress) -> RunPlan {
    let mut plan = plan.clone();
    if let Some(cfg) = plan.refine.take() {
        let options = crate::refine::RefineOptions::new(
            cfg,
            crate::refine::MapDepth::Fused(out.join("depth")),
        );
        plan.refine = Some(crate::refine::resolve_features(options, progress).config);
    }
    plan
}

/// Runs the stages of `plan` on `scene` into `out` (each resumable) and writes `report.md`;
/// `timings` holds the rows of stages run before (the demo's world).
pub fn run_plan(
    scene: &reloc_data::Scene,
    plan: &RunPlan,
    out: &Path,
    device: &burn::tensor::Device,
    progress: &dyn Progress,
    mut timings: Vec<Timing>,
) -> Result<PathBuf> {
    fs::create_dir_all(out)?;
    let mut resolved = resolve_refinement(plan, out, progress);
    resolved.cpu_replicas = resolved.placement(device).devices.len();
    let plan = &resolved;
    let oracle_deg = oracle_max_rotation_deg(scene, plan)?;
    fs::write_json(&out.join("plan.json"), plan)?;
    if let Some(skipped) = &plan.skipped {
        crate::screen::write_skipped(&out.join(crate::screen::SKIPPED_FILE), skipped)?;
    }
    // The map images' short side as the depth stage reads them (its own, or the images').
    let working_short_side = plan.depth.short_side.unwrap_or_else(|| {
        scene
            .split(reloc_data::Split::Train)
            .next()
            .map_or(0, |f| f.camera.width.min(f.camera.height))
    });
    let commands = |rows: Option<&[Row]>| {
        fs::write(
            &out.join("commands.txt"),
            commands_txt(&scene.root, plan, oracle_deg, working_short_side, out, rows),
        )
    };
    commands(None)?;
    let timings = &mut timings;
    let (analysis, checks) = data_stages(scene, plan, out, timings, progress)?;
    confirm_training(scene, plan, out, device, progress)?;
    let depth_dir = out.join("depth");
    for model in plan.models() {
        let opts = plan.train_options(model, out);
        let dir = out.join(model.dir_name());
        run_stage(out, model.dir_name(), timings, progress, |_| {
            let o = train::run(
                scene,
                &depth_dir,
                &opts,
                &dir,
                &plan.placement(device),
                progress,
            )?;
            Ok(TrainStage {
                real_pairs: o.real_pairs,
                metrics: o.metrics,
            })
        })?;
    }
    let results = run_stage(out, "results", timings, progress, |dir| {
        results::run(scene, plan, out, dir, oracle_deg, device, progress)
    })?;
    commands(Some(&results.typed_rows()))?;
    fs::write(
        &out.join("results/summary.md"),
        report::summary_table(&results),
    )?;
    let report = out.join("report.md");
    let markdown = report::report_markdown(plan, timings, &analysis, &checks, &results);
    fs::write(&report, &markdown)?;
    // The same Markdown as one self-contained page for a browser.
    fs::write(
        &out.join("report.html"),
        crate::html::report_html(&markdown, &plan.title, out),
    )?;
    Ok(report)
}

/// The stages before training: pose-bias analysis, depth, Out-of-Distribution synthesis and
/// the synthesis check.
fn data_stages(
    scene: &reloc_data::Scene,
    plan: &RunPlan,
    out: &Path,
    timings: &mut Vec<Timing>,
    progress: &dyn Progress,
) -> Result<(analyze::Analysis, CheckPair)> {
    let analysis = run_stage(out, "analysis", timings, progress, |dir| {
        let (a, angles) = analyze::analyze_scene(scene, 5.0, None)?;
        analyze::write(dir, &a, &angles)?;
        Ok(a)
    })?;
    let depth_dir = out.join("depth");
    run_stage(
        out,
        "depth",
        timings,
        progress,
        |dir| -> Result<DepthOutcome> {
            let o = depth::run(scene, &plan.depth, dir, progress)?;
            fs::write_json(&dir.join("depth_options.json"), &plan.depth)?;
            Ok(o)
        },
    )?;
    let synth_options = SynthOptions {
        mode: ViewMode::Out,
        per_image: 1,
        preset: plan.scene_preset,
        seed: plan.seed,
        skip_bad: false,
    };
    run_stage(
        out,
        "synth-ood",
        timings,
        progress,
        |dir| -> Result<SynthOutcome> {
            let o = synth::write_views(scene, &depth_dir, &synth_options, dir, progress)?;
            figures::trajectory_with_synthetic(scene, dir, &dir.join("trajectory.png"))?;
            Ok(o)
        },
    )?;
    let checks = run_stage(out, "synth-check", timings, progress, |dir| {
        // The frames' own depth where every training frame has it (RGB-D, rendered worlds).
        let v = CheckPair {
            exact_depth: if scene.train_frames_have_depth() {
                Some(check::check(scene, &plan.check, None, progress)?)
            } else {
                None
            },
            fused_depth: check::check(scene, &plan.check, Some(&depth_dir), progress)?,
        };
        fs::write_json(&dir.join("synth_check.json"), &v)?;
        Ok(v)
    })?;
    Ok((analysis, checks))
}

/// With `plan.confirm` and a model still to train: estimates the training time from a short
/// timed probe, says it, and stops above the limit unless the user said yes.
fn confirm_training(
    scene: &reloc_data::Scene,
    plan: &RunPlan,
    out: &Path,
    device: &burn::tensor::Device,
    progress: &dyn Progress,
) -> Result<()> {
    let Some(confirm) = &plan.confirm else {
        return Ok(());
    };
    let models = plan.models();
    if models.iter().all(|m| stage::is_done(out, m.dir_name())) {
        return Ok(());
    }
    let est = crate::train::estimate(
        scene,
        &out.join("depth"),
        &plan.train_options(Model::Out, out),
        &out.join("probe"),
        &plan.placement(device),
    )?;
    let total = est.total_secs * models.len() as f64;
    let pools = if est.pools > 0 {
        format!(
            ", {} pools of synthetic views at {:.0} s",
            est.pools, est.secs_per_pool
        )
    } else {
        String::new()
    };
    progress.message(&format!(
        "[reloc] training {} models: about {} on this device (a model: {:.0} s of set-up{pools}, {} steps at {:.3} s; from a {}-step probe)",
        models.len(),
        crate::train::human_duration(total),
        est.overhead_secs,
        est.steps,
        est.secs_per_step,
        est.probe_steps,
    ));
    crate::error::ensure!(
        confirm.yes || total <= confirm.above_secs,
        "training would take about {} on this device; pass --yes to run it anyway (or a smaller preset, --epochs/--steps, a GPU --device)",
        crate::train::human_duration(total)
    );
    Ok(())
}
