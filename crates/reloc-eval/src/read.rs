//! The file-system edge: read pose files and dataset folders, write prediction files.
//! Everything else in the crate works on strings and in-memory poses.
//!
//! A pose file is read once, as strict UTF-8 (`reloc_data::text::read_text_file`: a file that
//! is not UTF-8 is one [`DataError::Binary`] with the byte offset of the first invalid byte, a
//! leading byte-order mark is removed). A file that is empty or only whitespace is an error
//! saying so ([`crate::formats::empty_text_error`]), and so is a file that gives no poses.

use std::path::Path;

use reloc_data::{DataError, Split};

use crate::formats::{
    empty_text_error, format_entries, is_blank, parse_text, PoseEntry, PoseFormat, PoseSet,
};

fn read_text(path: &Path) -> Result<String, DataError> {
    reloc_data::text::read_text_file(path)
}

fn file_name(path: &Path) -> Option<String> {
    path.file_name().map(|n| n.to_string_lossy().into_owned())
}

fn parent_name(path: &Path) -> Option<String> {
    path.parent()
        .and_then(Path::file_name)
        .map(|n| n.to_string_lossy().into_owned())
}

fn is_dataset_manifest(path: &Path, text: &str) -> bool {
    if file_name(path).as_deref() == Some(reloc_data::reloc_layout::MANIFEST) {
        return true;
    }
    text.trim_start().starts_with('{')
        && serde_json::from_str::<serde_json::Value>(text)
            .ok()
            .and_then(|v| v.get("format").and_then(|f| f.as_str()).map(str::to_string))
            .as_deref()
            == Some(reloc_data::reloc_layout::FORMAT)
}

/// Detect the format of a path (rule 1 of [`crate::formats`], then the content rules of
/// [`crate::formats::detect_text_format`]). An empty file is an error saying so.
pub fn detect_path_format(path: &Path) -> Result<PoseFormat, DataError> {
    if path.is_dir() {
        return Ok(PoseFormat::Dataset);
    }
    let text = read_text(path)?;
    detect_file_format(path, &text)
}

/// [`detect_path_format`] of a file whose text has been read.
fn detect_file_format(path: &Path, text: &str) -> Result<PoseFormat, DataError> {
    let source = path.display().to_string();
    if is_blank(text) {
        return Err(empty_text_error(text, &source));
    }
    if is_dataset_manifest(path, text) {
        return Ok(PoseFormat::Dataset);
    }
    crate::formats::detect_text_format(text, file_name(path).as_deref(), &source)
}

/// The error for a pose file that parsed but gave no poses.
fn no_poses_error(set: &PoseSet) -> DataError {
    let message = match (set.warnings.first(), set.format) {
        (Some(w), _) => format!(
            "no poses left ({} format): {} warning(s), the first: {w}",
            set.format,
            set.warnings.len()
        ),
        (None, PoseFormat::RelocJson) => "no poses: `predictions` is empty".to_string(),
        (None, f) => format!("no poses ({f} format): only comments, header or blank lines"),
    };
    DataError::Invalid {
        file: set.source.clone(),
        message,
    }
}

/// Options of [`read_poses_with`].
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Accept duplicate image names: the first occurrence is used, the later ones are dropped
    /// with a warning each ([`PoseSet::drop_duplicates`]). Default `false`: a duplicate name is
    /// an error naming both lines ([`PoseSet::resolve_duplicates`]).
    pub allow_duplicates: bool,
}

/// Read the poses of a file or dataset folder with default [`ReadOptions`] (duplicate names
/// are an error); see [`read_poses_with`].
pub fn read_poses(
    path: &Path,
    format: Option<PoseFormat>,
    split: Option<Split>,
) -> Result<PoseSet, DataError> {
    read_poses_with(path, format, split, &ReadOptions::default())
}

