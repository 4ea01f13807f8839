//! `reloc demo`: the whole method on a built-in world, stage by stage, resumable (a stage whose
//! `stage.json` exists is skipped on a rerun), ending in `report.md`.
//!
//! Stages now: world → pose-bias analysis → depth (simulated sparse MVS + dense prior, fused) →
//! Out-of-Distribution synthesis → synthesis check (warp vs copy, exact vs fused depth) →
//! report. Training, localisation and evaluation join as their crates land.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;

use crate::{analyze, depth_cmd, localize, synth_check, synth_cmd, train_cmd, world_cmd};

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Built-in world: `street` (Cambridge Street bias) or `room` (7-Scenes-like).
    #[arg(long, default_value = "street")]
    pub preset: String,
    /// Smoke-test size: tiny images and few frames (≤ 3 minutes).
    #[arg(long)]
    pub quick: bool,
    /// The paper's sizes (for a GPU): full-size images and frame counts.
    #[arg(long)]
    pub paper: bool,
    #[arg(long, default_value = "reloc-out/demo")]
    pub out: PathBuf,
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
    if args.weight_free {
        eprintln!("[demo] --weight-free: cpu-scratch preset, colour-histogram retrieval");
        return None;
    }
    match reloc_model::weights::find("mobilenet_v2", None, &reloc_model::weights::process_env) {
        Ok(p) => {
            eprintln!("[demo] ImageNet MobileNetV2: {}", p.display());
            Some(p)
        }
        Err(e) if args.offline => {
            eprintln!("[demo] {e}\n[demo] --offline: running the weight-free cpu-scratch preset");
            None
        }
        Err(_) => {
            eprintln!("[demo] torchvision's mobilenet_v2-b0353104.pth is not on this machine; fetching it (once) into reloc's cache (--offline forbids this)");
            match crate::weights_cmd::fetch("mobilenet_v2", None) {
                Ok(p) => Some(p),
                Err(e) => {
                    eprintln!("[demo] fetching failed: {e:#}\n[demo] running the weight-free cpu-scratch preset");
                    None
                }
            }
        }
    }
}

struct Stage<'a> {
    dir: PathBuf,
    name: &'a str,
}

impl Stage<'_> {
    fn done(&self) -> bool {
        self.dir.join("stage.json").is_file()
    }
    fn finish(&self, secs: f64, info: serde_json::Value) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        // Atomic: a kill while writing must not leave a partial marker that skips the stage.
        reloc_data::reloc_layout::write_atomic(
            &self.dir.join("stage.json"),
            serde_json::to_string_pretty(
                &json!({"stage": self.name, "seconds": secs, "info": info}),
            )?
            .as_bytes(),
        )?;
        Ok(())
    }
    fn seconds(&self) -> f64 {
        std::fs::read_to_string(self.dir.join("stage.json"))
            .ok()
            .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
            .and_then(|v| v["seconds"].as_f64())
            .unwrap_or(f64::NAN)
    }
}

fn run_stage(
    out: &Path,
    name: &'static str,
    timings: &mut Vec<(String, f64, bool)>,
    f: impl FnOnce(&Path) -> Result<serde_json::Value>,
) -> Result<()> {
    let stage = Stage {
        dir: out.join(name),
        name,
    };
    if stage.done() {
        eprintln!("[demo] {name}: done earlier, skipped");
        timings.push((name.into(), stage.seconds(), true));
        return Ok(());
    }
    eprintln!("[demo] {name} ...");
    let t = Instant::now();
    let info = f(&stage.dir).with_context(|| format!("demo stage `{name}`"))?;
    let secs = t.elapsed().as_secs_f64();
    stage.finish(secs, info)?;
    timings.push((name.into(), secs, false));
    Ok(())
}

