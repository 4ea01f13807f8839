//! Cambridge Landmarks pose lists (`dataset_train.txt`, `dataset_test.txt`).
//!
//! Rows are `ImageFile X Y Z W P Q R`: `X Y Z` is the **camera centre** in world coordinates and
//! `W P Q R` the **world-to-camera** (`cam_from_world`) rotation quaternion, w-first — the same
//! convention as the NVM file the lists were exported from (the NVM reader's
//! `NvmCamera::pose` uses it too, and the integration test `cambridge_matches_nvm_convention`
//! checks that a list row and an NVM camera give the same [`Pose`]).
//!
//! Header lines are recognised by content: a line is a data row when it has an image name and
//! seven numbers; lines before the first data row that are not rows are header text. Real
//! quirks handled (see `shared/data/README.md`): corrupt poses (coordinates beyond
//! [`CambridgeOptions::max_abs_coordinate_m`], e.g. GreatCourt line 1470) are excluded with a
//! warning naming the line; non-unit quaternions (Street, up to |q| ≈ 2) are normalised and
//! counted; image names are kept verbatim (`img_east/image_east_0001.png` in Street).

use std::io::Write;
use std::path::Path;

use reloc_geometry::{quaternion_to_wxyz, unit_quaternion_wxyz, PinholeCamera, Pose};
use serde::{Deserialize, Serialize};

use crate::text::{check_extra_fields, parse_f64, read_text, strip_bom, ExtraColumns};
use crate::{DataError, Frame, LoadReport, Scene, Skipped, Split};

/// Quaternions whose norm differs from 1 by more than this are counted (and warned about) as
/// non-unit. Every quaternion is normalised; smaller deviations (up to ~2e-3 in the real files)
/// are rounding of the 6-digit values and are normalised silently.
pub const NON_UNIT_TOLERANCE: f64 = 1e-2;

/// The three header lines of the original files.
pub const HEADER: [&str; 3] = [
    "Visual Landmark Dataset V1",
    "ImageFile, Camera Position [X Y Z W P Q R]",
    "",
];

/// Settings of the Cambridge reader.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CambridgeOptions {
    /// Rows with any camera-centre coordinate beyond this magnitude (metres) are corrupt and
    /// excluded. No Cambridge scene spans more than a kilometre; default 1e5 m.
    pub max_abs_coordinate_m: f64,
    /// Intrinsics used when no `reconstruction.nvm` gives per-image focal lengths: the original
    /// 1920x1080 frames with a focal length of 1670 px (typical of the scenes' NVM files) and the
    /// principal point at the image centre.
    pub default_camera: PinholeCamera,
    /// Rows that cannot be read (a number that is not one or not finite, a bad quaternion) are
    /// left out and listed in `LoadReport::bad` instead of stopping the reader (`--skip-bad`).
    #[serde(default)]
    pub skip_bad: bool,
}

impl Default for CambridgeOptions {
    fn default() -> Self {
        Self {
            max_abs_coordinate_m: 1e5,
            default_camera: PinholeCamera {
                width: 1920,
                height: 1080,
                fx: 1670.0,
                fy: 1670.0,
                cx: 959.5,
                cy: 539.5,
            },
            skip_bad: false,
        }
    }
}

/// One row of a pose list.
#[derive(Clone, Debug, PartialEq)]
pub struct CambridgeEntry {
    pub name: String,
    /// 1-based line number in the file.
    pub line: usize,
    pub pose: Pose,
    /// Norm of the quaternion as written (1 for clean rows).
    pub input_quaternion_norm: f64,
}

/// A parsed pose list.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct CambridgeList {
    pub entries: Vec<CambridgeEntry>,
    pub report: LoadReport,
    /// Rows with extra trailing numeric fields (ignored; each tally is also a warning in
    /// `report`).
    pub extra_columns: Vec<ExtraColumns>,
}

/// The row layout of a pose list, as named in messages.
pub const ROW_LAYOUT: &str = "ImageFile X Y Z W P Q R";

/// Parse a pose list with default options. `source` names the text in errors and warnings.
pub fn parse_list(text: &str, source: &str, split: Split) -> Result<CambridgeList, DataError> {
    parse_list_with(text, source, split, &CambridgeOptions::default())
}

/// A data row: a name and (at least) seven numbers; further fields are checked by the parser.
fn looks_like_row(tokens: &[&str]) -> bool {
    tokens.len() >= 8 && tokens[1..8].iter().all(|t| t.parse::<f64>().is_ok())
}

