//! Pose files of predictions and ground truth: parsers from `&str` (with a source name for
//! errors), the detection rule, and writers.
//!
//! | format | text | pose convention |
//! | --- | --- | --- |
//! | [`PoseFormat::Cambridge`] | `ImageFile X Y Z W P Q R`, optional header; extra trailing numbers ignored | camera centre, `cam_from_world` quaternion (w first) |
//! | [`PoseFormat::Hloc`] | `name qw qx qy qz tx ty tz`; `#` comments, blank lines ignored; extra trailing numbers ignored | `cam_from_world` `(q, t)`: `x_cam = R x_world + t` |
//! | [`PoseFormat::SevenScenes`] | 4 rows of 4 numbers (`frame-NNNNNN.pose.txt`) | `world_from_cam` 4x4 |
//! | [`PoseFormat::RelocJson`] | `{"format":"reloc-predictions","version":1,"predictions":[…]}` | `world_from_cam` 4x4 row-major |
//! | [`PoseFormat::Dataset`] | a dataset folder any reloc reader opens (see `reloc_data::open`) | — |
//!
//! # Detection rule ([`detect_text_format`], [`crate::read::detect_path_format`])
//! 1. A folder is a dataset ([`PoseFormat::Dataset`]); so is a file named `dataset.json` or a
//!    JSON file whose `format` is `reloc-dataset` (its folder is opened).
//! 2. Text whose first non-blank character is `{` is reloc's JSON predictions.
//! 3. A file name ending in `.pose.txt`, or text of exactly 4 non-blank lines of 4 numbers, is a
//!    7-Scenes pose file.
//! 4. A file named `dataset_train.txt`/`dataset_test.txt`, or text with a Cambridge header
//!    (`Visual Landmark Dataset…` or a line starting with `ImageFile`) before its first row, is a
//!    Cambridge list.
//! 5. Rows of a name and 7 numbers (possibly followed by more fields) are either: of the first
//!    100 rows, those where numbers 1–4 have unit norm (within 0.01) vote for hloc (quaternion
//!    first), those where numbers 4–7 have unit norm vote for Cambridge (quaternion last); the
//!    larger vote wins, a tie is an error asking for an explicit format.
//!
//! An explicit format (`--format`) skips detection.
//!
//! # Text
//! Every parser here (and [`detect_text_format`]) ignores a leading UTF-8 byte-order mark and
//! reads CRLF line ends like LF. Text that is empty or only whitespace is
//! [`empty_text_error`] ("is empty") rather than an undetectable format.
//!
//! # Extra columns
//! Cambridge-list and hloc rows may carry extra trailing fields after the format's eight
//! (published pseudo-ground-truth lists add the focal length as a 9th field; some estimate
//! files add two more). When they are all numbers they are ignored, counted in
//! [`PoseSet::extra_columns`] and reported by one warning per distinct count ("3 rows have 1
//! extra numeric column … ignored"); a non-numeric extra field is an error naming the line and
//! the field's position.
//!
//! # Duplicate names
//! An image name given twice in one file (or dataset) is found by [`PoseSet::find_duplicates`]
//! and, by the reader (`crate::read::read_poses_with`), refused
//! ([`PoseSet::resolve_duplicates`]): the error names both places (`file:line` of the first and
//! the second occurrence) and says whether and by how much the two poses differ. When
//! duplicates are allowed the **first** occurrence is used, the later ones are dropped from the
//! set and listed in [`PoseSet::duplicates`], each with a warning saying which line is used and
//! which is ignored.

use std::fmt;
use std::str::FromStr;

pub use reloc_data::text::ExtraColumns;
use reloc_data::text::{check_extra_fields, strip_bom};
use reloc_data::{DataError, Split};
use reloc_geometry::{
    quaternion_to_wxyz, rotation_error_deg, translation_error_m, unit_quaternion_wxyz, Matrix4,
    Pose, Vector3,
};
use serde::{Deserialize, Serialize};

/// `format` field of reloc's JSON predictions.
pub const PREDICTIONS_FORMAT: &str = "reloc-predictions";
/// `version` field of reloc's JSON predictions.
pub const PREDICTIONS_VERSION: u32 = 1;

/// Quaternions whose norm differs from 1 by more than this are reported (all are normalised).
pub const NON_UNIT_TOLERANCE: f64 = 1e-2;

/// The pose formats reloc evaluates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseFormat {
    /// Cambridge Landmarks pose list.
    Cambridge,
    /// hloc / COLMAP results: `name qw qx qy qz tx ty tz`, `cam_from_world`.
    Hloc,
    /// 7-Scenes `pose.txt` (one file, or a folder of `seq-NN/frame-NNNNNN.pose.txt`).
    #[serde(rename = "7scenes")]
    SevenScenes,
    /// reloc's JSON predictions.
    RelocJson,
    /// A whole dataset folder (reloc, Cambridge, 7-Scenes or COLMAP layout).
    Dataset,
}

impl PoseFormat {
    pub const ALL: [PoseFormat; 5] = [
        PoseFormat::Cambridge,
        PoseFormat::Hloc,
        PoseFormat::SevenScenes,
        PoseFormat::RelocJson,
        PoseFormat::Dataset,
    ];

    pub fn as_str(&self) -> &'static str {
        match self {
            PoseFormat::Cambridge => "cambridge",
            PoseFormat::Hloc => "hloc",
            PoseFormat::SevenScenes => "7scenes",
            PoseFormat::RelocJson => "reloc-json",
            PoseFormat::Dataset => "dataset",
        }
    }
}

impl fmt::Display for PoseFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for PoseFormat {
    type Err = String;

    /// `cambridge`, `hloc` (or `colmap`), `7scenes` (or `sevenscenes`, `7-scenes`),
    /// `reloc-json` (or `reloc`, `json`), `dataset`.
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "cambridge" => Ok(Self::Cambridge),
            "hloc" | "colmap" => Ok(Self::Hloc),
            "7scenes" | "7-scenes" | "sevenscenes" | "seven-scenes" => Ok(Self::SevenScenes),
            "reloc-json" | "reloc" | "json" => Ok(Self::RelocJson),
            "dataset" => Ok(Self::Dataset),
            other => Err(format!(
                "unknown pose format `{other}`: expected one of cambridge, hloc, 7scenes, reloc-json, dataset"
            )),
        }
    }
}