pub fn run(args: &DemoArgs) -> Result<()> {
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let (size, frames) = match (args.quick, args.paper, args.preset.as_str()) {
        (true, _, "room") => (Some("128x96".to_string()), Some("60,60".to_string())),
        (true, _, _) => (Some("128x72".to_string()), Some("60,90".to_string())),
        (_, true, _) => (None, None),
        (_, _, "room") => (Some("160x120".to_string()), None),
        _ => (Some("160x90".to_string()), None),
    };
    let world_dir = out.join("world");
    let mut timings = Vec::new();
    let gen = world_cmd::GenerateArgs {
        preset: args.preset.clone(),
        seed: args.seed,
        size,
        frames,
        format: "reloc".into(),
        out: world_dir.join("dataset"),
        overwrite: true,
    };
    run_stage(out, "world", &mut timings, |_| {
        let s = world_cmd::run_generate(&gen)?;
        let cfg = world_cmd::config_for(&gen)?;
        std::fs::write(
            world_dir.join("world_config.json"),
            serde_json::to_string_pretty(&cfg)?,
        )?;
        Ok(serde_json::to_value(&s)?)
    })?;
    let dataset = world_dir.join("dataset");
    run_stage(out, "analysis", &mut timings, |dir| {
        analyze::run(&analyze::AnalyzeArgs {
            dataset: dataset.clone(),
            out: Some(dir.to_path_buf()),
            json: false,
            yaw_radius_deg: 5.0,
            radius_m: None,
        })?;
        Ok(json!({}))
    })?;
    let depth_args = depth_cmd::DepthArgs {
        dataset: dataset.clone(),
        sparse: "simulate".into(),
        dense: "simulate".into(),
        out: out.join("depth"),
        short_side: None,
        split: depth_cmd::DepthSplit::Train,
        seed: args.seed,
    };
    run_stage(out, "depth", &mut timings, |_| {
        let set = depth_cmd::run(&depth_args)?;
        std::fs::write(
            out.join("depth").join("depth_args.json"),
            format!("{:#?}", depth_args),
        )?;
        Ok(json!({"maps": set.frames.len()}))
    })?;
    let synth_args = synth_cmd::SynthArgs {
        dataset: dataset.clone(),
        depth: out.join("depth"),
        mode: "out".into(),
        per_image: 1,
        preset: None,
        out: out.join("synth-ood"),
        seed: args.seed,
    };
    run_stage(out, "synth-ood", &mut timings, |dir| {
        synth_cmd::run(&synth_args)?;
        trajectory_with_synthetic(&dataset, dir, &dir.join("trajectory.png"))?;
        Ok(json!({}))
    })?;
    run_stage(out, "synth-check", &mut timings, |dir| {
        let exact = synth_check::check(&synth_check::SynthCheckArgs {
            dataset: dataset.clone(),
            k: vec![2, 5, 10],
            stride: 4,
            short_side: 0,
            splat_radius_px: 0,
            json: false,
            depth: None,
        })?;
        let fused = synth_check::check(&synth_check::SynthCheckArgs {
            dataset: dataset.clone(),
            k: vec![2, 5, 10],
            stride: 4,
            short_side: 0,
            splat_radius_px: 0,
            json: false,
            depth: Some(out.join("depth")),
        })?;
        std::fs::create_dir_all(dir)?;
        let v = json!({"exact_depth": exact, "fused_depth": fused});
        std::fs::write(
            dir.join("synth_check.json"),
            serde_json::to_string_pretty(&v)?,
        )?;
        Ok(v)
    })?;
    let weights = if args.paper { None } else { demo_weights(args) };
    // Training: real-only, In-Distribution, Out-of-Distribution (the paper's three rows).
    // With ImageNet weights the backbone is frozen and a step runs the correlation head on
    // cached features (~0.03 s), so the run affords 1,600 steps on one pool of synthetic views
    // (rotation keeps improving with steps: BENCHMARKS.md); the weight-free preset trains the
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
    let mut methods = vec![
        ("train-real", "none", "real only", false),
        ("train-in", "in", "In-Distribution", false),
        ("train-ood", "out", "Out-of-Distribution", false),
    ];
    if args.mlp {
        methods.push((
            "train-ood-mlp",
            "out",
            "Out-of-Distribution, MLP head (ablation, Table 3)",
            true,
        ));
    }
    for &(name, synth, _, mlp) in &methods {
        let ta = train_cmd::TrainArgs {
            dataset: dataset.clone(),
            depth: out.join("depth"),
            synth: synth.into(),
            preset: if args.paper {
                "paper".into()
            } else if weights.is_some() {
                "cpu".into()
            } else {
                "cpu-scratch".into()
            },
            epochs: Some(epochs),
            steps: Some(steps),
            backbone: None,
            backbone_weights: weights.clone(),
            no_pretrained: false,
            freeze_backbone: None,
            lr: None,
            pool_refresh: (weights.is_some() && !args.paper).then_some(4),
            fill_holes: None,
            input_scale: None,
            token_grid: None,
            feature_cache: Some(out.join("feature-cache")),
            mlp,
            head: None,
            scene_preset: None,
            out: out.join(name),
            resume: true,
            seed: args.seed,
            print_config: false,
            device: args.device.clone(),
        };
        run_stage(out, name, &mut timings, |_| {
            let o = train_cmd::run(&ta)?;
            Ok(json!({"real_pairs": o.real_pairs, "metrics": o.metrics}))
        })?;
    }
    run_stage(out, "results", &mut timings, |dir| {
        // The oracle NN obeys the synthesis source rule of the scene's preset (30° outdoor,
        // 15° indoor), decided as synthesis decides it.
        let scene = crate::dataset::open(&dataset)?;
        let poses: Vec<reloc_geometry::Pose> = scene
            .split(reloc_data::Split::Train)
            .map(|f| f.pose)
            .collect();
        let up = reloc_geometry::estimate_up(&poses)?.up_world;
        let oracle_deg = reloc_synth::ScenePreset::detect(&poses, &up)
            .configs()
            .2
            .source_max_rotation_deg;
        let device = reloc_train::select_device(&args.device)?;
        localize_and_evaluate(
            &dataset,
            out,
            dir,
            &methods,
            oracle_deg,
            weights.as_deref(),
            &device,
        )
    })?;
    write_report(out, &args.preset, &timings)?;
    eprintln!("[demo] report: {}", out.join("report.md").display());
    Ok(())
}

