//! Microsoft 7-Scenes: `<scene>/seq-NN/frame-NNNNNN.{color.png|color.jpg, depth.png, pose.txt}`.
//!
//! * `pose.txt`: 4x4 camera-to-world (`world_from_cam`), tab or space separated. Real files are
//!   slightly non-orthonormal; the rotation is projected onto SO(3) (see
//!   [`Pose::from_world_from_cam_matrix`]).
//! * `depth.png`: uint16 millimetres, `0` and `65535` invalid. The depth camera is **not
//!   registered** to the colour camera (a few pixels of parallax, and a different focal length);
//!   frames carry `registered: false` unless [`SevenScenesOptions::register_depth`] is set
//!   ([`SevenScenesOptions::kinect`], `reloc --seven-scenes kinect`), which re-projects the depth
//!   into the colour camera on loading.
//! * `TrainSplit.txt` / `TestSplit.txt`: lines `sequenceN` (CRLF in the originals).
//! * Intrinsics: not in the files (some copies ship `camera-intrinsics.txt`, which is read when
//!   present). The dataset's published calibration is f = 585, c = (320, 240) at 640x480
//!   ([`SevenScenesIntrinsics::Dataset585`], the default); many works use f = 525 for the RGB
//!   camera ([`SevenScenesIntrinsics::Rgb525`]).

use std::path::{Path, PathBuf};

use reloc_geometry::{Matrix4, PinholeCamera, Pose};
use serde::{Deserialize, Serialize};

use crate::text::{parse_f64, read_text, strip_bom};
use crate::{DataError, DepthSource, Frame, LoadReport, Scene, Split};

/// Named intrinsics for 7-Scenes colour images (640x480).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SevenScenesIntrinsics {
    /// f = 585 px, c = (320, 240): the dataset's calibration (default).
    #[default]
    Dataset585,
    /// f = 525 px, c = (320, 240): the value many RGB-only works use.
    Rgb525,
    /// Explicit intrinsics.
    Custom(PinholeCamera),
}

impl SevenScenesIntrinsics {
    pub fn camera(&self) -> PinholeCamera {
        let f = |f: f64| PinholeCamera {
            width: 640,
            height: 480,
            fx: f,
            fy: f,
            cx: 320.0,
            cy: 240.0,
        };
        match self {
            Self::Dataset585 => f(585.0),
            Self::Rgb525 => f(525.0),
            Self::Custom(c) => *c,
        }
    }
}

/// Settings of the 7-Scenes reader.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SevenScenesOptions {
    /// Intrinsics; a `camera-intrinsics.txt` beside the sequences overrides only when this is the
    /// default and `prefer_intrinsics_file` is true.
    pub intrinsics: SevenScenesIntrinsics,
    /// Read `camera-intrinsics.txt` when present.
    #[serde(default = "yes")]
    pub prefer_intrinsics_file: bool,
    /// Folder holding `TrainSplit.txt`/`TestSplit.txt` when they are not in the scene folder.
    pub splits_dir: Option<PathBuf>,
    /// Register the raw depth to the colour camera on loading (its `colour_camera` is replaced
    /// by the resolved colour intrinsics). `None` (default): the depth is used as if the colour
    /// camera had taken it, the consequence being a few pixels of parallax and a focal-length
    /// mismatch; [`SevenScenesOptions::kinect`] measures what that costs.
    #[serde(default)]
    pub register_depth: Option<crate::DepthRegistration>,
    /// A frame whose pose file cannot be read (not text, a number that is not finite, a
    /// degenerate rotation) is left out and listed in `LoadReport::bad` instead of stopping the
    /// reader (`--skip-bad`).
    #[serde(default)]
    pub skip_bad: bool,
}

impl SevenScenesOptions {
    /// The Kinect calibration: colour f = 525 px and the depth registered into the colour
    /// camera ([`crate::DepthRegistration::kinect_7scenes`]); ignores `camera-intrinsics.txt`
    /// (which in the common copies holds the depth camera's f = 585).
    pub fn kinect() -> Self {
        Self {
            intrinsics: SevenScenesIntrinsics::Rgb525,
            prefer_intrinsics_file: false,
            splits_dir: None,
            register_depth: Some(crate::DepthRegistration::kinect_7scenes()),
            skip_bad: false,
        }
    }
}

