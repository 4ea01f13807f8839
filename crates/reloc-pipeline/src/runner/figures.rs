//! The run's figures: cumulative error curves, the bird's-eye view of the test predictions,
//! the query gallery, the training curves and the trajectory with the synthetic cameras. Which
//! rows a figure shows, and in which colour, comes from their [`Row`].

use std::path::Path;

use super::results::{Evaluated, GalleryRow, Matrix};
use super::rows::{Model, Row};
use crate::error::{fs, Result};
use crate::localize::{self, Localized, MapImage};

/// `dir/error_curve_translation.png` and `dir/error_curve_rotation.png`: every row with a
/// curve of its own; one colour per model (its oracle-NN row dashed), each retrieval and
/// refinement row its own colour, diagnostic rows dashed.
pub(super) fn error_curves(dir: &Path, rows: &[Evaluated]) -> Result<()> {
    let curves: Vec<&Evaluated> = rows.iter().filter(|e| e.row.has_curve()).collect();
    let mut keys: Vec<String> = Vec::new();
    let style: Vec<(usize, bool)> = curves
        .iter()
        .map(|e| {
            let key = e.row.colour_key();
            let k = keys.iter().position(|m| *m == key).unwrap_or_else(|| {
                keys.push(key);
                keys.len() - 1
            });
            (k, e.row.is_diagnostic())
        })
        .collect();
    for (file, title, x_label, translation) in [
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
            .map(|(e, &(colour, dashed))| crate::plots::CurveSeries {
                label: &e.label,
                errors: if translation {
                    e.translation_m.clone()
                } else {
                    e.rotation_deg.clone()
                },
                dashed,
                colour,
            })
            .collect();
        crate::plots::error_curves_png(&dir.join(file), title, x_label, &series)?;
    }
    Ok(())
}

/// The model row (not a retrieval-only one) with the lowest median translation error among the
/// rows the figures may show: the one the bird's-eye figure and the gallery show.
fn best_model_row(rows: &[Evaluated]) -> Option<&Evaluated> {
    rows.iter()
        .filter(|e| e.row.is_placed() && e.row.model.is_some())
        .min_by(|a, b| {
            a.summary
                .median_translation_m
                .total_cmp(&b.summary.median_translation_m)
        })
}

/// `dir/predictions_birdseye.png`: true and predicted positions of the test set for the
/// pipeline's retrieval and the best model row.
pub(super) fn birdseye(
    dir: &Path,
    map: &[MapImage],
    truth: &[(String, reloc_geometry::Pose)],
    rows: &[Evaluated],
    retrieval: Row,
) -> Result<()> {
    let poses: Vec<reloc_geometry::Pose> = map.iter().map(|m| m.pose).collect();
    let up = reloc_geometry::estimate_up(&poses)?.up_world;
    let (e1, e2) = reloc_geometry::ground_basis(&up);
    let xy = |p: &reloc_geometry::Pose| (p.centre_world.dot(&e1), p.centre_world.dot(&e2));
    let truth: std::collections::HashMap<&str, &reloc_geometry::Pose> =
        truth.iter().map(|(n, p)| (n.as_str(), p)).collect();
    let retrieval = rows
        .iter()
        .find(|e| e.row == retrieval && e.row.is_placed());
    let panels: Vec<crate::plots::PredictionPanel> = [retrieval, best_model_row(rows)]
        .into_iter()
        .flatten()
        .map(|e| crate::plots::PredictionPanel {
            label: e.label.as_str(),
            queries: e
                .loc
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
        &dir.join("predictions_birdseye.png"),
        "Test set from above: true positions (black) and predictions",
        &panels,
    )
}

/// The query gallery: for the best, median and worst query (by translation error) of the best
/// model row, a row of query | retrieved NN | the nearest Out-of-Distribution synthetic view
/// (chosen by the synthesis source rule, if the run made synthetic views); the rows' names and
/// errors are returned for the report.
pub(super) fn gallery(
    png: &Path,
    m: &Matrix,
    rows: &[Evaluated],
    synth_dir: &Path,
    max_rotation_deg: f64,
) -> Result<Vec<GalleryRow>> {
    let Some(best) = best_model_row(rows) else {
        return Ok(Vec::new());
    };
    let truth: std::collections::HashMap<&str, &reloc_geometry::Pose> =
        m.truth.iter().map(|(n, p)| (n.as_str(), p)).collect();
    let mut scored: Vec<(&Localized, f64, f64)> = best
        .loc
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
    let (w, h) = m.queries.first().map_or((1, 1), |q| q.1.dimensions());
    let blank = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let mut gallery = Vec::new();
    let mut tiles = Vec::new();
    for (rank, k) in [
        ("best", 0),
        ("median", scored.len() / 2),
        ("worst", scored.len() - 1),
    ] {
        let (l, t_err, r_err) = scored[k];
        let query = m.queries.iter().find(|q| q.0 == l.name).map(|q| &q.1);
        let nn = m.map.iter().find(|v| v.name == l.nn).map(|v| &v.rgb);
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
        gallery.push(GalleryRow {
            rank: rank.into(),
            model: best.label.clone(),
            query: l.name.clone(),
            nn: l.nn.clone(),
            synthetic: syn.map(|s| s.0),
            translation_m: t_err,
            rotation_deg: r_err,
        });
    }
    fs::save_image(&crate::sheet::contact_sheet(&tiles), png)?;
    Ok(gallery)
}

/// `dir/loss_curves.png` and `dir/val_curves.png`: every model's training loss and validation
/// median translation error by epoch.
pub(super) fn training_curves(dir: &Path, out: &Path, models: &[Model]) -> Result<()> {
    let mut loss = Vec::new();
    let mut val = Vec::new();
    for &model in models {
        let m = reloc_train::read_metrics(&out.join(model.dir_name()))?;
        let series = |f: fn(&reloc_train::EpochMetrics) -> f64| -> Vec<(f64, f64)> {
            m.iter().map(|e| (e.epoch as f64 + 1.0, f(e))).collect()
        };
        loss.push((model.label().to_string(), series(|e| e.loss)));
        val.push((
            model.label().to_string(),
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
    )
}

/// The bird's-eye plot of paper Fig. 1 with the synthetic poses: training, test and
/// Out-of-Distribution camera centres and headings.
pub(super) fn trajectory_with_synthetic(
    scene: &reloc_data::Scene,
    synth: &Path,
    png: &Path,
) -> Result<()> {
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
