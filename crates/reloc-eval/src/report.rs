//! The evaluation of several methods against one ground truth: what `reloc eval` writes as
//! `results.json` and `results.md`.

use serde::{Deserialize, Serialize};

use crate::formats::PoseSet;
use crate::table::{format_threshold_m, ResultsTable};
use crate::{
    error_curves, evaluate_detailed, summarize_with, ErrorCurves, PoseErrors, Summary, Units,
};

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

/// How many names of [`Unmatched`] are listed as examples.
pub const UNMATCHED_EXAMPLES: usize = 5;

/// Names on one side of the matching that found no partner.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UnmatchedNames {
    /// How many names.
    pub count: usize,
    /// The first [`UNMATCHED_EXAMPLES`] of them, in file order.
    pub examples: Vec<String>,
}

impl UnmatchedNames {
    /// The count and the first [`UNMATCHED_EXAMPLES`] of `names`.
    pub fn of(names: &[String]) -> Self {
        Self {
            count: names.len(),
            examples: names.iter().take(UNMATCHED_EXAMPLES).cloned().collect(),
        }
    }

    /// `` `a`, `b` `` or `` `a`, …, `e`, … (3 more) `` (the examples, and how many more).
    pub fn list(&self) -> String {
        let mut s = self
            .examples
            .iter()
            .map(|n| format!("`{n}`"))
            .collect::<Vec<_>>()
            .join(", ");
        if self.count > self.examples.len() {
            s.push_str(&format!(", … ({} more)", self.count - self.examples.len()));
        }
        s
    }
}

/// What did not match, per method, for warnings whenever anything is unmatched.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Unmatched {
    /// Predictions whose name matches no ground-truth name (ignored).
    pub predictions: UnmatchedNames,
    /// Ground-truth images without a prediction (failed queries): the `missing` names.
    pub ground_truth: UnmatchedNames,
}

