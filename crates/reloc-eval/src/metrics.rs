//! Per-query pose errors, their summary (medians, means, threshold recalls) and cumulative error
//! curves.

use std::collections::HashMap;

use reloc_geometry::{rotation_error_deg, translation_error_m, Pose};
use serde::{Deserialize, Serialize};

/// Rotation error given to a query without a prediction (the largest possible angle).
pub const FAILED_ROTATION_DEG: f64 = 180.0;

/// The default `(metres, degrees)` thresholds of the recall statistics: the fine, medium and
/// coarse bins of the long-term localisation benchmarks (5 cm/5°, 25 cm/2°, 50 cm/5°, 5 m/10°).
pub const DEFAULT_THRESHOLDS: [(f64, f64); 4] = [(0.05, 5.0), (0.25, 2.0), (0.5, 5.0), (5.0, 10.0)];

/// The report columns of a scene in `units`, `(metres, degrees)`: outdoor 5 m, 10° / 0.5 m, 5° /
/// 0.25 m, 2°; indoor (centimetres) the 7-Scenes convention 5 cm, 5° / 10 cm, 10° / 2 cm, 2°.
pub fn report_thresholds(units: crate::Units) -> [(f64, f64); 3] {
    match units {
        crate::Units::Metres => [(5.0, 10.0), (0.5, 5.0), (0.25, 2.0)],
        crate::Units::Centimetres => [(0.05, 5.0), (0.10, 10.0), (0.02, 2.0)],
    }
}

/// [`DEFAULT_THRESHOLDS`] and the [`report_thresholds`] of `units` that it lacks, in that order.
pub fn thresholds_for(units: crate::Units) -> Vec<(f64, f64)> {
    let mut t = DEFAULT_THRESHOLDS.to_vec();
    for r in report_thresholds(units) {
        if !t.contains(&r) {
            t.push(r);
        }
    }
    t
}

/// The errors of one query (one ground-truth image).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseErrors {
    /// The ground-truth image name.
    pub name: String,
    /// Distance between the camera centres, metres; `f64::INFINITY` when the query has no
    /// prediction (written as the string `"inf"` in JSON).
    #[serde(with = "crate::json_f64")]
    pub translation_m: f64,
    /// Angle of `R_estᵀ R_gt`, degrees in `[0, 180]`; [`FAILED_ROTATION_DEG`] when the query has
    /// no prediction.
    pub rotation_deg: f64,
    /// Name of the prediction that was matched to this query (`None`: failed).
    #[serde(default)]
    pub prediction: Option<String>,
}

impl PoseErrors {
    /// The errors of a query without a prediction.
    pub fn failed(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            translation_m: f64::INFINITY,
            rotation_deg: FAILED_ROTATION_DEG,
            prediction: None,
        }
    }

    /// Whether the query had no prediction (or a non-finite one).
    pub fn is_failed(&self) -> bool {
        !self.translation_m.is_finite()
    }

    /// Whether both errors are within `(threshold_m, threshold_deg)` (inclusive).
    pub fn is_within(&self, threshold_m: f64, threshold_deg: f64) -> bool {
        self.translation_m <= threshold_m && self.rotation_deg <= threshold_deg
    }
}

/// Summary statistics of a set of queries.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Number of queries (ground-truth images), failed ones included.
    pub count: usize,
    /// Number of queries without a prediction.
    pub failed: usize,
    /// Median translation error over **all** queries, failed ones counting as infinitely wrong
    /// (so it is infinite once at least half of the queries failed). For an even count, the mean
    /// of the two middle values (infinite if either is). NaN for no queries.
    #[serde(with = "crate::json_f64")]
    pub median_translation_m: f64,
    /// Median rotation error over all queries, failed ones counting as 180°; same rules.
    #[serde(with = "crate::json_f64")]
    pub median_rotation_deg: f64,
    /// Mean translation error over the localised (non-failed) queries; NaN when there are none.
    #[serde(with = "crate::json_f64")]
    pub mean_translation_m: f64,
    /// Mean rotation error over the same localised queries; NaN when there are none.
    #[serde(with = "crate::json_f64")]
    pub mean_rotation_deg: f64,
    /// `(threshold_m, threshold_deg, fraction)`: the fraction of **all** queries whose
    /// translation and rotation errors are both within the thresholds (0 for no queries).
    pub within: Vec<(f64, f64, f64)>,
}