fn yes() -> bool {
    true
}

impl Default for SevenScenesOptions {
    fn default() -> Self {
        Self {
            intrinsics: SevenScenesIntrinsics::default(),
            prefer_intrinsics_file: true,
            splits_dir: None,
            register_depth: None,
            skip_bad: false,
        }
    }
}

/// Parse a 4x4 camera-to-world pose file. Returns the pose and the orthogonality error of the
/// rotation block.
pub fn parse_pose(text: &str, source: &str) -> Result<(Pose, f64), DataError> {
    let text = strip_bom(text);
    let mut m = Matrix4::zeros();
    let mut row = 0usize;
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        if row >= 4 {
            return Err(DataError::parse(
                source,
                line_no,
                "pose",
                "more than 4 rows",
            ));
        }
        let tokens: Vec<&str> = line.split_whitespace().collect();
        if tokens.len() != 4 {
            return Err(DataError::parse(
                source,
                line_no,
                format!("row {}", row + 1),
                format!("expected 4 numbers, found {}", tokens.len()),
            ));
        }
        for (c, t) in tokens.iter().enumerate() {
            m[(row, c)] = parse_f64(source, line_no, &format!("m{}{}", row + 1, c + 1), Some(t))?;
        }
        row += 1;
    }
    if row != 4 {
        return Err(DataError::parse(
            source,
            row + 1,
            "pose",
            format!("expected 4 rows, found {row}"),
        ));
    }
    Pose::from_world_from_cam_matrix(&m)
        .map_err(|e| DataError::parse(source, 1, "pose", e.to_string()))
}

/// Format a pose as a 7-Scenes `pose.txt` (camera-to-world, space separated).
pub fn format_pose(pose: &Pose) -> String {
    let m = pose.world_from_cam_matrix();
    let mut s = String::new();
    for r in 0..4 {
        let row: Vec<String> = (0..4).map(|c| format!("{:.9e}", m[(r, c)])).collect();
        s.push_str(&row.join(" "));
        s.push('\n');
    }
    s
}

/// Parse a split file: lines `sequenceN` (CRLF tolerated). Returns the sequence numbers.
pub fn parse_split(text: &str, source: &str) -> Result<Vec<u32>, DataError> {
    let text = strip_bom(text);
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() {
            continue;
        }
        let n = t
            .strip_prefix("sequence")
            .and_then(|n| n.parse::<u32>().ok())
            .ok_or_else(|| {
                DataError::parse(
                    source,
                    i + 1,
                    "sequence",
                    format!("expected `sequenceN`, found `{t}`"),
                )
            })?;
        out.push(n);
    }
    Ok(out)
}

/// Parse `camera-intrinsics.txt`: a 3x3 matrix `K`.
pub fn parse_intrinsics(
    text: &str,
    source: &str,
    width: u32,
    height: u32,
) -> Result<PinholeCamera, DataError> {
    let nums: Vec<&str> = strip_bom(text).split_whitespace().collect();
    if nums.len() != 9 {
        return Err(DataError::parse(
            source,
            1,
            "K",
            format!("expected 9 numbers, found {}", nums.len()),
        ));
    }
    let v = |i: usize, name: &str| parse_f64(source, 1 + i / 3, name, Some(nums[i]));
    PinholeCamera::new(
        width,
        height,
        v(0, "fx")?,
        v(4, "fy")?,
        v(2, "cx")?,
        v(5, "cy")?,
    )
    .map_err(|e| DataError::parse(source, 1, "K", e.to_string()))
}

/// Whether `dir` looks like a 7-Scenes scene (has `seq-*` folders with `frame-*.pose.txt`).
pub fn looks_like_scene(dir: &Path) -> bool {
    sequence_dirs(dir).map(|v| !v.is_empty()).unwrap_or(false)
}

