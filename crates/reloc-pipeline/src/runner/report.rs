//! `report.md`: the run's results table, what it shows (computed from the typed rows), the
//! refinement, the gallery, the pose bias, the synthetic views, the synthesis check and the
//! timings, from the stages' typed results.

use super::results::{ResultRow, Results};
use super::rows::{Model, Nn, Row};
use super::{CheckPair, RunPlan, Timing};
use crate::analyze;
use crate::depth::DepthOptions;
use crate::options::{DenseSource, SparseSource};

/// `report.md` from the stages' typed results.
pub(super) fn report_markdown(
    plan: &RunPlan,
    timings: &[Timing],
    a: &analyze::Analysis,
    sc: &CheckPair,
    res: &Results,
) -> String {
    let mut r = String::new();
    r.push_str(&format!("# {}\n\n", plan.title));
    if let Some(skipped) = &plan.skipped {
        r.push_str(&skipped_paragraph(skipped));
    }
    r.push_str(&stages_paragraph(plan, timings));
    r.push_str(&results_section(plan, res));
    r.push_str(&gallery_section(res));
    r.push_str(&bias_section(a));
    r.push_str(&synthetic_section(plan, sc));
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

/// What ran, in one paragraph.
fn stages_paragraph(plan: &RunPlan, timings: &[Timing]) -> String {
    let world = if timings.iter().any(|t| t.0 == "world") {
        "world generation, "
    } else {
        ""
    };
    let preset = match plan.train_preset.as_str() {
        "cpu-xfeat" => "the `cpu-xfeat` preset — XFeat frozen, the correspondence head, which solves the relative pose from soft matches and the NN's metric depth by Gauss–Newton (8 steps unrolled in training, 128 at localisation)".to_string(),
        "cpu" => "the `cpu` preset — torchvision's ImageNet MobileNetV2 frozen, the correlation-volume head".to_string(),
        "cpu-tokens" => "the `cpu-tokens` preset — torchvision's ImageNet MobileNetV2 frozen, spatial tokens into the Transformer".to_string(),
        "cpu-scratch" => "the `cpu-scratch` preset — no weights, the small network trained from random weights".to_string(),
        "paper" => "the paper's preset — ResNet-34 fine-tuned".to_string(),
        other => format!("the `{other}` training config"),
    };
    format!("Stages: {world}pose-bias analysis, depth fusion ({}), Out-of-Distribution view synthesis, synthesis check, training (real only, In-Distribution, Out-of-Distribution; {preset}; each model's config is in its `train-*/config.json`), localisation of the test set (the pipeline's retrieval — GeM on the ImageNet MobileNetV2, or the weight-free colour histogram without weights — + relative pose) and evaluation. Rows marked *oracle NN, diagnostic* replace retrieval by the map image a perfect retrieval would return (chosen from the test ground truth: the nearest camera centre within the synthesis source rotation limit); they are not a method, they show how much of the error is retrieval and how much regression.\n\n", depth_description(&plan.depth))
}

/// The results table (units and recall columns by the scene: metres and 5 m / 0.5 m / 0.25 m
/// outdoors, centimetres and 5 cm, 5° / 10 cm, 10° / 2 cm, 2° indoors, 7-Scenes' convention),
/// what it shows, the refinement and the figures.
fn results_section(plan: &RunPlan, res: &Results) -> String {
    let mut r = format!("## Results on the {} test images (median translation / rotation error; recall at thresholds)\n\n", res.queries);
    let (unit, scale) = unit_scale(res.units);
    let columns = reloc_eval::report_thresholds(res.units);
    let column =
        |(m, d): (f64, f64)| format!("{} {unit}, {d:.0}°", (m * scale * 1e6).round() / 1e6);
    r.push_str(&format!(
        "| method | median {unit} | median ° | {} | {} | {} | images/s |\n|---|---|---|---|---|---|---|\n",
        column(columns[0]),
        column(columns[1]),
        column(columns[2])
    ));
    for row in &res.rows {
        let s = &row.summary;
        let within = |(m, d): (f64, f64)| -> String {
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
            within(columns[0]),
            within(columns[1]),
            within(columns[2]),
            row.throughput.total_images_per_sec
        ));
    }
    r.push_str(&what_the_table_shows(res));
    r.push_str(&refinement_section(plan, &res.rows));
    r.push_str("\nTraining here is the CPU-sized run (see Timings and the configs in each `train-*/config.json`); the paper's result needs `--paper` on a GPU. Read the table as what this run measured, not as the paper's numbers.\n\n![translation error curves](results/error_curve_translation.png)\n\n![rotation error curves](results/error_curve_rotation.png)\n\n![test set from above: true and predicted positions](results/predictions_birdseye.png)\n\n![loss](results/loss_curves.png)\n\n![validation](results/val_curves.png)\n\n");
    r
}