/// The project's one median rule ([`reloc_geometry::stats::median`]).
pub use reloc_geometry::stats::median;

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// Summarise with the [`DEFAULT_THRESHOLDS`].
pub fn summarize(errors: &[PoseErrors]) -> Summary {
    summarize_with(errors, &DEFAULT_THRESHOLDS)
}

/// Summarise with explicit `(metres, degrees)` thresholds.
pub fn summarize_with(errors: &[PoseErrors], thresholds: &[(f64, f64)]) -> Summary {
    let t: Vec<f64> = errors.iter().map(|e| e.translation_m).collect();
    let r: Vec<f64> = errors.iter().map(|e| e.rotation_deg).collect();
    let localised = || errors.iter().filter(|e| !e.is_failed());
    let n = errors.len();
    Summary {
        count: n,
        failed: errors.iter().filter(|e| e.is_failed()).count(),
        median_translation_m: median(&t),
        median_rotation_deg: median(&r),
        mean_translation_m: mean(localised().map(|e| e.translation_m)),
        mean_rotation_deg: mean(localised().map(|e| e.rotation_deg)),
        within: thresholds
            .iter()
            .map(|&(m, deg)| {
                let k = errors.iter().filter(|e| e.is_within(m, deg)).count();
                let fraction = if n == 0 { 0.0 } else { k as f64 / n as f64 };
                (m, deg, fraction)
            })
            .collect(),
    }
}

/// The key under which names match when they do not match exactly:
/// backslashes become `/`, surrounding whitespace and any leading `./` are removed, then the
/// extension (from the last `.` of the last path component) and, after it, a 7-Scenes frame
/// suffix `.color`, `.pose` or `.depth` are stripped. So `./seq1/frame00001.jpg` matches
/// `seq1/frame00001.png`, and `seq-01/frame-000000.pose.txt` matches
/// `seq-01/frame-000000.color.png`. Case and folders are kept.
pub fn normalise_name(name: &str) -> String {
    let mut s = name.trim().replace('\\', "/");
    while let Some(rest) = s.strip_prefix("./") {
        s = rest.to_string();
    }
    strip_extensions(&s)
}

fn strip_last_extension(s: &str) -> Option<(&str, &str)> {
    let component_start = s.rfind('/').map_or(0, |i| i + 1);
    let dot = s[component_start..].rfind('.')?;
    if dot == 0 {
        return None; // a hidden-file name such as `.png` has no extension to strip
    }
    let at = component_start + dot;
    Some((&s[..at], &s[at..]))
}

fn strip_extensions(s: &str) -> String {
    let Some((stem, _)) = strip_last_extension(s) else {
        return s.to_string();
    };
    match strip_last_extension(stem) {
        Some((inner, ".color" | ".pose" | ".depth")) => inner.to_string(),
        _ => stem.to_string(),
    }
}

/// Result of matching predictions with ground truth ([`evaluate_detailed`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// One entry per ground-truth query, in ground-truth order.
    pub errors: Vec<PoseErrors>,
    /// Queries matched by exact name.
    pub matched_exact: usize,
    /// Queries matched through [`normalise_name`].
    pub matched_normalised: usize,
    /// Ground-truth names without a prediction (counted as failed).
    pub missing: Vec<String>,
    /// Predictions that matched no ground-truth name.
    pub unmatched_predictions: Vec<String>,
    /// Prediction names given more than once (the first occurrence is used).
    pub duplicate_predictions: Vec<String>,
    /// Ground-truth names whose normalised key matched several predictions (the first is used).
    pub ambiguous: Vec<String>,
    /// Ground-truth names given more than once: only the first is a query, the later
    /// occurrences are listed here (one entry each) and are not queries.
    #[serde(default)]
    pub duplicate_ground_truth: Vec<String>,
}

/// Errors of every ground-truth query; see [`evaluate_detailed`].
pub fn evaluate(predictions: &[(String, Pose)], truth: &[(String, Pose)]) -> Vec<PoseErrors> {
    evaluate_detailed(predictions, truth).errors
}

