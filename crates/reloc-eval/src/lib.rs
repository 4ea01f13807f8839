//! Evaluation of camera relocalisation, as reported in the paper's Table 1: per-query
//! translation (m) and rotation (°) errors, their medians, means and threshold recalls, results
//! tables (methods × scenes, cells `median m / median °`), cumulative error curves, and the pose
//! formats predictions and ground truth come in.
//!
//! * [`evaluate`] matches predictions to ground truth by image name (exact, then
//!   [`normalise_name`]) and gives one [`PoseErrors`] per ground-truth query; a query without a
//!   prediction is failed (`translation = ∞`, `rotation = 180°`).
//! * [`summarize`] gives a [`Summary`]: medians over all queries (failed included), means over
//!   the localised ones, and fractions within the [`DEFAULT_THRESHOLDS`] (both errors within).
//! * [`ResultsTable`] renders the paper-style table as Markdown and JSON.
//! * [`formats`] parses and writes Cambridge lists, hloc results, 7-Scenes pose files and
//!   reloc's JSON predictions from and to strings, and documents the detection rule;
//!   [`read`] is the only module touching files.
//! * [`report`] ties it together for `reloc eval` (`results.json`, `results.md`).
//! * [`units`] chooses display units (cm for indoor scenes, m outdoors) by the ground extent of
//!   the ground truth; `results.json` stays in metres.
//!
//! Errors are `reloc_data::DataError`s naming the file, line and field.

pub mod formats;
/// serde for f64 fields that may be NaN or infinite (in reloc-geometry, shared with training).
pub use reloc_geometry::json_f64;
mod metrics;
pub mod read;
pub mod report;
mod table;
pub mod units;

pub use formats::{DuplicateName, ExtraColumns, PoseEntry, PoseFormat, PoseSet, RefineNote};
pub use metrics::{
    error_curves, evaluate, evaluate_detailed, median, normalise_name, report_thresholds,
    summarize, summarize_with, thresholds_for, ErrorCurve, ErrorCurves, Evaluation, PoseErrors,
    Summary, DEFAULT_THRESHOLDS, FAILED_ROTATION_DEG,
};
pub use report::{evaluate_sets, EvalReport, MethodResult, SourceInfo, Unmatched, UnmatchedNames};
pub use table::{format_cell, format_value, ResultsTable, Row, RowAverage};
pub use units::Units;