/// Parse a pose list. The split is only used in messages.
///
/// A leading byte-order mark is ignored and CRLF line ends read like LF. Rows with extra
/// trailing fields that are all numbers (published pseudo-ground-truth lists add the focal length
/// as a 9th field) are read, the extra fields ignored and counted in
/// [`CambridgeList::extra_columns`] and one warning per distinct count; a non-numeric extra
/// field is an error naming the line and field.
pub fn parse_list_with(
    text: &str,
    source: &str,
    split: Split,
    options: &CambridgeOptions,
) -> Result<CambridgeList, DataError> {
    let mut out = CambridgeList::default();
    let mut in_data = false;
    for (i, raw) in strip_bom(text).lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        let tokens: Vec<&str> = line.split_whitespace().collect();
        if !in_data && !looks_like_row(&tokens) {
            // Header text before the first row ("Visual Landmark Dataset V1", "ImageFile, ...").
            continue;
        }
        in_data = true;
        match parse_row(source, line_no, &tokens, split, options, &mut out) {
            Ok(()) => {}
            Err(e) if options.skip_bad => {
                out.report
                    .warnings
                    .push(format!("{e}; row skipped (--skip-bad)"));
                out.report.bad.push(Skipped::new(
                    format!("{source}:{line_no}"),
                    tokens.first().copied(),
                    &e,
                ));
            }
            Err(e) => return Err(e),
        }
    }
    for e in &out.extra_columns {
        out.report.warnings.push(e.warning(source, ROW_LAYOUT));
    }
    Ok(out)
}

/// One data row of a pose list into `out` (an entry, or a warning for a corrupt pose beyond
/// `max_abs_coordinate_m`); an error names the line and field.
fn parse_row(
    source: &str,
    line_no: usize,
    tokens: &[&str],
    split: Split,
    options: &CambridgeOptions,
    out: &mut CambridgeList,
) -> Result<(), DataError> {
    if tokens.len() < 8 {
        return Err(DataError::parse(
            source,
            line_no,
            "row",
            format!(
                "expected `{ROW_LAYOUT}` (8 fields), found {} fields",
                tokens.len()
            ),
        ));
    }
    let names = ["X", "Y", "Z", "W", "P", "Q", "R"];
    let mut v = [0.0f64; 7];
    for (k, name) in names.iter().enumerate() {
        v[k] = parse_f64(source, line_no, name, tokens.get(k + 1).copied())?;
    }
    let extra = check_extra_fields(source, line_no, tokens, 8, ROW_LAYOUT)?;
    if extra > 0 {
        ExtraColumns::count(&mut out.extra_columns, extra, line_no);
    }
    if v[..3]
        .iter()
        .any(|c| c.abs() > options.max_abs_coordinate_m)
    {
        out.report.skipped += 1;
        out.report.warnings.push(format!(
            "{source}:{line_no}: {} ({}): corrupt pose, camera centre ({}, {}, {}) beyond {} m; excluded",
            tokens[0],
            split.as_str(),
            v[0],
            v[1],
            v[2],
            options.max_abs_coordinate_m
        ));
        return Ok(());
    }
    let q = unit_quaternion_wxyz(v[3], v[4], v[5], v[6])
        .map_err(|e| DataError::parse(source, line_no, "WPQR", e.to_string()))?;
    if q.was_non_unit(NON_UNIT_TOLERANCE) {
        out.report.non_unit_quaternions += 1;
        out.report.warnings.push(format!(
            "{source}:{line_no}: {}: quaternion norm {:.4}, normalised",
            tokens[0], q.input_norm
        ));
    }
    let cam_from_world = q.quaternion;
    let pose = Pose::new(
        cam_from_world.inverse(),
        nalgebra::Vector3::new(v[0], v[1], v[2]),
    );
    out.entries.push(CambridgeEntry {
        name: tokens[0].to_string(),
        line: line_no,
        pose,
        input_quaternion_norm: q.input_norm,
    });
    Ok(())
}

/// Read a pose list from a file.
pub fn read_list(
    path: &Path,
    split: Split,
    options: &CambridgeOptions,
) -> Result<CambridgeList, DataError> {
    let text = read_text(path)?;
    parse_list_with(&text, &path.display().to_string(), split, options)
}

/// Format one pose as a list row `name X Y Z W P Q R` (camera centre, cam_from_world, w ≥ 0).
pub fn format_row(name: &str, pose: &Pose) -> String {
    let (q, _) = pose.cam_from_world();
    let w = quaternion_to_wxyz(&q);
    let c = pose.centre_world;
    format!(
        "{name} {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {:.6}",
        c.x, c.y, c.z, w[0], w[1], w[2], w[3]
    )
}

