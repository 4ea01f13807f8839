//! Results tables in the layout of the paper's Table 1: one row per method, one column per
//! scene, cells `median translation (m) / median rotation (°)`, plus an average column.

use serde::{Deserialize, Serialize};

use crate::{Summary, Units};

/// One method's results over the table's scenes. Serialised with its [`Row::average`] as an
/// extra `average` field (ignored when read back).
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct Row {
    pub method: String,
    /// One cell per scene of the table, `None` where the method has no result (`-`).
    pub cells: Vec<Option<Summary>>,
}

impl Serialize for Row {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct RowOut<'a> {
            method: &'a str,
            cells: &'a [Option<Summary>],
            average: Option<RowAverage>,
        }
        RowOut {
            method: &self.method,
            cells: &self.cells,
            average: self.average(),
        }
        .serialize(s)
    }
}

/// The average column of a row.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RowAverage {
    /// Mean of the per-scene median translation errors (the paper's "average median error").
    #[serde(with = "crate::json_f64")]
    pub median_translation_m: f64,
    /// Mean of the per-scene median rotation errors.
    #[serde(with = "crate::json_f64")]
    pub median_rotation_deg: f64,
    /// Number of scenes averaged (those the row has results for).
    pub scenes: usize,
}

impl Row {
    /// Mean of the per-scene medians over the scenes this row has a result for (infinite when
    /// any of them is); `None` when it has none.
    pub fn average(&self) -> Option<RowAverage> {
        let present: Vec<&Summary> = self.cells.iter().flatten().collect();
        if present.is_empty() {
            return None;
        }
        let n = present.len() as f64;
        Some(RowAverage {
            median_translation_m: present.iter().map(|s| s.median_translation_m).sum::<f64>() / n,
            median_rotation_deg: present.iter().map(|s| s.median_rotation_deg).sum::<f64>() / n,
            scenes: present.len(),
        })
    }
}

/// A results table (rows = methods, columns = scenes).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ResultsTable {
    pub scenes: Vec<String>,
    pub rows: Vec<Row>,
}

/// Format one number the way the paper's table does: two decimals below 10 (three below 0.01,
/// so that small synthetic errors do not print as `0.00`), one decimal below 100, none above;
/// `inf` for infinite and `nan` for undefined values.
pub fn format_value(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        let a = v.abs();
        if a > 0.0 && a < 0.01 {
            format!("{v:.3}")
        } else if a < 10.0 {
            format!("{v:.2}")
        } else if a < 100.0 {
            format!("{v:.1}")
        } else {
            format!("{v:.0}")
        }
    }
}

/// A cell `0.44/5.61` (median m / median °).
pub fn format_cell(translation_m: f64, rotation_deg: f64) -> String {
    format!(
        "{}/{}",
        format_value(translation_m),
        format_value(rotation_deg)
    )
}

impl ResultsTable {
    pub fn new() -> Self {
        Self::default()
    }

    /// Set the cell of `method` on `scene`, adding the row and/or column as needed (new columns
    /// and rows are appended, keeping insertion order).
    pub fn insert(&mut self, method: &str, scene: &str, summary: Summary) {
        let col = match self.scenes.iter().position(|s| s == scene) {
            Some(c) => c,
            None => {
                self.scenes.push(scene.to_string());
                for r in &mut self.rows {
                    r.cells.push(None);
                }
                self.scenes.len() - 1
            }
        };
        let row = match self.rows.iter().position(|r| r.method == method) {
            Some(r) => r,
            None => {
                self.rows.push(Row {
                    method: method.to_string(),
                    cells: vec![None; self.scenes.len()],
                });
                self.rows.len() - 1
            }
        };
        self.rows[row].cells[col] = Some(summary);
    }

    /// The summary of `method` on `scene`, if present.
    pub fn get(&self, method: &str, scene: &str) -> Option<&Summary> {
        let c = self.scenes.iter().position(|s| s == scene)?;
        self.rows
            .iter()
            .find(|r| r.method == method)?
            .cells
            .get(c)?
            .as_ref()
    }

    /// Merge another table into this one (its cells win).
    pub fn merge(&mut self, other: &ResultsTable) {
        for r in &other.rows {
            for (scene, cell) in other.scenes.iter().zip(&r.cells) {
                if let Some(s) = cell {
                    self.insert(&r.method, scene, s.clone());
                }
            }
        }
    }

