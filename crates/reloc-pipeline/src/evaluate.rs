//! Evaluation (`reloc eval`): median translation / rotation errors of predictions against ground truth, as in
//! the paper's Table 1, with threshold recalls and cumulative error curves.
//!
//! Writes `results.md` (Table-1-style table and details), `results.json` (summaries and
//! per-query errors, [`reloc_eval::EvalReport`]) and `error_curves.png` (cumulative translation
//! and rotation error curves, one line per method) into `--out`
//! (default `reloc-out/eval/<scene>`).

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use reloc_data::Split;
use reloc_eval::read::{read_poses_with, ReadOptions};
use reloc_eval::units::Units;
use reloc_eval::{evaluate_sets, format_value, ErrorCurve, EvalReport, PoseFormat, PoseSet};

use crate::error::{bail, fs, Context, PipelineError, Result};

use crate::plots::PALETTE;

/// Options of [`evaluate_files`].
#[derive(Clone, Debug)]
pub struct EvalOptions {
    pub pred_format: Option<PoseFormat>,
    pub gt_format: Option<PoseFormat>,
    /// Split of a ground-truth dataset folder (`None`: all frames).
    pub split: Option<Split>,
    /// Scene name; default [`default_scene_name`].
    pub scene: Option<String>,
    /// `(metres, degrees)` recall thresholds.
    pub thresholds: Vec<(f64, f64)>,
    /// Accept duplicate image names (the first is used, a warning says which) instead of
    /// stopping with an error naming both lines.
    pub allow_duplicates: bool,
    /// Units of `results.md` and the console table (`None`: by the ground truth's extent, cm
    /// for indoor scenes, [`EvalReport::display_units`]); `results.json` stays in metres.
    pub units: Option<Units>,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            pred_format: None,
            gt_format: None,
            split: Some(Split::Test),
            scene: None,
            thresholds: reloc_eval::DEFAULT_THRESHOLDS.to_vec(),
            allow_duplicates: false,
            units: None,
        }
    }
}

/// Files written by [`write_outputs`].
#[derive(Clone, Debug)]
pub struct EvalOutputs {
    pub results_md: PathBuf,
    pub results_json: PathBuf,
    pub error_curves_png: PathBuf,
}

/// Split `METHOD=PATH` (when the text has a `=`, is not itself an existing path, and the part
/// before the `=` is non-empty and holds no path separator); otherwise the method is the file
/// stem of the path.
pub fn parse_pred_spec(spec: &str) -> (String, PathBuf) {
    if let Some((method, path)) = spec.split_once('=') {
        if !method.is_empty()
            && !method.contains(['/', '\\'])
            && !path.is_empty()
            && !Path::new(spec).exists()
        {
            return (method.to_string(), PathBuf::from(path));
        }
    }
    let path = PathBuf::from(spec);
    let method = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| spec.to_string());
    (method, path)
}

/// The scene name of a ground-truth path: a folder's name; for a file with a generic name
/// (`dataset_test.txt`, `dataset_train.txt`, `dataset.json`, `*.pose.txt`) the name of the
/// folder holding it (for a 7-Scenes `seq-NN` folder, the one above), else the file stem.
pub fn default_scene_name(gt: &Path) -> String {
    let name_of = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .filter(|n| !n.is_empty() && n != "." && n != "..")
    };
    let absolute = std::path::absolute(gt).unwrap_or_else(|_| gt.to_path_buf());
    if gt.is_dir() {
        return name_of(&absolute).unwrap_or_else(|| "scene".into());
    }
    let file = name_of(gt).unwrap_or_default();
    let generic = matches!(
        file.as_str(),
        "dataset_test.txt" | "dataset_train.txt" | "dataset.json"
    ) || file.ends_with(".pose.txt");
    if generic {
        let mut parent = absolute.parent();
        if file.ends_with(".pose.txt") {
            if let Some(p) = parent.filter(|p| name_of(p).is_some_and(|n| n.starts_with("seq-"))) {
                parent = p.parent();
            }
        }
        if let Some(n) = parent.and_then(name_of) {
            return n;
        }
    }
    gt.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into())
}

/// Read the ground truth and every prediction file and evaluate: the in-process form of
/// `reloc eval`. `predictions` are `(method, path)`.
pub fn evaluate_files(
    predictions: &[(String, PathBuf)],
    gt: &Path,
    options: &EvalOptions,
) -> Result<EvalReport> {
    if predictions.is_empty() {
        bail!("no predictions to evaluate");
    }
    let read = ReadOptions {
        allow_duplicates: options.allow_duplicates,
    };
    let truth = read_poses_with(gt, options.gt_format, options.split, &read)
        .with_context(|| format!("reading the ground truth {}", gt.display()))?;
    if truth.entries.is_empty() {
        bail!("{}: no ground-truth poses", gt.display());
    }
    let split = (truth.format == PoseFormat::Dataset).then(|| {
        options
            .split
            .map_or("all".to_string(), |s| s.as_str().to_string())
    });
    let mut methods: Vec<(String, PoseSet)> = Vec::new();
    for (method, path) in predictions {
        let set = read_poses_with(path, options.pred_format, None, &read)
            .with_context(|| format!("reading the predictions {}", path.display()))?;
        let mut name = method.clone();
        let mut k = 2;
        while methods.iter().any(|(m, _)| *m == name) {
            name = format!("{method} ({k})");
            k += 1;
        }
        methods.push((name, set));
    }
    let scene = options
        .scene
        .clone()
        .unwrap_or_else(|| default_scene_name(gt));
    Ok(evaluate_sets(
        &scene,
        &truth,
        split.as_deref(),
        &methods,
        &options.thresholds,
    ))
}