/// Write a pose list in the original layout (three header lines, then rows).
pub fn write_list<'a>(
    path: &Path,
    rows: impl IntoIterator<Item = (&'a str, &'a Pose)>,
) -> Result<(), DataError> {
    let mut text = String::new();
    for h in HEADER {
        text.push_str(h);
        text.push('\n');
    }
    for (name, pose) in rows {
        text.push_str(&format_row(name, pose));
        text.push('\n');
    }
    let mut f = std::fs::File::create(path).map_err(|e| DataError::io(path, e))?;
    f.write_all(text.as_bytes())
        .map_err(|e| DataError::io(path, e))
}

/// Open a Cambridge scene folder: `dataset_train.txt` and/or `dataset_test.txt`, images beside
/// them. If `reconstruction.nvm` is present its per-image focal lengths are used (matched by
/// image name without extension, since the NVM names `.jpg` what the lists name `.png`).
pub fn open_scene(dir: &Path, options: &CambridgeOptions) -> Result<Scene, DataError> {
    let mut report = LoadReport::default();
    let mut frames = Vec::new();
    let nvm_path = dir.join("reconstruction.nvm");
    // The image size the SfM ran at: the default (the original 1920x1080 frames, so that a
    // folder of downscaled images is rescaled at load), unless the NVM's measurements all lie
    // inside the stored images, whose size it then is (a model made at the stored size, e.g. a
    // built-in world written in this layout).
    let mut base_camera = options.default_camera;
    let focal_by_stem = if nvm_path.is_file() {
        let model = crate::nvm::read_nvm(&nvm_path)?;
        report.merge(model.report.clone());
        if let Some(size) = stored_size_if_measured_there(dir, &model) {
            base_camera = PinholeCamera {
                width: size.0,
                height: size.1,
                fx: base_camera.fx,
                fy: base_camera.fy,
                cx: (size.0 as f64 - 1.0) / 2.0,
                cy: (size.1 as f64 - 1.0) / 2.0,
            };
        }
        Some(
            model
                .cameras
                .iter()
                .map(|c| (stem(&c.name), c.focal_px))
                .collect::<std::collections::HashMap<_, _>>(),
        )
    } else {
        report.default_intrinsics = true;
        report.warnings.push(format!(
            "{}: no reconstruction.nvm, using default intrinsics {}x{} f={} px",
            dir.display(),
            options.default_camera.width,
            options.default_camera.height,
            options.default_camera.fx
        ));
        None
    };
    let mut any = false;
    for (file, split) in [
        ("dataset_train.txt", Split::Train),
        ("dataset_test.txt", Split::Test),
    ] {
        let path = dir.join(file);
        if !path.is_file() {
            continue;
        }
        any = true;
        let list = read_list(&path, split, options)?;
        report.merge(list.report);
        for e in list.entries {
            let mut camera = base_camera;
            if let Some(map) = &focal_by_stem {
                match map.get(&stem(&e.name)) {
                    Some(f) if *f > 0.0 => {
                        camera.fx = *f;
                        camera.fy = *f;
                    }
                    _ => report.warnings.push(format!(
                        "{}:{}: {} not in reconstruction.nvm, default focal used",
                        path.display(),
                        e.line,
                        e.name
                    )),
                }
            }
            let sequence = e
                .name
                .split('/')
                .next()
                .filter(|s| *s != e.name)
                .map(str::to_string);
            frames.push(Frame {
                image_path: dir.join(&e.name),
                name: e.name,
                pose: e.pose,
                camera,
                depth: None,
                split,
                sequence,
            });
        }
    }
    if !any {
        return Err(DataError::Layout {
            path: dir.to_path_buf(),
            message: "no dataset_train.txt or dataset_test.txt".into(),
        });
    }
    Ok(Scene {
        name: dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "cambridge".into()),
        root: dir.to_path_buf(),
        frames,
        report,
    })
}

