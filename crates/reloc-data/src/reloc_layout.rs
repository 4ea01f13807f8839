//! reloc's own dataset layout (documented in `docs/formats.md`).
//!
//! ```text
//! DIR/dataset.json        manifest: format, version, name, depth scale, cameras, frames
//! DIR/train.txt, test.txt frame names per split, one per line
//! DIR/images/<name>.png   colour
//! DIR/depth/<name>.png    16-bit depth, metres = value × depth_scale_m, 0 = invalid (optional)
//! ```
//! Each frame record holds the 4x4 `world_from_cam` matrix row-major (camera axes x right,
//! y down, z forward; depth along the optical axis).

use std::io::Write;
use std::path::{Path, PathBuf};

use reloc_geometry::{Matrix4, PinholeCamera, Pose};
use serde::{Deserialize, Serialize};

use crate::{DataError, DepthSource, Frame, LoadReport, Scene, Split};

pub const FORMAT: &str = "reloc-dataset";
pub const VERSION: u32 = 1;
pub const MANIFEST: &str = "dataset.json";

/// The manifest `dataset.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    pub name: String,
    /// Metres per unit of the 16-bit depth PNGs.
    pub depth_scale_m: f64,
    /// Whether the depth is exact (rendered), as opposed to measured.
    #[serde(default)]
    pub depth_exact: bool,
    /// The world up vector if the producer knows it (built-in worlds do).
    #[serde(default)]
    pub up_world: Option<[f64; 3]>,
    pub cameras: Vec<PinholeCamera>,
    pub frames: Vec<FrameRecord>,
    /// The frames' files may lie outside the dataset folder (a view made by `reloc split`,
    /// which references the source dataset's files). Without it, a path leading out of the
    /// folder is refused unless the reader is told to allow it (`OpenOptions::allow_outside`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub external_files: bool,
}

/// One frame of the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    pub name: String,
    /// Colour image path relative to the dataset folder.
    pub image: String,
    /// Depth image path relative to the dataset folder.
    #[serde(default)]
    pub depth: Option<String>,
    /// Index into `cameras`.
    pub camera: usize,
    pub split: Split,
    #[serde(default)]
    pub sequence: Option<String>,
    /// 4x4 `world_from_cam`, row-major.
    pub world_from_cam: [f64; 16],
    /// Depth values that mean "invalid" (default: `[0]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_invalid: Option<Vec<u16>>,
    /// The depth is from a separate depth camera and is re-projected into the colour camera on
    /// loading (e.g. a view of raw 7-Scenes written by `reloc split --seven-scenes kinect`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_registration: Option<crate::DepthRegistration>,
}

impl FrameRecord {
    pub fn pose_matrix(&self) -> Matrix4<f64> {
        Matrix4::from_row_slice(&self.world_from_cam)
    }
}

/// Row-major 16 numbers of a pose's `world_from_cam` matrix.
pub fn pose_row_major(pose: &Pose) -> [f64; 16] {
    let m = pose.world_from_cam_matrix();
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[r * 4 + c] = m[(r, c)];
        }
    }
    out
}

impl Manifest {
    pub fn new(name: impl Into<String>, depth_scale_m: f64) -> Self {
        Self {
            format: FORMAT.into(),
            version: VERSION,
            name: name.into(),
            depth_scale_m,
            depth_exact: false,
            up_world: None,
            cameras: Vec::new(),
            frames: Vec::new(),
            external_files: false,
        }
    }
}