/// The rows of [`summary_table`]: the pipeline's retrieval, real-only and Out-of-Distribution
/// with its NN (and read as rotation only), and the retrieval refined with each depth.
pub fn summary_rows(pipeline: Nn) -> Vec<Row> {
    let retrieval = Row::retrieval(pipeline);
    let ood = Row::model(Model::Out, pipeline);
    vec![
        retrieval,
        Row::model(Model::Real, pipeline),
        ood,
        ood.rotation_only(),
        retrieval.refined(super::RefineDepth::Dataset),
        retrieval.refined(super::RefineDepth::Fused),
    ]
}

/// The header of [`summary_table`] in `units`.
pub fn summary_header(units: reloc_eval::Units) -> String {
    let (unit, scale) = unit_scale(units);
    let (m, d) = reloc_eval::report_thresholds(units)[0];
    format!(
        "| row | median {unit} | median ° | within {} {unit}, {d:.0}° |\n|---|---|---|---|\n",
        (m * scale * 1e6).round() / 1e6
    )
}

/// `results/summary.md`: the few rows that say what the run shows, for a README (the table
/// under "What the demo shows" is this file of the default demo, `tools/readme_demo_table.sh`).
pub fn summary_table(res: &Results) -> String {
    let Some(pipeline) = res.pipeline_nn else {
        return String::new();
    };
    let (_, scale) = unit_scale(res.units);
    let first = reloc_eval::report_thresholds(res.units)[0];
    let mut t = summary_header(res.units);
    for row in summary_rows(pipeline) {
        let Some(r) = res.find(row) else { continue };
        let s = &r.summary;
        let within = s
            .within
            .iter()
            .find(|w| (w.0, w.1) == first)
            .map_or_else(|| "-".to_string(), |w| format!("{:.1}%", 100.0 * w.2));
        t.push_str(&format!(
            "| {} | {:.2} | {:.2} | {within} |\n",
            r.method,
            s.median_translation_m * scale,
            s.median_rotation_deg
        ));
    }
    t
}

/// The unit's name and its scale from metres.
fn unit_scale(units: reloc_eval::Units) -> (&'static str, f64) {
    match units {
        reloc_eval::Units::Metres => ("m", 1.0),
        reloc_eval::Units::Centimetres => ("cm", 100.0),
    }
}

/// Median translation and rotation of `row`.
fn medians(res: &Results, row: Row) -> Option<(f64, f64)> {
    res.find(row).map(|r| {
        (
            r.summary.median_translation_m,
            r.summary.median_rotation_deg,
        )
    })
}

