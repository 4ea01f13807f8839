//! The evaluation of several methods against one ground truth: what `reloc eval` writes as
//! `results.json` and `results.md`.

use serde::{Deserialize, Serialize};

use crate::formats::PoseSet;
use crate::table::{format_threshold_m, ResultsTable};
use crate::{error_curves, evaluate_detailed, summarize_with, ErrorCurves, PoseErrors, Summary};

/// `format` field of `results.json`.
pub const RESULTS_FORMAT: &str = "reloc-eval-results";
/// `version` field of `results.json`.
pub const RESULTS_VERSION: u32 = 1;

/// Where a set of poses came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SourceInfo {
    pub path: String,
    /// `cambridge`, `hloc`, `7scenes`, `reloc-json` or `dataset`.
    pub format: String,
    /// Number of poses read.
    pub count: usize,
    /// The split used (dataset ground truth only).
    #[serde(default)]
    pub split: Option<String>,
    /// Later occurrences of duplicate names that were dropped (duplicates allowed; the first
    /// occurrence is used and counted in `count`).
    #[serde(default)]
    pub duplicates: usize,
}

impl SourceInfo {
    pub fn of(set: &PoseSet, split: Option<&str>) -> Self {
        Self {
            path: set.source.clone(),
            format: set.format.as_str().into(),
            count: set.entries.len(),
            split: split.map(str::to_string),
            duplicates: set.duplicates.len(),
        }
    }
}

/// One method's evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodResult {
    pub method: String,
    pub predictions: SourceInfo,
    pub summary: Summary,
    pub matched_exact: usize,
    pub matched_normalised: usize,
    /// Ground-truth names without a prediction (failed).
    pub missing: Vec<String>,
    pub unmatched_predictions: Vec<String>,
    /// Prediction names given more than once (one entry per ignored occurrence; the first is
    /// used): those the reader dropped ([`PoseSet::duplicates`]) and any left in the set.
    pub duplicate_predictions: Vec<String>,
    pub ambiguous: Vec<String>,
    /// Warnings of the prediction reader.
    pub warnings: Vec<String>,
    /// Per-query errors, in ground-truth order.
    pub errors: Vec<PoseErrors>,
}

impl MethodResult {
    pub fn curves(&self) -> ErrorCurves {
        error_curves(&self.errors)
    }
}

/// The evaluation of several methods on one scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub format: String,
    pub version: u32,
    pub scene: String,
    pub ground_truth: SourceInfo,
    /// Warnings of the ground-truth reader.
    pub ground_truth_warnings: Vec<String>,
    /// Ground-truth names given more than once (one entry per ignored occurrence): only the
    /// first occurrence is a query.
    #[serde(default)]
    pub ground_truth_duplicates: Vec<String>,
    /// `(metres, degrees)` of the recall statistics.
    pub thresholds: Vec<(f64, f64)>,
    /// One row per method, one column (`scene`).
    pub table: ResultsTable,
    pub methods: Vec<MethodResult>,
}

/// Evaluate each `(method, predictions)` against `truth` and collect the report.
///
/// Duplicate ground-truth names never become extra queries: sets from
/// `crate::read::read_poses_with` have none left (refused, or dropped when allowed); any still
/// in `truth` are dropped here (the first occurrence is used) with the warnings of
/// [`PoseSet::drop_duplicates`].
pub fn evaluate_sets(
    scene: &str,
    truth: &PoseSet,
    truth_split: Option<&str>,
    methods: &[(String, PoseSet)],
    thresholds: &[(f64, f64)],
) -> EvalReport {
    let deduplicated;
    let truth = if truth.find_duplicates().is_empty() {
        truth
    } else {
        let mut t = truth.clone();
        t.drop_duplicates();
        deduplicated = t;
        &deduplicated
    };
    let gt = truth.pairs();
    let mut table = ResultsTable::new();
    table.scenes.push(scene.to_string());
    let mut results = Vec::new();
    for (method, set) in methods {
        let ev = evaluate_detailed(&set.pairs(), &gt);
        let summary = summarize_with(&ev.errors, thresholds);
        table.insert(method, scene, summary.clone());
        results.push(MethodResult {
            method: method.clone(),
            predictions: SourceInfo::of(set, None),
            summary,
            matched_exact: ev.matched_exact,
            matched_normalised: ev.matched_normalised,
            missing: ev.missing,
            unmatched_predictions: ev.unmatched_predictions,
            duplicate_predictions: set
                .duplicates
                .iter()
                .map(|d| d.name.clone())
                .chain(ev.duplicate_predictions)
                .collect(),
            ambiguous: ev.ambiguous,
            warnings: set.warnings.clone(),
            errors: ev.errors,
        });
    }
    EvalReport {
        format: RESULTS_FORMAT.into(),
        version: RESULTS_VERSION,
        scene: scene.to_string(),
        ground_truth: SourceInfo::of(truth, truth_split),
        ground_truth_warnings: truth.warnings.clone(),
        ground_truth_duplicates: truth.duplicates.iter().map(|d| d.name.clone()).collect(),
        thresholds: thresholds.to_vec(),
        table,
        methods: results,
    }
}