/// Parse a manifest from JSON text (`source` names it in errors).
pub fn parse_manifest(text: &str, source: &str) -> Result<Manifest, DataError> {
    let m: Manifest = serde_json::from_str(crate::text::strip_bom(text))
        .map_err(|e| DataError::parse(source, e.line(), "dataset.json", e.to_string()))?;
    if m.format != FORMAT {
        return Err(DataError::parse(
            source,
            1,
            "format",
            format!("expected `{FORMAT}`, found `{}`", m.format),
        ));
    }
    if m.version != VERSION {
        return Err(DataError::parse(
            source,
            1,
            "version",
            format!("unsupported version {}", m.version),
        ));
    }
    if !(m.depth_scale_m.is_finite() && m.depth_scale_m > 0.0) {
        return Err(DataError::parse(
            source,
            1,
            "depth_scale_m",
            "must be positive",
        ));
    }
    for (i, c) in m.cameras.iter().enumerate() {
        c.validate()
            .map_err(|e| DataError::parse(source, 1, format!("cameras[{i}]"), e.to_string()))?;
    }
    Ok(m)
}

/// Write the manifest and the split lists (atomically: temp file + rename).
pub fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<(), DataError> {
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    let json = serde_json::to_string_pretty(manifest).map_err(|e| DataError::Invalid {
        file: dir.join(MANIFEST).display().to_string(),
        message: e.to_string(),
    })?;
    write_atomic(&dir.join(MANIFEST), json.as_bytes())?;
    for split in [Split::Train, Split::Test] {
        let mut list = String::new();
        for f in manifest.frames.iter().filter(|f| f.split == split) {
            list.push_str(&f.name);
            list.push('\n');
        }
        write_atomic(
            &dir.join(format!("{}.txt", split.as_str())),
            list.as_bytes(),
        )?;
    }
    Ok(())
}

/// Write a file atomically: to a temporary sibling ([`temp_sibling`], flushed to disk), then
/// renamed into place ([`persist`]). A write that fails (disk full, file size limit, vanished
/// folder) is an error naming `path`, and the temporary file is removed: nothing partial is
/// left. reloc's one atomic writer: every file it writes goes through this or [`persist`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DataError> {
    let tmp = temp_sibling(path);
    let written = std::fs::File::create(&tmp).and_then(|mut f| f.write_all(bytes));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(DataError::io(path, e));
    }
    persist(&tmp, path)
}

/// The temporary sibling of `path` that [`write_atomic`] writes first (`name.tmp-write`).
pub fn temp_sibling(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp-write");
    path.with_file_name(name)
}

/// A file written by other code at `tmp` (e.g. [`temp_sibling`]`(path)`: a download, a
/// checkpoint) flushed to disk and renamed to `path`; on an error `tmp` is removed and the
/// error names `path`.
pub fn persist(tmp: &Path, path: &Path) -> Result<(), DataError> {
    let done = std::fs::File::open(tmp)
        .and_then(|f| f.sync_all())
        .and_then(|()| std::fs::rename(tmp, path));
    done.map_err(|e| {
        let _ = std::fs::remove_file(tmp);
        DataError::io(path, e)
    })
}

/// Read a dataset in reloc's layout (files outside its folder refused unless the manifest says
/// `external_files`).
pub fn read(dir: &Path) -> Result<Scene, DataError> {
    read_with(dir, false)
}

/// [`read`], with `allow_outside`: files the manifest names outside the folder are read even
/// when it does not say `external_files`.
pub fn read_with(dir: &Path, allow_outside: bool) -> Result<Scene, DataError> {
    read_with_options(dir, allow_outside, false)
}

/// [`read_with`], and with `skip_bad` a frame whose pose is not a rotation and translation
/// (`world_from_cam` degenerate) is left out and listed in `LoadReport::bad` instead of
/// stopping the reader.
pub fn read_with_options(
    dir: &Path,
    allow_outside: bool,
    skip_bad: bool,
) -> Result<Scene, DataError> {
    let path = dir.join(MANIFEST);
    let text = crate::text::read_text(&path)?;
    let manifest = parse_manifest(&text, &path.display().to_string())?;
    let source = path.display().to_string();
    if !(allow_outside || manifest.external_files) {
        for (i, rec) in manifest.frames.iter().enumerate() {
            for (what, file) in [("image", Some(&rec.image)), ("depth", rec.depth.as_ref())] {
                if let Some(file) = file {
                    if !crate::safe_path::is_inside(dir, &dir.join(file)) {
                        return Err(DataError::Invalid {
                            file: source,
                            message: format!(
                                "frames[{i}] ({}): {what} `{file}` lies outside the dataset folder {}; reloc reads it only with --allow-outside-files",
                                rec.name,
                                dir.display()
                            ),
                        });
                    }
                }
            }
        }
    }
    scene_from_manifest_with(dir, &manifest, &source, skip_bad)
}

