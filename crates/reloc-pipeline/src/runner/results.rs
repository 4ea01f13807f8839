//! The results stage: the test split localised for every [`Row`] of the table (retrieval alone,
//! each model with the pipeline's NN and with the oracle NN, their rotation-only readings, the
//! refinement rows), evaluated, written as `results/predictions_<row>.json`, with the figures
//! of [`super::figures`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::rows::{refined_starts, table_rows, Model, Nn, RefineDepth, Row};
use super::RunPlan;
use crate::error::{fs, Result};
use crate::localize::{self, Localized, MapImage, NnChoice, Throughput};
use crate::refine::MapDepth;
use crate::Progress;

/// One row of the results table.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ResultRow {
    /// The row's label ([`Row::label`]).
    pub method: String,
    /// The row itself (`None` in a `results.json` written before rows were typed).
    #[serde(default)]
    pub row: Option<Row>,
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
    /// The label of the pipeline's retrieval row.
    pub pipeline_retrieval: String,
    /// How a model row names the pipeline's NN (`GeM NN`, `histogram NN`).
    pub nn_label: String,
    /// The pipeline's retrieval (`None` in an older `results.json`).
    #[serde(default)]
    pub pipeline_nn: Option<Nn>,
    /// The query gallery (`results/gallery.png`): best, median and worst query of the best
    /// model row.
    #[serde(default)]
    pub gallery: Vec<GalleryRow>,
}

impl Results {
    /// The result of `row`, if the table has it.
    pub fn find(&self, row: Row) -> Option<&ResultRow> {
        find_row(&self.rows, row)
    }

    /// The typed rows, in the table's order (empty for an older `results.json`).
    pub fn typed_rows(&self) -> Vec<Row> {
        self.rows.iter().filter_map(|r| r.row).collect()
    }
}