/// Read the poses of a file or dataset folder.
///
/// `format`: `None` detects it ([`crate::formats`] documents the rule). `split` applies to
/// dataset folders only: `Some(split)` keeps that split, `None` keeps every frame; a split with
/// no frames in a non-empty dataset is an error (a 7-Scenes folder without
/// `TrainSplit.txt`/`TestSplit.txt` has only training frames). Files always give all entries.
///
/// Errors besides those of the parsers: a file that is not UTF-8 (the byte offset), an empty or
/// whitespace-only file ("is empty"), a file that gives no poses, and a duplicate image name
/// unless `options.allow_duplicates`.
pub fn read_poses_with(
    path: &Path,
    format: Option<PoseFormat>,
    split: Option<Split>,
    options: &ReadOptions,
) -> Result<PoseSet, DataError> {
    let mut set = if path.is_dir() {
        match format {
            None | Some(PoseFormat::Dataset | PoseFormat::SevenScenes | PoseFormat::Cambridge) => {
                read_dataset(path, split)?
            }
            Some(other) => {
                return Err(DataError::Layout {
                    path: path.to_path_buf(),
                    message: format!("is a folder; format `{other}` is a file format"),
                })
            }
        }
    } else {
        read_file(path, format, split)?
    };
    set.resolve_duplicates(options.allow_duplicates)?;
    Ok(set)
}

/// [`read_poses`] of a file: read once, checked, detected, parsed.
fn read_file(
    path: &Path,
    format: Option<PoseFormat>,
    split: Option<Split>,
) -> Result<PoseSet, DataError> {
    let source = path.display().to_string();
    let text = read_text(path)?;
    if is_blank(&text) {
        return Err(empty_text_error(&text, &source));
    }
    let format = match format {
        Some(f) => f,
        None => detect_file_format(path, &text)?,
    };
    if format == PoseFormat::Dataset {
        if is_dataset_manifest(path, &text) {
            let dir = path.parent().unwrap_or(Path::new("."));
            let dir = if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            };
            return read_dataset(dir, split);
        }
        return Err(DataError::Layout {
            path: path.to_path_buf(),
            message: "is a file; a dataset is a folder (or its dataset.json)".into(),
        });
    }
    let set = parse_text(
        &text,
        &source,
        file_name(path).as_deref(),
        parent_name(path).as_deref(),
        Some(format),
    )?;
    if set.entries.is_empty() {
        return Err(no_poses_error(&set));
    }
    Ok(set)
}

/// Read a dataset folder with `reloc_data::open` and keep one split (or all frames). Duplicate
/// names are kept here ([`read_poses_with`] checks them).
pub fn read_dataset(dir: &Path, split: Option<Split>) -> Result<PoseSet, DataError> {
    let scene = reloc_data::open(dir)?;
    let mut set = PoseSet::new(dir.display().to_string(), PoseFormat::Dataset);
    set.warnings = scene.report.warnings.clone();
    set.scene_name = Some(scene.name.clone());
    let total = scene.frames.len();
    set.entries = scene
        .frames
        .into_iter()
        .filter(|f| split.is_none_or(|s| f.split == s))
        .map(|f| PoseEntry::new(f.name, f.pose))
        .collect();
    if let Some(s) = split {
        if set.entries.is_empty() && total > 0 {
            return Err(DataError::Layout {
                path: dir.to_path_buf(),
                message: format!(
                    "has no {} frames ({total} frames in other splits); choose another split, or all frames (`reloc eval --split all`)",
                    s.as_str()
                ),
            });
        }
    }
    Ok(set)
}