fn list_some(names: &[String], max: usize) -> String {
    let mut s = names
        .iter()
        .take(max)
        .map(|n| format!("`{n}`"))
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > max {
        s.push_str(&format!(", … ({} more)", names.len() - max));
    }
    s
}

impl EvalReport {
    /// `results.md`: the Table-1-style table, the detail table and the matching notes.
    pub fn to_markdown(&self) -> String {
        let mut s = format!("# Evaluation: {}\n\n", self.scene);
        s.push_str(&format!(
            "Ground truth: `{}` ({}{}, {} queries). Cells are median translation (m) / median \
             rotation (°); queries without a prediction count as failed (infinite translation, \
             180°).\n\n",
            self.ground_truth.path,
            self.ground_truth.format,
            self.ground_truth
                .split
                .as_ref()
                .map(|s| format!(", {s} split"))
                .unwrap_or_default(),
            self.ground_truth.count
        ));
        if !self.ground_truth_duplicates.is_empty() {
            s.push_str(&format!(
                "Duplicate ground-truth names (first used, later ones ignored): {}\n\n",
                list_some(&self.ground_truth_duplicates, 10)
            ));
        }
        s.push_str(&self.table.to_markdown());
        s.push_str("\n## Details\n\n");
        s.push_str(&self.table.detail_markdown(&self.scene));
        let th: Vec<String> = self
            .thresholds
            .iter()
            .map(|(m, d)| format!("{}/{d}°", format_threshold_m(*m)))
            .collect();
        s.push_str(&format!(
            "\nThreshold columns: fraction of all queries with both errors within {}. Means are \
             over the localised queries.\n",
            th.join(", ")
        ));
        for m in &self.methods {
            s.push_str(&format!(
                "\n### {}\n\nPredictions: `{}` ({}, {} poses); matched {} by exact name, {} by \
                 normalised name; {} missing.\n",
                m.method,
                m.predictions.path,
                m.predictions.format,
                m.predictions.count,
                m.matched_exact,
                m.matched_normalised,
                m.missing.len()
            ));
            if !m.missing.is_empty() {
                s.push_str(&format!(
                    "\nMissing (failed): {}\n",
                    list_some(&m.missing, 10)
                ));
            }
            if !m.unmatched_predictions.is_empty() {
                s.push_str(&format!(
                    "\nPredictions matching no query: {}\n",
                    list_some(&m.unmatched_predictions, 10)
                ));
            }
            if !m.duplicate_predictions.is_empty() {
                s.push_str(&format!(
                    "\nDuplicate predictions (first used): {}\n",
                    list_some(&m.duplicate_predictions, 10)
                ));
            }
        }
        s
    }

    /// `results.json`, pretty-printed.
    pub fn to_json(&self) -> String {
        // Only strings, numbers (non-finite ones as strings) and vectors: cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default() + "\n"
    }

