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

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::check::{CheckOptions, SynthCheck};
use crate::depth::{DepthOptions, DepthOutcome};
use crate::error::{fs, Context, Result};
use crate::localize::{self, Throughput};
use crate::options::{DenseSource, SparseSource, TrainPreset, ViewMode};
use crate::synth::{SynthOptions, SynthOutcome};
use crate::train::TrainOptions;
use crate::{analyze, check, depth, synth, train, Progress};

/// `<stage>/stage.json`: the stage's name, time and typed result.
#[derive(Serialize, Deserialize)]
struct StageRecord<T> {
    stage: String,
    seconds: f64,
    info: T,
}

/// One row of the timings table: stage, seconds, whether it was done by an earlier run.
pub type Timing = (String, f64, bool);

/// Runs `f` as stage `name` unless `out/name/stage.json` holds its result already (then that
/// result is read back, as `T`: a file of another shape is an error naming it).
pub fn run_stage<T: Serialize + DeserializeOwned>(
    out: &Path,
    name: &str,
    timings: &mut Vec<Timing>,
    progress: &dyn Progress,
    f: impl FnOnce(&Path) -> Result<T>,
) -> Result<T> {
    let dir = out.join(name);
    let marker = dir.join("stage.json");
    if marker.is_file() {
        let rec: StageRecord<T> = fs::read_json(&marker).with_context(|| {
            format!(
                "demo stage `{name}` was done by an earlier run but its result does not read (delete {} to run it again)",
                dir.display()
            )
        })?;
        progress.message(&format!("[reloc] {name}: done earlier, skipped"));
        timings.push((name.into(), rec.seconds, true));
        return Ok(rec.info);
    }
    progress.message(&format!("[reloc] {name} ..."));
    let t = Instant::now();
    let info = f(&dir).with_context(|| format!("demo stage `{name}`"))?;
    let seconds = t.elapsed().as_secs_f64();
    // Atomic: a kill while writing must not leave a partial marker that skips the stage.
    fs::write_json(
        &marker,
        &StageRecord {
            stage: name.to_string(),
            seconds,
            info: &info,
        },
    )?;
    timings.push((name.into(), seconds, false));
    Ok(info)
}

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

/// One row of the results table.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ResultRow {
    pub method: String,
    pub summary: reloc_eval::Summary,
    pub throughput: Throughput,
}

/// The results stage: every row, and which retrieval the pipeline rows used.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Results {
    pub queries: usize,
    /// The units of the report's table (centimetres for an indoor scene: `Units::for_poses` of
    /// the test poses) and with them its recall columns (`reloc_eval::report_thresholds`).
    #[serde(default)]
    pub units: reloc_eval::Units,
    pub rows: Vec<ResultRow>,
    pub pipeline_retrieval: String,
    pub nn_label: String,
    /// The query gallery (`results/gallery.png`): best, median and worst query of the best
    /// model row.
    #[serde(default)]
    pub gallery: Vec<GalleryRow>,
}

/// One row of the query gallery.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct GalleryRow {
    /// `best`, `median` or `worst` (by the model's translation error).
    pub rank: String,
    pub model: String,
    pub query: String,
    /// The retrieved map image the model started from.
    pub nn: String,
    /// The Out-of-Distribution synthetic view nearest the query (the synthesis source rule),
    /// if the run made any.
    pub synthetic: Option<String>,
    #[serde(with = "reloc_geometry::json_f64")]
    pub translation_m: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub rotation_deg: f64,
}

/// One trained model of the demo: its folder, synthetic pairs, label and head.
struct Method {
    name: &'static str,
    synth: reloc_train::SynthMode,
    label: &'static str,
    mlp: bool,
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
    #[serde(default)]
    pub refine: Option<reloc_refine::RefineConfig>,
    /// `Some` when `--skip-bad` was given: the frames left out before the run
    /// ([`crate::screen`]), listed in the report and `skipped.json`; the commands in
    /// `commands.txt` then carry the flag.
    #[serde(default)]
    pub skipped: Option<Vec<reloc_data::Skipped>>,
}

impl RunPlan {
    /// The training options of one model.
    pub fn train_options(
        &self,
        synth: reloc_train::SynthMode,
        mlp: bool,
        out: &Path,
    ) -> TrainOptions {
        TrainOptions {
            synth,
            preset: TrainPreset::Named(self.train_preset.clone()),
            epochs: self.epochs,
            steps: self.steps,
            backbone_weights: self.imagenet_weights.clone(),
            pool_refresh: self.pool_refresh,
            token_grid: self.token_grid,
            feature_cache: Some(out.join("feature-cache")),
            head: mlp.then_some(crate::options::HeadKind::Mlp),
            scene_preset: self.scene_preset,
            resume: true,
            seed: self.seed,
            ..TrainOptions::default()
        }
    }

    /// The models of the run: real only, In-Distribution, Out-of-Distribution (and the MLP
    /// ablation).
    fn methods(&self) -> Vec<Method> {
        use reloc_train::SynthMode;
        let mut methods = vec![
            Method {
                name: "train-real",
                synth: SynthMode::None,
                label: "real only",
                mlp: false,
            },
            Method {
                name: "train-in",
                synth: SynthMode::In,
                label: "In-Distribution",
                mlp: false,
            },
            Method {
                name: "train-ood",
                synth: SynthMode::Out,
                label: "Out-of-Distribution",
                mlp: false,
            },
        ];
        if self.mlp {
            methods.push(Method {
                name: "train-ood-mlp",
                synth: SynthMode::Out,
                label: "Out-of-Distribution, MLP head (ablation, Table 3)",
                mlp: true,
            });
        }
        methods
    }
}

/// `p` quoted for a POSIX shell by shlex (a path with a NUL byte, which no shell can pass, is
/// written as Rust shows it).
fn shell_quote(p: &Path) -> String {
    let s = p.display().to_string();
    shlex::try_quote(&s)
        .map(|c| c.into_owned())
        .unwrap_or_else(|_| format!("{s:?}"))
}