/// One named pose read from a file.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseEntry {
    pub name: String,
    pub pose: Pose,
    /// The nearest neighbour (database image) the prediction was made from, where the file says.
    pub nn: Option<String>,
    /// 1-based line of the entry in a text file.
    pub line: Option<usize>,
    /// What a geometric refinement did for this query, where the file says (reloc JSON only).
    pub refine: Option<RefineNote>,
}

impl PoseEntry {
    pub fn new(name: impl Into<String>, pose: Pose) -> Self {
        Self {
            name: name.into(),
            pose,
            nn: None,
            line: None,
            refine: None,
        }
    }
}

/// What the geometric refinement of `reloc localize --refine pnp` did for one query: whether
/// the pose is the refined one or the fallback (the regressed pose, or the NN's), why, and the
/// support it had.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefineNote {
    /// `refined` or `fallback`.
    pub status: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// 2D–3D matches.
    pub matches: usize,
    pub inliers: usize,
    /// RMSE of the inliers' reprojection, px (`null` without a solve).
    #[serde(with = "reloc_geometry::json_f64")]
    pub rmse_px: f64,
}

/// Poses read from one source.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseSet {
    /// The file or folder, as named in messages.
    pub source: String,
    pub format: PoseFormat,
    pub entries: Vec<PoseEntry>,
    /// What the reader repaired or skipped, each naming the file (and line).
    pub warnings: Vec<String>,
    /// The scene name a dataset gives itself (dataset folders only).
    pub scene_name: Option<String>,
    /// Rows with extra trailing numeric fields, which were ignored (Cambridge lists and hloc
    /// files; each tally is also one of the `warnings`).
    pub extra_columns: Vec<ExtraColumns>,
    /// Later occurrences of duplicate names that were dropped (the first occurrence is used),
    /// filled by [`PoseSet::drop_duplicates`]; each is also one of the `warnings`.
    pub duplicates: Vec<DuplicateName>,
    /// `(line, norm)` of the rows whose quaternion was off unit length by more than
    /// [`NON_UNIT_TOLERANCE`] and was normalised (hloc files; each is also one of the
    /// `warnings`).
    pub non_unit_quaternions: Vec<(usize, f64)>,
}

/// Poses whose centres are closer than this (metres) and rotations closer than
/// [`SAME_POSE_DEG`] count as the same pose in duplicate reports.
pub const SAME_POSE_M: f64 = 1e-9;
/// See [`SAME_POSE_M`] (degrees; the rotation-error formula gives about 1e-6° for two copies
/// of one rotation).
pub const SAME_POSE_DEG: f64 = 1e-5;

/// A name given twice in one pose set: where the first (used) and the later (ignored)
/// occurrence are, and how far apart their poses are.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DuplicateName {
    pub name: String,
    /// The first occurrence, the one used: `file:line` (`file:line (predictions[i])` in reloc
    /// JSON, `file (entry k)` where there is no line, e.g. dataset folders).
    pub first: String,
    /// The later occurrence, the one ignored (same forms).
    pub ignored: String,
    /// Distance between the two camera centres, metres.
    pub translation_m: f64,
    /// Angle between the two rotations, degrees.
    pub rotation_deg: f64,
}

fn format_small(v: f64) -> String {
    if v > 0.0 && v < 1e-3 {
        format!("{v:.1e}")
    } else {
        crate::format_value(v)
    }
}

impl DuplicateName {
    /// Whether the two poses differ (by more than [`SAME_POSE_M`] or [`SAME_POSE_DEG`]).
    pub fn poses_differ(&self) -> bool {
        self.translation_m > SAME_POSE_M || self.rotation_deg > SAME_POSE_DEG
    }

    /// `the poses differ by 0.50 m and 90.0°` or `the poses are the same`.
    pub fn difference(&self) -> String {
        if self.poses_differ() {
            format!(
                "the poses differ by {} m and {}°",
                format_small(self.translation_m),
                format_small(self.rotation_deg)
            )
        } else {
            "the poses are the same".into()
        }
    }

    /// The warning when duplicates are allowed: `p.txt:7: duplicate image name `a.png`
    /// ignored; p.txt:3 is used; the poses differ by 0.50 m and 90.0°`.
    pub fn warning(&self) -> String {
        format!(
            "{}: duplicate image name `{}` ignored; {} is used; {}",
            self.ignored,
            self.name,
            self.first,
            self.difference()
        )
    }
}

impl PoseSet {
    pub fn new(source: impl Into<String>, format: PoseFormat) -> Self {
        Self {
            source: source.into(),
            format,
            entries: Vec::new(),
            warnings: Vec::new(),
            scene_name: None,
            extra_columns: Vec::new(),
            duplicates: Vec::new(),
            non_unit_quaternions: Vec::new(),
        }
    }

    /// Where entry `i` is, for messages: `file:line`, `file:line (predictions[i])` for reloc
    /// JSON, `file (entry i+1)` without a line.
    pub fn location(&self, i: usize) -> String {
        let line = self.entries.get(i).and_then(|e| e.line);
        match (line, self.format) {
            (Some(l), PoseFormat::RelocJson) => format!("{}:{l} (predictions[{i}])", self.source),
            (Some(l), _) => format!("{}:{l}", self.source),
            (None, PoseFormat::RelocJson) => format!("{} (predictions[{i}])", self.source),
            (None, _) => format!("{} (entry {})", self.source, i + 1),
        }
    }

    /// Every later occurrence of a name already given, paired with the first one, in file
    /// order (a name given three times gives two).
    pub fn find_duplicates(&self) -> Vec<DuplicateName> {
        let mut first: std::collections::HashMap<&str, usize> = std::collections::HashMap::new();
        let mut out = Vec::new();
        for (i, e) in self.entries.iter().enumerate() {
            match first.get(e.name.as_str()) {
                Some(&f) => {
                    let used = &self.entries[f].pose;
                    out.push(DuplicateName {
                        name: e.name.clone(),
                        first: self.location(f),
                        ignored: self.location(i),
                        translation_m: translation_error_m(&e.pose, used),
                        rotation_deg: rotation_error_deg(&e.pose, used),
                    });
                }
                None => {
                    first.insert(e.name.as_str(), i);
                }
            }
        }
        out
    }