/// The result of `row` in `rows` (a row of an older `results.json` by its label).
pub fn find_row(rows: &[ResultRow], row: Row) -> Option<&ResultRow> {
    rows.iter().find(|r| match r.row {
        Some(typed) => typed == row,
        None => r.method == row.label(),
    })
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

/// The map depths the refinement rows use: each frame's own (where every training frame has
/// it) and the fused.
pub fn refine_depths(scene: &reloc_data::Scene) -> Vec<RefineDepth> {
    let mut d = Vec::new();
    if scene.train_frames_have_depth() {
        d.push(RefineDepth::Dataset);
    }
    d.push(RefineDepth::Fused);
    d
}

/// Every row of a run's table, in its order: [`table_rows`] with each model row's
/// rotation-only reading after it, then (with `plan.refine`) the refinement rows, depth by
/// depth.
pub fn all_rows(plan: &RunPlan, pipeline: Nn, depths: &[RefineDepth]) -> Vec<Row> {
    let models = plan.models();
    let mut rows = Vec::new();
    for row in table_rows(pipeline, &models) {
        rows.push(row);
        if row.model.is_some() {
            rows.push(row.rotation_only());
        }
    }
    if plan.refine.is_some() {
        for &d in depths {
            rows.extend(
                refined_starts(pipeline, &models)
                    .iter()
                    .map(|r| r.refined(d)),
            );
        }
    }
    rows
}

/// A row's predictions and their speed.
pub(super) struct Predicted {
    pub row: Row,
    pub loc: Vec<Localized>,
    pub speed: Throughput,
}

/// A row's predictions scored against the ground truth.
pub(super) struct Evaluated {
    pub row: Row,
    pub label: String,
    pub summary: reloc_eval::Summary,
    /// Per query, in the ground truth's order.
    pub translation_m: Vec<f64>,
    pub rotation_deg: Vec<f64>,
    pub loc: Vec<Localized>,
}

/// The test split and the map of the results stage.
pub(super) struct Matrix {
    pub map: Vec<MapImage>,
    pub queries: Vec<(String, image::RgbImage)>,
    pub truth: Vec<(String, reloc_geometry::Pose)>,
    /// The working size of the map images.
    pub size: (u32, u32),
}

impl Matrix {
    /// The map (training views at the depth stage's working size) and the test queries at the
    /// same short side.
    pub fn load(
        scene: &reloc_data::Scene,
        depth_dir: &Path,
        progress: &dyn Progress,
    ) -> Result<Self> {
        let views = crate::synth::load_training_views(scene, depth_dir, progress)?;
        let size = views[0].rgb.dimensions();
        let short = size.0.min(size.1);
        let test: Vec<_> = scene.split(reloc_data::Split::Test).collect();
        let mut queries = Vec::new();
        for f in &test {
            let (img, _) = reloc_data::load_rgb_resized(&f.image_path, &f.camera, short)?;
            queries.push((f.name.clone(), img));
        }
        let truth = test.iter().map(|f| (f.name.clone(), f.pose)).collect();
        let map = views
            .into_iter()
            .map(|v| MapImage {
                name: v.name,
                rgb: v.rgb,
                pose: v.pose,
                depth: Some((v.depth, v.camera)),
            })
            .collect();
        Ok(Matrix {
            map,
            queries,
            truth,
            size,
        })
    }
}

/// The pipeline's retrieval, run once for every row that uses it.
pub(super) struct PipelineNn {
    pub nn: Nn,
    /// Top-K lists per query (as many as the refinement matches against; rows take the first).
    pub lists: Option<Vec<Vec<usize>>>,
    pub secs: f64,
}

impl PipelineNn {
    /// GeM on the ImageNet MobileNetV2 at twice the working size when the weights are here (the
    /// paper's retrieval is a pretrained GeM network), else the weight-free colour histogram.
    pub fn run(
        m: &Matrix,
        imagenet_weights: Option<&Path>,
        k: usize,
        device: &burn::tensor::Device,
        progress: &dyn Progress,
    ) -> Result<Self> {
        let (gw, gh) = reloc_train::config::scale_size(m.size, 2.0);
        let t = Instant::now();
        let (nn, lists) = match imagenet_weights {
            Some(p) => {
                let net = localize::imagenet_gem(Some(p), gw, gh, device)?;
                progress.message(&format!(
                    "[reloc] GeM retrieval (ImageNet MobileNetV2, {gw}x{gh}) of {} queries in {} map images ...",
                    m.queries.len(),
                    m.map.len()
                ));
                let lists =
                    localize::neighbours(&m.map, &m.queries, None, NnChoice::Network(&net), k)?;
                (
                    Nn::ImagenetGem {
                        width: gw,
                        height: gh,
                    },
                    lists,
                )
            }
            None => (
                Nn::Histogram,
                localize::neighbours(&m.map, &m.queries, None, histogram(), k)?,
            ),
        };
        Ok(PipelineNn {
            nn,
            lists,
            secs: t.elapsed().as_secs_f64(),
        })
    }

    fn choice(&self) -> NnChoice<'_> {
        match &self.lists {
            Some(lists) => NnChoice::Given(lists),
            None => histogram(),
        }
    }
}

fn histogram() -> NnChoice<'static> {
    NnChoice::WeightFree(reloc_retrieval::WeightFree::default())
}

