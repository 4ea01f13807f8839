//! `reloc eval`: median translation / rotation errors of predictions against ground truth, as in
//! the paper's Table 1, with threshold recalls and cumulative error curves.
//!
//! Writes `results.md` (Table-1-style table and details), `results.json` (summaries and
//! per-query errors, [`reloc_eval::EvalReport`]) and `error_curves.png` (cumulative translation
//! and rotation error curves, one line per method) into `--out`
//! (default `reloc-out/eval/<scene>`), with `reloc_pipeline::evaluate`.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_eval::units::Units;
use reloc_eval::{EvalReport, PoseFormat};
use reloc_pipeline::evaluate::{
    evaluate_files, parse_pred_spec, write_outputs, EvalOptions, EvalOutputs,
};
use reloc_pipeline::options::FrameSplit;

fn parse_format(s: &str) -> Result<PoseFormat, String> {
    s.parse()
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Predictions, repeatable: `PATH` or `METHOD=PATH` (the row name; default the file stem).
    /// A file in Cambridge list, hloc (`name qw qx qy qz tx ty tz`, world-to-camera), 7-Scenes
    /// `pose.txt` or reloc JSON format, or a dataset folder; detected from the content.
    #[arg(long = "pred", value_name = "[METHOD=]PATH", required = true)]
    pub pred: Vec<String>,
    /// Ground truth: a dataset folder (its `--split`, default the test split) or a pose file.
    #[arg(long, value_name = "PATH")]
    pub gt: PathBuf,
    /// Scene (column) name; default the ground-truth folder name.
    #[arg(long)]
    pub scene: Option<String>,
    /// Output folder (default `reloc-out/eval/<scene>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print `results.json` on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Format of the predictions instead of detecting it: cambridge, hloc, 7scenes,
    /// reloc-json, dataset.
    #[arg(long, value_parser = parse_format)]
    pub format: Option<PoseFormat>,
    /// Format of the ground truth instead of detecting it.
    #[arg(long, value_parser = parse_format)]
    pub gt_format: Option<PoseFormat>,
    /// Queries of a ground-truth dataset folder.
    #[arg(long, value_enum, default_value_t = FrameSplit::Test)]
    pub split: FrameSplit,
    /// Accept duplicate image names in the ground truth or the predictions: the first is used
    /// and a warning says which line is used, which is ignored and whether the poses differ
    /// (default: an error naming both lines).
    #[arg(long)]
    pub allow_duplicates: bool,
    /// Translation units of the table and `results.md`: `m` or `cm` (default: cm when the
    /// ground-truth cameras span at most 20 m, an indoor scene; `results.json` stays in metres).
    #[arg(long, value_parser = parse_units)]
    pub units: Option<Units>,
}

fn parse_units(s: &str) -> Result<Units, String> {
    Units::parse(s).ok_or_else(|| format!("`{s}`: m or cm"))
}

/// `reloc eval`.
pub fn run(args: &EvalArgs) -> Result<()> {
    let predictions: Vec<(String, PathBuf)> =
        args.pred.iter().map(|s| parse_pred_spec(s)).collect();
    let options = EvalOptions {
        pred_format: args.format,
        gt_format: args.gt_format,
        split: args.split.split(),
        scene: args.scene.clone(),
        allow_duplicates: args.allow_duplicates,
        units: args.units,
        ..EvalOptions::default()
    };
    let report = evaluate_files(&predictions, &args.gt, &options)?;
    let units = args.units.unwrap_or_else(|| report.display_units());
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| crate::default_out("eval", &report.scene));
    let outputs = write_outputs(&report, &out, units)?;
    print_warnings(&report);
    if args.json {
        print!("{}", report.to_json());
    } else {
        print_text(&report, &outputs, units);
    }
    Ok(())
}

fn print_warnings(report: &EvalReport) {
    let limit = 10;
    let mut all: Vec<&String> = report.ground_truth_warnings.iter().collect();
    for m in &report.methods {
        all.extend(&m.warnings);
    }
    for w in all.iter().take(limit) {
        eprintln!("warning: {w}");
    }
    if all.len() > limit {
        eprintln!("warning: … and {} more warnings", all.len() - limit);
    }
    // Any unmatched name on either side, with counts and the first few names.
    for w in report.match_warnings() {
        eprintln!("warning: {w}");
    }
}

fn print_text(report: &EvalReport, outputs: &EvalOutputs, units: Units) {
    println!(
        "Scene {}: {} queries from {} ({}{})",
        report.scene,
        report.ground_truth.count,
        report.ground_truth.path,
        report.ground_truth.format,
        report
            .ground_truth
            .split
            .as_ref()
            .map(|s| format!(", {s} split"))
            .unwrap_or_default()
    );
    println!(
        "Median translation ({}) / rotation (deg):\n",
        units.symbol()
    );
    print!("{}", report.table.to_markdown_with(units));
    println!();
    for m in &report.methods {
        let s = &m.summary;
        let within: Vec<String> = s
            .within
            .iter()
            .map(|(t, r, f)| format!("{}m/{}deg {:.1}%", t, r, 100.0 * f))
            .collect();
        println!(
            "{}: {} predictions ({}), {} matched ({} exact, {} normalised), {} failed, {} unmatched; mean {} {} / {} deg; {}",
            m.method,
            m.predictions.count,
            m.predictions.format,
            m.matched_exact + m.matched_normalised,
            m.matched_exact,
            m.matched_normalised,
            s.failed,
            m.unmatched_predictions.len(),
            units.format_translation(s.mean_translation_m),
            units.symbol(),
            reloc_eval::format_value(s.mean_rotation_deg),
            within.join(", ")
        );
    }
    println!(
        "\nwrote {}, {}, {}",
        outputs.results_md.display(),
        outputs.results_json.display(),
        outputs.error_curves_png.display()
    );
}