/// Localise the test split with retrieval alone and with each trained model; evaluate.
fn localize_and_evaluate(
    dataset: &Path,
    out: &Path,
    dir: &Path,
    methods: &[(&str, &str, &str, bool)],
    oracle_max_rotation_deg: f64,
    imagenet_weights: Option<&Path>,
    device: &burn::tensor::Device,
) -> Result<serde_json::Value> {
    std::fs::create_dir_all(dir)?;
    let (scene, views) = synth_cmd::load_training_views(dataset, &out.join("depth"))?;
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
    let mut rows = Vec::new();
    let mut curves_t = Vec::new();
    let mut curves_r = Vec::new();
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
    let t_nn = Instant::now();
    let pipeline_nn = match &gem_net {
        Some(net) => {
            eprintln!("[demo] GeM retrieval (ImageNet MobileNetV2, {gw}x{gh}) of {} queries in {} map images ...", queries.len(), map.len());
            localize::neighbours(&map, &queries, None, localize::NnChoice::Network(net), 1)?
        }
        None => localize::neighbours(&map, &queries, None, histogram, 1)?,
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
    for (name, _, label, _) in methods {
        entries.push((
            format!("{label} ({nn_label})"),
            Some(out.join(name)),
            pipeline,
            false,
        ));
    }
    for (name, _, label, _) in methods {
        entries.push((
            format!("{label} (oracle NN, diagnostic)"),
            Some(out.join(name)),
            oracle,
            false,
        ));
    }
    // The models share the frozen ImageNet backbone: each image's features once for all rows.
    let mut memo = localize::FeatureMemo::default();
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
            let preds: Vec<(String, reloc_geometry::Pose)> =
                loc.iter().map(|l| (l.name.clone(), l.pose)).collect();
            let errors = reloc_eval::evaluate(&preds, &truth);
            let summary = reloc_eval::summarize(&errors);
            let cum = |mut v: Vec<f64>| -> Vec<(f64, f64)> {
                v.sort_by(f64::total_cmp);
                let n = v.len().max(1) as f64;
                v.iter()
                    .enumerate()
                    .map(|(i, e)| (*e, (i + 1) as f64 / n))
                    .collect()
            };
            curves_t.push((
                label.clone(),
                cum(errors.iter().map(|e| e.translation_m).collect()),
            ));
            curves_r.push((
                label.clone(),
                cum(errors.iter().map(|e| e.rotation_deg).collect()),
            ));
            let slug: String = label
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                .collect();
            std::fs::write(
                dir.join(format!("predictions_{slug}.json")),
                localize::predictions_json(&loc),
            )?;
            rows.push(json!({"method": label, "summary": summary, "throughput": speed}));
        }
    }
    crate::plots::lines_png(
        &dir.join("error_curve_translation.png"),
        "Cumulative translation error (test set)",
        "translation error (m)",
        "fraction of queries",
        &curves_t,
    )?;
    crate::plots::lines_png(
        &dir.join("error_curve_rotation.png"),
        "Cumulative rotation error (test set)",
        "rotation error (deg)",
        "fraction of queries",
        &curves_r,
    )?;
    let mut loss = Vec::new();
    let mut val = Vec::new();
    for (name, _, label, _) in methods {
        let m = reloc_train::read_metrics(&out.join(name))?;
        let series = |f: fn(&reloc_train::EpochMetrics) -> f64| -> Vec<(f64, f64)> {
            m.iter().map(|e| (e.epoch as f64 + 1.0, f(e))).collect()
        };
        loss.push(((*label).to_string(), series(|e| e.loss)));
        val.push(((*label).to_string(), series(|e| e.val_median_translation_m)));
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
    let v = json!({
        "queries": queries.len(),
        "rows": rows,
        "pipeline_retrieval": pipeline_label,
        "nn_label": nn_label,
    });
    std::fs::write(dir.join("results.json"), serde_json::to_string_pretty(&v)?)?;
    Ok(v)
}