/// Match predictions to ground truth by image name and compute the errors of every ground-truth
/// query. A query matches the prediction with exactly its name; failing that, the prediction
/// whose [`normalise_name`] key equals the query's (the first one if several). Queries without a
/// prediction are failed ([`PoseErrors::failed`]). Of duplicate prediction names the first is
/// used; a ground-truth name given more than once is one query (the first occurrence), the
/// others are listed in [`Evaluation::duplicate_ground_truth`].
pub fn evaluate_detailed(predictions: &[(String, Pose)], truth: &[(String, Pose)]) -> Evaluation {
    let mut out = Evaluation::default();
    let mut exact: HashMap<&str, usize> = HashMap::new();
    let mut by_key: HashMap<String, Vec<usize>> = HashMap::new();
    for (i, (name, _)) in predictions.iter().enumerate() {
        if exact.contains_key(name.as_str()) {
            out.duplicate_predictions.push(name.clone());
            continue;
        }
        exact.insert(name.as_str(), i);
        by_key.entry(normalise_name(name)).or_default().push(i);
    }
    let mut used = vec![false; predictions.len()];
    let mut queries: std::collections::HashSet<&str> = std::collections::HashSet::new();
    for (name, gt) in truth {
        if !queries.insert(name.as_str()) {
            out.duplicate_ground_truth.push(name.clone());
            continue;
        }
        let found = match exact.get(name.as_str()) {
            Some(&i) => {
                out.matched_exact += 1;
                Some(i)
            }
            None => match by_key.get(&normalise_name(name)).map(Vec::as_slice) {
                Some([i, rest @ ..]) => {
                    if !rest.is_empty() {
                        out.ambiguous.push(name.clone());
                    }
                    out.matched_normalised += 1;
                    Some(*i)
                }
                _ => None,
            },
        };
        match found {
            Some(i) => {
                used[i] = true;
                let (pred_name, est) = &predictions[i];
                out.errors.push(PoseErrors {
                    name: name.clone(),
                    translation_m: translation_error_m(est, gt),
                    rotation_deg: rotation_error_deg(est, gt),
                    prediction: Some(pred_name.clone()),
                });
            }
            None => {
                out.missing.push(name.clone());
                out.errors.push(PoseErrors::failed(name.clone()));
            }
        }
    }
    // Only first occurrences can be used; later duplicates are reported separately.
    out.unmatched_predictions = predictions
        .iter()
        .enumerate()
        .filter(|(i, (n, _))| !used[*i] && exact.get(n.as_str()) == Some(i))
        .map(|(_, (n, _))| n.clone())
        .collect();
    out
}

/// A cumulative error curve: the fraction of **all** queries whose error is at most `x`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorCurve {
    /// Number of queries (the denominator), failed ones included.
    pub total: usize,
    /// `(x, fraction)` at each distinct finite error `x`, increasing: the fraction of queries
    /// with error `<= x`. Infinite errors never appear, so the curve ends below 1 when queries
    /// failed.
    pub points: Vec<(f64, f64)>,
}

impl ErrorCurve {
    /// The curve of a set of errors.
    pub fn new(values: &[f64]) -> Self {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let total = values.len();
        let mut points: Vec<(f64, f64)> = Vec::new();
        for (i, x) in v.iter().enumerate() {
            let f = (i + 1) as f64 / total as f64;
            match points.last_mut() {
                Some(last) if last.0 == *x => last.1 = f,
                _ => points.push((*x, f)),
            }
        }
        Self { total, points }
    }

    /// Fraction of queries with error `<= x`.
    pub fn fraction_at(&self, x: f64) -> f64 {
        self.points
            .iter()
            .take_while(|(px, _)| *px <= x)
            .last()
            .map_or(0.0, |(_, f)| *f)
    }

    /// The `q`-quantile (`0..=1`) of the finite errors, for choosing a plot range; `None` when
    /// there are none.
    pub fn finite_quantile(&self, q: f64) -> Option<f64> {
        let last = self.points.last()?;
        let target = q.clamp(0.0, 1.0) * last.1;
        self.points
            .iter()
            .find(|(_, f)| *f >= target - 1e-12)
            .map(|(x, _)| *x)
    }
}