/// A paragraph computed from the results rows: how much each model moves the median error away
/// from its NN's own pose, with retrieved and with oracle NNs, and the checks of the method's
/// claims (pretrained retrieval vs the colour histogram; the Out-of-Distribution model vs its NN
/// and vs real-only). It states what the run measured, whichever way it came out.
fn what_the_table_shows(res: &Results) -> String {
    let Some(pipeline) = res.pipeline_nn else {
        return String::new();
    };
    let median = |row: Row| medians(res, row);
    let (Some(ret), Some(orc)) = (
        median(Row::retrieval(pipeline)),
        median(Row::retrieval(Nn::Oracle)),
    ) else {
        return String::new();
    };
    let retrieval = Row::retrieval(pipeline).label();
    let mut out = format!(
        "\n**What this run shows.** The pipeline's retrieval ({retrieval}) is {:.2} m / {:.1}°; a perfect retrieval (oracle NN) would be {:.2} m / {:.1}°. Each model's change of the median error relative to the pose of the NN it was given (negative = the regressor helped):\n\n| model | with retrieved NN | rotation only | with oracle NN |\n|---|---|---|---|\n",
        ret.0, ret.1, orc.0, orc.1
    );
    let mut helped = false;
    for model in Model::PAPER {
        let (Some(h), Some(ro), Some(o)) = (
            median(Row::model(model, pipeline)),
            median(Row::model(model, pipeline).rotation_only()),
            median(Row::model(model, Nn::Oracle)),
        ) else {
            continue;
        };
        helped |= h.0 < 0.9 * ret.0 || h.1 < 0.9 * ret.1 || ro.1 < 0.9 * ret.1;
        out.push_str(&format!(
            "| {} | {:+.2} m / {:+.1}° | {:+.2} m / {:+.1}° | {:+.2} m / {:+.1}° |\n",
            model.label(),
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
    out.push_str(&claims_checked(res, pipeline, ret));
    out
}

/// The method's claims, checked on this run (a table of check | measured | yes/no).
fn claims_checked(res: &Results, pipeline: Nn, ret: (f64, f64)) -> String {
    let median = |row: Row| medians(res, row);
    let mut checks = String::from("\n| check | measured | |\n|---|---|---|\n");
    let mut check = |what: &str, measured: String, ok: bool| {
        checks.push_str(&format!(
            "| {what} | {measured} | {} |\n",
            if ok { "yes" } else { "**no**" }
        ));
    };
    if pipeline != Nn::Histogram {
        if let Some(hist) = median(Row::retrieval(Nn::Histogram)) {
            check(
                "pretrained retrieval at most 0.75x the colour histogram's median translation",
                format!("{:.2} m vs {:.2} m ({:.2}x)", ret.0, hist.0, ret.0 / hist.0),
                ret.0 <= 0.75 * hist.0,
            );
        }
    }
    // The reading of a model's prediction with the lower median rotation, ties to "both".
    let best = |model: Model| -> Option<(&'static str, (f64, f64))> {
        let both = median(Row::model(model, pipeline))?;
        let rot = median(Row::model(model, pipeline).rotation_only())?;
        Some(if rot.1 < both.1 - 1e-9 && rot.0 <= both.0 + 1e-9 {
            ("rotation only", rot)
        } else {
            ("both", both)
        })
    };
    if let (Some((ood_take, ood)), Some((_, real))) = (best(Model::Out), best(Model::Real)) {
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
            "Out-of-Distribution median translation at most 0.85x its NN's (issue 35's target)",
            format!("{:.2}x ({ood_take})", ood.0 / ret.0),
            ood.0 <= 0.85 * ret.0,
        );
        check(
            "Out-of-Distribution median rotation at most 0.5x its NN's (issue 35's target)",
            format!("{:.2}x ({ood_take})", ood.1 / ret.1),
            ood.1 <= 0.5 * ret.1,
        );
        if let Some((_, ind)) = best(Model::In) {
            check(
                "Out-of-Distribution ahead of In-Distribution (median translation and rotation)",
                format!(
                    "{:.2} m / {:.1}° vs {:.2} m / {:.1}°",
                    ood.0, ood.1, ind.0, ind.1
                ),
                ood.1 < ind.1 && ood.0 < ind.0,
            );
        }
        check(
            "Out-of-Distribution ahead of real-only (median rotation, translation no worse)",
            format!(
                "{:.2} m / {:.1}° vs {:.2} m / {:.1}°",
                ood.0, ood.1, real.0, real.1
            ),
            ood.1 < real.1 && ood.0 <= real.0 + 1e-9,
        );
    }
    checks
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
    let retry = if cfg.retry_from_pose {
        format!("; a query neither round refined is matched once more with the {} map images nearest the row's own pose (a model row's regressed pose, a retrieval row's NN) and, for a model row, with those nearest its NN as well, unguided, then a second round from there, the refined answer with more inliers kept — a query refined before is never touched, so a model row refines every query its NN's row refines", cfg.top_k)
    } else {
        String::new()
    };
    let mut s = format!(
        "\n**Geometric refinement (beyond the paper).** Rows marked *+ PnP* refine the row above them: {features} features of the query ({size}) matched with its top {} retrieved map images ({matching}), lifted to 3-D with the map depth — *dataset depth* is each frame's own (the exact rendered depth on a built-in world, RGB-D on 7-Scenes), *fused depth* the `depth/` stage's (keypoints whose 3x3 depth neighbourhood varies by more than {:.0}% of dataset depth, {:.0}% of fused depth, are on a depth edge and dropped) — then PnP + RANSAC ({:.0} px) and a Levenberg–Marquardt finish; {rounds}{retry}. A query keeps the row's pose (fallback) unless at least {} inliers, {:.0}% of its matches, agree with an RMSE of at most {:.1} px; `results/predictions_*PnP*.json` say which, and why, per query. Rows of one retrieval and depth share the first two rounds (they never read the fallback pose), so they share those times.\n\n| row | refined | of them from the row's pose | fell back | ms / query: features | matching | PnP | LM | map features (s) |\n|---|---|---|---|---|---|---|---|---|\n",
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
            "| {} | {} | {} of {} | {} | {f:.1} | {m:.1} | {p:.1} | {l:.1} | {:.1} ({} images) |\n",
            row.method,
            t.refined,
            t.retry_refined,
            t.retried,
            t.fallback,
            t.map_features_secs,
            t.map_images
        ));
    }
    s
}