/// Write entries as Cambridge, hloc or reloc JSON (chosen by `format`).
pub fn write_poses(
    path: &Path,
    format: PoseFormat,
    entries: &[PoseEntry],
) -> Result<(), DataError> {
    let text = format_entries(entries, format).ok_or_else(|| DataError::Invalid {
        file: path.display().to_string(),
        message: format!("format `{format}` has no writer (cambridge, hloc, reloc-json have)"),
    })?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    std::fs::write(path, text).map_err(|e| DataError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use reloc_geometry::Pose;

    fn pose_text(x: f64) -> String {
        reloc_data::sevenscenes::format_pose(&Pose::new(
            reloc_geometry::UnitQuaternion::identity(),
            reloc_geometry::Vector3::new(x, 0.0, 0.0),
        ))
    }

    fn seven_scenes(dir: &Path, splits: bool) {
        for (seq, x) in [("seq-01", 1.0), ("seq-02", 2.0)] {
            std::fs::create_dir_all(dir.join(seq)).unwrap();
            std::fs::write(dir.join(seq).join("frame-000000.pose.txt"), pose_text(x)).unwrap();
        }
        if splits {
            std::fs::write(dir.join("TrainSplit.txt"), "sequence1\r\n").unwrap();
            std::fs::write(dir.join("TestSplit.txt"), "sequence2\r\n").unwrap();
        }
    }

    #[test]
    fn seven_scenes_folder_splits_and_single_file() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("chess");
        seven_scenes(&dir, true);
        assert_eq!(detect_path_format(&dir).unwrap(), PoseFormat::Dataset);
        let test = read_poses(&dir, None, Some(Split::Test)).unwrap();
        assert_eq!(test.entries.len(), 1);
        assert_eq!(test.entries[0].name, "seq-02/frame-000000.color.png");
        assert_eq!(test.scene_name.as_deref(), Some("chess"));
        assert_eq!(read_poses(&dir, None, None).unwrap().entries.len(), 2);
        let file = dir.join("seq-02/frame-000000.pose.txt");
        assert_eq!(detect_path_format(&file).unwrap(), PoseFormat::SevenScenes);
        let one = read_poses(&file, None, Some(Split::Test)).unwrap();
        assert_eq!(one.entries[0].name, "seq-02/frame-000000.color.png");
        assert_eq!(one.entries[0].pose.centre_world.x, 2.0);

        let bare = tmp.path().join("bare");
        seven_scenes(&bare, false);
        let err = read_poses(&bare, None, Some(Split::Test))
            .unwrap_err()
            .to_string();
        assert!(err.contains("no test frames"), "{err}");
        assert_eq!(
            read_poses(&bare, Some(PoseFormat::SevenScenes), None)
                .unwrap()
                .entries
                .len(),
            2
        );
    }

    #[test]
    fn empty_binary_and_poseless_files() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("p.txt");
        let show = p.display().to_string();
        for (bytes, want) in [
            (&b""[..], "the file is empty: no poses to read"),
            (
                &b"\xef\xbb\xbf \r\n\r\n"[..],
                "the file is empty (only whitespace): no poses to read",
            ),
        ] {
            std::fs::write(&p, bytes).unwrap();
            for format in [None, Some(PoseFormat::Hloc), Some(PoseFormat::Cambridge)] {
                let err = read_poses(&p, format, None).unwrap_err().to_string();
                assert_eq!(err, format!("{show}: {want}"), "{format:?}");
            }
            let err = detect_path_format(&p).unwrap_err().to_string();
            assert_eq!(err, format!("{show}: {want}"));
        }
        // An empty `dataset.json` is empty too, not a JSON error.
        let manifest = tmp.path().join("dataset.json");
        std::fs::write(&manifest, "").unwrap();
        let err = read_poses(&manifest, None, Some(Split::Test))
            .unwrap_err()
            .to_string();
        assert!(
            err.ends_with("the file is empty: no poses to read"),
            "{err}"
        );

        // Not UTF-8: one error with the byte offset of the first invalid byte.
        std::fs::write(&p, b"a.png 1 0 0 0 1 2 3\n\x89PNG\r\n").unwrap();
        let err = read_poses(&p, None, None).unwrap_err();
        assert!(
            matches!(err, DataError::Binary { offset: 20, .. }),
            "{err:?}"
        );
        assert_eq!(
            err.to_string(),
            format!(
                "{show}: byte offset 20: field `text`: byte 0x89 is not valid UTF-8: not a \
                 text file (binary?)"
            )
        );
        assert_eq!(
            detect_path_format(&p).unwrap_err().to_string(),
            err.to_string()
        );

        // Text that gives no poses.
        std::fs::write(&p, "# hloc results\n# none\n").unwrap();
        let err = read_poses(&p, Some(PoseFormat::Hloc), None)
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            format!("{show}: no poses (hloc format): only comments, header or blank lines")
        );
        let json = tmp.path().join("p.json");
        std::fs::write(
            &json,
            r#"{"format":"reloc-predictions","version":1,"predictions":[]}"#,
        )
        .unwrap();
        let err = read_poses(&json, None, None).unwrap_err().to_string();
        assert_eq!(
            err,
            format!("{}: no poses: `predictions` is empty", json.display())
        );
    }

    #[test]
    fn duplicates_are_an_error_unless_allowed() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("dataset_test.txt");
        std::fs::write(
            &p,
            "seq1/a.png 0 0 0 1 0 0 0\nseq1/b.png 1 0 0 1 0 0 0\nseq1/a.png 0 0 0.1 1 0 0 0\n",
        )
        .unwrap();
        let show = p.display().to_string();
        let err = read_poses(&p, None, None).unwrap_err().to_string();
        assert_eq!(
            err,
            format!(
                "{show}: duplicate image name `seq1/a.png` (field `name`): first at {show}:1, \
                 again at {show}:3; the poses differ by 0.10 m and 0.00°; remove the \
                 duplicates, or allow them (`--allow-duplicates`: the first is used)"
            )
        );
        let allow = ReadOptions {
            allow_duplicates: true,
        };
        let set = read_poses_with(&p, None, None, &allow).unwrap();
        assert_eq!(set.entries.len(), 2);
        assert_eq!(set.entries[0].pose.centre_world.z, 0.0, "the first is used");
        assert_eq!(set.duplicates.len(), 1);
        assert_eq!(
            set.warnings,
            vec![format!(
                "{show}:3: duplicate image name `seq1/a.png` ignored; {show}:1 is used; the \
                 poses differ by 0.10 m and 0.00°"
            )]
        );
        // The same list as a Cambridge dataset folder (ground truth): entries have no lines.
        let dir = tmp.path();
        let err = read_poses(dir, None, Some(Split::Test))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("first at ")
                && err.contains("(entry 1), again at ")
                && err.contains("(entry 3)"),
            "{err}"
        );
        let set = read_poses_with(dir, None, Some(Split::Test), &allow).unwrap();
        assert_eq!(set.entries.len(), 2);
    }

    #[test]
    fn bom_crlf_files_and_dataset_json() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("results.txt");
        std::fs::write(
            &p,
            "\u{feff}q/a.jpg 1 0 0 0 1 2 3\r\nq/b.jpg 1 0 0 0 0 0 0\r\n",
        )
        .unwrap();
        let set = read_poses(&p, None, None).unwrap();
        assert_eq!(set.format, PoseFormat::Hloc);
        assert_eq!(set.entries[0].name, "q/a.jpg");
        assert_eq!(set.entries.len(), 2);
        // A reloc dataset's manifest saved with a byte-order mark and CRLF, as ground truth.
        let dir = tmp.path().join("ds");
        let mut m = reloc_data::reloc_layout::Manifest::new("bom", 0.001);
        m.cameras
            .push(reloc_geometry::PinholeCamera::new(32, 24, 30.0, 30.0, 15.5, 11.5).unwrap());
        m.frames.push(reloc_data::reloc_layout::FrameRecord {
            name: "a".into(),
            image: "images/a.png".into(),
            depth: None,
            camera: 0,
            split: Split::Test,
            sequence: None,
            world_from_cam: reloc_data::reloc_layout::pose_row_major(&Pose::identity()),
            depth_invalid: None,
            depth_registration: None,
        });
        reloc_data::reloc_layout::write_manifest(&dir, &m).unwrap();
        let manifest = dir.join("dataset.json");
        let text = std::fs::read_to_string(&manifest).unwrap();
        std::fs::write(&manifest, format!("\u{feff}{}", text.replace('\n', "\r\n"))).unwrap();
        assert_eq!(detect_path_format(&manifest).unwrap(), PoseFormat::Dataset);
        let set = read_poses(&manifest, None, Some(Split::Test)).unwrap();
        assert_eq!(set.format, PoseFormat::Dataset);
        assert_eq!(set.entries[0].name, "a");
        assert_eq!(set.scene_name.as_deref(), Some("bom"));
    }

    #[test]
    fn write_and_read_each_format() {
        let tmp = tempfile::tempdir().unwrap();
        let entries = vec![PoseEntry::new(
            "seq1/frame00001.png",
            Pose::new(
                reloc_geometry::UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
                reloc_geometry::Vector3::new(3.0, 1.0, -2.0),
            ),
        )];
        for (file, format) in [
            ("a/dataset_test.txt", PoseFormat::Cambridge),
            ("b/results.txt", PoseFormat::Hloc),
            ("c/predictions.json", PoseFormat::RelocJson),
        ] {
            let path = tmp.path().join(file);
            write_poses(&path, format, &entries).unwrap();
            assert_eq!(detect_path_format(&path).unwrap(), format);
            let back = read_poses(&path, None, None).unwrap();
            assert_eq!(back.format, format);
            assert_eq!(back.entries[0].name, "seq1/frame00001.png");
        }
        // A Cambridge folder is a dataset; its test split is the test list.
        let cam = tmp.path().join("a");
        let set = read_poses(&cam, None, Some(Split::Test)).unwrap();
        assert_eq!((set.format, set.entries.len()), (PoseFormat::Dataset, 1));
        assert!(write_poses(&tmp.path().join("x"), PoseFormat::Dataset, &entries).is_err());
        let err = read_poses(&tmp.path().join("missing.txt"), None, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("missing.txt"), "{err}");
    }
}