/// The size of the model's first image as stored in `dir`, when every measurement of the NVM
/// model lies inside an image of that size (measurements are relative to the image centre).
fn stored_size_if_measured_there(dir: &Path, model: &crate::nvm::NvmModel) -> Option<(u32, u32)> {
    let first = model.cameras.first()?;
    let (w, h) = image::image_dimensions(dir.join(&first.name))
        .or_else(|_| {
            // The NVM may name `.jpg` what is stored as `.png` (and the reverse).
            let stem = crate::name_stem(&first.name);
            ["png", "jpg", "jpeg"]
                .iter()
                .map(|ext| dir.join(format!("{stem}.{ext}")))
                .find(|p| p.is_file())
                .map_or(
                    Err(image::ImageError::IoError(
                        std::io::ErrorKind::NotFound.into(),
                    )),
                    image::image_dimensions,
                )
        })
        .ok()?;
    let (mut mx, mut my, mut any) = (0.0f64, 0.0f64, false);
    for m in model.points.iter().flat_map(|p| &p.measurements) {
        mx = mx.max(m.x.abs());
        my = my.max(m.y.abs());
        any = true;
    }
    (any && mx <= w as f64 / 2.0 + 1.0 && my <= h as f64 / 2.0 + 1.0).then_some((w, h))
}