/// The query gallery's section (empty without one).
fn gallery_section(res: &Results) -> String {
    let Some(first) = res.gallery.first() else {
        return String::new();
    };
    let mut r = format!(
        "## Query gallery ({})\n\nThe best, median and worst test query by translation error: query | retrieved NN the model started from | the nearest Out-of-Distribution synthetic view (the synthesis source rule).\n\n![query gallery](results/gallery.png)\n\n| rank | query | NN | nearest synthetic view | error m | error ° |\n|---|---|---|---|---|---|\n",
        first.model
    );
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
    r
}

/// The pose bias (paper Fig. 1 and Fig. 2).
fn bias_section(a: &analyze::Analysis) -> String {
    format!(
        "## The pose bias (paper Fig. 1 and Fig. 2)\n\n- frames: {} train / {} test\n- training yaw modes (deg): {}\n- test yaws with no training yaw within 5°: **{:.1}%**; with 4 Out-of-Distribution samples per training pose: **{:.1}%**\n\n![trajectory](analysis/trajectory.png)\n\n![yaw histogram](analysis/yaw_hist.png)\n\n",
        a.frames_train,
        a.frames_test,
        serde_json::Value::from(a.train_yaw_modes_deg.clone()),
        100.0 * a.test_yaw_uncovered_fraction,
        100.0 * a.test_yaw_uncovered_fraction_with_ood
    )
}

/// The synthetic views (paper Fig. 6) and the synthesis check's table.
fn synthetic_section(plan: &RunPlan, sc: &CheckPair) -> String {
    let sparse = if plan.depth.sparse == SparseSource::Simulate {
        "simulated sparse"
    } else {
        "sparse"
    };
    let mut r = format!("## Synthetic views (paper Fig. 6)\n\nWhere they are (paper Fig. 1 with the synthetic poses):\n\n![trajectory with synthetic poses](synth-ood/trajectory.png)\n\nReal training image | Out-of-Distribution synthetic view | mask of projected pixels:\n\n![synthetic views](synth-ood/contact_sheet.png)\n\nFused depth (colour | {sparse} | fused):\n\n![depth](depth/preview.png)\n\n");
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
    r
}

/// The depth of a plan in words (the report's stage list).
fn depth_description(d: &DepthOptions) -> String {
    let sparse = match &d.sparse {
        SparseSource::Simulate => "simulated sparse MVS depth".to_string(),
        SparseSource::Dataset => "the dataset's own depth".to_string(),
        SparseSource::Nvm(p) => format!("SfM points of {}", p.display()),
        SparseSource::Colmap(p) => format!("SfM points of the COLMAP model {}", p.display()),
        SparseSource::Kapture(p) => format!("the reconstruction of the kapture {}", p.display()),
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The README's demo table is `results/summary.md` of the default demo
    /// (`tools/readme_demo_table.sh` puts it there): its header is [`summary_header`]'s and
    /// every row one of [`summary_rows`]' labels, so a renamed row or column fails here.
    #[test]
    fn the_readmes_demo_table_is_the_summarys() {
        let readme = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../README.md"),
        )
        .unwrap();
        let start = readme
            .find("<!-- demo-table:start -->")
            .expect("README has the demo table's start marker");
        let end = readme
            .find("<!-- demo-table:end -->")
            .expect("README has the demo table's end marker");
        let block: Vec<&str> = readme[start..end]
            .lines()
            .filter(|l| l.starts_with('|'))
            .collect();
        let header = summary_header(reloc_eval::Units::Metres);
        let header: Vec<&str> = header.lines().collect();
        assert_eq!(block[..2], header[..], "the README table's header");
        let labels: Vec<String> = summary_rows(Nn::ImagenetGem {
            width: 320,
            height: 180,
        })
        .iter()
        .map(Row::label)
        .collect();
        assert!(block.len() >= 5, "{block:?}");
        for line in &block[2..] {
            let label = line.trim_start_matches("| ").split(" | ").next().unwrap();
            assert!(
                labels.iter().any(|l| l == label),
                "{label} is not a demo row: {labels:?}"
            );
        }
    }
}