/// The single `reloc` commands that do what [`run_plan`] does (each stage's artefacts in the
/// same folders; the results stage localises and evaluates in one process, sharing retrieval
/// and features, where these commands run one `localize` per row).
pub fn commands_txt(
    dataset: &Path,
    plan: &RunPlan,
    oracle_max_rotation_deg: f64,
    out: &Path,
) -> String {
    let q = shell_quote;
    let d = q(dataset);
    let o = |sub: &str| q(&out.join(sub));
    let reader = format!(
        "{}{}",
        match plan.reader {
            crate::options::SevenScenesReading::File => "",
            crate::options::SevenScenesReading::Kinect => "--seven-scenes kinect ",
        },
        if plan.skipped.is_some() {
            "--skip-bad "
        } else {
            ""
        }
    );
    let mut c = format!(
        "# The stages of this run as single reloc commands (run from the folder reloc ran in).\n\nreloc {reader}analyze {d} --out {}\n",
        o("analysis")
    );
    c.push_str(&format!(
        "reloc {reader}depth --dataset {d} --sparse {} --dense {}{} --split train --seed {} --out {}\n",
        plan.depth.sparse,
        plan.depth.dense,
        plan.depth
            .short_side
            .map(|s| format!(" --short-side {s}"))
            .unwrap_or_default(),
        plan.depth.seed,
        o("depth")
    ));
    let scene_preset = plan
        .scene_preset
        .map(|p| format!(" --scene-preset {}", p.name()))
        .unwrap_or_default();
    c.push_str(&format!(
        "reloc {reader}synth --dataset {d} --depth {} --mode out --per-image 1{} --seed {} --out {}\n",
        o("depth"),
        plan.scene_preset
            .map(|p| format!(" --preset {}", p.name()))
            .unwrap_or_default(),
        plan.seed,
        o("synth-ood")
    ));
    let k: Vec<String> = plan.check.k.iter().map(|k| k.to_string()).collect();
    c.push_str(&format!(
        "reloc {reader}synth-check {d} --depth {} --k {} --stride {} --short-side {}\n",
        o("depth"),
        k.join(","),
        plan.check.stride,
        plan.check.short_side
    ));
    let weights = plan
        .imagenet_weights
        .as_deref()
        .map(|w| format!(" --backbone-weights {}", q(w)))
        .unwrap_or_default();
    for m in plan.methods() {
        let synth = crate::train::synth_mode_name(m.synth);
        let mut extra = String::new();
        if let Some(e) = plan.epochs {
            extra.push_str(&format!(" --epochs {e}"));
        }
        if let Some(s) = plan.steps {
            extra.push_str(&format!(" --steps {s}"));
        }
        if let Some(p) = plan.pool_refresh {
            extra.push_str(&format!(" --pool-refresh {p}"));
        }
        if let Some([r, cols]) = plan.token_grid {
            extra.push_str(&format!(" --token-grid {r}x{cols}"));
        }
        if m.mlp {
            extra.push_str(" --head mlp");
        }
        c.push_str(&format!(
            "reloc {reader}train --dataset {d} --depth {} --synth {synth} --preset {}{extra}{scene_preset}{weights} --feature-cache {} --resume --seed {} --out {}\n",
            o("depth"),
            plan.train_preset,
            o("feature-cache"),
            plan.seed,
            o(m.name)
        ));
    }
    let (retrieval, gem) = match &plan.imagenet_weights {
        Some(w) => ("imagenet", format!(" --imagenet-weights {}", q(w))),
        None => ("histogram", String::new()),
    };
    let oracle = format!(" --oracle-max-rotation-deg {oracle_max_rotation_deg}");
    let short = plan.depth.short_side.unwrap_or(0);
    let short_flag = if short > 0 {
        format!(" --short-side {short}")
    } else {
        String::new()
    };
    let mut preds = Vec::new();
    for r in [retrieval, "oracle"] {
        let dir = o(&format!("loc/retrieval-{r}"));
        c.push_str(&format!(
            "reloc {reader}localize --dataset {d} --retrieval {r}{gem}{oracle}{short_flag} --out {dir}\n"
        ));
        preds.push(format!(
            "--pred 'retrieval only ({r} NN)={dir}/predictions.json'"
        ));
    }
    for m in plan.methods() {
        for r in [retrieval, "oracle"] {
            let dir = o(&format!("loc/{}-{r}", m.name));
            c.push_str(&format!(
                "reloc {reader}localize --dataset {d} --model {} --retrieval {r}{gem}{oracle} --out {dir}\n",
                o(m.name)
            ));
            preds.push(format!(
                "--pred '{} ({r} NN)={dir}/predictions.json'",
                m.label
            ));
        }
    }
    if let Some(cfg) = &plan.refine {
        // The refinement rows: the pipeline's retrieval and the Out-of-Distribution model, with
        // the frames' own depth (where the dataset has it; else `--refine-depth` is needed) and
        // with the fused depth.
        for (model, label) in [
            (None, "retrieval only"),
            (Some("train-ood"), "Out-of-Distribution"),
        ] {
            for (depth_flag, name) in [
                (String::new(), "frames-depth"),
                (format!(" --refine-depth {}", o("depth")), "fused-depth"),
            ] {
                let dir = o(&format!(
                    "loc/{}-{retrieval}-pnp-{name}",
                    model.unwrap_or("retrieval")
                ));
                let model_flag = model
                    .map(|m| format!(" --model {}", o(m)))
                    .unwrap_or_default();
                c.push_str(&format!(
                    "reloc {reader}localize --dataset {d}{model_flag} --retrieval {retrieval}{gem} --refine pnp --refine-top-k {}{depth_flag} --seed {} --out {dir}\n",
                    cfg.top_k, plan.seed
                ));
                preds.push(format!(
                    "--pred '{label} ({retrieval} NN) + PnP ({name})={dir}/predictions.json'"
                ));
            }
        }
    }
    c.push_str(&format!(
        "reloc {reader}eval {} --gt {d} --out {}\n",
        preds.join(" "),
        o("eval")
    ));
    c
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
    // The oracle NN obeys the synthesis source rule of the scene's preset (30° outdoor, 15°
    // indoor), decided as synthesis decides it.
    let poses: Vec<reloc_geometry::Pose> = scene
        .split(reloc_data::Split::Train)
        .map(|f| f.pose)
        .collect();
    let up = reloc_geometry::estimate_up(&poses)?.up_world;
    let oracle_deg = plan
        .scene_preset
        .unwrap_or_else(|| reloc_synth::ScenePreset::detect(&poses, &up))
        .configs()
        .2
        .source_max_rotation_deg;
    fs::write_json(&out.join("plan.json"), plan)?;
    if let Some(skipped) = &plan.skipped {
        crate::screen::write_skipped(&out.join(crate::screen::SKIPPED_FILE), skipped)?;
    }
    fs::write(
        &out.join("commands.txt"),
        commands_txt(&scene.root, plan, oracle_deg, out),
    )?;
    let timings = &mut timings;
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
            trajectory_with_synthetic(scene, dir, &dir.join("trajectory.png"))?;
            Ok(o)
        },
    )?;
    let checks = run_stage(out, "synth-check", timings, progress, |dir| {
        // The frames' own depth where every training frame has it (RGB-D, rendered worlds).
        let own_depth = train_frames_have_depth(scene);
        let v = CheckPair {
            exact_depth: if own_depth {
                Some(check::check(scene, &plan.check, None, progress)?)
            } else {
                None
            },
            fused_depth: check::check(scene, &plan.check, Some(&depth_dir), progress)?,
        };
        fs::write_json(&dir.join("synth_check.json"), &v)?;
        Ok(v)
    })?;
    let methods = plan.methods();
    if let Some(confirm) = &plan.confirm {
        if !methods
            .iter()
            .all(|m| out.join(m.name).join("stage.json").is_file())
        {
            let est = crate::train::estimate(
                scene,
                &depth_dir,
                &plan.train_options(reloc_train::SynthMode::Out, false, out),
                &out.join("probe"),
                device,
            )?;
            let total = est.total_secs * methods.len() as f64;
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
                methods.len(),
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
        }
    }
    for m in &methods {
        let opts = plan.train_options(m.synth, m.mlp, out);
        let dir = out.join(m.name);
        run_stage(out, m.name, timings, progress, |_| {
            let placement = reloc_train::Placement::single(device.clone());
            let o = train::run(scene, &depth_dir, &opts, &dir, &placement, progress)?;
            Ok(TrainStage {
                real_pairs: o.real_pairs,
                metrics: o.metrics,
            })
        })?;
    }
    let results = run_stage(out, "results", timings, progress, |dir| {
        localize_and_evaluate(
            scene,
            out,
            dir,
            &methods,
            oracle_deg,
            plan.imagenet_weights.as_deref(),
            plan.refine.as_ref(),
            device,
            progress,
        )
    })?;
    let report = out.join("report.md");
    let markdown = report_markdown(plan, timings, &analysis, &checks, &results);
    fs::write(&report, &markdown)?;
    // The same Markdown as one self-contained page for a browser.
    fs::write(
        &out.join("report.html"),
        crate::html::report_html(&markdown, &plan.title, out),
    )?;
    Ok(report)
}