/// Localises the queries for every row of [`table_rows`] (each model row also read as rotation
/// only, from the same predictions); returns them in the table's order.
pub(super) fn localize_rows(
    m: &Matrix,
    out: &Path,
    models: &[Model],
    pipeline: &PipelineNn,
    oracle_max_rotation_deg: f64,
    device: &burn::tensor::Device,
) -> Result<Vec<Predicted>> {
    let query_poses: Vec<reloc_geometry::Pose> = m.truth.iter().map(|t| t.1).collect();
    let oracle = NnChoice::Oracle {
        query_poses: &query_poses,
        max_rotation_deg: oracle_max_rotation_deg,
    };
    // Map image poses by name: the NN's own pose for the retrieval-only and rotation-only rows.
    let map_pose: std::collections::HashMap<&str, reloc_geometry::Pose> =
        m.map.iter().map(|v| (v.name.as_str(), v.pose)).collect();
    // The models share the frozen ImageNet backbone: each image's features once for all rows.
    let mut memo = localize::FeatureMemo::default();
    let mut predicted = Vec::new();
    for row in table_rows(pipeline.nn, models) {
        let choice = if row.nn == pipeline.nn {
            pipeline.choice()
        } else {
            match row.nn {
                Nn::Histogram => histogram(),
                Nn::Thumbnail => {
                    NnChoice::WeightFree(reloc_retrieval::WeightFree::Thumbnail(Default::default()))
                }
                Nn::BackboneGem => NnChoice::Gem,
                Nn::Oracle => oracle,
                Nn::ImagenetGem { .. } => pipeline.choice(),
            }
        };
        // GeM of the trained backbone is read from the Out-of-Distribution model; such a row
        // keeps the NN's own pose.
        let nn_only = row.model.is_none() && row.nn == Nn::BackboneGem;
        let ckpt = row
            .model
            .or(nn_only.then_some(Model::Out))
            .map(|m| out.join(m.dir_name()));
        let predictor = match &ckpt {
            Some(d) => Some(reloc_train::load_trained(d, device)?),
            None => None,
        };
        let (mut loc, mut speed) = localize::localize_with(
            &m.map,
            &m.queries,
            predictor.as_ref(),
            choice,
            1,
            reloc_train::Take::Both,
            &mut memo,
        )?;
        if matches!(choice, NnChoice::Given(_)) {
            speed.add_retrieval_secs(pipeline.secs);
        }
        if nn_only {
            for l in loc.iter_mut() {
                if let Some(p) = map_pose.get(l.nn.as_str()) {
                    l.pose = *p;
                }
            }
        }
        // A model's predictions read as "rotation only" (predicted rotation, NN's centre): one
        // more row from the same regression, no second pass.
        let rotation_only = row.model.is_some().then(|| {
            let loc: Vec<Localized> = loc
                .iter()
                .map(|l| {
                    let mut l = l.clone();
                    if let Some(p) = map_pose.get(l.nn.as_str()) {
                        l.pose.centre_world = p.centre_world;
                    }
                    l
                })
                .collect();
            Predicted {
                row: row.rotation_only(),
                loc,
                speed: speed.clone(),
            }
        });
        predicted.push(Predicted { row, loc, speed });
        predicted.extend(rotation_only);
    }
    Ok(predicted)
}

/// The refinement rows: each row of [`refined_starts`] refined with each of `depths`, one
/// refiner (query features once). The rows share their NN lists, so rounds 1 and 2 are the
/// same for each (they never read the fallback pose): solved once per depth; a query they did
/// not refine is then retried from each row's own pose ([`crate::refine::Refiner::retry`]),
/// and keeps that pose where the retry fails too. Writes the config that ran to
/// [`super::commands::REFINE_CONFIG`].
#[allow(clippy::too_many_arguments)]
pub(super) fn refine_rows(
    scene: &reloc_data::Scene,
    out: &Path,
    cfg: &reloc_refine::RefineConfig,
    depths: &[RefineDepth],
    lists: &[Vec<usize>],
    starts: &[&Predicted],
    progress: &dyn Progress,
) -> Result<Vec<Predicted>> {
    let map_depth = |d: RefineDepth| match d {
        RefineDepth::Dataset => MapDepth::Dataset,
        RefineDepth::Fused => MapDepth::Fused(out.join("depth")),
    };
    let Some(&first_depth) = depths.first() else {
        return Ok(Vec::new());
    };
    let mut refiner = crate::refine::Refiner::new(
        scene,
        crate::refine::RefineOptions::new(cfg.clone(), map_depth(first_depth)),
        progress,
    )?;
    if depths.len() > 1 {
        // The map images' features once for every depth (only the lifting differs).
        refiner.keep_map_features();
    }
    fs::write_json(
        &out.join(super::commands::REFINE_CONFIG),
        &refiner.options.config,
    )?;
    let mut refined = Vec::new();
    for &depth in depths {
        refiner.set_depth(map_depth(depth))?;
        let Some(first) = starts.first() else {
            continue;
        };
        let mut solved = first.loc.clone();
        let solve_timing = refiner.solve(scene, lists, &mut solved, progress)?;
        for start in starts {
            let mut loc: Vec<Localized> = start
                .loc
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
            let mut timing = solve_timing.clone();
            refiner.retry(scene, &mut loc, &mut timing, progress)?;
            let mut speed = start.speed.clone();
            speed.refine = Some(timing);
            refined.push(Predicted {
                row: start.row.refined(depth),
                loc,
                speed,
            });
        }
    }
    Ok(refined)
}