    /// Markdown: a header `| Method | scene… | Average |`, cells `t/r` (median m / median °),
    /// `-` where a method has no result; an average over fewer scenes than the table has is
    /// marked `(k/N scenes)`.
    pub fn to_markdown(&self) -> String {
        self.to_markdown_with(Units::Metres)
    }

    /// [`ResultsTable::to_markdown`] with the translations in `units` (cells `44.0/5.61` in
    /// centimetres); the caller says which units the cells are in.
    pub fn to_markdown_with(&self, units: Units) -> String {
        let mut header = vec!["Method".to_string()];
        header.extend(self.scenes.iter().cloned());
        header.push("Average".into());
        let mut lines = vec![
            format!("| {} |", header.join(" | ")),
            format!(
                "|{}",
                header
                    .iter()
                    .enumerate()
                    .map(|(i, _)| if i == 0 { " --- |" } else { " :---: |" })
                    .collect::<String>()
            ),
        ];
        for r in &self.rows {
            let mut cells = vec![escape(&r.method)];
            cells.extend(r.cells.iter().map(|c| match c {
                Some(s) => units.format_cell(s.median_translation_m, s.median_rotation_deg),
                None => "-".into(),
            }));
            cells.push(match r.average() {
                None => "-".into(),
                Some(a) if a.scenes < self.scenes.len() => format!(
                    "{} ({}/{} scenes)",
                    units.format_cell(a.median_translation_m, a.median_rotation_deg),
                    a.scenes,
                    self.scenes.len()
                ),
                Some(a) => units.format_cell(a.median_translation_m, a.median_rotation_deg),
            });
            lines.push(format!("| {} |", cells.join(" | ")));
        }
        lines.join("\n") + "\n"
    }

    /// Markdown detail table for one scene: count, failed, medians, means and the threshold
    /// fractions (as percentages) of every method with a result there.
    pub fn detail_markdown(&self, scene: &str) -> String {
        self.detail_markdown_with(scene, Units::Metres)
    }

    /// [`ResultsTable::detail_markdown`] with the translations in `units` (columns
    /// `Median cm`, `Mean cm`); threshold labels keep their own units (`≤5cm/5°`).
    pub fn detail_markdown_with(&self, scene: &str, units: Units) -> String {
        let Some(col) = self.scenes.iter().position(|s| s == scene) else {
            return String::new();
        };
        let present: Vec<(&str, &Summary)> = self
            .rows
            .iter()
            .filter_map(|r| r.cells.get(col)?.as_ref().map(|s| (r.method.as_str(), s)))
            .collect();
        let Some((_, first)) = present.first() else {
            return String::new();
        };
        let mut header: Vec<String> = vec![
            "Method".to_string(),
            "Queries".to_string(),
            "Failed".to_string(),
            format!("Median {}", units.symbol()),
            "Median °".to_string(),
            format!("Mean {}", units.symbol()),
            "Mean °".to_string(),
        ];
        header.extend(
            first
                .within
                .iter()
                .map(|(m, d, _)| format!("≤{}/{}°", format_threshold_m(*m), d)),
        );
        let mut lines = vec![
            format!("| {} |", header.join(" | ")),
            format!("|{}", " --- |".repeat(header.len())),
        ];
        for (method, s) in present {
            let mut cells = vec![
                escape(method),
                s.count.to_string(),
                s.failed.to_string(),
                units.format_translation(s.median_translation_m),
                format_value(s.median_rotation_deg),
                units.format_translation(s.mean_translation_m),
                format_value(s.mean_rotation_deg),
            ];
            cells.extend(
                s.within
                    .iter()
                    .map(|(_, _, f)| format!("{:.1}%", 100.0 * f)),
            );
            lines.push(format!("| {} |", cells.join(" | ")));
        }
        lines.join("\n") + "\n"
    }
}

/// `5 cm`, `25 cm`, `5 m` style threshold labels.
pub fn format_threshold_m(m: f64) -> String {
    if m < 1.0 {
        format!("{}cm", (m * 100.0 * 1000.0).round() / 1000.0)
    } else {
        format!("{m}m")
    }
}