/// Localise the test split with retrieval alone and with each trained model; evaluate.
#[allow(clippy::too_many_arguments)]
fn localize_and_evaluate(
    scene: &reloc_data::Scene,
    out: &Path,
    dir: &Path,
    methods: &[Method],
    oracle_max_rotation_deg: f64,
    imagenet_weights: Option<&Path>,
    refine: Option<&reloc_refine::RefineConfig>,
    device: &burn::tensor::Device,
    progress: &dyn Progress,
) -> Result<Results> {
    fs::create_dir_all(dir)?;
    let views = synth::load_training_views(scene, &out.join("depth"), progress)?;
    let (w, h) = views[0].rgb.dimensions();
    let short = w.min(h);
    let test: Vec<_> = scene.split(reloc_data::Split::Test).collect();
    let mut queries = Vec::new();
    for f in &test {
        let (img, _) = reloc_data::load_rgb_resized(&f.image_path, &f.camera, short)?;
        queries.push((f.name.clone(), img));
    }
    let truth: Vec<(String, reloc_geometry::Pose)> =
        test.iter().map(|f| (f.name.clone(), f.pose)).collect();
    let units = reloc_eval::Units::for_poses(&test.iter().map(|f| f.pose).collect::<Vec<_>>());
    let thresholds = reloc_eval::thresholds_for(units);
    let mut rows = Vec::new();
    let mut curves: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
    // Rows with a retrieved NN: (label, median translation, predictions) for the bird's-eye
    // figure.
    let mut placed: Vec<Placed> = Vec::new();
    // Rows: retrieval alone (colour histogram, thumbnail, GeM of the Out-of-Distribution
    // backbone, and the oracle NN), then each model with the histogram NN (the pipeline) and
    // with the oracle NN (diagnostic: regression alone, retrieval errors removed).
    let ood_dir = out.join("train-ood");
    let query_poses: Vec<reloc_geometry::Pose> = truth.iter().map(|t| t.1).collect();
    let oracle = localize::NnChoice::Oracle {
        query_poses: &query_poses,
        max_rotation_deg: oracle_max_rotation_deg,
    };
    let histogram = localize::NnChoice::WeightFree(reloc_retrieval::WeightFree::default());
    // The pipeline's retrieval: GeM on the ImageNet MobileNetV2 at twice the working size when
    // the weights are here (the paper's retrieval is a pretrained GeM network), else the
    // weight-free colour histogram.
    let (gw, gh) = reloc_train::config::scale_size((w, h), 2.0);
    let gem_net = match imagenet_weights {
        Some(p) => Some(localize::imagenet_gem(Some(p), gw, gh, device)?),
        None => None,
    };
    // The map, built once for all rows.
    let map: Vec<localize::MapImage> = views
        .into_iter()
        .map(|v| localize::MapImage {
            name: v.name,
            rgb: v.rgb,
            pose: v.pose,
        })
        .collect();
    // Retrieved once, used by the retrieval row and every model row (whose throughput then
    // includes this retrieval time).
    // (Without weights the pipeline's retrieval is the colour histogram: described once too, not
    // once per row.)
    // (As many neighbours as the refinement matches against; the rows take the first.)
    let nn_k = refine.map(|c| c.top_k.max(1)).unwrap_or(1);
    let t_nn = Instant::now();
    let pipeline_nn = match &gem_net {
        Some(net) => {
            progress.message(&format!("[reloc] GeM retrieval (ImageNet MobileNetV2, {gw}x{gh}) of {} queries in {} map images ...", queries.len(), map.len()));
            localize::neighbours(&map, &queries, None, localize::NnChoice::Network(net), nn_k)?
        }
        None => localize::neighbours(&map, &queries, None, histogram, nn_k)?,
    };
    let pipeline_secs = t_nn.elapsed().as_secs_f64();
    let pipeline_label = match &gem_net {
        Some(_) => format!("retrieval only (GeM ImageNet MobileNetV2 {gw}x{gh})"),
        None => "retrieval only (colour histogram NN)".to_string(),
    };
    // Map image poses by name: the NN's own pose for the retrieval-only and rotation-only rows.
    let map_pose: std::collections::HashMap<&str, reloc_geometry::Pose> =
        map.iter().map(|m| (m.name.as_str(), m.pose)).collect();
    let nn_label = if gem_net.is_some() {
        "GeM NN"
    } else {
        "histogram NN"
    };
    let pipeline = match &pipeline_nn {
        Some(lists) => localize::NnChoice::Given(lists),
        None => histogram,
    };
    let mut entries: Vec<(String, Option<PathBuf>, localize::NnChoice, bool)> = vec![
        (
            "retrieval only (colour histogram NN)".into(),
            None,
            if gem_net.is_some() {
                histogram
            } else {
                pipeline
            },
            false,
        ),
        (
            "retrieval only (thumbnail NN)".into(),
            None,
            localize::NnChoice::WeightFree(reloc_retrieval::WeightFree::Thumbnail(
                Default::default(),
            )),
            false,
        ),
        // With ImageNet weights the backbone is frozen: GeM of the trained backbone would be
        // the ImageNet GeM at half the resolution, so the ImageNet row stands in its place.
        match &gem_net {
            Some(_) => (pipeline_label.clone(), None, pipeline, false),
            None => (
                "retrieval only (GeM, OoD backbone)".into(),
                Some(ood_dir),
                localize::NnChoice::Gem,
                true,
            ),
        },
        (
            "retrieval only (oracle NN, diagnostic)".into(),
            None,
            oracle,
            false,
        ),
    ];
    for m in methods {
        entries.push((
            format!("{} ({nn_label})", m.label),
            Some(out.join(m.name)),
            pipeline,
            false,
        ));
    }
    for m in methods {
        entries.push((
            format!("{} (oracle NN, diagnostic)", m.label),
            Some(out.join(m.name)),
            oracle,
            false,
        ));
    }
    // The models share the frozen ImageNet backbone: each image's features once for all rows.
    let mut memo = localize::FeatureMemo::default();
    let mut prediction_files = reloc_data::safe_path::OutputNames::default();
    let mut to_refine: Vec<(String, Vec<localize::Localized>, Throughput)> = Vec::new();
    let mut rows_to_record: Vec<(String, Vec<localize::Localized>, Throughput)> = Vec::new();
    let mut refined: Vec<(String, Vec<localize::Localized>, Throughput)> = Vec::new();
    for (label, ckpt, choice, nn_only) in entries {
        let predictor = match &ckpt {
            Some(d) => Some(reloc_train::load_trained(d, device)?),
            None => None,
        };
        let given = matches!(choice, localize::NnChoice::Given(_));
        let (mut loc, mut speed) = localize::localize_with(
            &map,
            &queries,
            predictor.as_ref(),
            choice,
            1,
            reloc_train::Take::Both,
            &mut memo,
        )?;
        if given {
            speed.add_retrieval_secs(pipeline_secs);
        }
        // The rows the refinement starts from: the pipeline's retrieval and the
        // Out-of-Distribution model with it.
        if given && (ckpt.is_none() || label.starts_with("Out-of-Distribution (")) {
            to_refine.push((label.clone(), loc.clone(), speed.clone()));
        }
        if nn_only {
            // The NN's own pose: the retrieval baseline with these descriptors.
            for l in loc.iter_mut() {
                if let Some(p) = map_pose.get(l.nn.as_str()) {
                    l.pose = *p;
                }
            }
        }
        // With a model, the same predictions read as "rotation only" (predicted rotation, NN's
        // centre): one more row from the same regression, no second pass.
        let mut variants = vec![(label.clone(), loc.clone())];
        if ckpt.is_some() && !nn_only {
            let rot: Vec<localize::Localized> = loc
                .iter()
                .map(|l| {
                    let mut l = l.clone();
                    if let Some(p) = map_pose.get(l.nn.as_str()) {
                        l.pose.centre_world = p.centre_world;
                    }
                    l
                })
                .collect();
            variants.push((format!("{label}, rotation only"), rot));
        }
        for (label, loc) in variants {
            rows_to_record.push((label, loc, speed.clone()));
        }
    }
    // Refinement rows: each starting row refined with the frames' own depth (where every map
    // frame has it) and with the fused depth, one refiner (query features once).
    if let (Some(cfg), Some(lists)) = (refine, &pipeline_nn) {
        let mut sources = Vec::new();
        if train_frames_have_depth(scene) {
            sources.push(crate::refine::MapDepth::Dataset);
        }
        sources.push(crate::refine::MapDepth::Fused(out.join("depth")));
        let mut refiner = crate::refine::Refiner::new(
            scene,
            crate::refine::RefineOptions::new(cfg.clone(), sources[0].clone()),
            progress,
        )?;
        for source in sources {
            refiner.set_depth(source.clone())?;
            // The rows share their NN lists, so the matching and PnP are the same for each
            // (the rounds never read the fallback pose): solved once, on the first row; a
            // query the refinement did not trust keeps each row's own pose.
            let Some((_, first, _)) = to_refine.first() else {
                continue;
            };
            let mut solved = first.clone();
            let timing = refiner.refine(scene, lists, &mut solved, progress)?;
            for (label, loc, speed) in &to_refine {
                let loc: Vec<localize::Localized> = loc
                    .iter()
                    .zip(&solved)
                    .map(|(own, s)| {
                        let mut l = own.clone();
                        if s.refine.as_ref().is_some_and(|r| r.refined) {
                            l.pose = s.pose;
                        }
                        l.refine = s.refine.clone();
                        l
                    })
                    .collect();
                let mut speed = speed.clone();
                speed.refine = Some(timing.clone());
                refined.push((format!("{label} + PnP ({})", source.describe()), loc, speed));
            }
        }
    }
    rows_to_record.extend(refined);
    for (label, loc, speed) in rows_to_record {
        {
            let preds: Vec<(String, reloc_geometry::Pose)> =
                loc.iter().map(|l| (l.name.clone(), l.pose)).collect();
            let errors = reloc_eval::evaluate(&preds, &truth);
            let summary = reloc_eval::summarize_with(&errors, &thresholds);
            // The curves: every row but the rotation-only readings (their translation is the
            // NN's, their rotation the row above's).
            if !label.ends_with(", rotation only") && !label.contains("oracle") {
                placed.push((label.clone(), summary.median_translation_m, loc.clone()));
            }
            if !label.ends_with(", rotation only") {
                curves.push((
                    label.clone(),
                    errors.iter().map(|e| e.translation_m).collect::<Vec<f64>>(),
                    errors.iter().map(|e| e.rotation_deg).collect::<Vec<f64>>(),
                ));
            }
            let slug: String = label
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                .collect();
            // Two method labels with one file name would overwrite each other: an error.
            let file = dir.join(format!("predictions_{slug}.json"));
            prediction_files.claim(&file, &label, "the results rows")?;
            fs::write(&file, localize::predictions_json(&loc))?;
            rows.push(ResultRow {
                method: label,
                summary,
                throughput: speed,
            });
        }
    }
    // One colour per model (a model's oracle-NN row shares it, dashed); the retrieval rows
    // their own colours, the oracle retrieval dashed.
    let mut models: Vec<String> = Vec::new();
    let style: Vec<(usize, bool)> = curves
        .iter()
        .map(|(label, _, _)| {
            let oracle = label.contains("(oracle NN, diagnostic)");
            let base = if label.starts_with("retrieval only") || label.contains(" + PnP (") {
                label.clone()
            } else {
                label
                    .split(" (")
                    .next()
                    .unwrap_or(label.as_str())
                    .to_string()
            };
            let k = models.iter().position(|m| *m == base).unwrap_or_else(|| {
                models.push(base);
                models.len() - 1
            });
            (k, oracle)
        })
        .collect();
    for (file, title, x_label, pick) in [
        (
            "error_curve_translation.png",
            "Cumulative translation error (test set)",
            "translation error (m)",
            true,
        ),
        (
            "error_curve_rotation.png",
            "Cumulative rotation error (test set)",
            "rotation error (deg)",
            false,
        ),
    ] {
        let series: Vec<crate::plots::CurveSeries> = curves
            .iter()
            .zip(&style)
            .map(
                |((label, t, r), (colour, dashed))| crate::plots::CurveSeries {
                    label,
                    errors: if pick { t.clone() } else { r.clone() },
                    dashed: *dashed,
                    colour: *colour,
                },
            )
            .collect();
        crate::plots::error_curves_png(&dir.join(file), title, x_label, &series)?;
    }
    birdseye(
        &dir.join("predictions_birdseye.png"),
        &map,
        &truth,
        &placed,
        &pipeline_label,
    )?;
    let gallery = gallery(
        &dir.join("gallery.png"),
        &map,
        &queries,
        &truth,
        &placed,
        &out.join("synth-ood"),
        oracle_max_rotation_deg,
    )?;
    let mut loss = Vec::new();
    let mut val = Vec::new();
    for method in methods {
        let m = reloc_train::read_metrics(&out.join(method.name))?;
        let series = |f: fn(&reloc_train::EpochMetrics) -> f64| -> Vec<(f64, f64)> {
            m.iter().map(|e| (e.epoch as f64 + 1.0, f(e))).collect()
        };
        loss.push((method.label.to_string(), series(|e| e.loss)));
        val.push((
            method.label.to_string(),
            series(|e| e.val_median_translation_m),
        ));
    }
    crate::plots::lines_png(
        &dir.join("loss_curves.png"),
        "Training loss (Eq. 3)",
        "epoch",
        "loss",
        &loss,
    )?;
    crate::plots::lines_png(
        &dir.join("val_curves.png"),
        "Validation median translation error",
        "epoch",
        "m",
        &val,
    )?;
    let v = Results {
        queries: queries.len(),
        units,
        rows,
        pipeline_retrieval: pipeline_label,
        nn_label: nn_label.to_string(),
        gallery,
    };
    fs::write_json(&dir.join("results.json"), &v)?;
    Ok(v)
}