/// Scores every row and writes its predictions to `dir/predictions_<row>.json` (two rows with
/// one file name would overwrite each other: an error).
pub(super) fn evaluate_rows(
    dir: &Path,
    predicted: Vec<Predicted>,
    truth: &[(String, reloc_geometry::Pose)],
    thresholds: &[(f64, f64)],
) -> Result<(Vec<ResultRow>, Vec<Evaluated>)> {
    let mut files = reloc_data::safe_path::OutputNames::default();
    let mut rows = Vec::new();
    let mut evaluated = Vec::new();
    for Predicted { row, loc, speed } in predicted {
        let label = row.label();
        let preds: Vec<(String, reloc_geometry::Pose)> =
            loc.iter().map(|l| (l.name.clone(), l.pose)).collect();
        let errors = reloc_eval::evaluate(&preds, truth);
        let summary = reloc_eval::summarize_with(&errors, thresholds);
        let file: PathBuf = dir.join(format!("predictions_{}.json", row.slug()));
        files.claim(&file, &label, "the results rows")?;
        fs::write(&file, localize::predictions_json(&loc))?;
        rows.push(ResultRow {
            method: label.clone(),
            row: Some(row),
            summary: summary.clone(),
            throughput: speed,
        });
        evaluated.push(Evaluated {
            row,
            label,
            summary,
            translation_m: errors.iter().map(|e| e.translation_m).collect(),
            rotation_deg: errors.iter().map(|e| e.rotation_deg).collect(),
            loc,
        });
    }
    Ok((rows, evaluated))
}

/// The results stage in `dir` (`out/results`): localise, refine, evaluate, draw, and write
/// `results.json`.
pub(super) fn run(
    scene: &reloc_data::Scene,
    plan: &RunPlan,
    out: &Path,
    dir: &Path,
    oracle_max_rotation_deg: f64,
    device: &burn::tensor::Device,
    progress: &dyn Progress,
) -> Result<Results> {
    fs::create_dir_all(dir)?;
    let m = Matrix::load(scene, &out.join("depth"), progress)?;
    let units = reloc_eval::Units::for_poses(&m.truth.iter().map(|t| t.1).collect::<Vec<_>>());
    let thresholds = reloc_eval::thresholds_for(units);
    let models = plan.models();
    let nn_k = plan.refine.as_ref().map(|c| c.top_k.max(1)).unwrap_or(1);
    let pipeline = PipelineNn::run(&m, plan.imagenet_weights.as_deref(), nn_k, device, progress)?;
    let mut predicted =
        localize_rows(&m, out, &models, &pipeline, oracle_max_rotation_deg, device)?;
    if let (Some(cfg), Some(lists)) = (&plan.refine, &pipeline.lists) {
        let starts = refined_starts(pipeline.nn, &models);
        let starts: Vec<&Predicted> = starts
            .iter()
            .filter_map(|s| predicted.iter().find(|p| p.row == *s))
            .collect();
        let refined = refine_rows(
            scene,
            out,
            cfg,
            &refine_depths(scene),
            lists,
            &starts,
            progress,
        )?;
        predicted.extend(refined);
    }
    let (rows, evaluated) = evaluate_rows(dir, predicted, &m.truth, &thresholds)?;
    let pipeline_row = Row::retrieval(pipeline.nn);
    super::figures::error_curves(dir, &evaluated)?;
    super::figures::birdseye(dir, &m.map, &m.truth, &evaluated, pipeline_row)?;
    let gallery = super::figures::gallery(
        &dir.join("gallery.png"),
        &m,
        &evaluated,
        &out.join("synth-ood"),
        oracle_max_rotation_deg,
    )?;
    super::figures::training_curves(dir, out, &models)?;
    let v = Results {
        queries: m.queries.len(),
        units,
        rows,
        pipeline_retrieval: pipeline_row.label(),
        nn_label: pipeline.nn.model_label().to_string(),
        pipeline_nn: Some(pipeline.nn),
        gallery,
    };
    fs::write_json(&dir.join("results.json"), &v)?;
    Ok(v)
}