fn stem(name: &str) -> String {
    crate::name_stem(name).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use reloc_geometry::{rotation_error_deg, translation_error_m};

    const SAMPLE: &str =
        "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n\
        seq1/frame00001.png 1.0 2.0 3.0 1.0 0.0 0.0 0.0\n\
        seq1/frame00002.png 0.0 0.0 0.0 0.0 0.0 0.0 2.0\n\
        seq5/frame00297.png 3117382476.41 -137672612.29 -1240777531.79 0.3 -0.5 0.2 0.7\n";

    #[test]
    fn parses_rows_and_quirks() {
        let list = parse_list(SAMPLE, "t.txt", Split::Train).unwrap();
        assert_eq!(list.entries.len(), 2);
        assert_eq!(list.entries[0].line, 4);
        assert_eq!(
            list.entries[0].pose.centre_world,
            nalgebra::Vector3::new(1.0, 2.0, 3.0)
        );
        // Second row: |q| = 2 -> normalised to a 180 deg rotation about z, counted.
        assert_eq!(list.report.non_unit_quaternions, 1);
        assert!((list.entries[1].input_quaternion_norm - 2.0).abs() < 1e-12);
        assert!(
            (rotation_error_deg(&list.entries[1].pose, &Pose::identity()) - 180.0).abs() < 1e-6
        );
        assert_eq!(list.report.skipped, 1);
        assert!(list
            .report
            .warnings
            .iter()
            .any(|w| w.contains("t.txt:6") && w.contains("corrupt")));
    }

    #[test]
    fn quaternion_is_world_to_camera() {
        // Camera looking along world +x, world +z up: cam_from_world maps world x to camera z.
        // world_from_cam columns: x_cam=-y_w, y_cam=-z_w, z_cam=x_w; quaternion of its inverse:
        let list = parse_list("a.png 0 0 0 0.5 0.5 -0.5 0.5\n", "t", Split::Test).unwrap();
        let f = list.entries[0].pose.forward_world();
        assert!((f - nalgebra::Vector3::x()).norm() < 1e-9, "forward {f:?}");
        let up = list.entries[0].pose.up_world();
        assert!((up - nalgebra::Vector3::z()).norm() < 1e-9, "up {up:?}");
    }

    #[test]
    fn malformed_rows_name_line_and_field() {
        let err = parse_list(
            "a.png 1 2 3 1 0 0 0\nb.png 1 2 x 1 0 0 0\n",
            "f.txt",
            Split::Train,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("f.txt:2") && err.contains("`Z`"), "{err}");
        let err = parse_list("a.png 1 2 3 1 0 0 0\nb.png 1 2\n", "f.txt", Split::Train)
            .unwrap_err()
            .to_string();
        assert!(err.contains("f.txt:2"), "{err}");
        let err = parse_list("a.png 1 2 3 0 0 0 0\n", "f.txt", Split::Train)
            .unwrap_err()
            .to_string();
        assert!(err.contains("WPQR"), "{err}");
    }

    #[test]
    fn a_nan_pose_stops_the_reader_unless_bad_rows_are_skipped() {
        let text = "a.png 1 2 3 1 0 0 0\nb.png 1 nan 3 1 0 0 0\nc.png 4 5 6 1 0 0 0\n";
        let err = parse_list(text, "f.txt", Split::Train)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("f.txt:2") && err.contains("not finite"),
            "{err}"
        );
        let options = CambridgeOptions {
            skip_bad: true,
            ..CambridgeOptions::default()
        };
        let list = parse_list_with(text, "f.txt", Split::Train, &options).unwrap();
        let names: Vec<&str> = list.entries.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, vec!["a.png", "c.png"]);
        assert_eq!(list.report.bad.len(), 1);
        assert_eq!(list.report.bad[0].file, "f.txt:2");
        assert_eq!(list.report.bad[0].frame.as_deref(), Some("b.png"));
        assert!(list.report.bad[0].reason.contains("not finite"));
    }

    #[test]
    fn bom_and_crlf_keep_the_first_row() {
        // No header: the byte-order mark sits right before the first image name.
        let text =
            "\u{feff}seq1/frame00001.png 1 2 3 1 0 0 0\r\nseq1/frame00002.png 4 5 6 1 0 0 0\r\n";
        let list = parse_list(text, "t.txt", Split::Test).unwrap();
        let names: Vec<&str> = list.entries.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, vec!["seq1/frame00001.png", "seq1/frame00002.png"]);
        assert_eq!((list.entries[0].line, list.entries[1].line), (1, 2));
        assert_eq!(
            list.entries[1].pose.centre_world,
            nalgebra::Vector3::new(4.0, 5.0, 6.0)
        );
        assert!(
            list.report.warnings.is_empty(),
            "{:?}",
            list.report.warnings
        );
        // With the original header, BOM + CRLF.
        let text = format!("\u{feff}{}", SAMPLE.replace('\n', "\r\n"));
        let list = parse_list(&text, "t.txt", Split::Test).unwrap();
        assert_eq!(list.entries.len(), 2);
        assert_eq!(list.entries[0].name, "seq1/frame00001.png");
        assert_eq!(list.entries[0].line, 4);
    }

    #[test]
    fn extra_numeric_columns_are_ignored_with_a_warning() {
        // A pseudo-ground-truth release: the focal length as a 9th field; one row with two more.
        let text = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n\
            seq1/frame00001.png 1 2 3 1 0 0 0 1670.5\n\
            seq1/frame00002.png 4 5 6 1 0 0 0 1671\n\
            seq1/frame00003.png 7 8 9 1 0 0 0 1672 0.5 -2\n";
        let list = parse_list(text, "pgt.txt", Split::Test).unwrap();
        assert_eq!(list.entries.len(), 3);
        assert_eq!(
            list.entries[2].pose.centre_world,
            nalgebra::Vector3::new(7.0, 8.0, 9.0)
        );
        assert_eq!(
            list.extra_columns,
            vec![
                ExtraColumns {
                    extra: 1,
                    rows: 2,
                    first_line: 4
                },
                ExtraColumns {
                    extra: 3,
                    rows: 1,
                    first_line: 6
                }
            ]
        );
        assert_eq!(
            list.report.warnings,
            vec![
                "pgt.txt: 2 rows have 1 extra numeric column after `ImageFile X Y Z W P Q R` \
                 (first on line 4); ignored",
                "pgt.txt: 1 row has 3 extra numeric columns after `ImageFile X Y Z W P Q R` \
                 (first on line 6); ignored"
            ]
        );
        // A 9-field first row is a row, not header text.
        let list = parse_list("a.png 1 2 3 1 0 0 0 1670\n", "p.txt", Split::Test).unwrap();
        assert_eq!(list.entries.len(), 1);
        // Non-numeric trailing fields stay an error naming the line and the field.
        let err = parse_list(
            "a.png 1 2 3 1 0 0 0\nb.png 1 2 3 1 0 0 0 1670 note\n",
            "p.txt",
            Split::Test,
        )
        .unwrap_err()
        .to_string();
        assert_eq!(
            err,
            "p.txt:2: field `10`: `note` is not a number: a row is `ImageFile X Y Z W P Q R`, \
             and extra trailing fields are accepted (and ignored) only when they are numbers"
        );
    }

    #[test]
    fn write_then_read_roundtrip() {
        let dir = tempfile::tempdir().unwrap();
        let list = parse_list(SAMPLE, "t.txt", Split::Train).unwrap();
        let path = dir.path().join("dataset_train.txt");
        write_list(
            &path,
            list.entries.iter().map(|e| (e.name.as_str(), &e.pose)),
        )
        .unwrap();
        let back = read_list(&path, Split::Train, &CambridgeOptions::default()).unwrap();
        assert_eq!(back.entries.len(), 2);
        for (a, b) in list.entries.iter().zip(&back.entries) {
            assert_eq!(a.name, b.name);
            assert!(translation_error_m(&a.pose, &b.pose) < 1e-5);
            assert!(rotation_error_deg(&a.pose, &b.pose) < 1e-3);
        }
        assert_eq!(back.report.non_unit_quaternions, 0);
    }
}