/// Rows with a retrieved NN: (label, median translation, predictions).
type Placed = (String, f64, Vec<localize::Localized>);

/// The model row (not a retrieval-only one) with the lowest median translation error: the one
/// the bird's-eye figure and the gallery show.
fn best_model_row(placed: &[Placed]) -> Option<&Placed> {
    placed
        .iter()
        .filter(|p| !p.0.starts_with("retrieval only"))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Whether every training frame of `scene` has its own depth (RGB-D, rendered worlds, COLMAP
/// dense maps).
pub fn train_frames_have_depth(scene: &reloc_data::Scene) -> bool {
    scene.count(reloc_data::Split::Train) > 0
        && scene
            .split(reloc_data::Split::Train)
            .all(|f| f.depth.is_some())
}

/// The query gallery: for the best, median and worst query (by translation error) of the model
/// row with the lowest median translation error, a row of query | retrieved NN | the nearest
/// Out-of-Distribution synthetic view (chosen by the synthesis source rule, if the run made
/// synthetic views); the rows' names and errors are returned for the report.
fn gallery(
    png: &Path,
    map: &[localize::MapImage],
    queries: &[(String, image::RgbImage)],
    truth: &[(String, reloc_geometry::Pose)],
    placed: &[Placed],
    synth_dir: &Path,
    max_rotation_deg: f64,
) -> Result<Vec<GalleryRow>> {
    let Some((model, _, loc)) = best_model_row(placed) else {
        return Ok(Vec::new());
    };
    let truth: std::collections::HashMap<&str, &reloc_geometry::Pose> =
        truth.iter().map(|(n, p)| (n.as_str(), p)).collect();
    let mut scored: Vec<(&localize::Localized, f64, f64)> = loc
        .iter()
        .filter_map(|l| {
            let t = truth.get(l.name.as_str())?;
            Some((
                l,
                reloc_geometry::translation_error_m(&l.pose, t),
                reloc_geometry::rotation_error_deg(&l.pose, t),
            ))
        })
        .collect();
    if scored.is_empty() {
        return Ok(Vec::new());
    }
    scored.sort_by(|a, b| a.1.total_cmp(&b.1));
    let synthetic = reloc_data::open(synth_dir).ok();
    let synth_poses: Vec<reloc_geometry::Pose> = synthetic
        .iter()
        .flat_map(|s| s.frames.iter().map(|f| f.pose))
        .collect();
    let (w, h) = queries.first().map_or((1, 1), |q| q.1.dimensions());
    let blank = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let mut rows = Vec::new();
    let mut tiles = Vec::new();
    for (rank, k) in [
        ("best", 0),
        ("median", scored.len() / 2),
        ("worst", scored.len() - 1),
    ] {
        let (l, t_err, r_err) = scored[k];
        let query = queries.iter().find(|q| q.0 == l.name).map(|q| &q.1);
        let nn = map.iter().find(|m| m.name == l.nn).map(|m| &m.rgb);
        let syn = match (&synthetic, truth.get(l.name.as_str())) {
            (Some(s), Some(t)) if !synth_poses.is_empty() => {
                let j = localize::oracle_nn(t, &synth_poses, max_rotation_deg);
                s.frames.get(j).map(|f| {
                    let img = reloc_data::load_rgb_resized(&f.image_path, &f.camera, w.min(h))
                        .map(|x| x.0)
                        .unwrap_or_else(|_| blank.clone());
                    (f.name.clone(), img)
                })
            }
            _ => None,
        };
        tiles.push(vec![
            query.cloned().unwrap_or_else(|| blank.clone()),
            nn.cloned().unwrap_or_else(|| blank.clone()),
            syn.as_ref().map_or_else(|| blank.clone(), |s| s.1.clone()),
        ]);
        rows.push(GalleryRow {
            rank: rank.into(),
            model: model.clone(),
            query: l.name.clone(),
            nn: l.nn.clone(),
            synthetic: syn.map(|s| s.0),
            translation_m: t_err,
            rotation_deg: r_err,
        });
    }
    fs::save_image(&crate::sheet::contact_sheet(&tiles), png)?;
    Ok(rows)
}

/// The bird's-eye figure of the test set: true and predicted positions of the pipeline's
/// retrieval and of the model row with the lowest median translation error.
fn birdseye(
    png: &Path,
    map: &[localize::MapImage],
    truth: &[(String, reloc_geometry::Pose)],
    placed: &[Placed],
    retrieval_label: &str,
) -> Result<()> {
    let poses: Vec<reloc_geometry::Pose> = map.iter().map(|m| m.pose).collect();
    let up = reloc_geometry::estimate_up(&poses)?.up_world;
    let (e1, e2) = reloc_geometry::ground_basis(&up);
    let xy = |p: &reloc_geometry::Pose| (p.centre_world.dot(&e1), p.centre_world.dot(&e2));
    let truth: std::collections::HashMap<&str, &reloc_geometry::Pose> =
        truth.iter().map(|(n, p)| (n.as_str(), p)).collect();
    let retrieval = placed.iter().find(|p| p.0 == retrieval_label);
    let best = best_model_row(placed);
    let panels: Vec<crate::plots::PredictionPanel> = [retrieval, best]
        .into_iter()
        .flatten()
        .map(|(label, _, loc)| crate::plots::PredictionPanel {
            label: label.as_str(),
            queries: loc
                .iter()
                .filter_map(|l| {
                    let t = truth.get(l.name.as_str())?;
                    Some((
                        xy(t),
                        xy(&l.pose),
                        reloc_geometry::translation_error_m(&l.pose, t),
                    ))
                })
                .collect(),
        })
        .collect();
    if panels.is_empty() {
        return Ok(());
    }
    crate::plots::birdseye_predictions_png(
        png,
        "Test set from above: true positions (black) and predictions",
        &panels,
    )
}

/// A paragraph computed from the results rows: how much each model moves the median error away
/// from its NN's own pose, with retrieved and with oracle NNs, and the checks of the method's
/// claims (pretrained retrieval vs the colour histogram; the Out-of-Distribution model vs its NN
/// and vs real-only). It states what the run measured, whichever way it came out.
fn what_the_table_shows(rows: &[ResultRow], retrieval: &str, nn_label: &str) -> String {
    let median = |label: &str| -> Option<(f64, f64)> {
        rows.iter().find(|r| r.method == label).map(|r| {
            (
                r.summary.median_translation_m,
                r.summary.median_rotation_deg,
            )
        })
    };
    let (Some(ret), Some(orc), Some(hist)) = (
        median(retrieval),
        median("retrieval only (oracle NN, diagnostic)"),
        median("retrieval only (colour histogram NN)"),
    ) else {
        return String::new();
    };
    let mut out = format!(
        "\n**What this run shows.** The pipeline's retrieval ({retrieval}) is {:.2} m / {:.1}°; a perfect retrieval (oracle NN) would be {:.2} m / {:.1}°. Each model's change of the median error relative to the pose of the NN it was given (negative = the regressor helped):\n\n| model | with retrieved NN | rotation only | with oracle NN |\n|---|---|---|---|\n",
        ret.0, ret.1, orc.0, orc.1
    );
    let mut helped = false;
    for label in ["real only", "In-Distribution", "Out-of-Distribution"] {
        let (Some(h), Some(ro), Some(o)) = (
            median(&format!("{label} ({nn_label})")),
            median(&format!("{label} ({nn_label}), rotation only")),
            median(&format!("{label} (oracle NN, diagnostic)")),
        ) else {
            continue;
        };
        helped |= h.0 < 0.9 * ret.0 || h.1 < 0.9 * ret.1 || ro.1 < 0.9 * ret.1;
        out.push_str(&format!(
            "| {label} | {:+.2} m / {:+.1}° | {:+.2} m / {:+.1}° | {:+.2} m / {:+.1}° |\n",
            h.0 - ret.0,
            h.1 - ret.1,
            ro.0 - ret.0,
            ro.1 - ret.1,
            o.0 - orc.0,
            o.1 - orc.1
        ));
    }
    out.push_str(if helped {
        "\nAt least one model improves on its NN's pose by more than 10% in translation or rotation.\n"
    } else {
        "\nNo model moves the median by more than 10% of its NN's error: the regressors predict close to the average relative pose of their training pairs, so every row is close to the retrieval it starts from.\n"
    });
    // The claims, checked on this run.
    let mut checks = String::from("\n| check | measured | |\n|---|---|---|\n");
    let mut check = |what: &str, measured: String, ok: bool| {
        checks.push_str(&format!(
            "| {what} | {measured} | {} |\n",
            if ok { "yes" } else { "**no**" }
        ));
    };
    if retrieval != "retrieval only (colour histogram NN)" {
        check(
            "pretrained retrieval at most 0.75x the colour histogram's median translation",
            format!("{:.2} m vs {:.2} m ({:.2}x)", ret.0, hist.0, ret.0 / hist.0),
            ret.0 <= 0.75 * hist.0,
        );
    }
    let best = |label: &str| -> Option<(String, (f64, f64))> {
        let both = median(&format!("{label} ({nn_label})"))?;
        let rot = median(&format!("{label} ({nn_label}), rotation only"))?;
        // The reading of the prediction with the lower median rotation, ties to "both".
        Some(if rot.1 < both.1 - 1e-9 && rot.0 <= both.0 + 1e-9 {
            ("rotation only".to_string(), rot)
        } else {
            ("both".to_string(), both)
        })
    };
    if let (Some((ood_take, ood)), Some((_, real))) =
        (best("Out-of-Distribution"), best("real only"))
    {
        check(
            "Out-of-Distribution median rotation at least 20% below its NN's",
            format!(
                "{:.1}° vs {:.1}° ({:+.0}%, {ood_take})",
                ood.1,
                ret.1,
                100.0 * (ood.1 / ret.1 - 1.0)
            ),
            ood.1 <= 0.8 * ret.1,
        );
        check(
            "Out-of-Distribution median translation no worse than its NN's",
            format!("{:.2} m vs {:.2} m ({ood_take})", ood.0, ret.0),
            ood.0 <= ret.0 + 1e-9,
        );
        check(
            "Out-of-Distribution ahead of real-only (median rotation, translation no worse)",
            format!(
                "{:.2} m / {:.1}° vs {:.2} m / {:.1}°",
                ood.0, ood.1, real.0, real.1
            ),
            ood.1 < real.1 && ood.0 <= real.0 + 1e-9,
        );
    }
    out.push_str(&checks);
    out
}

/// The report's paragraph and table on the refinement rows (empty without them).
fn refinement_section(plan: &RunPlan, rows: &[ResultRow]) -> String {
    let refined: Vec<(&ResultRow, &crate::refine::RefineTiming)> = rows
        .iter()
        .filter_map(|r| r.throughput.refine.as_ref().map(|t| (r, t)))
        .collect();
    let Some(cfg) = &plan.refine else {
        return String::new();
    };
    if refined.is_empty() {
        return String::new();
    }
    // The features that ran (a learned detector without its weights falls back).
    let features = refined
        .first()
        .map(|(_, t)| t.features.clone())
        .filter(|f| !f.is_empty())
        .unwrap_or_else(|| cfg.detector.label().to_string());
    let size = if cfg.detector.is_learned() && features == cfg.detector.label() {
        format!(
            "short side {} px, upscaled to {} px where smaller",
            cfg.short_side, cfg.xfeat_short_side
        )
    } else {
        format!("short side {} px", cfg.short_side)
    };
    let matching = if cfg.detector.learned_matcher() && features == cfg.detector.label() {
        "LighterGlue".to_string()
    } else {
        format!("mutual nearest neighbours, ratio {:.2}", cfg.ratio)
    };
    let rounds = match (cfg.rounds >= 2, cfg.retry_min_inliers) {
        (false, _) => "one round".to_string(),
        (true, 0) => format!("a second round matches the {} map images nearest the refined pose, guided by it", cfg.top_k),
        (true, n) => format!("a second round matches the {} map images nearest the refined pose, guided by it, or nearest a near miss (a solve with at least {n} inliers that fell short of the rule; unguided)", cfg.top_k),
    };
    let mut s = format!(
        "\n**Geometric refinement (beyond the paper).** Rows marked *+ PnP* refine the row above them: {features} features of the query ({size}) matched with its top {} retrieved map images ({matching}), lifted to 3-D with the map depth — *dataset depth* is each frame's own (the exact rendered depth on a built-in world, RGB-D on 7-Scenes), *fused depth* the `depth/` stage's (keypoints whose 3x3 depth neighbourhood varies by more than {:.0}% of dataset depth, {:.0}% of fused depth, are on a depth edge and dropped) — then PnP + RANSAC ({:.0} px) and a Levenberg–Marquardt finish; {rounds}. A query keeps the row's pose (fallback) unless at least {} inliers, {:.0}% of its matches, agree with an RMSE of at most {:.1} px; `results/predictions_*PnP*.json` say which, and why, per query. Rows of one retrieval and depth share one solve (the matching never reads the fallback pose), so they share its times.\n\n| row | refined | fell back | ms / query: features | matching | PnP | LM | map features (s) |\n|---|---|---|---|---|---|---|---|\n",
        cfg.top_k,
        100.0 * cfg.depth_edge_tolerance,
        100.0 * cfg.fused_depth_edge_tolerance,
        cfg.reproj_threshold_px,
        cfg.min_inliers,
        100.0 * cfg.min_inlier_ratio,
        cfg.max_rmse_px
    );
    for (row, t) in refined {
        let [f, m, p, l] = t.per_query_ms();
        s.push_str(&format!(
            "| {} | {} | {} | {f:.1} | {m:.1} | {p:.1} | {l:.1} | {:.1} ({} images) |\n",
            row.method, t.refined, t.fallback, t.map_features_secs, t.map_images
        ));
    }
    s
}

/// The bird's-eye plot of paper Fig. 1 with the synthetic poses: training, test and
/// Out-of-Distribution camera centres and headings.
fn trajectory_with_synthetic(scene: &reloc_data::Scene, synth: &Path, png: &Path) -> Result<()> {
    use reloc_geometry::stats::yaws_deg;
    let syn = reloc_data::open(synth)?;
    let poses =
        |sc: &reloc_data::Scene, split: Option<reloc_data::Split>| -> Vec<reloc_geometry::Pose> {
            sc.frames
                .iter()
                .filter(|f| split.is_none_or(|s| f.split == s))
                .map(|f| f.pose)
                .collect()
        };
    let train = poses(scene, Some(reloc_data::Split::Train));
    let test = poses(scene, Some(reloc_data::Split::Test));
    let synthetic = poses(&syn, None);
    let up = reloc_geometry::estimate_up(&train)?.up_world;
    let (e1, e2) = reloc_geometry::ground_basis(&up);
    let set = |label: &'static str, p: &[reloc_geometry::Pose]| crate::plots::CameraSet {
        label,
        xy: p
            .iter()
            .map(|q| (q.centre_world.dot(&e1), q.centre_world.dot(&e2)))
            .collect(),
        yaw_deg: yaws_deg(p, &up),
    };
    crate::plots::trajectory_png(
        png,
        "training, test and Out-of-Distribution synthetic cameras (bird's-eye)",
        &[
            set("train", &train),
            set("test", &test),
            set("synthetic (OoD)", &synthetic),
        ],
    )
}

/// The depth of a plan in words (the report's stage list).
fn depth_description(d: &DepthOptions) -> String {
    let sparse = match &d.sparse {
        SparseSource::Simulate => "simulated sparse MVS depth".to_string(),
        SparseSource::Dataset => "the dataset's own depth".to_string(),
        SparseSource::Nvm(p) => format!("SfM points of {}", p.display()),
        SparseSource::Colmap(p) => format!("SfM points of the COLMAP model {}", p.display()),
    };
    let dense = match &d.dense {
        DenseSource::Simulate => "simulated dense prior".to_string(),
        DenseSource::Densify => "the built-in edge-aware densification".to_string(),
        DenseSource::Files { dir, .. } => format!("dense priors from {}", dir.display()),
        DenseSource::Onnx { model, .. } => format!("the ONNX depth network {}", model.display()),
        DenseSource::None => "no dense prior".to_string(),
    };
    format!("{sparse} + {dense}")
}

/// The report's note of what `--skip-bad` left out (the first ten; all in `skipped.json`).
fn skipped_paragraph(skipped: &[reloc_data::Skipped]) -> String {
    if skipped.is_empty() {
        return "Run with `--skip-bad`: every file could be read, nothing was skipped.\n\n".into();
    }
    let mut r = format!(
        "**{} frame(s) left out (`--skip-bad`)**, their files could not be read (all in [`skipped.json`](skipped.json)):\n\n",
        skipped.len()
    );
    for k in skipped.iter().take(10) {
        r.push_str(&format!("- `{}`: {}\n", k.file, k.reason));
    }
    if skipped.len() > 10 {
        r.push_str(&format!("- … and {} more\n", skipped.len() - 10));
    }
    r.push('\n');
    r
}

/// `report.md` from the stages' typed results.
fn report_markdown(
    plan: &RunPlan,
    timings: &[Timing],
    a: &analyze::Analysis,
    sc: &CheckPair,
    res: &Results,
) -> String {
    let mut r = String::new();
    r.push_str(&format!("# {}\n\n", plan.title));
    let world = if timings.iter().any(|t| t.0 == "world") {
        "world generation, "
    } else {
        ""
    };
    if let Some(skipped) = &plan.skipped {
        r.push_str(&skipped_paragraph(skipped));
    }
    r.push_str(&format!("Stages: {world}pose-bias analysis, depth fusion ({}), Out-of-Distribution view synthesis, synthesis check, training (real only, In-Distribution, Out-of-Distribution; the `cpu` preset — torchvision's ImageNet MobileNetV2 frozen, the correlation-volume head — when the weights are here, `cpu-scratch` without them, `paper` with `--paper`; each model's config is in its `train-*/config.json`), localisation of the test set (the pipeline's retrieval — GeM on the ImageNet MobileNetV2, or the weight-free colour histogram without weights — + relative pose) and evaluation. Rows marked *oracle NN, diagnostic* replace retrieval by the map image a perfect retrieval would return (chosen from the test ground truth: the nearest camera centre within the synthesis source rotation limit); they are not a method, they show how much of the error is retrieval and how much regression.\n\n", depth_description(&plan.depth)));
    {
        let rows = &res.rows;
        r.push_str(&format!("## Results on the {} test images (median translation / rotation error; recall at thresholds)\n\n", res.queries));
        // Units and recall columns by the scene: metres and 5 m / 0.5 m / 0.25 m outdoors,
        // centimetres and 5 cm, 5° / 10 cm, 10° / 2 cm, 2° indoors (7-Scenes' convention).
        let (unit, scale) = match res.units {
            reloc_eval::Units::Metres => ("m", 1.0),
            reloc_eval::Units::Centimetres => ("cm", 100.0),
        };
        let columns = reloc_eval::report_thresholds(res.units);
        let column =
            |(m, d): (f64, f64)| format!("{} {unit}, {d:.0}°", (m * scale * 1e6).round() / 1e6);
        r.push_str(&format!(
            "| method | median {unit} | median ° | {} | {} | {} | images/s |\n|---|---|---|---|---|---|---|\n",
            column(columns[0]),
            column(columns[1]),
            column(columns[2])
        ));
        for row in rows {
            let s = &row.summary;
            let within = |m: f64, d: f64| -> String {
                s.within
                    .iter()
                    .find(|t| t.0 == m && t.1 == d)
                    .map(|t| format!("{:.1}%", 100.0 * t.2))
                    .unwrap_or_else(|| "-".into())
            };
            r.push_str(&format!(
                "| {} | {:.2} | {:.2} | {} | {} | {} | {:.0} |\n",
                row.method,
                s.median_translation_m * scale,
                s.median_rotation_deg,
                within(columns[0].0, columns[0].1),
                within(columns[1].0, columns[1].1),
                within(columns[2].0, columns[2].1),
                row.throughput.total_images_per_sec
            ));
        }
        r.push_str(&what_the_table_shows(
            rows,
            &res.pipeline_retrieval,
            &res.nn_label,
        ));
        r.push_str(&refinement_section(plan, rows));
        r.push_str("\nTraining here is the CPU-sized run (see Timings and the configs in each `train-*/config.json`); the paper's result needs `--paper` on a GPU. Read the table as what this run measured, not as the paper's numbers.\n\n![translation error curves](results/error_curve_translation.png)\n\n![rotation error curves](results/error_curve_rotation.png)\n\n![test set from above: true and predicted positions](results/predictions_birdseye.png)\n\n![loss](results/loss_curves.png)\n\n![validation](results/val_curves.png)\n\n");
    }
    if !res.gallery.is_empty() {
        r.push_str(&format!(
            "## Query gallery ({})\n\nThe best, median and worst test query by translation error: query | retrieved NN the model started from | the nearest Out-of-Distribution synthetic view (the synthesis source rule).\n\n![query gallery](results/gallery.png)\n\n| rank | query | NN | nearest synthetic view | error m | error ° |\n|---|---|---|---|---|---|\n",
            res.gallery[0].model
        ));
        for g in &res.gallery {
            r.push_str(&format!(
                "| {} | {} | {} | {} | {:.2} | {:.1} |\n",
                g.rank,
                g.query,
                g.nn,
                g.synthetic.as_deref().unwrap_or("-"),
                g.translation_m,
                g.rotation_deg
            ));
        }
        r.push('\n');
    }
    r.push_str("## The pose bias (paper Fig. 1 and Fig. 2)\n\n");
    r.push_str(&format!(
        "- frames: {} train / {} test\n- training yaw modes (deg): {}\n- test yaws with no training yaw within 5°: **{:.1}%**; with 4 Out-of-Distribution samples per training pose: **{:.1}%**\n\n",
        a.frames_train, a.frames_test, serde_json::Value::from(a.train_yaw_modes_deg.clone()), 100.0 * a.test_yaw_uncovered_fraction,
        100.0 * a.test_yaw_uncovered_fraction_with_ood
    ));
    r.push_str(
        "![trajectory](analysis/trajectory.png)\n\n![yaw histogram](analysis/yaw_hist.png)\n\n",
    );
    let sparse = if plan.depth.sparse == SparseSource::Simulate {
        "simulated sparse"
    } else {
        "sparse"
    };
    r.push_str(&format!("## Synthetic views (paper Fig. 6)\n\nWhere they are (paper Fig. 1 with the synthetic poses):\n\n![trajectory with synthetic poses](synth-ood/trajectory.png)\n\nReal training image | Out-of-Distribution synthetic view | mask of projected pixels:\n\n![synthetic views](synth-ood/contact_sheet.png)\n\nFused depth (colour | {} | fused):\n\n![depth](depth/preview.png)\n\n", sparse));
    r.push_str("## Synthesis check: warp frame i into frame i+k vs copying frame i (masked PSNR, dB)\n\n| depth | k | pairs | warp | copy | filled |\n|---|---|---|---|---|---|\n");
    for (key, check) in [
        ("exact depth", sc.exact_depth.as_ref()),
        ("fused depth", Some(&sc.fused_depth)),
    ] {
        for row in check.iter().flat_map(|c| &c.results) {
            r.push_str(&format!(
                "| {key} | {} | {} | {:.2} | {:.2} | {:.1}% |\n",
                row.k,
                row.pairs,
                row.warp_psnr_db,
                row.copy_psnr_db,
                100.0 * row.filled_fraction
            ));
        }
    }
    r.push_str("\n## Timings\n\n| stage | seconds | |\n|---|---|---|\n");
    for (name, secs, skipped) in timings {
        r.push_str(&format!(
            "| {name} | {secs:.1} | {} |\n",
            if *skipped { "from an earlier run" } else { "" }
        ));
    }
    r.push_str("\n## Configs\n\n`world/world_config.json`, `depth/depth.json`, `synth-ood/synth_config.json`, `analysis/analysis.json`.\n");
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_quoted_for_the_shell() {
        assert_eq!(shell_quote(Path::new("/data/kitchen")), "/data/kitchen");
        for odd in [
            "/my data/it's",
            "/d/$HOME;rm -rf x",
            "/d/a\"b`c`",
            "/d/*.png",
        ] {
            let quoted = shell_quote(Path::new(odd));
            assert_eq!(
                shlex::split(&quoted),
                Some(vec![odd.to_string()]),
                "{quoted}"
            );
        }
    }

    /// A stage runs once; a rerun reads its typed result back without running it; a record of
    /// another shape (an older format, a hand edit) is an error naming the file, not NaN.
    #[test]
    fn stages_resume_typed_and_refuse_foreign_records() {
        let dir = tempfile::tempdir().unwrap();
        let mut timings = Vec::new();
        let first = run_stage(dir.path(), "s", &mut timings, &crate::Silent, |_| {
            Ok(TrainStage {
                real_pairs: 7,
                metrics: Vec::new(),
            })
        })
        .unwrap();
        assert_eq!(first.real_pairs, 7);
        let again: TrainStage = run_stage(dir.path(), "s", &mut timings, &crate::Silent, |_| {
            panic!("a finished stage must not run again")
        })
        .unwrap();
        assert_eq!(again.real_pairs, 7);
        assert!(timings[1].2, "the rerun is marked as from an earlier run");
        fs::write(
            &dir.path().join("s/stage.json"),
            r#"{"stage": "s", "seconds": 1.0, "info": {"pairs": 7}}"#,
        )
        .unwrap();
        let err = run_stage::<TrainStage>(dir.path(), "s", &mut timings, &crate::Silent, |_| {
            panic!("not run")
        })
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("stage.json") && err.contains("real_pairs"),
            "{err}"
        );
    }
}