    /// Keep the first occurrence of every name: drop the later ones, list them in
    /// [`PoseSet::duplicates`] and add one warning each ([`DuplicateName::warning`]). Returns
    /// how many entries were dropped.
    pub fn drop_duplicates(&mut self) -> usize {
        let found = self.find_duplicates();
        if found.is_empty() {
            return 0;
        }
        let mut seen = std::collections::HashSet::new();
        self.entries.retain(|e| seen.insert(e.name.clone()));
        self.warnings
            .extend(found.iter().map(DuplicateName::warning));
        let n = found.len();
        self.duplicates.extend(found);
        n
    }

    /// Refuse duplicate names unless `allow_duplicates` ([`PoseSet::drop_duplicates`] then
    /// keeps the first of each). The error names the file, both places of the first duplicate
    /// found and whether the poses differ, and counts the others.
    pub fn resolve_duplicates(&mut self, allow_duplicates: bool) -> Result<(), DataError> {
        if allow_duplicates {
            self.drop_duplicates();
            return Ok(());
        }
        let found = self.find_duplicates();
        let Some(d) = found.first() else {
            return Ok(());
        };
        let more = match found.len() {
            1 => String::new(),
            n => format!(" ({} more duplicate entries follow)", n - 1),
        };
        Err(DataError::Invalid {
            file: self.source.clone(),
            message: format!(
                "duplicate image name `{}` (field `name`): first at {}, again at {}; {}{more}; \
                 remove the duplicates, or allow them (`--allow-duplicates`: the first is used)",
                d.name,
                d.first,
                d.ignored,
                d.difference()
            ),
        })
    }

    /// `(name, pose)` pairs for [`crate::evaluate`].
    pub fn pairs(&self) -> Vec<(String, Pose)> {
        self.entries
            .iter()
            .map(|e| (e.name.clone(), e.pose))
            .collect()
    }
}

fn parse_num(source: &str, line: usize, field: &str, token: &str) -> Result<f64, DataError> {
    let v: f64 = token
        .parse()
        .map_err(|_| DataError::parse(source, line, field, format!("`{token}` is not a number")))?;
    if !v.is_finite() {
        return Err(DataError::parse(
            source,
            line,
            field,
            format!("`{token}` is not finite"),
        ));
    }
    Ok(v)
}

/// Parse a Cambridge Landmarks list (via `reloc_data::cambridge::parse_list`: header lines,
/// corrupt rows excluded with a warning, quaternions normalised).
pub fn parse_cambridge(text: &str, source: &str) -> Result<PoseSet, DataError> {
    let list = reloc_data::cambridge::parse_list(text, source, Split::Test)?;
    let mut set = PoseSet::new(source, PoseFormat::Cambridge);
    set.warnings = list.report.warnings;
    set.extra_columns = list.extra_columns;
    set.entries = list
        .entries
        .into_iter()
        .map(|e| PoseEntry {
            name: e.name,
            pose: e.pose,
            nn: None,
            line: Some(e.line),
            refine: None,
        })
        .collect();
    Ok(set)
}

/// The row layout of hloc results, as named in messages.
pub const HLOC_ROW_LAYOUT: &str = "name qw qx qy qz tx ty tz";

/// Parse hloc / COLMAP localisation results: one line per query `name qw qx qy qz tx ty tz`
/// with `(q, t)` the `cam_from_world` transform (`x_cam = R(q) x_world + t`). Lines starting
/// with `#` and blank lines are ignored; quaternions are normalised (a norm off by more than
/// [`NON_UNIT_TOLERANCE`] is warned about). Extra trailing numeric fields are ignored with a
/// warning (module documentation, "Extra columns").
pub fn parse_hloc(text: &str, source: &str) -> Result<PoseSet, DataError> {
    let mut set = PoseSet::new(source, PoseFormat::Hloc);
    for (i, raw) in strip_bom(text).lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let tokens: Vec<&str> = line.split_whitespace().collect();
        if tokens.len() < 8 {
            return Err(DataError::parse(
                source,
                line_no,
                "row",
                format!(
                    "expected `{HLOC_ROW_LAYOUT}` (8 fields), found {} fields",
                    tokens.len()
                ),
            ));
        }
        let names = ["qw", "qx", "qy", "qz", "tx", "ty", "tz"];
        let mut v = [0.0f64; 7];
        for (k, field) in names.iter().enumerate() {
            v[k] = parse_num(source, line_no, field, tokens[k + 1])?;
        }
        let extra = check_extra_fields(source, line_no, &tokens, 8, HLOC_ROW_LAYOUT)?;
        if extra > 0 {
            ExtraColumns::count(&mut set.extra_columns, extra, line_no);
        }
        let q = unit_quaternion_wxyz(v[0], v[1], v[2], v[3])
            .map_err(|e| DataError::parse(source, line_no, "qw qx qy qz", e.to_string()))?;
        if q.was_non_unit(NON_UNIT_TOLERANCE) {
            set.warnings.push(format!(
                "{source}:{line_no}: {}: quaternion norm {:.4}, normalised",
                tokens[0], q.input_norm
            ));
            set.non_unit_quaternions.push((line_no, q.input_norm));
        }
        let pose = Pose::from_cam_from_world(q.quaternion, Vector3::new(v[4], v[5], v[6]));
        set.entries.push(PoseEntry {
            name: tokens[0].to_string(),
            pose,
            nn: None,
            line: Some(line_no),
            refine: None,
        });
    }
    for e in &set.extra_columns {
        set.warnings.push(e.warning(source, HLOC_ROW_LAYOUT));
    }
    Ok(set)
}

/// Parse one 7-Scenes `pose.txt` (4x4 `world_from_cam`), naming the pose `name`.
pub fn parse_seven_scenes_pose(text: &str, source: &str, name: &str) -> Result<PoseSet, DataError> {
    let (pose, deviation) = reloc_data::sevenscenes::parse_pose(text, source)?;
    let mut set = PoseSet::new(source, PoseFormat::SevenScenes);
    if deviation > 1e-2 {
        set.warnings.push(format!(
            "{source}: rotation orthogonality error {deviation:.1e}"
        ));
    }
    set.entries.push(PoseEntry::new(name, pose));
    Ok(set)
}