/// Write `results.md` (in `units`), `results.json` (metres) and `error_curves.png` into `out`.
pub fn write_outputs(report: &EvalReport, out: &Path, units: Units) -> Result<EvalOutputs> {
    fs::create_dir_all(out)?;
    let outputs = EvalOutputs {
        results_md: out.join("results.md"),
        results_json: out.join("results.json"),
        error_curves_png: out.join("error_curves.png"),
    };
    fs::write(&outputs.results_md, report.to_markdown_with(units))?;
    fs::write(&outputs.results_json, report.to_json())?;
    error_curves_png(&outputs.error_curves_png, report)?;
    Ok(outputs)
}

use crate::plots::ensure_font;

fn plot_err<E: std::fmt::Debug>(path: &Path) -> impl Fn(E) -> PipelineError + '_ {
    move |e| PipelineError::Plot {
        path: path.to_path_buf(),
        message: format!("{e:?}"),
    }
}

/// One panel of [`cumulative_curves_png`].
pub struct CurvePanel<'a> {
    pub title: String,
    pub x_label: &'a str,
    /// `(label, curve)` per series.
    pub series: Vec<(String, &'a ErrorCurve)>,
}

/// Right end of a panel's x axis: 1.2 × the largest 90th percentile of the series' finite
/// errors (1 when there are none or all are zero).
pub fn curve_x_max(series: &[(String, &ErrorCurve)]) -> f64 {
    let m = series
        .iter()
        .filter_map(|(_, c)| c.finite_quantile(0.9))
        .fold(0.0, f64::max);
    if m > 0.0 {
        m * 1.2
    } else {
        1.0
    }
}

/// The step polyline of a cumulative curve from 0 to `x_max`.
fn step_points(curve: &ErrorCurve, x_max: f64) -> Vec<(f64, f64)> {
    let mut pts = vec![(0.0, 0.0)];
    let mut prev = 0.0;
    for &(x, f) in &curve.points {
        if x > x_max {
            break;
        }
        pts.push((x, prev));
        pts.push((x, f));
        prev = f;
    }
    pts.push((x_max, prev));
    pts
}

/// Cumulative error curves, panels side by side: fraction of queries (y, 0–1) with error at
/// most x, one step line per series.
pub fn cumulative_curves_png(path: &Path, panels: &[CurvePanel]) -> Result<()> {
    ensure_font();
    let n = panels.len().max(1);
    crate::plots::draw_png(path, (620 * n as u32, 460), |root| {
        root.fill(&WHITE).map_err(plot_err(path))?;
        let areas = root.split_evenly((1, n));
        for (area, panel) in areas.iter().zip(panels) {
            let x_max = curve_x_max(&panel.series);
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, ("sans-serif", 20))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(55)
                .build_cartesian_2d(0.0..x_max, 0.0..1.02)
                .map_err(plot_err(path))?;
            chart
                .configure_mesh()
                .x_desc(panel.x_label)
                .y_desc("fraction of queries")
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(plot_err(path))?;
            for (k, (label, curve)) in panel.series.iter().enumerate() {
                let c = PALETTE[k % PALETTE.len()];
                chart
                    .draw_series(LineSeries::new(
                        step_points(curve, x_max),
                        c.stroke_width(2),
                    ))
                    .map_err(plot_err(path))?
                    .label(label.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()
                .map_err(plot_err(path))?;
        }
        root.present().map_err(plot_err(path))?;
        Ok(())
    })
}

/// `error_curves.png` of a report: translation (left) and rotation (right) panels.
pub fn error_curves_png(path: &Path, report: &EvalReport) -> Result<()> {
    let curves: Vec<(String, reloc_eval::ErrorCurves, &reloc_eval::Summary)> = report
        .methods
        .iter()
        .map(|m| (m.method.clone(), m.curves(), &m.summary))
        .collect();
    let panels = [
        CurvePanel {
            title: format!("{}: translation error", report.scene),
            x_label: "translation error (m)",
            series: curves
                .iter()
                .map(|(m, c, s)| {
                    (
                        format!("{m} (median {} m)", format_value(s.median_translation_m)),
                        &c.translation,
                    )
                })
                .collect(),
        },
        CurvePanel {
            title: format!("{}: rotation error", report.scene),
            x_label: "rotation error (deg)",
            series: curves
                .iter()
                .map(|(m, c, s)| {
                    (
                        format!("{m} (median {} deg)", format_value(s.median_rotation_deg)),
                        &c.rotation,
                    )
                })
                .collect(),
        },
    ];
    cumulative_curves_png(path, &panels)
}