/// Cumulative translation and rotation error curves of one method.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorCurves {
    /// Translation error in metres.
    pub translation: ErrorCurve,
    /// Rotation error in degrees (failed queries sit at 180°).
    pub rotation: ErrorCurve,
}

/// Cumulative curves of a set of query errors.
pub fn error_curves(errors: &[PoseErrors]) -> ErrorCurves {
    let t: Vec<f64> = errors.iter().map(|e| e.translation_m).collect();
    let r: Vec<f64> = errors.iter().map(|e| e.rotation_deg).collect();
    ErrorCurves {
        translation: ErrorCurve::new(&t),
        rotation: ErrorCurve::new(&r),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reloc_geometry::{UnitQuaternion, Vector3};

    /// A truth pose and a prediction `t_err` metres along x and `r_err` degrees about z away.
    fn pair(t_err: f64, r_err: f64) -> (Pose, Pose) {
        let base = Pose::new(
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
            Vector3::new(10.0, -4.0, 2.0),
        );
        let est = Pose::new(
            base.world_from_cam
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), r_err.to_radians()),
            base.centre_world + Vector3::new(t_err, 0.0, 0.0),
        );
        (base, est)
    }

    /// Five queries a..e with errors (0.01 m, 1°), (0.1, 3), (0.3, 1.5), (2, 8) and e missing.
    type Named = Vec<(String, Pose)>;

    fn five() -> (Named, Named) {
        let errs = [(0.01, 1.0), (0.1, 3.0), (0.3, 1.5), (2.0, 8.0), (0.0, 0.0)];
        let mut truth = Vec::new();
        let mut pred = Vec::new();
        for (i, (t, r)) in errs.iter().enumerate() {
            let (gt, est) = pair(*t, *r);
            let name = format!("seq1/frame{i:05}.png");
            truth.push((name.clone(), gt));
            if i < 4 {
                pred.push((name, est));
            }
        }
        (pred, truth)
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-6
    }

    #[test]
    fn five_queries_by_hand() {
        let (pred, truth) = five();
        let errors = evaluate(&pred, &truth);
        assert_eq!(errors.len(), 5);
        assert!(close(errors[1].translation_m, 0.1) && close(errors[1].rotation_deg, 3.0));
        assert!(errors[4].is_failed());
        assert_eq!(errors[4].rotation_deg, 180.0);
        assert_eq!(errors[4].prediction, None);
        let s = summarize(&errors);
        assert_eq!((s.count, s.failed), (5, 1));
        // t sorted: 0.01 0.1 0.3 2 inf -> 0.3; r sorted: 1 1.5 3 8 180 -> 3.
        assert!(close(s.median_translation_m, 0.3), "{s:?}");
        assert!(close(s.median_rotation_deg, 3.0), "{s:?}");
        // Means over the 4 localised: 2.41 / 4 and 13.5 / 4.
        assert!(close(s.mean_translation_m, 0.6025), "{s:?}");
        assert!(close(s.mean_rotation_deg, 3.375), "{s:?}");
        let fr: Vec<f64> = s.within.iter().map(|w| w.2).collect();
        // 5cm/5°: a. 25cm/2°: a (b has 3°, c has 0.3 m). 50cm/5°: a b c. 5m/10°: a b c d.
        assert_eq!(fr.len(), 4);
        for (got, want) in fr.iter().zip([0.2, 0.2, 0.6, 0.8]) {
            assert!(close(*got, want), "{fr:?}");
        }
        assert_eq!(s.within[1].0, 0.25);
        assert_eq!(s.within[1].1, 2.0);
    }

    #[test]
    fn even_count_medians() {
        let (pred, truth) = five();
        // Drop query a: b c d e -> t 0.1 0.3 2 inf -> (0.3 + 2) / 2; r 1.5 3 8 180 -> 5.5.
        let errors = evaluate(&pred, &truth[1..]);
        let s = summarize(&errors);
        assert!(close(s.median_translation_m, 1.15), "{s:?}");
        assert!(close(s.median_rotation_deg, 5.5), "{s:?}");
        // Two queries, one failed: the upper middle is infinite.
        let s = summarize(&evaluate(&pred, &truth[3..]));
        assert_eq!(s.median_translation_m, f64::INFINITY);
        assert!(close(s.median_rotation_deg, (8.0 + 180.0) / 2.0));
        assert!(close(s.mean_translation_m, 2.0));
    }

    #[test]
    fn median_rules() {
        assert!(median(&[]).is_nan());
        assert_eq!(median(&[3.0]), 3.0);
        assert_eq!(median(&[4.0, 1.0, 3.0]), 3.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(&[f64::INFINITY, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[f64::INFINITY, f64::INFINITY, 1.0]), f64::INFINITY);
    }

    #[test]
    fn all_failed_and_empty() {
        let errors = vec![PoseErrors::failed("a"), PoseErrors::failed("b")];
        let s = summarize(&errors);
        assert_eq!(s.median_translation_m, f64::INFINITY);
        assert_eq!(s.median_rotation_deg, 180.0);
        assert!(s.mean_translation_m.is_nan() && s.mean_rotation_deg.is_nan());
        assert!(s.within.iter().all(|w| w.2 == 0.0));
        let s = summarize(&[]);
        assert_eq!(s.count, 0);
        assert!(s.median_translation_m.is_nan());
        assert!(s.within.iter().all(|w| w.2 == 0.0));
    }

    #[test]
    fn threshold_is_inclusive_and_needs_both() {
        let e = PoseErrors {
            name: "x".into(),
            translation_m: 0.05,
            rotation_deg: 5.0,
            prediction: Some("x".into()),
        };
        assert!(e.is_within(0.05, 5.0));
        assert!(!e.is_within(0.05, 4.9));
        assert!(!e.is_within(0.04, 5.0));
    }

    #[test]
    fn normalisation() {
        assert_eq!(normalise_name("./seq1/frame00001.png"), "seq1/frame00001");
        assert_eq!(normalise_name("seq1/frame00001.jpg"), "seq1/frame00001");
        assert_eq!(normalise_name("seq1\\frame00001.jpg"), "seq1/frame00001");
        assert_eq!(
            normalise_name("seq-01/frame-000000.pose.txt"),
            normalise_name("seq-01/frame-000000.color.png")
        );
        assert_eq!(normalise_name("seq.v2/frame"), "seq.v2/frame");
        assert_eq!(normalise_name(".hidden"), ".hidden");
        assert_eq!(normalise_name("a.b.c"), "a.b");
    }

    #[test]
    fn matching_exact_then_normalised() {
        let (g0, e0) = pair(0.5, 0.0);
        let (g1, e1) = pair(0.0, 2.0);
        let truth = vec![
            ("seq1/frame00001.png".to_string(), g0),
            ("seq1/frame00002.png".to_string(), g1),
        ];
        let pred = vec![
            ("./seq1/frame00001.jpg".to_string(), e0),
            ("seq1/frame00002.png".to_string(), e1),
            ("seq1/frame00002.png".to_string(), g1), // duplicate: ignored
            ("seq9/other.png".to_string(), e1),
        ];
        let ev = evaluate_detailed(&pred, &truth);
        assert_eq!((ev.matched_exact, ev.matched_normalised), (1, 1));
        assert!(close(ev.errors[0].translation_m, 0.5));
        assert_eq!(
            ev.errors[0].prediction.as_deref(),
            Some("./seq1/frame00001.jpg")
        );
        assert!(
            close(ev.errors[1].rotation_deg, 2.0),
            "first duplicate wins"
        );
        assert_eq!(ev.duplicate_predictions, vec!["seq1/frame00002.png"]);
        assert_eq!(ev.unmatched_predictions, vec!["seq9/other.png"]);
        assert!(ev.missing.is_empty());
        // Exact beats normalised even when a normalised twin comes first.
        let pred = vec![
            ("seq1/frame00001.jpg".to_string(), e1),
            ("seq1/frame00001.png".to_string(), e0),
        ];
        let ev = evaluate_detailed(&pred, &truth[..1]);
        assert_eq!(ev.matched_exact, 1);
        assert!(close(ev.errors[0].translation_m, 0.5));
    }

    #[test]
    fn duplicate_ground_truth_is_one_query() {
        let (g0, e0) = pair(0.5, 0.0);
        let (g1, _) = pair(3.0, 0.0);
        let truth = vec![
            ("a.png".to_string(), g0),
            ("b.png".to_string(), g1),
            ("a.png".to_string(), g1), // a later, different pose: not a query
        ];
        let ev = evaluate_detailed(&[("a.png".to_string(), e0)], &truth);
        assert_eq!(ev.errors.len(), 2);
        assert_eq!(ev.errors[0].name, "a.png");
        assert!(
            close(ev.errors[0].translation_m, 0.5),
            "the first is the query"
        );
        assert!(ev.errors[1].is_failed());
        assert_eq!(ev.duplicate_ground_truth, vec!["a.png"]);
        assert_eq!(ev.missing, vec!["b.png"]);
    }

    #[test]
    fn curves() {
        let (pred, truth) = five();
        let c = error_curves(&evaluate(&pred, &truth));
        assert_eq!(c.translation.total, 5);
        assert_eq!(c.translation.points.len(), 4);
        assert!(close(c.translation.fraction_at(0.0), 0.0));
        assert!(close(c.translation.fraction_at(0.2), 0.4));
        assert!(close(c.translation.fraction_at(1e9), 0.8));
        assert!(close(c.rotation.fraction_at(2.0), 0.4));
        assert!(close(c.rotation.fraction_at(180.0), 1.0));
        let curve = ErrorCurve::new(&[1.0, 1.0, 2.0]);
        assert_eq!(curve.points, vec![(1.0, 2.0 / 3.0), (2.0, 1.0)]);
        assert_eq!(curve.finite_quantile(0.5), Some(1.0));
        assert_eq!(ErrorCurve::new(&[f64::INFINITY]).finite_quantile(0.9), None);
    }

    #[test]
    fn json_keeps_infinity() {
        let (pred, truth) = five();
        let errors = evaluate(&pred, &truth);
        let s = summarize(&errors[3..]);
        let text = serde_json::to_string(&(&errors, &s)).unwrap();
        assert!(text.contains("\"translation_m\":\"inf\""), "{text}");
        let (back_e, back_s): (Vec<PoseErrors>, Summary) = serde_json::from_str(&text).unwrap();
        assert_eq!(back_e[4].translation_m, f64::INFINITY);
        assert_eq!(back_s.median_translation_m, f64::INFINITY);
        assert!(close(back_e[1].translation_m, errors[1].translation_m));
        let empty: Summary =
            serde_json::from_str(&serde_json::to_string(&summarize(&[])).unwrap()).unwrap();
        assert!(empty.median_translation_m.is_nan());
    }

    /// The report's columns by units, and the summary thresholds that include them: metres keep
    /// the long-term benchmark's four; centimetres add 10 cm, 10° and 2 cm, 2° after them.
    #[test]
    fn report_thresholds_by_units() {
        use crate::Units;
        assert_eq!(
            report_thresholds(Units::Metres),
            [(5.0, 10.0), (0.5, 5.0), (0.25, 2.0)]
        );
        assert_eq!(thresholds_for(Units::Metres), DEFAULT_THRESHOLDS.to_vec());
        let cm = thresholds_for(Units::Centimetres);
        assert_eq!(&cm[..4], &DEFAULT_THRESHOLDS[..]);
        assert_eq!(&cm[4..], &[(0.10, 10.0), (0.02, 2.0)]);
        // A query 3 cm / 1° off is within 5 cm, 5° and 10 cm, 10° but not 2 cm, 2°.
        let e = PoseErrors {
            name: "q".into(),
            translation_m: 0.03,
            rotation_deg: 1.0,
            prediction: Some("q".into()),
        };
        let s = summarize_with(&[e], &report_thresholds(Units::Centimetres));
        let within: Vec<f64> = s.within.iter().map(|t| t.2).collect();
        assert_eq!(within, vec![1.0, 1.0, 0.0]);
    }
}