fn sequence_dirs(dir: &Path) -> Result<Vec<(u32, PathBuf)>, DataError> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))? {
        let entry = entry.map_err(|e| DataError::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(n) = name
            .strip_prefix("seq-")
            .and_then(|n| n.parse::<u32>().ok())
        {
            if entry.path().is_dir() {
                out.push((n, entry.path()));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The size of the first `frame-*.color.{png,jpg}` of the first sequence (header only).
fn first_colour_size(dir: &Path) -> Option<(u32, u32)> {
    let (_, seq) = sequence_dirs(dir).ok()?.into_iter().next()?;
    let mut names: Vec<PathBuf> = std::fs::read_dir(&seq)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name().map(|n| n.to_string_lossy()).is_some_and(|n| {
                n.starts_with("frame-") && (n.ends_with(".color.png") || n.ends_with(".color.jpg"))
            })
        })
        .collect();
    names.sort();
    image::image_dimensions(names.first()?).ok()
}

/// Open a 7-Scenes scene folder.
pub fn open_scene(dir: &Path, options: &SevenScenesOptions) -> Result<Scene, DataError> {
    let mut report = LoadReport::default();
    let mut camera = options.intrinsics.camera();
    let intr_path = dir.join("camera-intrinsics.txt");
    if options.prefer_intrinsics_file
        && options.intrinsics == SevenScenesIntrinsics::default()
        && intr_path.is_file()
    {
        // The file's intrinsics are in pixels of the stored images: their size is that of the
        // first colour image (640x480 in 7-Scenes; a copy written at another size says so).
        let (width, height) = first_colour_size(dir).unwrap_or((640, 480));
        camera = parse_intrinsics(
            &read_text(&intr_path)?,
            &intr_path.display().to_string(),
            width,
            height,
        )?;
    }
    let registration = options.register_depth.map(|r| crate::DepthRegistration {
        colour_camera: camera,
        ..r
    });
    // Splits: in the scene folder, else in `splits_dir`.
    let mut split_of = std::collections::HashMap::new();
    let split_dir = [Some(dir.to_path_buf()), options.splits_dir.clone()]
        .into_iter()
        .flatten()
        .find(|d| d.join("TrainSplit.txt").is_file() || d.join("TestSplit.txt").is_file());
    match &split_dir {
        Some(d) => {
            for (file, split) in [
                ("TrainSplit.txt", Split::Train),
                ("TestSplit.txt", Split::Test),
            ] {
                let p = d.join(file);
                if p.is_file() {
                    for n in parse_split(&read_text(&p)?, &p.display().to_string())? {
                        split_of.insert(n, split);
                    }
                }
            }
        }
        None => report.warnings.push(format!(
            "{}: no TrainSplit.txt/TestSplit.txt; all sequences treated as training",
            dir.display()
        )),
    }
    let mut frames = Vec::new();
    for (seq, seq_dir) in sequence_dirs(dir)? {
        let split = match split_of.get(&seq) {
            Some(s) => *s,
            None => {
                if split_dir.is_some() {
                    report.warnings.push(format!(
                        "{}: sequence {seq} is in neither split file; treated as training",
                        seq_dir.display()
                    ));
                }
                Split::Train
            }
        };
        let mut poses: Vec<String> = std::fs::read_dir(&seq_dir)
            .map_err(|e| DataError::io(&seq_dir, e))?
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("frame-") && n.ends_with(".pose.txt"))
            .collect();
        poses.sort();
        let seq_name = seq_dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        for pose_file in poses {
            let stem = pose_file.trim_end_matches(".pose.txt");
            let pose_path = seq_dir.join(&pose_file);
            // A pose file that is not text (`DataError::Binary`) is a bad file like a corrupt one;
            // other read errors (permissions, I/O) stop the scene.
            let parsed = match read_text(&pose_path) {
                Ok(text) => parse_pose(&text, &pose_path.display().to_string()),
                Err(e @ DataError::Binary { .. }) => Err(e),
                Err(e) => return Err(e),
            };
            let (pose, dev) = match parsed {
                Ok(p) => p,
                Err(e) if options.skip_bad => {
                    report.bad.push(crate::Skipped::new(
                        pose_path.display().to_string(),
                        Some(&format!("{seq_name}/{stem}")),
                        &e,
                    ));
                    continue;
                }
                Err(e) => return Err(e),
            };
            if dev > 1e-2 {
                report.warnings.push(format!(
                    "{}: rotation orthogonality error {dev:.1e}",
                    pose_path.display()
                ));
            }
            let image_path = ["color.png", "color.jpg"]
                .iter()
                .map(|ext| seq_dir.join(format!("{stem}.{ext}")))
                .find(|p| p.is_file())
                .unwrap_or_else(|| seq_dir.join(format!("{stem}.color.png")));
            let depth_path = seq_dir.join(format!("{stem}.depth.png"));
            let ext = image_path
                .extension()
                .map(|e| e.to_string_lossy().into_owned())
                .unwrap_or_default();
            frames.push(Frame {
                name: format!("{seq_name}/{stem}.color.{ext}"),
                image_path,
                pose,
                camera,
                depth: depth_path.is_file().then(|| DepthSource::Png16 {
                    path: depth_path,
                    scale_m: 0.001,
                    invalid: vec![0, 65535],
                    registered: registration.is_some(),
                    registration: registration.map(Box::new),
                }),
                split,
                sequence: Some(seq_name.clone()),
            });
        }
    }
    if frames.is_empty() {
        return Err(DataError::Layout {
            path: dir.to_path_buf(),
            message: "no seq-NN/frame-NNNNNN.pose.txt files".into(),
        });
    }
    Ok(Scene {
        name: dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "7scenes".into()),
        root: dir.to_path_buf(),
        frames,
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_tab_and_space_separated() {
        let text = "1\t0\t0\t1.5\n0\t1\t0\t-2\n0 0 1 3\n0 0 0 1\n";
        let (pose, dev) = parse_pose(text, "p.txt").unwrap();
        assert!(dev < 1e-12);
        assert_eq!(pose.centre_world, nalgebra::Vector3::new(1.5, -2.0, 3.0));
        let (back, _) = parse_pose(&format_pose(&pose), "q").unwrap();
        assert!((back.centre_world - pose.centre_world).norm() < 1e-9);
    }

    #[test]
    fn bad_pose_names_line_and_field() {
        let err = parse_pose("1 0 0 0\n0 1 0 0\n0 0 1 zz\n0 0 0 1\n", "p.txt")
            .unwrap_err()
            .to_string();
        assert!(err.contains("p.txt:3") && err.contains("m34"), "{err}");
        let err = parse_pose("1 0 0 0\n0 1 0 0\n", "p.txt")
            .unwrap_err()
            .to_string();
        assert!(err.contains("4 rows"), "{err}");
        let err = parse_pose("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "p.txt")
            .unwrap_err()
            .to_string();
        assert!(err.contains("orthogonality"), "{err}");
    }

    #[test]
    fn a_bad_pose_file_stops_the_scene_unless_bad_frames_are_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let seq = dir.path().join("seq-01");
        std::fs::create_dir_all(&seq).unwrap();
        let good = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
        std::fs::write(seq.join("frame-000000.pose.txt"), good).unwrap();
        std::fs::write(
            seq.join("frame-000001.pose.txt"),
            "1 0 0 nan\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
        )
        .unwrap();
        std::fs::write(seq.join("frame-000002.pose.txt"), good).unwrap();
        let err = open_scene(dir.path(), &SevenScenesOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("frame-000001.pose.txt") && err.contains("not finite"),
            "{err}"
        );
        let options = SevenScenesOptions {
            skip_bad: true,
            ..SevenScenesOptions::default()
        };
        let scene = open_scene(dir.path(), &options).unwrap();
        assert_eq!(scene.frames.len(), 2);
        assert_eq!(scene.report.bad.len(), 1);
        assert!(scene.report.bad[0].file.ends_with("frame-000001.pose.txt"));
        assert_eq!(
            scene.report.bad[0].frame.as_deref(),
            Some("seq-01/frame-000001")
        );
    }

    #[test]
    fn split_with_crlf() {
        assert_eq!(
            parse_split("sequence3\r\nsequence14\r\n", "s").unwrap(),
            vec![3, 14]
        );
        assert!(parse_split("seq3\r\n", "s")
            .unwrap_err()
            .to_string()
            .contains("s:1"));
    }

    #[test]
    fn intrinsics_file() {
        let c = parse_intrinsics("585 0 320\n0 585 240\n0 0 1\n", "k", 640, 480).unwrap();
        assert_eq!((c.fx, c.cy), (585.0, 240.0));
        assert_eq!(SevenScenesIntrinsics::Rgb525.camera().fx, 525.0);
        // The default reads `camera-intrinsics.txt` when present (as deserialised configs do).
        assert!(SevenScenesOptions::default().prefer_intrinsics_file);
    }
}