/// A paragraph computed from the results rows: how much each model moves the median error away
/// from its NN's own pose, with retrieved and with oracle NNs, and the checks of the method's
/// claims (pretrained retrieval vs the colour histogram; the Out-of-Distribution model vs its NN
/// and vs real-only). It states what the run measured, whichever way it came out.
fn what_the_table_shows(rows: &[serde_json::Value], retrieval: &str, nn_label: &str) -> String {
    let median = |label: &str| -> Option<(f64, f64)> {
        rows.iter()
            .find(|r| r["method"].as_str() == Some(label))
            .map(|r| {
                (
                    r["summary"]["median_translation_m"]
                        .as_f64()
                        .unwrap_or(f64::NAN),
                    r["summary"]["median_rotation_deg"]
                        .as_f64()
                        .unwrap_or(f64::NAN),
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

/// The bird's-eye plot of paper Fig. 1 with the synthetic poses: training, test and
/// Out-of-Distribution camera centres and headings.
fn trajectory_with_synthetic(dataset: &Path, synth: &Path, png: &Path) -> Result<()> {
    use reloc_geometry::stats::yaws_deg;
    let scene = crate::dataset::open(dataset)?;
    let syn = crate::dataset::open(synth)?;
    let poses =
        |sc: &reloc_data::Scene, split: Option<reloc_data::Split>| -> Vec<reloc_geometry::Pose> {
            sc.frames
                .iter()
                .filter(|f| split.is_none_or(|s| f.split == s))
                .map(|f| f.pose)
                .collect()
        };
    let train = poses(&scene, Some(reloc_data::Split::Train));
    let test = poses(&scene, Some(reloc_data::Split::Test));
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

fn read_json(p: &Path) -> serde_json::Value {
    std::fs::read_to_string(p)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or(serde_json::Value::Null)
}

fn write_report(out: &Path, preset: &str, timings: &[(String, f64, bool)]) -> Result<()> {
    let a = read_json(&out.join("analysis/analysis.json"));
    let sc = read_json(&out.join("synth-check/synth_check.json"));
    let mut r = String::new();
    r.push_str(&format!("# reloc demo: built-in `{preset}` world\n\n"));
    r.push_str("Stages: world generation, pose-bias analysis, depth fusion (simulated sparse MVS depth + simulated dense prior), Out-of-Distribution view synthesis, synthesis check, training (real only, In-Distribution, Out-of-Distribution; the `cpu` preset — torchvision's ImageNet MobileNetV2 frozen, the correlation-volume head — when the weights are here, `cpu-scratch` without them, `paper` with `--paper`; each model's config is in its `train-*/config.json`), localisation of the test set (the pipeline's retrieval — GeM on the ImageNet MobileNetV2, or the weight-free colour histogram without weights — + relative pose) and evaluation. Rows marked *oracle NN, diagnostic* replace retrieval by the map image a perfect retrieval would return (chosen from the test ground truth: the nearest camera centre within the synthesis source rotation limit); they are not a method, they show how much of the error is retrieval and how much regression.\n\n");
    let res = read_json(&out.join("results/results.json"));
    if let Some(rows) = res["rows"].as_array() {
        r.push_str(&format!("## Results on the {} test images (median translation / rotation error; recall at thresholds)\n\n", res["queries"]));
        r.push_str("| method | median m | median ° | 5 m, 10° | 0.5 m, 5° | 0.25 m, 2° | images/s |\n|---|---|---|---|---|---|---|\n");
        for row in rows {
            let s = &row["summary"];
            let within = |m: f64, d: f64| -> String {
                s["within"]
                    .as_array()
                    .and_then(|w| {
                        w.iter()
                            .find(|t| t[0].as_f64() == Some(m) && t[1].as_f64() == Some(d))
                    })
                    .and_then(|t| t[2].as_f64())
                    .map(|f| format!("{:.1}%", 100.0 * f))
                    .unwrap_or_else(|| "-".into())
            };
            r.push_str(&format!(
                "| {} | {:.2} | {:.2} | {} | {} | {} | {:.0} |\n",
                row["method"].as_str().unwrap_or("?"),
                s["median_translation_m"].as_f64().unwrap_or(f64::NAN),
                s["median_rotation_deg"].as_f64().unwrap_or(f64::NAN),
                within(5.0, 10.0),
                within(0.5, 5.0),
                within(0.25, 2.0),
                row["throughput"]["total_images_per_sec"]
                    .as_f64()
                    .unwrap_or(f64::NAN)
            ));
        }
        r.push_str(&what_the_table_shows(
            rows,
            res["pipeline_retrieval"]
                .as_str()
                .unwrap_or("retrieval only (colour histogram NN)"),
            res["nn_label"].as_str().unwrap_or("histogram NN"),
        ));
        r.push_str("\nTraining here is the CPU-sized run (see Timings and the configs in each `train-*/config.json`); the paper's result needs `--paper` on a GPU. Read the table as what this run measured, not as the paper's numbers.\n\n![translation error curves](results/error_curve_translation.png)\n\n![rotation error curves](results/error_curve_rotation.png)\n\n![loss](results/loss_curves.png)\n\n![validation](results/val_curves.png)\n\n");
    }
    r.push_str("## The pose bias (paper Fig. 1 and Fig. 2)\n\n");
    r.push_str(&format!(
        "- frames: {} train / {} test\n- training yaw modes (deg): {}\n- test yaws with no training yaw within 5°: **{:.1}%**; with 4 Out-of-Distribution samples per training pose: **{:.1}%**\n\n",
        a["frames_train"], a["frames_test"], a["train_yaw_modes_deg"], 100.0 * a["test_yaw_uncovered_fraction"].as_f64().unwrap_or(f64::NAN),
        100.0 * a["test_yaw_uncovered_fraction_with_ood"].as_f64().unwrap_or(f64::NAN)
    ));
    r.push_str(
        "![trajectory](analysis/trajectory.png)\n\n![yaw histogram](analysis/yaw_hist.png)\n\n",
    );
    r.push_str("## Synthetic views (paper Fig. 6)\n\nWhere they are (paper Fig. 1 with the synthetic poses):\n\n![trajectory with synthetic poses](synth-ood/trajectory.png)\n\nReal training image | Out-of-Distribution synthetic view | mask of projected pixels:\n\n![synthetic views](synth-ood/contact_sheet.png)\n\nFused depth (colour | simulated sparse | fused):\n\n![depth](depth/preview.png)\n\n");
    r.push_str("## Synthesis check: warp frame i into frame i+k vs copying frame i (masked PSNR, dB)\n\n| depth | k | pairs | warp | copy | filled |\n|---|---|---|---|---|---|\n");
    for key in ["exact_depth", "fused_depth"] {
        for row in sc[key]["results"].as_array().cloned().unwrap_or_default() {
            r.push_str(&format!(
                "| {} | {} | {} | {:.2} | {:.2} | {:.1}% |\n",
                key.replace('_', " "),
                row["k"],
                row["pairs"],
                row["warp_psnr_db"].as_f64().unwrap_or(f64::NAN),
                row["copy_psnr_db"].as_f64().unwrap_or(f64::NAN),
                100.0 * row["filled_fraction"].as_f64().unwrap_or(f64::NAN)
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
    std::fs::write(out.join("report.md"), r)?;
    Ok(())
}