/// The name a 7-Scenes pose file stands for: `frame-000000.pose.txt` in folder `seq-01` is
/// `seq-01/frame-000000.color.png` (the name the 7-Scenes reader gives the frame); in any other
/// folder just `frame-000000.color.png`.
pub fn seven_scenes_name(file_name: &str, parent: Option<&str>) -> String {
    let stem = file_name
        .strip_suffix(".pose.txt")
        .or_else(|| file_name.strip_suffix(".txt"))
        .unwrap_or(file_name);
    let frame = format!("{stem}.color.png");
    match parent {
        Some(p) if p.starts_with("seq-") => format!("{p}/{frame}"),
        _ => frame,
    }
}

/// reloc's JSON predictions, as written by `reloc localize`.
///
/// ```json
/// {"format": "reloc-predictions", "version": 1,
///  "predictions": [{"name": "seq1/frame00001.png",
///                   "world_from_cam": [r00, r01, r02, cx, r10, r11, r12, cy, r20, r21, r22, cz, 0, 0, 0, 1],
///                   "nn": "seq2/frame00042.png"}]}
/// ```
/// `world_from_cam` is the 4x4 camera-to-world matrix, row-major (camera centre in the last
/// column); `nn`, the nearest neighbour the pose was regressed from, is optional.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PredictionsFile {
    pub format: String,
    pub version: u32,
    pub predictions: Vec<PredictionRecord>,
}

/// One record of [`PredictionsFile`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PredictionRecord {
    pub name: String,
    /// 4x4 `world_from_cam`, row-major.
    pub world_from_cam: [f64; 16],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nn: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refine: Option<RefineNote>,
}

/// The 1-based lines on which the elements of the array under `key` of a top-level JSON object
/// start; `None` when no such array is found (a light scan: strings and nesting are followed,
/// the JSON is validated by serde).
fn json_array_element_lines(text: &str, key: &str) -> Option<Vec<usize>> {
    let mut line = 1usize;
    let mut depth = 0usize;
    let (mut in_string, mut escape) = (false, false);
    let mut string = String::new();
    let mut last_string: Option<String> = None;
    let (mut expect_array, mut in_array, mut expect_element) = (false, false, false);
    let mut out = Vec::new();
    for c in text.chars() {
        if c == '\n' {
            line += 1;
        }
        if in_string {
            if escape {
                escape = false;
                string.push(c);
            } else if c == '\\' {
                escape = true;
            } else if c == '"' {
                in_string = false;
                if depth == 1 {
                    last_string = Some(std::mem::take(&mut string));
                }
            } else {
                string.push(c);
            }
            continue;
        }
        if in_array && depth == 2 && expect_element && !c.is_whitespace() && c != ']' {
            out.push(line);
            expect_element = false;
        }
        match c {
            '"' => {
                in_string = true;
                string.clear();
            }
            ':' if depth == 1 => expect_array = last_string.as_deref() == Some(key),
            '[' | '{' => {
                if c == '[' && depth == 1 && expect_array {
                    in_array = true;
                    expect_element = true;
                }
                depth += 1;
            }
            ']' | '}' => {
                depth = depth.checked_sub(1)?;
                if in_array && depth == 1 {
                    return Some(out);
                }
            }
            ',' if depth == 1 => expect_array = false,
            ',' if in_array && depth == 2 => expect_element = true,
            _ => {}
        }
    }
    None
}

/// Parse reloc's JSON predictions ([`PredictionsFile`]). Each entry's `line` is the line on
/// which its record starts.
pub fn parse_reloc_json(text: &str, source: &str) -> Result<PoseSet, DataError> {
    let text = strip_bom(text);
    let file: PredictionsFile = serde_json::from_str(text)
        .map_err(|e| DataError::parse(source, e.line(), "json", e.to_string()))?;
    if file.format != PREDICTIONS_FORMAT {
        return Err(DataError::Invalid {
            file: source.into(),
            message: format!(
                "field `format`: `{}`, expected `{PREDICTIONS_FORMAT}`",
                file.format
            ),
        });
    }
    if file.version != PREDICTIONS_VERSION {
        return Err(DataError::Invalid {
            file: source.into(),
            message: format!(
                "field `version`: {} is not supported (this reader knows version {PREDICTIONS_VERSION})",
                file.version
            ),
        });
    }
    let lines = json_array_element_lines(text, "predictions")
        .filter(|l| l.len() == file.predictions.len())
        .unwrap_or_default();
    let mut set = PoseSet::new(source, PoseFormat::RelocJson);
    for (i, rec) in file.predictions.into_iter().enumerate() {
        let m = Matrix4::from_row_slice(&rec.world_from_cam);
        let (pose, deviation) =
            Pose::from_world_from_cam_matrix(&m).map_err(|e| DataError::Invalid {
                file: source.into(),
                message: format!(
                    "field `predictions[{i}].world_from_cam` ({}): {e}",
                    rec.name
                ),
            })?;
        if deviation > 1e-2 {
            set.warnings.push(format!(
                "{source}: predictions[{i}] ({}): rotation orthogonality error {deviation:.1e}",
                rec.name
            ));
        }
        set.entries.push(PoseEntry {
            name: rec.name,
            pose,
            nn: rec.nn,
            line: lines.get(i).copied(),
            refine: rec.refine,
        });
    }
    Ok(set)
}

fn data_rows(text: &str) -> impl Iterator<Item = Vec<&str>> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
}

/// A name and seven numbers, possibly followed by extra fields (checked by the parsers).
fn is_name_and_seven_numbers(tokens: &[&str]) -> bool {
    tokens.len() >= 8 && tokens[1..8].iter().all(|t| t.parse::<f64>().is_ok())
}

fn is_unit(v: &[f64]) -> bool {
    (v.iter().map(|x| x * x).sum::<f64>().sqrt() - 1.0).abs() < 0.01
}

/// The error for a pose file that is empty or holds only whitespace (`p.txt: the file is empty:
/// no poses to read`, `p.txt: the file is empty (only whitespace): no poses to read`).
pub fn empty_text_error(text: &str, source: &str) -> DataError {
    DataError::Invalid {
        file: source.into(),
        message: if strip_bom(text).is_empty() {
            "the file is empty: no poses to read".into()
        } else {
            "the file is empty (only whitespace): no poses to read".into()
        },
    }
}