/// Convert a parsed manifest into a [`Scene`] rooted at `dir`.
pub fn scene_from_manifest(dir: &Path, m: &Manifest, source: &str) -> Result<Scene, DataError> {
    scene_from_manifest_with(dir, m, source, false)
}

/// [`scene_from_manifest`]; with `skip_bad` frames with a degenerate pose are left out and
/// listed in `LoadReport::bad`.
fn scene_from_manifest_with(
    dir: &Path,
    m: &Manifest,
    source: &str,
    skip_bad: bool,
) -> Result<Scene, DataError> {
    let mut report = LoadReport::default();
    let mut frames = Vec::with_capacity(m.frames.len());
    for (i, rec) in m.frames.iter().enumerate() {
        let field = format!("frames[{i}] ({})", rec.name);
        let camera = *m.cameras.get(rec.camera).ok_or_else(|| {
            DataError::parse(
                source,
                1,
                format!("{field}.camera"),
                format!("camera index {} out of range", rec.camera),
            )
        })?;
        let (pose, dev) = match Pose::from_world_from_cam_matrix(&rec.pose_matrix()) {
            Ok(p) => p,
            Err(e) => {
                let e =
                    DataError::parse(source, 1, format!("{field}.world_from_cam"), e.to_string());
                if !skip_bad {
                    return Err(e);
                }
                report
                    .bad
                    .push(crate::Skipped::new(source, Some(&rec.name), &e));
                continue;
            }
        };
        if dev > 1e-6 {
            report.warnings.push(format!(
                "{source}: {field}: rotation orthogonality error {dev:.2e}, projected onto SO(3)"
            ));
        }
        frames.push(Frame {
            name: rec.name.clone(),
            image_path: dir.join(&rec.image),
            pose,
            camera,
            depth: rec.depth.as_ref().map(|d| DepthSource::Png16 {
                path: dir.join(d),
                scale_m: m.depth_scale_m,
                invalid: rec.depth_invalid.clone().unwrap_or_else(|| vec![0]),
                registered: true,
                registration: rec.depth_registration.map(Box::new),
            }),
            split: rec.split,
            sequence: rec.sequence.clone(),
        });
    }
    Ok(Scene {
        name: m.name.clone(),
        root: dir.to_path_buf(),
        frames,
        report,
    })
}