impl Unmatched {
    /// Whether any name on either side is unmatched.
    pub fn any(&self) -> bool {
        self.predictions.count > 0 || self.ground_truth.count > 0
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
    /// Counts and first names of the unmatched predictions and of the ground-truth images
    /// without a prediction ([`MethodResult::match_warnings`] words them).
    #[serde(default)]
    pub unmatched: Unmatched,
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

fn plural(n: usize, one: &str, many: &str) -> String {
    if n == 1 {
        format!("{n} {one}")
    } else {
        format!("{n} {many}")
    }
}

impl MethodResult {
    pub fn curves(&self) -> ErrorCurves {
        error_curves(&self.errors)
    }

    /// Warnings about the matching, one per kind, empty when every prediction matched a query
    /// and every query has a prediction:
    /// * nothing matched: `A: none of the 4 predictions matched a ground-truth name (e.g.
    ///   prediction `x`, ground truth `y`); every query counts as failed`;
    /// * otherwise `A: 2 of 7 predictions match no ground-truth name and are ignored: `x`, `y``,
    ///   `A: 1 of 5 ground-truth images has no prediction and counts as failed: `q3.png``, and
    ///   `A: 1 ground-truth name matched several predictions by normalised name (the first is
    ///   used): `q1.png``.
    pub fn match_warnings(&self) -> Vec<String> {
        let u = &self.unmatched;
        let queries = self.errors.len();
        let matched = self.matched_exact + self.matched_normalised;
        if matched == 0 && queries > 0 {
            return vec![format!(
                "{}: none of the {} matched a ground-truth name (e.g. prediction `{}`, ground \
                 truth `{}`); every query counts as failed",
                self.method,
                plural(self.predictions.count, "prediction", "predictions"),
                u.predictions.examples.first().map_or("-", String::as_str),
                u.ground_truth.examples.first().map_or("-", String::as_str),
            )];
        }
        let mut out = Vec::new();
        if u.predictions.count > 0 {
            let (verb, rest) = if u.predictions.count == 1 {
                ("matches", "is")
            } else {
                ("match", "are")
            };
            out.push(format!(
                "{}: {} of {} {verb} no ground-truth name and {rest} ignored: {}",
                self.method,
                u.predictions.count,
                plural(self.predictions.count, "prediction", "predictions"),
                u.predictions.list()
            ));
        }
        if u.ground_truth.count > 0 {
            let (has, counts) = if u.ground_truth.count == 1 {
                ("has", "counts")
            } else {
                ("have", "count")
            };
            out.push(format!(
                "{}: {} of {} {has} no prediction and {counts} as failed: {}",
                self.method,
                u.ground_truth.count,
                plural(queries, "ground-truth image", "ground-truth images"),
                u.ground_truth.list()
            ));
        }
        if !self.ambiguous.is_empty() {
            out.push(format!(
                "{}: {} several predictions by normalised name (the first is used): {}",
                self.method,
                plural(
                    self.ambiguous.len(),
                    "ground-truth name matched",
                    "ground-truth names matched"
                ),
                UnmatchedNames::of(&self.ambiguous).list()
            ));
        }
        out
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
    /// Ground extent of the ground-truth cameras, metres ([`crate::units::ground_extent_m`]);
    /// `None` when it cannot be computed. [`EvalReport::display_units`] is chosen from it.
    #[serde(default)]
    pub ground_truth_extent_m: Option<f64>,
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
            unmatched: Unmatched {
                predictions: UnmatchedNames::of(&ev.unmatched_predictions),
                ground_truth: UnmatchedNames::of(&ev.missing),
            },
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
        ground_truth_extent_m: crate::units::ground_extent_m(
            &truth.entries.iter().map(|e| e.pose).collect::<Vec<_>>(),
        )
        .filter(|e| e.is_finite()),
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
    /// [`MethodResult::match_warnings`] of every method, in order.
    pub fn match_warnings(&self) -> Vec<String> {
        self.methods
            .iter()
            .flat_map(MethodResult::match_warnings)
            .collect()
    }

    /// The display units for this scene ([`crate::units`]: centimetres when the ground truth
    /// spans at most [`Units::INDOOR_MAX_EXTENT_M`], else metres; metres when the extent is
    /// unknown).
    pub fn display_units(&self) -> Units {
        self.ground_truth_extent_m
            .map_or(Units::Metres, Units::from_extent_m)
    }

    /// `results.md`: the Table-1-style table, the detail table and the matching notes, in
    /// metres.
    pub fn to_markdown(&self) -> String {
        self.to_markdown_with(Units::Metres)
    }

    /// [`EvalReport::to_markdown`] with translations in `units` (e.g.
    /// [`EvalReport::display_units`]); the text says which.
    pub fn to_markdown_with(&self, units: Units) -> String {
        let mut s = format!("# Evaluation: {}\n\n", self.scene);
        s.push_str(&format!(
            "Ground truth: `{}` ({}{}, {} queries). Cells are median translation ({}) / median \
             rotation (°); queries without a prediction count as failed (infinite translation, \
             180°).\n\n",
            self.ground_truth.path,
            self.ground_truth.format,
            self.ground_truth
                .split
                .as_ref()
                .map(|s| format!(", {s} split"))
                .unwrap_or_default(),
            self.ground_truth.count,
            units.symbol()
        ));
        if !self.ground_truth_duplicates.is_empty() {
            s.push_str(&format!(
                "Duplicate ground-truth names (first used, later ones ignored): {}\n\n",
                list_some(&self.ground_truth_duplicates, 10)
            ));
        }
        s.push_str(&self.table.to_markdown_with(units));
        s.push_str("\n## Details\n\n");
        s.push_str(&self.table.detail_markdown_with(&self.scene, units));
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
        assert!(md.contains("Cells are median translation (m) /"), "{md}");
        // Every ground-truth camera at the origin: extent 0, an indoor scene, centimetres.
        assert_eq!(report.ground_truth_extent_m, Some(0.0));
        assert_eq!(report.display_units(), Units::Centimetres);
        let md = report.to_markdown_with(report.display_units());
        assert!(md.contains("| A | 30.0/0.00 | 30.0/0.00 |"), "{md}");
        assert!(md.contains("Cells are median translation (cm) /"), "{md}");
        assert!(md.contains("| Median cm |"), "{md}");
        // The JSON stays in metres.
        let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
        assert_eq!(json["methods"][0]["errors"][0]["translation_m"], 0.1);
        assert_eq!(json["ground_truth_extent_m"], 0.0);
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
    fn unmatched_names_are_counted_with_examples() {
        let mut truth = PoseSet::new("gt.txt", PoseFormat::Hloc);
        for i in 0..8 {
            truth
                .entries
                .push(PoseEntry::new(format!("q{i}.png"), Pose::identity()));
        }
        // Matches q0 (exact) and q1 (normalised); 6 predictions match nothing.
        let mut pred = PoseSet::new("p.txt", PoseFormat::Hloc);
        pred.entries
            .push(PoseEntry::new("q0.png", Pose::identity()));
        pred.entries
            .push(PoseEntry::new("q1.jpg", Pose::identity()));
        for i in 0..6 {
            pred.entries
                .push(PoseEntry::new(format!("x{i}.png"), Pose::identity()));
        }
        let mut one = PoseSet::new("one.txt", PoseFormat::Hloc);
        one.entries.push(PoseEntry::new("q7.png", Pose::identity()));
        one.entries.push(PoseEntry::new("z.png", Pose::identity()));
        let mut none = PoseSet::new("none.txt", PoseFormat::Hloc);
        none.entries.push(PoseEntry::new("z.png", Pose::identity()));
        let mut all = PoseSet::new("all.txt", PoseFormat::Hloc);
        for e in &truth.entries {
            all.entries.push(e.clone());
        }
        let report = evaluate_sets(
            "S",
            &truth,
            None,
            &[
                ("A".into(), pred),
                ("B".into(), one),
                ("C".into(), none),
                ("D".into(), all),
            ],
            &crate::DEFAULT_THRESHOLDS,
        );
        let a = &report.methods[0];
        assert_eq!(a.unmatched.predictions.count, 6);
        assert_eq!(
            a.unmatched.predictions.examples,
            vec!["x0.png", "x1.png", "x2.png", "x3.png", "x4.png"]
        );
        assert_eq!(a.unmatched.ground_truth.count, 6);
        assert_eq!(a.unmatched.ground_truth.examples[0], "q2.png");
        assert!(a.unmatched.any());
        assert_eq!(
            a.match_warnings(),
            vec![
                "A: 6 of 8 predictions match no ground-truth name and are ignored: `x0.png`, \
                 `x1.png`, `x2.png`, `x3.png`, `x4.png`, … (1 more)",
                "A: 6 of 8 ground-truth images have no prediction and count as failed: \
                 `q2.png`, `q3.png`, `q4.png`, `q5.png`, `q6.png`, … (1 more)"
            ]
        );
        assert_eq!(
            report.methods[1].match_warnings(),
            vec![
                "B: 1 of 2 predictions matches no ground-truth name and is ignored: `z.png`",
                "B: 7 of 8 ground-truth images have no prediction and count as failed: \
                 `q0.png`, `q1.png`, `q2.png`, `q3.png`, `q4.png`, … (2 more)"
            ]
        );
        assert_eq!(
            report.methods[2].match_warnings(),
            vec![
                "C: none of the 1 prediction matched a ground-truth name (e.g. prediction \
                 `z.png`, ground truth `q0.png`); every query counts as failed"
            ]
        );
        let d = &report.methods[3];
        assert!(!d.unmatched.any());
        assert!(d.match_warnings().is_empty());
        assert_eq!(report.match_warnings().len(), 5);
        // In the JSON, and read back.
        let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
        assert_eq!(json["methods"][0]["unmatched"]["predictions"]["count"], 6);
        assert_eq!(
            json["methods"][1]["unmatched"]["ground_truth"]["examples"][4],
            "q4.png"
        );
        let back = EvalReport::from_json(&report.to_json(), "r.json").unwrap();
        for (b, m) in back.methods.iter().zip(&report.methods) {
            assert_eq!(b.unmatched, m.unmatched);
        }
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