/// Whether `text` (after a byte-order mark) is empty or only whitespace.
pub fn is_blank(text: &str) -> bool {
    strip_bom(text).trim().is_empty()
}

/// Detect the format of a text file from its content and file name (rules 2–5 of the module
/// documentation). `file_name` is the last path component, if known. Empty (or whitespace-only)
/// text is [`empty_text_error`].
pub fn detect_text_format(
    text: &str,
    file_name: Option<&str>,
    source: &str,
) -> Result<PoseFormat, DataError> {
    let text = strip_bom(text);
    if is_blank(text) {
        return Err(empty_text_error(text, source));
    }
    let trimmed = text.trim_start();
    if trimmed.starts_with('{') {
        return Ok(PoseFormat::RelocJson);
    }
    if file_name.is_some_and(|n| n.ends_with(".pose.txt")) {
        return Ok(PoseFormat::SevenScenes);
    }
    let rows: Vec<Vec<&str>> = data_rows(text).collect();
    if rows.len() == 4
        && rows
            .iter()
            .all(|r| r.len() == 4 && r.iter().all(|t| t.parse::<f64>().is_ok()))
    {
        return Ok(PoseFormat::SevenScenes);
    }
    if file_name.is_some_and(|n| n == "dataset_train.txt" || n == "dataset_test.txt") {
        return Ok(PoseFormat::Cambridge);
    }
    for r in &rows {
        if is_name_and_seven_numbers(r) {
            break;
        }
        let line = r.join(" ");
        if line.starts_with("Visual Landmark Dataset") || line.starts_with("ImageFile") {
            return Ok(PoseFormat::Cambridge);
        }
    }
    let (mut front, mut back, mut seen) = (0usize, 0usize, 0usize);
    for r in rows
        .iter()
        .filter(|r| is_name_and_seven_numbers(r))
        .take(100)
    {
        let v: Vec<f64> = r[1..8].iter().filter_map(|t| t.parse().ok()).collect();
        seen += 1;
        front += usize::from(is_unit(&v[0..4]));
        back += usize::from(is_unit(&v[3..7]));
    }
    if seen == 0 {
        return Err(DataError::Invalid {
            file: source.into(),
            message: "cannot tell the pose format: no JSON, no 4x4 matrix and no \
                      `name` + 7-number rows; pass the format explicitly"
                .into(),
        });
    }
    match front.cmp(&back) {
        std::cmp::Ordering::Greater => Ok(PoseFormat::Hloc),
        std::cmp::Ordering::Less => Ok(PoseFormat::Cambridge),
        std::cmp::Ordering::Equal => Err(DataError::Invalid {
            file: source.into(),
            message: format!(
                "cannot tell hloc (`name qw qx qy qz tx ty tz`) from Cambridge (`name X Y Z W P Q R`) rows: \
                 {front} of {seen} rows have a unit quaternion in front and {back} at the back; \
                 pass the format explicitly (hloc or cambridge)"
            ),
        }),
    }
}

/// Parse a text file of a known or detected format. `file_name` (last path component) names
/// 7-Scenes poses and helps detection; `parent` is the folder name (7-Scenes sequence).
pub fn parse_text(
    text: &str,
    source: &str,
    file_name: Option<&str>,
    parent: Option<&str>,
    format: Option<PoseFormat>,
) -> Result<PoseSet, DataError> {
    let text = strip_bom(text);
    let format = match format {
        Some(f) => f,
        None => detect_text_format(text, file_name, source)?,
    };
    match format {
        PoseFormat::Cambridge => parse_cambridge(text, source),
        PoseFormat::Hloc => parse_hloc(text, source),
        PoseFormat::SevenScenes => {
            let name = seven_scenes_name(file_name.unwrap_or("frame.pose.txt"), parent);
            parse_seven_scenes_pose(text, source, &name)
        }
        PoseFormat::RelocJson => parse_reloc_json(text, source),
        PoseFormat::Dataset => Err(DataError::Invalid {
            file: source.into(),
            message: "a dataset is a folder, not a text file".into(),
        }),
    }
}

/// Write a Cambridge list: the three original header lines, then `name X Y Z W P Q R` rows
/// (camera centre, `cam_from_world` quaternion with `W >= 0`, six decimals).
pub fn format_cambridge(entries: &[PoseEntry]) -> String {
    let mut s = String::new();
    for h in reloc_data::cambridge::HEADER {
        s.push_str(h);
        s.push('\n');
    }
    for e in entries {
        s.push_str(&reloc_data::cambridge::format_row(&e.name, &e.pose));
        s.push('\n');
    }
    s
}

/// Write hloc results: `name qw qx qy qz tx ty tz` per line, `cam_from_world`, `qw >= 0`,
/// numbers in Rust's shortest exact form.
pub fn format_hloc(entries: &[PoseEntry]) -> String {
    let mut s = String::new();
    for e in entries {
        let (q, t) = e.pose.cam_from_world();
        let w = quaternion_to_wxyz(&q);
        s.push_str(&format!(
            "{} {} {} {} {} {} {} {}\n",
            e.name, w[0], w[1], w[2], w[3], t.x, t.y, t.z
        ));
    }
    s
}

/// Write reloc's JSON predictions ([`PredictionsFile`]), pretty-printed.
pub fn format_reloc_json(entries: &[PoseEntry]) -> String {
    let file = PredictionsFile {
        format: PREDICTIONS_FORMAT.into(),
        version: PREDICTIONS_VERSION,
        predictions: entries
            .iter()
            .map(|e| PredictionRecord {
                name: e.name.clone(),
                world_from_cam: reloc_data::reloc_layout::pose_row_major(&e.pose),
                nn: e.nn.clone(),
                refine: e.refine.clone(),
            })
            .collect(),
    };
    // Serialising plain numbers and strings cannot fail.
    serde_json::to_string_pretty(&file).unwrap_or_default() + "\n"
}