/// Build a manifest from a scene (image and depth paths made relative to `dir` where possible).
pub fn manifest_from_scene(scene: &Scene, dir: &Path, depth_scale_m: f64) -> Manifest {
    let mut m = Manifest::new(scene.name.clone(), depth_scale_m);
    for f in &scene.frames {
        let camera = match m.cameras.iter().position(|c| c == &f.camera) {
            Some(i) => i,
            None => {
                m.cameras.push(f.camera);
                m.cameras.len() - 1
            }
        };
        let rel = |p: &PathBuf| {
            p.strip_prefix(dir)
                .map(|r| r.to_string_lossy().into_owned())
                .unwrap_or_else(|_| p.to_string_lossy().into_owned())
        };
        m.frames.push(FrameRecord {
            name: f.name.clone(),
            image: rel(&f.image_path),
            depth: match &f.depth {
                Some(DepthSource::Png16 { path, .. }) => Some(rel(path)),
                _ => None,
            },
            camera,
            split: f.split,
            sequence: f.sequence.clone(),
            world_from_cam: pose_row_major(&f.pose),
            depth_invalid: match &f.depth {
                Some(DepthSource::Png16 { invalid, .. }) if invalid.as_slice() != [0] => {
                    Some(invalid.clone())
                }
                _ => None,
            },
            depth_registration: match &f.depth {
                Some(DepthSource::Png16 {
                    registration: Some(r),
                    ..
                }) => Some(**r),
                _ => None,
            },
        });
        let outside = |p: &Path| !crate::safe_path::is_inside(dir, p);
        m.external_files |= outside(&f.image_path)
            || matches!(&f.depth, Some(DepthSource::Png16 { path, .. }) if outside(path));
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use reloc_geometry::{UnitQuaternion, Vector3};

    #[test]
    fn manifest_roundtrip() {
        let dir = tempfile::tempdir().unwrap();
        let mut m = Manifest::new("t", 0.001);
        m.cameras
            .push(PinholeCamera::new(32, 24, 30.0, 30.0, 15.5, 11.5).unwrap());
        let pose = Pose::new(
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
            Vector3::new(1.0, 2.0, 3.0),
        );
        m.frames.push(FrameRecord {
            name: "a".into(),
            image: "images/a.png".into(),
            depth: Some("depth/a.png".into()),
            camera: 0,
            split: Split::Test,
            sequence: Some("s0".into()),
            world_from_cam: pose_row_major(&pose),
            depth_invalid: None,
            depth_registration: None,
        });
        write_manifest(dir.path(), &m).unwrap();
        let scene = read(dir.path()).unwrap();
        assert_eq!(scene.frames.len(), 1);
        let f = &scene.frames[0];
        assert!(reloc_geometry::rotation_error_deg(&f.pose, &pose) < 1e-6);
        assert!((f.pose.centre_world - pose.centre_world).norm() < 1e-12);
        assert_eq!(f.camera, m.cameras[0]);
        assert_eq!(
            std::fs::read_to_string(dir.path().join("test.txt")).unwrap(),
            "a\n"
        );
        let back = manifest_from_scene(&scene, dir.path(), 0.001);
        assert_eq!(back.frames[0].image, "images/a.png");
    }

    #[test]
    fn a_degenerate_pose_stops_the_reader_unless_bad_frames_are_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let mut m = Manifest::new("t", 0.001);
        m.cameras
            .push(PinholeCamera::new(32, 24, 30.0, 30.0, 15.5, 11.5).unwrap());
        for (name, scale) in [("a", 1.0), ("b", 0.0), ("c", 1.0)] {
            let mut world_from_cam = pose_row_major(&Pose::identity());
            for v in &mut world_from_cam[..11] {
                *v *= scale; // b: a zero rotation block
            }
            m.frames.push(FrameRecord {
                name: name.into(),
                image: format!("images/{name}.png"),
                depth: None,
                camera: 0,
                split: Split::Train,
                sequence: None,
                world_from_cam,
                depth_invalid: None,
                depth_registration: None,
            });
        }
        write_manifest(dir.path(), &m).unwrap();
        let err = read(dir.path()).unwrap_err().to_string();
        assert!(err.contains("frames[1] (b).world_from_cam"), "{err}");
        let scene = read_with_options(dir.path(), false, true).unwrap();
        let names: Vec<&str> = scene.frames.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, vec!["a", "c"]);
        assert_eq!(scene.report.bad.len(), 1);
        assert_eq!(scene.report.bad[0].frame.as_deref(), Some("b"));
        assert!(scene.report.bad[0].file.ends_with("dataset.json"));
    }

    #[test]
    fn bad_manifest_names_field() {
        let err = parse_manifest(r#"{"format":"x","version":1}"#, "m.json")
            .unwrap_err()
            .to_string();
        assert!(err.contains("m.json"), "{err}");
        let text = r#"{"format":"reloc-dataset","version":1,"name":"n","depth_scale_m":0.001,
            "cameras":[{"width":0,"height":1,"fx":1,"fy":1,"cx":0,"cy":0}],"frames":[]}"#;
        let err = parse_manifest(text, "m.json").unwrap_err().to_string();
        assert!(err.contains("cameras[0]"), "{err}");
    }
}