    /// Read a `results.json` back.
    pub fn from_json(text: &str, source: &str) -> Result<Self, reloc_data::DataError> {
        let r: Self = serde_json::from_str(reloc_data::text::strip_bom(text))
            .map_err(|e| reloc_data::DataError::parse(source, e.line(), "json", e.to_string()))?;
        if r.format != RESULTS_FORMAT {
            return Err(reloc_data::DataError::Invalid {
                file: source.into(),
                message: format!(
                    "field `format`: `{}`, expected `{RESULTS_FORMAT}`",
                    r.format
                ),
            });
        }
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::{PoseEntry, PoseFormat};
    use reloc_geometry::{Pose, Vector3};

    #[test]
    fn report_by_hand_and_json_roundtrip() {
        let at = |x: f64| {
            Pose::new(
                reloc_geometry::UnitQuaternion::identity(),
                Vector3::new(x, 0.0, 0.0),
            )
        };
        let mut truth = PoseSet::new("gt.txt", PoseFormat::Cambridge);
        let mut pred = PoseSet::new("p.txt", PoseFormat::Hloc);
        for (i, err) in [0.1, 0.2, 0.4].iter().enumerate() {
            truth
                .entries
                .push(PoseEntry::new(format!("q{i}.png"), at(0.0)));
            pred.entries
                .push(PoseEntry::new(format!("q{i}.jpg"), at(*err)));
        }
        truth.entries.push(PoseEntry::new("q3.png", at(0.0)));
        let report = evaluate_sets(
            "Kings",
            &truth,
            Some("test"),
            &[("A".into(), pred)],
            &crate::DEFAULT_THRESHOLDS,
        );
        let m = &report.methods[0];
        // 0.1 0.2 0.4 inf -> (0.2 + 0.4) / 2 = 0.3
        assert!((m.summary.median_translation_m - 0.3).abs() < 1e-12);
        assert_eq!(m.matched_normalised, 3);
        assert_eq!(m.missing, vec!["q3.png"]);
        let md = report.to_markdown();
        assert!(md.contains("| A | 0.30/0.00 | 0.30/0.00 |"), "{md}");
        assert!(md.contains("Missing (failed): `q3.png`"), "{md}");
        let back = EvalReport::from_json(&report.to_json(), "r.json").unwrap();
        assert_eq!(back.methods[0].errors[3].translation_m, f64::INFINITY);
        assert_eq!(back.scene, "Kings");
        assert_eq!(back.table.rows[0].method, "A");
        assert_eq!(back, report);
        // With a byte-order mark and CRLF.
        let text = format!("\u{feff}{}", report.to_json().replace('\n', "\r\n"));
        assert_eq!(EvalReport::from_json(&text, "r.json").unwrap(), report);
    }

    #[test]
    fn duplicate_ground_truth_is_not_an_extra_query() {
        let at = |x: f64| {
            Pose::new(
                reloc_geometry::UnitQuaternion::identity(),
                Vector3::new(x, 0.0, 0.0),
            )
        };
        let mut truth = PoseSet::new("gt.txt", PoseFormat::Hloc);
        for (i, (name, x)) in [("a", 0.0), ("b", 0.0), ("a", 2.0)].iter().enumerate() {
            let mut e = PoseEntry::new(*name, at(*x));
            e.line = Some(i + 1);
            truth.entries.push(e);
        }
        let mut pred = PoseSet::new("p.txt", PoseFormat::Hloc);
        pred.entries.push(PoseEntry::new("a", at(0.25)));
        pred.entries.push(PoseEntry::new("b", at(0.5)));
        pred.entries.push(PoseEntry::new("b", at(9.0)));
        let report = evaluate_sets("S", &truth, None, &[("M".into(), pred)], &[(1.0, 1.0)]);
        assert_eq!(report.ground_truth.count, 2);
        assert_eq!(report.ground_truth.duplicates, 1);
        assert_eq!(report.ground_truth_duplicates, vec!["a"]);
        assert_eq!(
            report.ground_truth_warnings,
            vec![
                "gt.txt:3: duplicate image name `a` ignored; gt.txt:1 is used; the poses \
                  differ by 2.00 m and 0.00°"
            ]
        );
        let m = &report.methods[0];
        assert_eq!(m.errors.len(), 2);
        // a: 0.25 (against the first `a`), b: 0.5 (the first `b` prediction).
        assert_eq!(m.errors[0].translation_m, 0.25);
        assert_eq!(m.errors[1].translation_m, 0.5);
        assert_eq!(m.duplicate_predictions, vec!["b"]);
        let md = report.to_markdown();
        assert!(
            md.contains("Duplicate ground-truth names (first used, later ones ignored): `a`"),
            "{md}"
        );
        assert!(
            md.contains("Duplicate predictions (first used): `b`"),
            "{md}"
        );
    }
}