/// Write entries in a text format: Cambridge, hloc or reloc JSON (`None` for the others).
pub fn format_entries(entries: &[PoseEntry], format: PoseFormat) -> Option<String> {
    match format {
        PoseFormat::Cambridge => Some(format_cambridge(entries)),
        PoseFormat::Hloc => Some(format_hloc(entries)),
        PoseFormat::RelocJson => Some(format_reloc_json(entries)),
        PoseFormat::SevenScenes | PoseFormat::Dataset => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reloc_geometry::{rotation_error_deg, translation_error_m, UnitQuaternion};

    fn sample_pose() -> Pose {
        Pose::new(
            UnitQuaternion::from_euler_angles(0.4, -0.1, 2.0),
            Vector3::new(1.5, -2.0, 0.25),
        )
    }

    fn same(a: &Pose, b: &Pose, tol: f64) -> bool {
        translation_error_m(a, b) < tol && rotation_error_deg(a, b) < tol
    }

    #[test]
    fn hloc_is_cam_from_world() {
        // Identity rotation, t = (1, 2, 3): camera centre at -t.
        let set = parse_hloc("# comment\n\nquery/a.jpg 1 0 0 0 1 2 3\n", "r.txt").unwrap();
        assert_eq!(set.entries.len(), 1);
        assert_eq!(set.entries[0].line, Some(3));
        assert!((set.entries[0].pose.centre_world - Vector3::new(-1.0, -2.0, -3.0)).norm() < 1e-12);
        // 90° about z, t = (1, 0, 0): c = -R^T t = -(Rz(-90) (1,0,0)) = (0, 1, 0).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let set = parse_hloc(&format!("b.png {h} 0 0 {h} 1 0 0\n"), "r.txt").unwrap();
        let p = &set.entries[0].pose;
        assert!(
            (p.centre_world - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12,
            "{p:?}"
        );
        assert!((p.forward_world() - Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn hloc_errors_name_line_and_field() {
        let err = parse_hloc("a 1 0 0 0 1 2 3\nb 1 0 0 0 1 x 3\n", "r.txt")
            .unwrap_err()
            .to_string();
        assert!(err.contains("r.txt:2") && err.contains("`ty`"), "{err}");
        let err = parse_hloc("a 1 0 0 0 1 2\n", "r.txt")
            .unwrap_err()
            .to_string();
        assert!(err.contains("r.txt:1") && err.contains("8 fields"), "{err}");
        let err = parse_hloc("a 0 0 0 0 1 2 3\n", "r.txt")
            .unwrap_err()
            .to_string();
        assert!(err.contains("qw qx qy qz"), "{err}");
        let set = parse_hloc("a 2 0 0 0 1 2 3\n", "r.txt").unwrap();
        assert!(set.warnings[0].contains("r.txt:1"));
    }

    #[test]
    fn writers_roundtrip() {
        let mut e = PoseEntry::new("seq1/frame00001.png", sample_pose());
        e.nn = Some("seq2/frame00007.png".into());
        let entries = vec![e, PoseEntry::new("seq1/frame00002.png", Pose::identity())];
        for format in [
            PoseFormat::Cambridge,
            PoseFormat::Hloc,
            PoseFormat::RelocJson,
        ] {
            let text = format_entries(&entries, format).unwrap();
            assert_eq!(
                detect_text_format(&text, Some("x.txt"), "x").unwrap(),
                format,
                "{text}"
            );
            let back = parse_text(&text, "x", None, None, Some(format)).unwrap();
            assert_eq!(back.entries.len(), 2, "{format}");
            for (a, b) in entries.iter().zip(&back.entries) {
                assert_eq!(a.name, b.name);
                // Cambridge writes six decimals; the others are exact.
                assert!(same(&a.pose, &b.pose, 1e-4), "{format}");
            }
            if format == PoseFormat::RelocJson {
                assert_eq!(back.entries[0].nn.as_deref(), Some("seq2/frame00007.png"));
                assert!(same(&entries[0].pose, &back.entries[0].pose, 1e-9));
            }
        }
        assert!(format_entries(&entries, PoseFormat::SevenScenes).is_none());
    }

    #[test]
    fn reloc_json_checks() {
        let err = parse_reloc_json(
            "{\"format\":\"x\",\"version\":1,\"predictions\":[]}",
            "p.json",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("p.json") && err.contains("`format`"), "{err}");
        let err = parse_reloc_json(
            "{\"format\":\"reloc-predictions\",\"version\":2,\"predictions\":[]}",
            "p.json",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("`version`"), "{err}");
        let bad = "{\"format\":\"reloc-predictions\",\"version\":1,\"predictions\":[\n\
                   {\"name\":\"a\",\"world_from_cam\":[2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}]}";
        let err = parse_reloc_json(bad, "p.json").unwrap_err().to_string();
        assert!(
            err.contains("predictions[0].world_from_cam") && err.contains("(a)"),
            "{err}"
        );
        let err = parse_reloc_json(
            "{\"format\":\"reloc-predictions\",\n\"version\":1}",
            "p.json",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("p.json:2"), "{err}");
    }

    #[test]
    fn detection_rule() {
        let real_cambridge = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n\
            seq7/frame00030.png -20.134839 -16.641770 1.735459 0.672315 0.574745 -0.296687 0.360053\n";
        assert_eq!(
            detect_text_format(real_cambridge, None, "t").unwrap(),
            PoseFormat::Cambridge
        );
        let rows = "seq7/frame00030.png -20.134839 -16.641770 1.735459 0.672315 0.574745 -0.296687 0.360053\n";
        assert_eq!(
            detect_text_format(rows, None, "t").unwrap(),
            PoseFormat::Cambridge
        );
        assert_eq!(
            detect_text_format("a 0 0 0 1 0 0 0\n", Some("dataset_test.txt"), "t").unwrap(),
            PoseFormat::Cambridge
        );
        let hloc =
            "# hloc\nseq7/frame00030.png 0.672315 0.574745 -0.296687 0.360053 -20.1 -16.6 1.7\n";
        assert_eq!(
            detect_text_format(hloc, None, "t").unwrap(),
            PoseFormat::Hloc
        );
        let pose = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
        assert_eq!(
            detect_text_format(pose, None, "t").unwrap(),
            PoseFormat::SevenScenes
        );
        assert_eq!(
            detect_text_format("x", Some("frame-000001.pose.txt"), "t").unwrap(),
            PoseFormat::SevenScenes
        );
        assert_eq!(
            detect_text_format("  {\"a\":1}", None, "t").unwrap(),
            PoseFormat::RelocJson
        );
        // (1,0,0,0) in front and (0,1,0,0) at the back: both readings have a unit quaternion.
        let err = detect_text_format("a 1 0 0 0 1 0 0\n", Some("r.txt"), "r.txt")
            .unwrap_err()
            .to_string();
        assert!(err.contains("r.txt") && err.contains("explicitly"), "{err}");
        assert!(detect_text_format("hello world\n", None, "t").is_err());
        assert_eq!("colmap".parse::<PoseFormat>().unwrap(), PoseFormat::Hloc);
        assert_eq!(
            "7scenes".parse::<PoseFormat>().unwrap(),
            PoseFormat::SevenScenes
        );
        assert!("nope".parse::<PoseFormat>().is_err());
        for f in PoseFormat::ALL {
            assert_eq!(f.as_str().parse::<PoseFormat>().unwrap(), f);
        }
    }

    /// `text` with a byte-order mark in front and CRLF line ends.
    fn bom_crlf(text: &str) -> String {
        format!("\u{feff}{}", text.replace('\n', "\r\n"))
    }

    #[test]
    fn bom_and_crlf_keep_the_first_row() {
        // Cambridge list without header: the mark sits right before the first name.
        let list =
            bom_crlf("seq1/frame00001.png 1 2 3 1 0 0 0\nseq1/frame00002.png 4 5 6 1 0 0 0\n");
        assert_eq!(
            detect_text_format(&list, None, "c.txt").unwrap(),
            PoseFormat::Cambridge
        );
        let set = parse_text(&list, "c.txt", None, None, None).unwrap();
        assert_eq!(set.format, PoseFormat::Cambridge);
        assert_eq!(set.entries.len(), 2);
        assert_eq!(set.entries[0].name, "seq1/frame00001.png");
        assert_eq!(set.entries[0].line, Some(1));
        assert_eq!(
            set.entries[0].pose.centre_world,
            Vector3::new(1.0, 2.0, 3.0)
        );
        assert!(set.warnings.is_empty(), "{:?}", set.warnings);
        let set = parse_cambridge(&list, "c.txt").unwrap();
        assert_eq!(set.entries[0].name, "seq1/frame00001.png");

        // hloc: identity rotation, t = (1, 2, 3) -> centre (-1, -2, -3).
        let hloc = bom_crlf("query/a.jpg 1 0 0 0 1 2 3\n# comment\nquery/b.jpg 1 0 0 0 0 0 0\n");
        assert_eq!(
            detect_text_format(&hloc, None, "h.txt").unwrap(),
            PoseFormat::Hloc
        );
        let set = parse_hloc(&hloc, "h.txt").unwrap();
        let names: Vec<&str> = set.entries.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, vec!["query/a.jpg", "query/b.jpg"]);
        assert_eq!(
            set.entries[0].pose.centre_world,
            Vector3::new(-1.0, -2.0, -3.0)
        );
        assert_eq!(set.entries[1].line, Some(3));
        assert!(set.warnings.is_empty(), "{:?}", set.warnings);

        // reloc JSON, pretty-printed with CRLF.
        let json = bom_crlf(&format_reloc_json(&[PoseEntry::new(
            "a.png",
            sample_pose(),
        )]));
        assert_eq!(
            detect_text_format(&json, None, "p.json").unwrap(),
            PoseFormat::RelocJson
        );
        let set = parse_text(&json, "p.json", None, None, None).unwrap();
        assert_eq!(set.entries[0].name, "a.png");
        assert!(same(&set.entries[0].pose, &sample_pose(), 1e-9));
        assert_eq!(parse_reloc_json(&json, "p.json").unwrap().entries.len(), 1);

        // 7-Scenes pose file.
        let pose = bom_crlf("1 0 0 0.5\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
        assert_eq!(
            detect_text_format(&pose, None, "t").unwrap(),
            PoseFormat::SevenScenes
        );
        let set = parse_seven_scenes_pose(&pose, "p", "frame-000000.color.png").unwrap();
        assert_eq!(set.entries[0].pose.centre_world.x, 0.5);
    }

    #[test]
    fn empty_text_says_empty() {
        for (text, want) in [
            ("", "e.txt: the file is empty: no poses to read"),
            ("\u{feff}", "e.txt: the file is empty: no poses to read"),
            (
                " \r\n\t\n",
                "e.txt: the file is empty (only whitespace): no poses to read",
            ),
        ] {
            let err = detect_text_format(text, Some("frame-000000.pose.txt"), "e.txt")
                .unwrap_err()
                .to_string();
            assert_eq!(err, want);
            let err = parse_text(text, "e.txt", None, None, None)
                .unwrap_err()
                .to_string();
            assert_eq!(err, want);
        }
    }

    #[test]
    fn extra_trailing_numeric_columns() {
        // Cambridge pseudo ground truth: the focal length as a 9th field.
        let list = "seq1/frame00001.png 1 2 3 0.672315 0.574745 -0.296687 0.360053 1670.3\n\
                    seq1/frame00002.png 4 5 6 0.672315 0.574745 -0.296687 0.360053 1670.9\n";
        assert_eq!(
            detect_text_format(list, None, "pgt.txt").unwrap(),
            PoseFormat::Cambridge
        );
        let set = parse_text(list, "pgt.txt", None, None, None).unwrap();
        assert_eq!(set.entries.len(), 2);
        assert_eq!(
            set.entries[1].pose.centre_world,
            Vector3::new(4.0, 5.0, 6.0)
        );
        assert_eq!(
            set.extra_columns,
            vec![ExtraColumns {
                extra: 1,
                rows: 2,
                first_line: 1
            }]
        );
        assert_eq!(
            set.warnings,
            vec![
                "pgt.txt: 2 rows have 1 extra numeric column after `ImageFile X Y Z W P Q R` \
                  (first on line 1); ignored"
            ]
        );
        // hloc with two more numbers on one row and none on the other.
        let hloc = "a.jpg 1 0 0 0 1 2 3 0.5 120\nb.jpg 1 0 0 0 0 0 0\n";
        assert_eq!(
            detect_text_format(hloc, None, "h.txt").unwrap(),
            PoseFormat::Hloc
        );
        let set = parse_hloc(hloc, "h.txt").unwrap();
        assert_eq!(set.entries.len(), 2);
        assert_eq!(
            set.entries[0].pose.centre_world,
            Vector3::new(-1.0, -2.0, -3.0)
        );
        assert_eq!(
            set.warnings,
            vec![
                "h.txt: 1 row has 2 extra numeric columns after `name qw qx qy qz tx ty tz` \
                  (first on line 1); ignored"
            ]
        );
        // Non-numeric trailing fields stay errors naming the line and the field.
        let err = parse_hloc("a.jpg 1 0 0 0 1 2 3\nb.jpg 1 0 0 0 1 2 3 0.5 ok\n", "h.txt")
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "h.txt:2: field `10`: `ok` is not a number: a row is `name qw qx qy qz tx ty tz`, \
             and extra trailing fields are accepted (and ignored) only when they are numbers"
        );
        let err = parse_text(
            "a.png 1 2 3 0.672315 0.574745 -0.296687 0.360053 f=1670\n",
            "c.txt",
            None,
            None,
            Some(PoseFormat::Cambridge),
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.starts_with("c.txt:1: field `9`: `f=1670` is not a number"),
            "{err}"
        );
    }

    #[test]
    fn duplicate_names_name_both_lines() {
        // `a` on lines 2 and 4 (0.5 m and 90° about z apart), `b` twice with the same pose.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let text = format!(
            "# results\na 1 0 0 0 0 0 0\nb 1 0 0 0 1 2 3\na {h} 0 0 {h} 0.5 0 0\nb 1 0 0 0 1 2 3\n"
        );
        let set = parse_hloc(&text, "r.txt").unwrap();
        let found = set.find_duplicates();
        assert_eq!(found.len(), 2);
        assert_eq!(
            (
                found[0].name.as_str(),
                found[0].first.as_str(),
                found[0].ignored.as_str()
            ),
            ("a", "r.txt:2", "r.txt:4")
        );
        assert!((found[0].translation_m - 0.5).abs() < 1e-12);
        assert!((found[0].rotation_deg - 90.0).abs() < 1e-9);
        assert!(found[0].poses_differ());
        assert!(!found[1].poses_differ());
        assert_eq!(found[1].difference(), "the poses are the same");

        let err = set
            .clone()
            .resolve_duplicates(false)
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "r.txt: duplicate image name `a` (field `name`): first at r.txt:2, again at r.txt:4; \
             the poses differ by 0.50 m and 90.0° (1 more duplicate entries follow); remove the \
             duplicates, or allow them (`--allow-duplicates`: the first is used)"
        );

        let mut allowed = set.clone();
        allowed.resolve_duplicates(true).unwrap();
        let names: Vec<&str> = allowed.entries.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, vec!["a", "b"]);
        assert_eq!(allowed.entries[0].line, Some(2), "the first is used");
        assert_eq!(allowed.duplicates, found);
        assert_eq!(
            allowed.warnings,
            vec![
                "r.txt:4: duplicate image name `a` ignored; r.txt:2 is used; the poses differ by \
                 0.50 m and 90.0°",
                "r.txt:5: duplicate image name `b` ignored; r.txt:3 is used; the poses are the same"
            ]
        );
        // No duplicates: nothing changes.
        let mut once = parse_hloc("a 1 0 0 0 0 0 0\n", "r.txt").unwrap();
        once.resolve_duplicates(false).unwrap();
        assert_eq!(once.drop_duplicates(), 0);
        assert!(once.warnings.is_empty());
    }

    #[test]
    fn reloc_json_entries_know_their_lines() {
        let text = "{\"format\": \"reloc-predictions\", \"version\": 1,\n\
                    \"note\": {\"predictions\": [1, 2]},\n\
                    \"predictions\": [\n\
                    {\"name\": \"a\", \"world_from_cam\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]},\n\
                    \n\
                    {\"name\": \"a\",\n\"nn\": \"x]\\\"{\",\n\
                     \"world_from_cam\": [1,0,0,0.25, 0,1,0,0, 0,0,1,0, 0,0,0,1]}\n]}\n";
        let set = parse_reloc_json(text, "p.json").unwrap();
        let lines: Vec<Option<usize>> = set.entries.iter().map(|e| e.line).collect();
        assert_eq!(lines, vec![Some(4), Some(6)]);
        assert_eq!(set.entries[1].nn.as_deref(), Some("x]\"{"));
        let found = set.find_duplicates();
        assert_eq!(found[0].first, "p.json:4 (predictions[0])");
        assert_eq!(found[0].ignored, "p.json:6 (predictions[1])");
        assert_eq!(
            found[0].difference(),
            "the poses differ by 0.25 m and 0.00°"
        );
        assert_eq!(
            json_array_element_lines("{\"predictions\": []}", "predictions"),
            Some(vec![])
        );
        assert_eq!(
            json_array_element_lines("{\"other\": [1]}", "predictions"),
            None
        );
        // Entries without lines (dataset folders) are named by position.
        let mut ds = PoseSet::new("scene", PoseFormat::Dataset);
        ds.entries.push(PoseEntry::new("f", Pose::identity()));
        ds.entries.push(PoseEntry::new("f", Pose::identity()));
        assert_eq!(
            ds.find_duplicates()[0].warning(),
            "scene (entry 2): duplicate image name `f` ignored; scene (entry 1) is used; the \
             poses are the same"
        );
    }

    #[test]
    fn seven_scenes_names() {
        assert_eq!(
            seven_scenes_name("frame-000012.pose.txt", Some("seq-03")),
            "seq-03/frame-000012.color.png"
        );
        assert_eq!(
            seven_scenes_name("frame-000012.pose.txt", Some("tmp")),
            "frame-000012.color.png"
        );
        let set = parse_text(
            "1 0 0 0.5\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
            "p",
            Some("frame-000012.pose.txt"),
            Some("seq-03"),
            None,
        )
        .unwrap();
        assert_eq!(set.entries[0].name, "seq-03/frame-000012.color.png");
        assert_eq!(set.entries[0].pose.centre_world.x, 0.5);
    }
}