fn escape(s: &str) -> String {
    s.replace('|', "\\|")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{summarize, PoseErrors};

    fn summary(t: &[f64], r: &[f64]) -> Summary {
        let errors: Vec<PoseErrors> = t
            .iter()
            .zip(r)
            .enumerate()
            .map(|(i, (t, r))| PoseErrors {
                name: format!("q{i}"),
                translation_m: *t,
                rotation_deg: *r,
                prediction: Some(format!("q{i}")),
            })
            .collect();
        summarize(&errors)
    }

    #[test]
    fn values_like_the_paper() {
        assert_eq!(format_cell(0.44, 5.61), "0.44/5.61");
        assert_eq!(format_cell(5.81, 16.2), "5.81/16.2");
        assert_eq!(format_cell(20.3, 125.4), "20.3/125");
        assert_eq!(format_cell(0.004, 0.0), "0.004/0.00");
        assert_eq!(format_cell(f64::INFINITY, 180.0), "inf/180");
        assert_eq!(format_threshold_m(0.05), "5cm");
        assert_eq!(format_threshold_m(5.0), "5m");
    }

    #[test]
    fn table_markdown_average_and_json() {
        let mut t = ResultsTable::new();
        t.insert(
            "Ours",
            "Kings",
            summary(&[0.2, 0.24, 0.3], &[0.3, 0.38, 0.5]),
        );
        t.insert("Ours", "Old", summary(&[0.5, 0.66], &[1.0, 1.2]));
        t.insert("PoseNet", "Kings", summary(&[1.92], &[5.40]));
        assert_eq!(t.scenes, vec!["Kings", "Old"]);
        assert_eq!(t.rows.len(), 2);
        assert!(t.rows[1].cells[1].is_none());
        let avg = t.rows[0].average().unwrap();
        // Medians: Kings 0.24/0.38, Old (0.5+0.66)/2 = 0.58 / 1.1 -> average 0.41/0.74.
        assert!((avg.median_translation_m - 0.41).abs() < 1e-9);
        assert!((avg.median_rotation_deg - 0.74).abs() < 1e-9);
        let md = t.to_markdown();
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(lines[0], "| Method | Kings | Old | Average |");
        assert_eq!(lines[2], "| Ours | 0.24/0.38 | 0.58/1.10 | 0.41/0.74 |");
        assert_eq!(
            lines[3],
            "| PoseNet | 1.92/5.40 | - | 1.92/5.40 (1/2 scenes) |"
        );
        let detail = t.detail_markdown("Kings");
        assert!(detail.contains("≤5cm/5°"), "{detail}");
        assert!(
            detail.contains("| Ours | 3 | 0 | 0.24 | 0.38 |"),
            "{detail}"
        );
        let json = serde_json::to_value(&t).unwrap();
        assert_eq!(json["rows"][0]["average"]["scenes"], 2);
        assert!(json["rows"][1]["cells"][1].is_null());
        let back: ResultsTable = serde_json::from_value(json).unwrap();
        assert_eq!(back, t);
        assert_eq!(back.get("Ours", "Old").map(|s| s.count), Some(2));
        // In centimetres.
        let md = t.to_markdown_with(Units::Centimetres);
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(lines[2], "| Ours | 24.0/0.38 | 58.0/1.10 | 41.0/0.74 |");
        assert_eq!(
            lines[3],
            "| PoseNet | 192/5.40 | - | 192/5.40 (1/2 scenes) |"
        );
        assert_eq!(t.to_markdown_with(Units::Metres), t.to_markdown());
        let detail = t.detail_markdown_with("Kings", Units::Centimetres);
        let lines: Vec<&str> = detail.lines().collect();
        assert_eq!(
            lines[0],
            "| Method | Queries | Failed | Median cm | Median ° | Mean cm | Mean ° | ≤5cm/5° | \
             ≤25cm/2° | ≤50cm/5° | ≤5m/10° |"
        );
        // Ours on Kings: medians 0.24 m / 0.38°, means 0.2467 m / 0.3933°.
        assert_eq!(
            lines[2],
            "| Ours | 3 | 0 | 24.0 | 0.38 | 24.7 | 0.39 | 0.0% | 66.7% | 100.0% | 100.0% |"
        );
        let mut merged = ResultsTable::new();
        merged.insert("GeM", "Shop", summary(&[1.57], &[8.25]));
        merged.merge(&t);
        assert_eq!(merged.scenes, vec!["Shop", "Kings", "Old"]);
        assert_eq!(merged.rows.len(), 3);
    }
}
