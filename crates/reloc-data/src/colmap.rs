//! COLMAP models (`cameras`, `images`, `points3D`, `.txt` and `.bin`) and dense depth maps.
//!
//! # Conventions
//! * `images` store the **`cam_from_world`** rotation quaternion `QW QX QY QZ` (w first) and
//!   translation `TX TY TZ` (`x_cam = R x_world + t`); [`ColmapImage::pose`] converts them to
//!   [`Pose`]. The values are kept exactly as written so that writing a model back reproduces it.
//! * COLMAP puts the centre of the top-left pixel at `(0.5, 0.5)`; reloc (OpenCV) puts it at
//!   `(0, 0)`. [`ColmapCamera::to_pinhole`] therefore subtracts `0.5` from the principal point.
//!   2D observations ([`ColmapPoint2D`]) are kept in COLMAP's convention, as written.
//! * Camera models: every model id COLMAP defines (0–17) is read with its parameter count.
//!   `SIMPLE_PINHOLE`, `PINHOLE`, `SIMPLE_RADIAL`, `RADIAL`, `OPENCV` and `FULL_OPENCV` are
//!   *pinhole-like* (a pinhole `K` plus polynomial distortion) and convert to a
//!   [`PinholeCamera`], the distortion kept in [`ColmapCamera::distortion`]; the fisheye, FOV,
//!   division, EUCM and equirectangular models do not.
//! * Binary files are little-endian, as COLMAP's `read_write_model.py` describes: cameras
//!   `u64 n, n × (u32 id, i32 model, u64 width, u64 height, f64 × params)`; images
//!   `u64 n, n × (u32 id, f64 × 4 qvec, f64 × 3 tvec, u32 camera id, name NUL-terminated,
//!   u64 m, m × (f64 x, f64 y, i64 point3D id))`; points3D `u64 n, n × (u64 id, f64 × 3 xyz,
//!   u8 × 3 rgb, f64 error, u64 m, m × (u32 image id, u32 point2D index))`. A point3D id of `-1`
//!   marks an unmatched observation (`None` here). Counts never size an allocation beyond what the
//!   remaining bytes can hold.
//! * Dense depth maps (`*.geometric.bin`, `*.photometric.bin`): an ASCII header
//!   `width&height&channels&`, then `width × height × channels` little-endian `f32`. COLMAP's
//!   `mvs::Mat` stores element `(row, col, slice)` at `slice·width·height + row·width + col`
//!   (and `read_array` in `read_write_model.py` does `reshape((width, height, channels),
//!   order="F")` then swaps the first two axes, which is the same thing): the slices are planar
//!   and each is **row-major**, so for a one-channel depth map the data is exactly a row-major
//!   `height × width` image. Depth is metric along the optical axis; non-positive and non-finite
//!   values become `0.0` (invalid).
//!
//! # Scenes
//! [`open_scene`] reads a model folder (`.bin` preferred when both are complete) and builds a
//! [`Scene`]: one frame per image in image-id order, all [`Split::Train`] unless a file
//! `test.txt` beside the model files lists image names (one per line, `#` comments allowed),
//! which become [`Split::Test`]. The image path is `<dir>/images/<name>` or
//! `<dir>/../images/<name>`, whichever exists, else the former. A dense depth map
//! `stereo/depth_maps/<name>.geometric.bin` (else `.photometric.bin`) in `<dir>` or `<dir>/..`
//! (COLMAP's dense workspace layout) becomes the frame's [`DepthSource::ColmapBin`]. Images whose
//! camera is not pinhole-like are skipped with a warning; distortion is reported, not applied.

use std::collections::{HashMap, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{UnitQuaternion, Vector3};
use reloc_geometry::{unit_quaternion_wxyz, GeometryError, PinholeCamera, Pose};

use crate::reloc_layout::write_atomic;
use crate::text::{parse_f64, parse_int, read_text};
use crate::{DataError, DepthMap, DepthSource, Frame, LoadReport, Scene, Split};

/// COLMAP's camera models, with their numeric ids (`src/colmap/sensor/models.h`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CameraModel {
    SimplePinhole,
    Pinhole,
    SimpleRadial,
    Radial,
    OpenCv,
    OpenCvFisheye,
    FullOpenCv,
    Fov,
    SimpleRadialFisheye,
    RadialFisheye,
    ThinPrismFisheye,
    RadTanThinPrismFisheye,
    SimpleDivision,
    Division,
    SimpleFisheye,
    Fisheye,
    Eucm,
    Equirectangular,
}

impl CameraModel {
    /// All models in id order (`ALL[i].id() == i`).
    pub const ALL: [CameraModel; 18] = [
        Self::SimplePinhole,
        Self::Pinhole,
        Self::SimpleRadial,
        Self::Radial,
        Self::OpenCv,
        Self::OpenCvFisheye,
        Self::FullOpenCv,
        Self::Fov,
        Self::SimpleRadialFisheye,
        Self::RadialFisheye,
        Self::ThinPrismFisheye,
        Self::RadTanThinPrismFisheye,
        Self::SimpleDivision,
        Self::Division,
        Self::SimpleFisheye,
        Self::Fisheye,
        Self::Eucm,
        Self::Equirectangular,
    ];

    /// COLMAP's numeric model id.
    pub fn id(self) -> i32 {
        Self::ALL.iter().position(|m| *m == self).unwrap_or(0) as i32
    }

    pub fn from_id(id: i32) -> Option<Self> {
        usize::try_from(id)
            .ok()
            .and_then(|i| Self::ALL.get(i).copied())
    }

    /// COLMAP's model name as written in `cameras.txt`.
    pub fn name(self) -> &'static str {
        match self {
            Self::SimplePinhole => "SIMPLE_PINHOLE",
            Self::Pinhole => "PINHOLE",
            Self::SimpleRadial => "SIMPLE_RADIAL",
            Self::Radial => "RADIAL",
            Self::OpenCv => "OPENCV",
            Self::OpenCvFisheye => "OPENCV_FISHEYE",
            Self::FullOpenCv => "FULL_OPENCV",
            Self::Fov => "FOV",
            Self::SimpleRadialFisheye => "SIMPLE_RADIAL_FISHEYE",
            Self::RadialFisheye => "RADIAL_FISHEYE",
            Self::ThinPrismFisheye => "THIN_PRISM_FISHEYE",
            Self::RadTanThinPrismFisheye => "RAD_TAN_THIN_PRISM_FISHEYE",
            Self::SimpleDivision => "SIMPLE_DIVISION",
            Self::Division => "DIVISION",
            Self::SimpleFisheye => "SIMPLE_FISHEYE",
            Self::Fisheye => "FISHEYE",
            Self::Eucm => "EUCM",
            Self::Equirectangular => "EQUIRECTANGULAR",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|m| m.name() == name)
    }

    /// Number of parameters COLMAP stores for the model.
    pub fn num_params(self) -> usize {
        match self {
            Self::SimplePinhole | Self::SimpleFisheye => 3,
            Self::Pinhole
            | Self::SimpleRadial
            | Self::SimpleRadialFisheye
            | Self::SimpleDivision
            | Self::Fisheye => 4,
            Self::Radial | Self::Fov | Self::RadialFisheye | Self::Division => 5,
            Self::Eucm => 6,
            Self::OpenCv | Self::OpenCvFisheye => 8,
            Self::FullOpenCv | Self::ThinPrismFisheye => 12,
            Self::RadTanThinPrismFisheye => 16,
            Self::Equirectangular => 2,
        }
    }

    /// Number of leading focal-length and principal-point parameters (`f cx cy` = 3 or
    /// `fx fy cx cy` = 4; 0 for the equirectangular model, whose parameters are the image size).
    pub fn num_intrinsic_params(self) -> usize {
        match self {
            Self::SimplePinhole
            | Self::SimpleRadial
            | Self::Radial
            | Self::SimpleRadialFisheye
            | Self::RadialFisheye
            | Self::SimpleDivision
            | Self::SimpleFisheye => 3,
            Self::Equirectangular => 0,
            _ => 4,
        }
    }

    /// Whether the model is a pinhole `K` with (optional) polynomial distortion, so that it can be
    /// used as a [`PinholeCamera`] (exactly for `SIMPLE_PINHOLE` and `PINHOLE`).
    pub fn is_pinhole_like(self) -> bool {
        matches!(
            self,
            Self::SimplePinhole
                | Self::Pinhole
                | Self::SimpleRadial
                | Self::Radial
                | Self::OpenCv
                | Self::FullOpenCv
        )
    }
}

/// One camera of `cameras.txt` / `cameras.bin`.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapCamera {
    pub id: u32,
    pub model: CameraModel,
    pub width: u64,
    pub height: u64,
    /// The model's parameters as written, in COLMAP's pixel convention.
    pub params: Vec<f64>,
}

impl ColmapCamera {
    /// The pinhole intrinsics, principal point converted to reloc's convention (`- 0.5`).
    /// Fails for models that are not pinhole-like and for invalid sizes or focal lengths.
    pub fn to_pinhole(&self) -> Result<PinholeCamera, GeometryError> {
        if !self.model.is_pinhole_like() {
            return Err(GeometryError::InvalidIntrinsics {
                reason: format!("camera model {} is not pinhole-like", self.model.name()),
            });
        }
        if self.params.len() != self.model.num_params() {
            return Err(GeometryError::InvalidIntrinsics {
                reason: format!(
                    "{} needs {} parameters, found {}",
                    self.model.name(),
                    self.model.num_params(),
                    self.params.len()
                ),
            });
        }
        let size = |v: u64, what: &str| {
            u32::try_from(v).map_err(|_| GeometryError::InvalidIntrinsics {
                reason: format!("image {what} {v} too large"),
            })
        };
        let (width, height) = (size(self.width, "width")?, size(self.height, "height")?);
        let p = &self.params;
        let (fx, fy, cx, cy) = if self.model.num_intrinsic_params() == 3 {
            (p[0], p[0], p[1], p[2])
        } else {
            (p[0], p[1], p[2], p[3])
        };
        PinholeCamera::new(width, height, fx, fy, cx - 0.5, cy - 0.5)
    }

    /// The parameters after focal length and principal point (distortion coefficients in the
    /// model's order, e.g. `k1 k2 p1 p2` for `OPENCV`).
    pub fn distortion(&self) -> &[f64] {
        self.params
            .get(self.model.num_intrinsic_params()..)
            .unwrap_or(&[])
    }

    /// Whether any distortion coefficient is non-zero.
    pub fn has_distortion(&self) -> bool {
        self.distortion().iter().any(|k| *k != 0.0)
    }
}

/// One 2D feature of an image, in COLMAP's pixel convention (top-left pixel centre at 0.5, 0.5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColmapPoint2D {
    pub x: f64,
    pub y: f64,
    /// The 3D point it observes; `None` where COLMAP writes `-1` (binary: `u64::MAX`).
    pub point3d_id: Option<u64>,
}

/// One registered image of `images.txt` / `images.bin`.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapImage {
    pub id: u32,
    /// `cam_from_world` rotation, `(w, x, y, z)` as written.
    pub qvec: [f64; 4],
    /// `cam_from_world` translation as written.
    pub tvec: [f64; 3],
    pub camera_id: u32,
    pub name: String,
    pub points2d: Vec<ColmapPoint2D>,
}

impl ColmapImage {
    /// The pose (quaternion normalised). Fails only for a degenerate quaternion, which the
    /// parsers already reject.
    pub fn pose(&self) -> Result<Pose, GeometryError> {
        let [w, x, y, z] = self.qvec;
        let q = unit_quaternion_wxyz(w, x, y, z)?;
        Ok(Pose::from_cam_from_world(
            q.quaternion,
            Vector3::from(self.tvec),
        ))
    }

    /// Norm of `qvec` as written.
    pub fn input_quaternion_norm(&self) -> f64 {
        self.qvec.iter().map(|v| v * v).sum::<f64>().sqrt()
    }

    /// The `cam_from_world` rotation as a unit quaternion (normalised).
    pub fn cam_from_world_rotation(&self) -> Result<UnitQuaternion<f64>, GeometryError> {
        let [w, x, y, z] = self.qvec;
        Ok(unit_quaternion_wxyz(w, x, y, z)?.quaternion)
    }
}

/// One element of a 3D point's track.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrackElement {
    pub image_id: u32,
    /// Index into the image's [`ColmapImage::points2d`].
    pub point2d_idx: u32,
}

/// One 3D point of `points3D.txt` / `points3D.bin`.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapPoint3D {
    pub id: u64,
    pub xyz: Vector3<f64>,
    pub rgb: [u8; 3],
    /// Mean reprojection error in pixels.
    pub error: f64,
    pub track: Vec<TrackElement>,
}

/// A COLMAP sparse model.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ColmapModel {
    pub cameras: Vec<ColmapCamera>,
    pub images: Vec<ColmapImage>,
    pub points: Vec<ColmapPoint3D>,
    pub report: LoadReport,
}

/// Which files a model folder holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelFormat {
    Text,
    Binary,
}

impl ModelFormat {
    fn ext(self) -> &'static str {
        match self {
            Self::Text => "txt",
            Self::Binary => "bin",
        }
    }
}

impl ColmapModel {
    /// Assemble a model and check it: unique ids, every image's camera present (else an error);
    /// non-unit quaternions are counted, dangling references reported as warnings.
    pub fn from_parts(
        cameras: Vec<ColmapCamera>,
        images: Vec<ColmapImage>,
        points: Vec<ColmapPoint3D>,
        source: &str,
    ) -> Result<Self, DataError> {
        let invalid = |message: String| DataError::Invalid {
            file: source.to_string(),
            message,
        };
        let mut report = LoadReport::default();
        let mut camera_ids = HashSet::with_capacity(cameras.len());
        for c in &cameras {
            if !camera_ids.insert(c.id) {
                return Err(invalid(format!("duplicate camera id {}", c.id)));
            }
        }
        let mut image_points: HashMap<u32, usize> = HashMap::with_capacity(images.len());
        for im in &images {
            if image_points.insert(im.id, im.points2d.len()).is_some() {
                return Err(invalid(format!("duplicate image id {}", im.id)));
            }
            if !camera_ids.contains(&im.camera_id) {
                return Err(invalid(format!(
                    "image {} ({}) refers to camera {}, which is not in the model",
                    im.id, im.name, im.camera_id
                )));
            }
            let n = im.input_quaternion_norm();
            if (n - 1.0).abs() > 1e-3 {
                report.non_unit_quaternions += 1;
                report.warnings.push(format!(
                    "{source}: image {} ({}): quaternion norm {n:.4}, normalised",
                    im.id, im.name
                ));
            }
        }
        let mut point_ids = HashSet::with_capacity(points.len());
        let mut dangling_tracks = 0usize;
        for p in &points {
            if !point_ids.insert(p.id) {
                return Err(invalid(format!("duplicate 3D point id {}", p.id)));
            }
            dangling_tracks += p
                .track
                .iter()
                .filter(|t| {
                    image_points
                        .get(&t.image_id)
                        .is_none_or(|n| t.point2d_idx as usize >= *n)
                })
                .count();
        }
        if dangling_tracks > 0 {
            report.warnings.push(format!(
                "{source}: {dangling_tracks} track elements refer to missing images or 2D points"
            ));
        }
        if !points.is_empty() {
            let dangling_obs = images
                .iter()
                .flat_map(|im| im.points2d.iter())
                .filter(|p| p.point3d_id.is_some_and(|id| !point_ids.contains(&id)))
                .count();
            if dangling_obs > 0 {
                report.warnings.push(format!(
                    "{source}: {dangling_obs} 2D points refer to missing 3D points"
                ));
            }
        }
        for c in &cameras {
            if !c.model.is_pinhole_like() {
                report.warnings.push(format!(
                    "{source}: camera {} has model {}, which is not pinhole-like",
                    c.id,
                    c.model.name()
                ));
            }
        }
        Ok(Self {
            cameras,
            images,
            points,
            report,
        })
    }

    pub fn camera(&self, id: u32) -> Option<&ColmapCamera> {
        self.cameras.iter().find(|c| c.id == id)
    }

    pub fn image(&self, id: u32) -> Option<&ColmapImage> {
        self.images.iter().find(|i| i.id == id)
    }

    pub fn image_by_name(&self, name: &str) -> Option<&ColmapImage> {
        self.images.iter().find(|i| i.name == name)
    }
}

// ---------------------------------------------------------------------------------------------
// Text

/// Data lines of a COLMAP text file: 1-based number and trimmed content, without blank and `#`
/// lines.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

fn strip_bom(text: &str) -> &str {
    text.strip_prefix('\u{feff}').unwrap_or(text)
}

/// Parse `cameras.txt`: `CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]` per line.
pub fn parse_cameras_txt(text: &str, source: &str) -> Result<Vec<ColmapCamera>, DataError> {
    let mut out = Vec::new();
    let mut seen = HashMap::new();
    for (line_no, line) in data_lines(strip_bom(text)) {
        let mut t = line.split_whitespace();
        let id = parse_int::<u32>(source, line_no, "CAMERA_ID", t.next())?;
        let model_name = t
            .next()
            .ok_or_else(|| DataError::parse(source, line_no, "MODEL", "missing"))?;
        let model = CameraModel::from_name(model_name).ok_or_else(|| {
            DataError::parse(
                source,
                line_no,
                "MODEL",
                format!("unknown camera model `{}`", truncate(model_name)),
            )
        })?;
        let width = parse_int::<u64>(source, line_no, "WIDTH", t.next())?;
        let height = parse_int::<u64>(source, line_no, "HEIGHT", t.next())?;
        let rest: Vec<&str> = t.collect();
        if rest.len() != model.num_params() {
            return Err(DataError::parse(
                source,
                line_no,
                "PARAMS",
                format!(
                    "{} needs {} parameters, found {}",
                    model.name(),
                    model.num_params(),
                    rest.len()
                ),
            ));
        }
        let params = rest
            .iter()
            .enumerate()
            .map(|(k, tok)| parse_f64(source, line_no, &format!("PARAMS[{k}]"), Some(tok)))
            .collect::<Result<Vec<f64>, _>>()?;
        if let Some(first) = seen.insert(id, line_no) {
            return Err(DataError::parse(
                source,
                line_no,
                "CAMERA_ID",
                format!("duplicate camera id {id} (first on line {first})"),
            ));
        }
        out.push(ColmapCamera {
            id,
            model,
            width,
            height,
            params,
        });
    }
    Ok(out)
}

/// The first `n` whitespace-separated tokens of `line` and the trimmed rest.
fn split_n_rest(line: &str, n: usize) -> (Vec<&str>, &str) {
    let mut rest = line.trim_start();
    let mut tokens = Vec::with_capacity(n);
    while tokens.len() < n && !rest.is_empty() {
        let end = rest.find(char::is_whitespace).unwrap_or(rest.len());
        tokens.push(&rest[..end]);
        rest = rest[end..].trim_start();
    }
    (tokens, rest.trim_end())
}

/// Parse `images.txt`: per image a line `IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME` and the
/// next line (which may be empty) `X Y POINT3D_ID` triples. The name is the rest of the first
/// line, so names with inner spaces are kept.
pub fn parse_images_txt(text: &str, source: &str) -> Result<Vec<ColmapImage>, DataError> {
    let mut out = Vec::new();
    let mut seen = HashMap::new();
    let mut lines = strip_bom(text).lines().enumerate();
    while let Some((i, raw)) = lines.next() {
        let line_no = i + 1;
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (t, name) = split_n_rest(line, 9);
        let get = |k: usize| t.get(k).copied();
        let id = parse_int::<u32>(source, line_no, "IMAGE_ID", get(0))?;
        let mut qvec = [0.0; 4];
        for (k, f) in ["QW", "QX", "QY", "QZ"].iter().enumerate() {
            qvec[k] = parse_f64(source, line_no, f, get(1 + k))?;
        }
        let mut tvec = [0.0; 3];
        for (k, f) in ["TX", "TY", "TZ"].iter().enumerate() {
            tvec[k] = parse_f64(source, line_no, f, get(5 + k))?;
        }
        let camera_id = parse_int::<u32>(source, line_no, "CAMERA_ID", get(8))?;
        if name.is_empty() {
            return Err(DataError::parse(source, line_no, "NAME", "missing"));
        }
        unit_quaternion_wxyz(qvec[0], qvec[1], qvec[2], qvec[3])
            .map_err(|e| DataError::parse(source, line_no, "QW QX QY QZ", e.to_string()))?;
        if let Some(first) = seen.insert(id, line_no) {
            return Err(DataError::parse(
                source,
                line_no,
                "IMAGE_ID",
                format!("duplicate image id {id} (first on line {first})"),
            ));
        }
        // The POINTS2D line follows directly; it may be empty, or missing at the end of the file.
        let points2d = match lines.next() {
            Some((j, pts)) => parse_points2d_line(source, j + 1, pts)?,
            None => Vec::new(),
        };
        out.push(ColmapImage {
            id,
            qvec,
            tvec,
            camera_id,
            name: name.to_string(),
            points2d,
        });
    }
    Ok(out)
}

fn parse_points2d_line(
    source: &str,
    line_no: usize,
    line: &str,
) -> Result<Vec<ColmapPoint2D>, DataError> {
    let tokens: Vec<&str> = line.split_whitespace().collect();
    if !tokens.len().is_multiple_of(3) {
        return Err(DataError::parse(
            source,
            line_no,
            "POINTS2D",
            format!(
                "expected (X, Y, POINT3D_ID) triples, found {} fields",
                tokens.len()
            ),
        ));
    }
    tokens
        .chunks_exact(3)
        .enumerate()
        .map(|(k, c)| {
            let x = parse_f64(source, line_no, &format!("POINTS2D[{k}].X"), Some(c[0]))?;
            let y = parse_f64(source, line_no, &format!("POINTS2D[{k}].Y"), Some(c[1]))?;
            let field = format!("POINTS2D[{k}].POINT3D_ID");
            // `-1` is what COLMAP writes for "no 3D point"; its binary form is `u64::MAX`.
            let point3d_id = if c[2] == "-1" {
                None
            } else {
                Some(parse_int::<u64>(source, line_no, &field, Some(c[2]))?)
                    .filter(|id| *id != u64::MAX)
            };
            Ok(ColmapPoint2D { x, y, point3d_id })
        })
        .collect()
}

/// Parse `points3D.txt`: `POINT3D_ID X Y Z R G B ERROR (IMAGE_ID POINT2D_IDX)*` per line.
pub fn parse_points3d_txt(text: &str, source: &str) -> Result<Vec<ColmapPoint3D>, DataError> {
    let mut out = Vec::new();
    let mut seen = HashMap::new();
    for (line_no, line) in data_lines(strip_bom(text)) {
        let mut t = line.split_whitespace();
        let id = parse_int::<u64>(source, line_no, "POINT3D_ID", t.next())?;
        let mut xyz = [0.0; 3];
        for (v, f) in xyz.iter_mut().zip(["X", "Y", "Z"]) {
            *v = parse_f64(source, line_no, f, t.next())?;
        }
        let mut rgb = [0u8; 3];
        for (v, f) in rgb.iter_mut().zip(["R", "G", "B"]) {
            *v = parse_int::<u8>(source, line_no, f, t.next())?;
        }
        let error = parse_f64(source, line_no, "ERROR", t.next())?;
        let rest: Vec<&str> = t.collect();
        if !rest.len().is_multiple_of(2) {
            return Err(DataError::parse(
                source,
                line_no,
                "TRACK",
                format!(
                    "expected (IMAGE_ID, POINT2D_IDX) pairs, found {} fields",
                    rest.len()
                ),
            ));
        }
        let track = rest
            .chunks_exact(2)
            .enumerate()
            .map(|(k, c)| {
                Ok(TrackElement {
                    image_id: parse_int(
                        source,
                        line_no,
                        &format!("TRACK[{k}].IMAGE_ID"),
                        Some(c[0]),
                    )?,
                    point2d_idx: parse_int(
                        source,
                        line_no,
                        &format!("TRACK[{k}].POINT2D_IDX"),
                        Some(c[1]),
                    )?,
                })
            })
            .collect::<Result<Vec<_>, DataError>>()?;
        if let Some(first) = seen.insert(id, line_no) {
            return Err(DataError::parse(
                source,
                line_no,
                "POINT3D_ID",
                format!("duplicate point id {id} (first on line {first})"),
            ));
        }
        out.push(ColmapPoint3D {
            id,
            xyz: Vector3::from(xyz),
            rgb,
            error,
            track,
        });
    }
    Ok(out)
}

/// Shortest text that reads back as the same `f64`.
fn fmt_f64(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || (1e-5..1e16).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// `cameras.txt` text.
pub fn format_cameras_txt(cameras: &[ColmapCamera]) -> String {
    let mut s = String::new();
    s.push_str("# Camera list with one line of data per camera:\n");
    s.push_str("#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n");
    let _ = writeln!(s, "# Number of cameras: {}", cameras.len());
    for c in cameras {
        let _ = write!(s, "{} {} {} {}", c.id, c.model.name(), c.width, c.height);
        for p in &c.params {
            let _ = write!(s, " {}", fmt_f64(*p));
        }
        s.push('\n');
    }
    s
}

/// `images.txt` text.
pub fn format_images_txt(images: &[ColmapImage]) -> String {
    let mut s = String::new();
    let total: usize = images.iter().map(|i| i.points2d.len()).sum();
    let mean = if images.is_empty() {
        0.0
    } else {
        total as f64 / images.len() as f64
    };
    s.push_str("# Image list with two lines of data per image:\n");
    s.push_str("#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n");
    s.push_str("#   POINTS2D[] as (X, Y, POINT3D_ID)\n");
    let _ = writeln!(
        s,
        "# Number of images: {}, mean observations per image: {mean}",
        images.len()
    );
    for im in images {
        let _ = write!(s, "{}", im.id);
        for v in im.qvec.iter().chain(im.tvec.iter()) {
            let _ = write!(s, " {}", fmt_f64(*v));
        }
        let _ = writeln!(s, " {} {}", im.camera_id, im.name);
        for (k, p) in im.points2d.iter().enumerate() {
            if k > 0 {
                s.push(' ');
            }
            let _ = write!(s, "{} {} ", fmt_f64(p.x), fmt_f64(p.y));
            match p.point3d_id {
                Some(id) => {
                    let _ = write!(s, "{id}");
                }
                None => s.push_str("-1"),
            }
        }
        s.push('\n');
    }
    s
}

/// `points3D.txt` text.
pub fn format_points3d_txt(points: &[ColmapPoint3D]) -> String {
    let mut s = String::new();
    let total: usize = points.iter().map(|p| p.track.len()).sum();
    let mean = if points.is_empty() {
        0.0
    } else {
        total as f64 / points.len() as f64
    };
    s.push_str("# 3D point list with one line of data per point:\n");
    s.push_str("#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n");
    let _ = writeln!(
        s,
        "# Number of points: {}, mean track length: {mean}",
        points.len()
    );
    for p in points {
        let _ = write!(
            s,
            "{} {} {} {} {} {} {} {}",
            p.id,
            fmt_f64(p.xyz.x),
            fmt_f64(p.xyz.y),
            fmt_f64(p.xyz.z),
            p.rgb[0],
            p.rgb[1],
            p.rgb[2],
            fmt_f64(p.error)
        );
        for t in &p.track {
            let _ = write!(s, " {} {}", t.image_id, t.point2d_idx);
        }
        s.push('\n');
    }
    s
}

// ---------------------------------------------------------------------------------------------
// Binary

/// A little-endian cursor over bytes that names the file, offset and field in errors.
struct Bin<'a> {
    data: &'a [u8],
    pos: usize,
    source: &'a str,
}

impl<'a> Bin<'a> {
    fn new(data: &'a [u8], source: &'a str) -> Self {
        Self {
            data,
            pos: 0,
            source,
        }
    }

    fn error(&self, offset: usize, field: &str, message: impl Into<String>) -> DataError {
        DataError::Binary {
            file: self.source.to_string(),
            offset: offset as u64,
            field: field.to_string(),
            message: message.into(),
        }
    }

    fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    fn take<const N: usize>(&mut self, field: &str) -> Result<[u8; N], DataError> {
        let bytes = self
            .data
            .get(self.pos..self.pos + N)
            .and_then(|b| <[u8; N]>::try_from(b).ok())
            .ok_or_else(|| {
                self.error(
                    self.pos,
                    field,
                    format!(
                        "unexpected end of data: {N} bytes needed, {} left",
                        self.remaining()
                    ),
                )
            })?;
        self.pos += N;
        Ok(bytes)
    }

    fn u8(&mut self, field: &str) -> Result<u8, DataError> {
        Ok(self.take::<1>(field)?[0])
    }

    fn u32(&mut self, field: &str) -> Result<u32, DataError> {
        Ok(u32::from_le_bytes(self.take(field)?))
    }

    fn i32(&mut self, field: &str) -> Result<i32, DataError> {
        Ok(i32::from_le_bytes(self.take(field)?))
    }

    fn u64(&mut self, field: &str) -> Result<u64, DataError> {
        Ok(u64::from_le_bytes(self.take(field)?))
    }

    fn f64(&mut self, field: &str) -> Result<f64, DataError> {
        let at = self.pos;
        let v = f64::from_le_bytes(self.take(field)?);
        if !v.is_finite() {
            return Err(self.error(at, field, format!("{v} is not finite")));
        }
        Ok(v)
    }

    /// A count, with an upper bound on how many records of at least `min_record` bytes the
    /// remaining data can hold (for `Vec::with_capacity`).
    fn count(&mut self, field: &str, min_record: usize) -> Result<(u64, usize), DataError> {
        let n = self.u64(field)?;
        let cap =
            (self.remaining() / min_record.max(1)).min(usize::try_from(n).unwrap_or(usize::MAX));
        Ok((n, cap))
    }

    fn cstring(&mut self, field: &str) -> Result<String, DataError> {
        let start = self.pos;
        let rest = &self.data[self.pos..];
        let len = rest
            .iter()
            .position(|b| *b == 0)
            .ok_or_else(|| self.error(start, field, "no terminating NUL byte"))?;
        let s = std::str::from_utf8(&rest[..len])
            .map_err(|e| self.error(start, field, format!("not UTF-8: {e}")))?
            .to_string();
        self.pos += len + 1;
        Ok(s)
    }

    fn finish(&self) -> Result<(), DataError> {
        if self.remaining() != 0 {
            return Err(self.error(
                self.pos,
                "end",
                format!("{} trailing bytes after the last record", self.remaining()),
            ));
        }
        Ok(())
    }
}

/// Parse `cameras.bin`.
pub fn parse_cameras_bin(bytes: &[u8], source: &str) -> Result<Vec<ColmapCamera>, DataError> {
    let mut b = Bin::new(bytes, source);
    let (n, cap) = b.count("num_cameras", 24)?;
    let mut out = Vec::with_capacity(cap);
    let mut seen = HashMap::with_capacity(cap);
    for k in 0..n {
        let at = b.pos;
        let id = b.u32(&format!("cameras[{k}].camera_id"))?;
        let model_at = b.pos;
        let model_id = b.i32(&format!("cameras[{k}].model_id"))?;
        let model = CameraModel::from_id(model_id).ok_or_else(|| {
            b.error(
                model_at,
                &format!("cameras[{k}].model_id"),
                format!("unknown camera model id {model_id}"),
            )
        })?;
        let width = b.u64(&format!("cameras[{k}].width"))?;
        let height = b.u64(&format!("cameras[{k}].height"))?;
        let params = (0..model.num_params())
            .map(|j| b.f64(&format!("cameras[{k}].params[{j}]")))
            .collect::<Result<Vec<_>, _>>()?;
        if let Some(first) = seen.insert(id, at) {
            return Err(b.error(
                at,
                &format!("cameras[{k}].camera_id"),
                format!("duplicate camera id {id} (first at offset {first})"),
            ));
        }
        out.push(ColmapCamera {
            id,
            model,
            width,
            height,
            params,
        });
    }
    b.finish()?;
    Ok(out)
}

/// Parse `images.bin`.
pub fn parse_images_bin(bytes: &[u8], source: &str) -> Result<Vec<ColmapImage>, DataError> {
    let mut b = Bin::new(bytes, source);
    let (n, cap) = b.count("num_reg_images", 73)?;
    let mut out = Vec::with_capacity(cap);
    let mut seen = HashMap::with_capacity(cap);
    for k in 0..n {
        let at = b.pos;
        let id = b.u32(&format!("images[{k}].image_id"))?;
        let q_at = b.pos;
        let mut qvec = [0.0; 4];
        for (j, v) in qvec.iter_mut().enumerate() {
            *v = b.f64(&format!("images[{k}].qvec[{j}]"))?;
        }
        unit_quaternion_wxyz(qvec[0], qvec[1], qvec[2], qvec[3])
            .map_err(|e| b.error(q_at, &format!("images[{k}].qvec"), e.to_string()))?;
        let mut tvec = [0.0; 3];
        for (j, v) in tvec.iter_mut().enumerate() {
            *v = b.f64(&format!("images[{k}].tvec[{j}]"))?;
        }
        let camera_id = b.u32(&format!("images[{k}].camera_id"))?;
        let name = b.cstring(&format!("images[{k}].name"))?;
        let (m, cap2) = b.count(&format!("images[{k}].num_points2D"), 24)?;
        let mut points2d = Vec::with_capacity(cap2);
        for j in 0..m {
            let x = b.f64(&format!("images[{k}].points2D[{j}].x"))?;
            let y = b.f64(&format!("images[{k}].points2D[{j}].y"))?;
            let pid = b.u64(&format!("images[{k}].points2D[{j}].point3D_id"))?;
            points2d.push(ColmapPoint2D {
                x,
                y,
                point3d_id: (pid != u64::MAX).then_some(pid),
            });
        }
        if let Some(first) = seen.insert(id, at) {
            return Err(b.error(
                at,
                &format!("images[{k}].image_id"),
                format!("duplicate image id {id} (first at offset {first})"),
            ));
        }
        out.push(ColmapImage {
            id,
            qvec,
            tvec,
            camera_id,
            name,
            points2d,
        });
    }
    b.finish()?;
    Ok(out)
}

/// Parse `points3D.bin`.
pub fn parse_points3d_bin(bytes: &[u8], source: &str) -> Result<Vec<ColmapPoint3D>, DataError> {
    let mut b = Bin::new(bytes, source);
    let (n, cap) = b.count("num_points", 51)?;
    let mut out = Vec::with_capacity(cap);
    let mut seen = HashMap::with_capacity(cap);
    for k in 0..n {
        let at = b.pos;
        let id = b.u64(&format!("points3D[{k}].point3D_id"))?;
        let mut xyz = [0.0; 3];
        for (j, v) in xyz.iter_mut().enumerate() {
            *v = b.f64(&format!("points3D[{k}].xyz[{j}]"))?;
        }
        let mut rgb = [0u8; 3];
        for (j, v) in rgb.iter_mut().enumerate() {
            *v = b.u8(&format!("points3D[{k}].rgb[{j}]"))?;
        }
        let error = b.f64(&format!("points3D[{k}].error"))?;
        let (m, cap2) = b.count(&format!("points3D[{k}].track_length"), 8)?;
        let mut track = Vec::with_capacity(cap2);
        for j in 0..m {
            track.push(TrackElement {
                image_id: b.u32(&format!("points3D[{k}].track[{j}].image_id"))?,
                point2d_idx: b.u32(&format!("points3D[{k}].track[{j}].point2D_idx"))?,
            });
        }
        if let Some(first) = seen.insert(id, at) {
            return Err(b.error(
                at,
                &format!("points3D[{k}].point3D_id"),
                format!("duplicate point id {id} (first at offset {first})"),
            ));
        }
        out.push(ColmapPoint3D {
            id,
            xyz: Vector3::from(xyz),
            rgb,
            error,
            track,
        });
    }
    b.finish()?;
    Ok(out)
}

/// `cameras.bin` bytes.
pub fn encode_cameras_bin(cameras: &[ColmapCamera]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(&(cameras.len() as u64).to_le_bytes());
    for c in cameras {
        out.extend_from_slice(&c.id.to_le_bytes());
        out.extend_from_slice(&c.model.id().to_le_bytes());
        out.extend_from_slice(&c.width.to_le_bytes());
        out.extend_from_slice(&c.height.to_le_bytes());
        for p in &c.params {
            out.extend_from_slice(&p.to_le_bytes());
        }
    }
    out
}

/// `images.bin` bytes.
pub fn encode_images_bin(images: &[ColmapImage]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(&(images.len() as u64).to_le_bytes());
    for im in images {
        out.extend_from_slice(&im.id.to_le_bytes());
        for v in im.qvec.iter().chain(im.tvec.iter()) {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&im.camera_id.to_le_bytes());
        out.extend_from_slice(im.name.as_bytes());
        out.push(0);
        out.extend_from_slice(&(im.points2d.len() as u64).to_le_bytes());
        for p in &im.points2d {
            out.extend_from_slice(&p.x.to_le_bytes());
            out.extend_from_slice(&p.y.to_le_bytes());
            out.extend_from_slice(&p.point3d_id.unwrap_or(u64::MAX).to_le_bytes());
        }
    }
    out
}

/// `points3D.bin` bytes.
pub fn encode_points3d_bin(points: &[ColmapPoint3D]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(&(points.len() as u64).to_le_bytes());
    for p in points {
        out.extend_from_slice(&p.id.to_le_bytes());
        for v in p.xyz.iter() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&p.rgb);
        out.extend_from_slice(&p.error.to_le_bytes());
        out.extend_from_slice(&(p.track.len() as u64).to_le_bytes());
        for t in &p.track {
            out.extend_from_slice(&t.image_id.to_le_bytes());
            out.extend_from_slice(&t.point2d_idx.to_le_bytes());
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Dense depth maps

/// Parse a COLMAP dense depth map (`*.geometric.bin`, `*.photometric.bin`); see the module
/// documentation for the layout. Only one-channel maps are depth (normal maps have three).
pub fn parse_depth_map(bytes: &[u8], source: &str) -> Result<DepthMap, DataError> {
    let err = |offset: usize, field: &str, message: String| DataError::Binary {
        file: source.to_string(),
        offset: offset as u64,
        field: field.to_string(),
        message,
    };
    let mut pos = 0usize;
    let mut dims = [0u64; 3];
    for (k, field) in ["width", "height", "channels"].iter().enumerate() {
        // `operator>>` skips leading whitespace before each number.
        while bytes.get(pos).is_some_and(|b| b.is_ascii_whitespace()) {
            pos += 1;
        }
        let start = pos;
        let mut v: u64 = 0;
        while let Some(d) = bytes.get(pos).filter(|b| b.is_ascii_digit()) {
            v = v
                .checked_mul(10)
                .and_then(|v| v.checked_add(u64::from(d - b'0')))
                .ok_or_else(|| err(start, field, "number too large".into()))?;
            pos += 1;
        }
        if pos == start {
            return Err(err(
                start,
                field,
                "expected a decimal number in the header `width&height&channels&`".into(),
            ));
        }
        if bytes.get(pos) != Some(&b'&') {
            return Err(err(pos, field, "expected `&` after the number".into()));
        }
        pos += 1;
        dims[k] = v;
    }
    let [width, height, channels] = dims;
    if channels != 1 {
        return Err(err(
            0,
            "channels",
            format!("a depth map has 1 channel, found {channels}"),
        ));
    }
    let w = u32::try_from(width).map_err(|_| err(0, "width", format!("{width} too large")))?;
    let h = u32::try_from(height).map_err(|_| err(0, "height", format!("{height} too large")))?;
    if w == 0 || h == 0 {
        return Err(err(0, "width", format!("empty depth map {w}x{h}")));
    }
    let data = &bytes[pos..];
    let expected = (w as usize)
        .checked_mul(h as usize)
        .and_then(|n| n.checked_mul(4));
    if expected != Some(data.len()) {
        return Err(err(
            pos,
            "data",
            format!(
                "{w}x{h} float32 values need {} bytes, found {}",
                expected.map_or("too many".to_string(), |e| e.to_string()),
                data.len()
            ),
        ));
    }
    let depth_m = data
        .chunks_exact(4)
        .map(|c| {
            let d = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            if d.is_finite() && d > 0.0 {
                d
            } else {
                0.0
            }
        })
        .collect();
    Ok(DepthMap {
        width: w,
        height: h,
        depth_m,
    })
}

/// Read a COLMAP dense depth map from disk.
pub fn read_depth_map(path: &Path) -> Result<DepthMap, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    parse_depth_map(&bytes, &path.display().to_string())
}

/// Encode a depth map in COLMAP's format (one channel).
pub fn encode_depth_map(depth: &DepthMap) -> Vec<u8> {
    let mut out = format!("{}&{}&1&", depth.width, depth.height).into_bytes();
    out.reserve(depth.depth_m.len() * 4);
    for d in &depth.depth_m {
        out.extend_from_slice(&d.to_le_bytes());
    }
    out
}

/// Write a depth map in COLMAP's format.
pub fn write_depth_map(path: &Path, depth: &DepthMap) -> Result<(), DataError> {
    if depth.depth_m.len() != depth.width as usize * depth.height as usize {
        return Err(DataError::Invalid {
            file: path.display().to_string(),
            message: format!(
                "depth map of {}x{} holds {} values",
                depth.width,
                depth.height,
                depth.depth_m.len()
            ),
        });
    }
    write_atomic(path, &encode_depth_map(depth))
}

// ---------------------------------------------------------------------------------------------
// Model folders

fn file_name(format: ModelFormat, stem: &str) -> String {
    format!("{stem}.{}", format.ext())
}

/// Which complete model a folder holds: `.bin` if `cameras.bin` and `images.bin` exist, else
/// `.txt` likewise, else `None`.
pub fn detect_model_format(dir: &Path) -> Option<ModelFormat> {
    [ModelFormat::Binary, ModelFormat::Text]
        .into_iter()
        .find(|f| {
            dir.join(file_name(*f, "cameras")).is_file()
                && dir.join(file_name(*f, "images")).is_file()
        })
}

/// Read the model in `dir` (`.bin` preferred over `.txt`). `points3D` may be absent (warning).
pub fn read_model(dir: &Path) -> Result<ColmapModel, DataError> {
    let format = detect_model_format(dir).ok_or_else(|| DataError::Layout {
        path: dir.to_path_buf(),
        message:
            "no COLMAP model: expected cameras.bin and images.bin, or cameras.txt and images.txt"
                .into(),
    })?;
    read_model_as(dir, format)
}

/// Read the model in `dir` in the given format.
pub fn read_model_as(dir: &Path, format: ModelFormat) -> Result<ColmapModel, DataError> {
    let path = |stem: &str| dir.join(file_name(format, stem));
    let (cam_p, img_p, pts_p) = (path("cameras"), path("images"), path("points3D"));
    let name = |p: &Path| p.display().to_string();
    let (cameras, images) = match format {
        ModelFormat::Text => (
            parse_cameras_txt(&read_text(&cam_p)?, &name(&cam_p))?,
            parse_images_txt(&read_text(&img_p)?, &name(&img_p))?,
        ),
        ModelFormat::Binary => (
            parse_cameras_bin(&read_bytes(&cam_p)?, &name(&cam_p))?,
            parse_images_bin(&read_bytes(&img_p)?, &name(&img_p))?,
        ),
    };
    let mut missing_points = false;
    let points = if pts_p.is_file() {
        match format {
            ModelFormat::Text => parse_points3d_txt(&read_text(&pts_p)?, &name(&pts_p))?,
            ModelFormat::Binary => parse_points3d_bin(&read_bytes(&pts_p)?, &name(&pts_p))?,
        }
    } else {
        missing_points = true;
        Vec::new()
    };
    let mut model = ColmapModel::from_parts(cameras, images, points, &dir.display().to_string())?;
    if missing_points {
        model.report.warnings.push(format!(
            "{}: missing, model read without 3D points",
            name(&pts_p)
        ));
    }
    Ok(model)
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, DataError> {
    std::fs::read(path).map_err(|e| DataError::io(path, e))
}

/// Check that a model can be written and read back (finite numbers, parameter counts, names).
fn check_writable(dir: &Path, model: &ColmapModel, format: ModelFormat) -> Result<(), DataError> {
    let invalid = |message: String| DataError::Invalid {
        file: dir.display().to_string(),
        message,
    };
    for c in &model.cameras {
        if c.params.len() != c.model.num_params() {
            return Err(invalid(format!(
                "camera {}: {} needs {} parameters, has {}",
                c.id,
                c.model.name(),
                c.model.num_params(),
                c.params.len()
            )));
        }
        if c.params.iter().any(|p| !p.is_finite()) {
            return Err(invalid(format!("camera {}: non-finite parameter", c.id)));
        }
    }
    for im in &model.images {
        let finite = im.qvec.iter().chain(im.tvec.iter()).all(|v| v.is_finite())
            && im
                .points2d
                .iter()
                .all(|p| p.x.is_finite() && p.y.is_finite());
        if !finite {
            return Err(invalid(format!("image {}: non-finite value", im.id)));
        }
        let bad_name = match format {
            ModelFormat::Text => {
                im.name.is_empty() || im.name.trim() != im.name || im.name.contains(['\n', '\r'])
            }
            ModelFormat::Binary => im.name.contains('\0'),
        };
        if bad_name {
            return Err(invalid(format!(
                "image {}: name {:?} cannot be written in {} form",
                im.id,
                im.name,
                format.ext()
            )));
        }
    }
    for p in &model.points {
        if !(p.xyz.iter().all(|v| v.is_finite()) && p.error.is_finite()) {
            return Err(invalid(format!("point {}: non-finite value", p.id)));
        }
    }
    Ok(())
}

/// Write `cameras.txt`, `images.txt` and `points3D.txt` into `dir` (created if needed).
pub fn write_model_txt(dir: &Path, model: &ColmapModel) -> Result<(), DataError> {
    check_writable(dir, model, ModelFormat::Text)?;
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    write_atomic(
        &dir.join("cameras.txt"),
        format_cameras_txt(&model.cameras).as_bytes(),
    )?;
    write_atomic(
        &dir.join("images.txt"),
        format_images_txt(&model.images).as_bytes(),
    )?;
    write_atomic(
        &dir.join("points3D.txt"),
        format_points3d_txt(&model.points).as_bytes(),
    )
}

/// Write `cameras.bin`, `images.bin` and `points3D.bin` into `dir` (created if needed).
pub fn write_model_bin(dir: &Path, model: &ColmapModel) -> Result<(), DataError> {
    check_writable(dir, model, ModelFormat::Binary)?;
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    write_atomic(
        &dir.join("cameras.bin"),
        &encode_cameras_bin(&model.cameras),
    )?;
    write_atomic(&dir.join("images.bin"), &encode_images_bin(&model.images))?;
    write_atomic(
        &dir.join("points3D.bin"),
        &encode_points3d_bin(&model.points),
    )
}

/// The scene name for a model folder: the folder's name, or that of the nearest ancestor whose
/// name is not a generic COLMAP folder name (`sparse`, `0`, `reconstruction`, `dense`, ...).
fn scene_name(dir: &Path) -> String {
    let generic = |s: &str| {
        matches!(
            s,
            "sparse" | "dense" | "reconstruction" | "model" | "models" | "colmap" | "." | ".."
        ) || s.chars().all(|c| c.is_ascii_digit())
    };
    let abs = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    abs.ancestors()
        .filter_map(|p| p.file_name().and_then(|n| n.to_str()))
        .find(|n| !generic(n))
        .or_else(|| dir.file_name().and_then(|n| n.to_str()))
        .unwrap_or("colmap")
        .to_string()
}

fn read_test_list(path: &Path) -> Result<Option<HashSet<String>>, DataError> {
    if !path.is_file() {
        return Ok(None);
    }
    let text = read_text(path)?;
    Ok(Some(
        text.lines()
            .map(str::trim)
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
            .map(str::to_string)
            .collect(),
    ))
}

fn find_depth(dir: &Path, name: &str) -> Option<PathBuf> {
    for base in [dir.join("stereo"), dir.join("..").join("stereo")] {
        for kind in ["geometric", "photometric"] {
            let p = base.join("depth_maps").join(format!("{name}.{kind}.bin"));
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// Build a [`Scene`] from the COLMAP model in `dir` (see the module documentation).
pub fn open_scene(dir: &Path) -> Result<Scene, DataError> {
    let model = read_model(dir)?;
    let source = dir.display().to_string();
    let mut report = model.report.clone();
    let test_path = dir.join("test.txt");
    let test = read_test_list(&test_path)?;

    let mut cameras: HashMap<u32, Option<PinholeCamera>> = HashMap::new();
    for c in &model.cameras {
        let pin = match c.to_pinhole() {
            Ok(p) => {
                if c.has_distortion() {
                    report.warnings.push(format!(
                        "{source}: camera {} ({}) has distortion {:?}; frames use its pinhole part only",
                        c.id,
                        c.model.name(),
                        c.distortion()
                    ));
                }
                Some(p)
            }
            Err(e) => {
                report.warnings.push(format!(
                    "{source}: camera {}: {e}; its images are skipped",
                    c.id
                ));
                None
            }
        };
        cameras.insert(c.id, pin);
    }

    let mut images: Vec<&ColmapImage> = model.images.iter().collect();
    images.sort_by_key(|i| i.id);
    let mut frames = Vec::with_capacity(images.len());
    let mut names = HashSet::with_capacity(images.len());
    for im in images {
        names.insert(im.name.as_str());
        let Some(camera) = cameras.get(&im.camera_id).copied().flatten() else {
            report.skipped += 1;
            continue;
        };
        let pose = im.pose().map_err(|e| DataError::Invalid {
            file: source.clone(),
            message: format!("image {} ({}): {e}", im.id, im.name),
        })?;
        let own = dir.join("images").join(&im.name);
        let parent = dir.join("..").join("images").join(&im.name);
        let image_path = if !own.exists() && parent.exists() {
            parent
        } else {
            own
        };
        let split = match &test {
            Some(t) if t.contains(&im.name) => Split::Test,
            _ => Split::Train,
        };
        frames.push(Frame {
            name: im.name.clone(),
            image_path,
            pose,
            camera,
            depth: find_depth(dir, &im.name).map(|path| DepthSource::ColmapBin { path }),
            split,
            sequence: None,
        });
    }
    if let Some(t) = &test {
        let unknown = t.iter().filter(|n| !names.contains(n.as_str())).count();
        if unknown > 0 {
            report.warnings.push(format!(
                "{}: {unknown} listed images are not in the model",
                test_path.display()
            ));
        }
    }
    Ok(Scene {
        name: scene_name(dir),
        root: dir.to_path_buf(),
        frames,
        report,
    })
}

/// At most 40 characters of `s`, for messages about arbitrary input.
fn truncate(s: &str) -> String {
    if s.chars().count() <= 40 {
        s.to_string()
    } else {
        let mut t: String = s.chars().take(40).collect();
        t.push('…');
        t
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn data_dir() -> Option<PathBuf> {
        let root = crate::real_data_dir();
        let p = Path::new(&root).join("colmap/maupertuis");
        if p.join("reconstruction/cameras.txt").is_file() {
            Some(p)
        } else {
            eprintln!(
                "skipping: real COLMAP model {} not found (set RELOC_DATA)",
                p.display()
            );
            None
        }
    }

    const CAMERAS: &str = "# comment\n\
        1 SIMPLE_PINHOLE 640 480 500 320.5 240.5\n\
        \n\
        2 OPENCV 100 50 80 81 50 25 0.1 -0.01 0.001 0.002\n\
        3 OPENCV_FISHEYE 100 50 80 81 50 25 0 0 0 0\n";
    // Image 1: identity rotation, t = (0, 0, 5): the camera centre is (0, 0, -5). Its 2D points:
    // (330.5, 240.5) observes point 7, (1, 2) observes nothing. Image 2 has no observations.
    const IMAGES: &str = "# Image list\n\
        1 1 0 0 0 0 0 5 1 a b.png\n\
        330.5 240.5 7 1 2 -1\n\
        2 0.7071067811865476 0 0 0.7071067811865476 1 2 3 2 dir/c.jpg\n\
        \n";
    // Point 7 at (0.1, 0, 0): 5 m in front of camera 1, 0.1 m to the right.
    const POINTS: &str = "7 0.1 0 0 255 0 10 0.5 1 0\n";

    fn tiny() -> ColmapModel {
        ColmapModel::from_parts(
            parse_cameras_txt(CAMERAS, "cameras.txt").unwrap(),
            parse_images_txt(IMAGES, "images.txt").unwrap(),
            parse_points3d_txt(POINTS, "points3D.txt").unwrap(),
            "tiny",
        )
        .unwrap()
    }

    #[test]
    fn tiny_text_model_by_hand() {
        let m = tiny();
        assert_eq!((m.cameras.len(), m.images.len(), m.points.len()), (3, 2, 1));
        let c1 = m.camera(1).unwrap().to_pinhole().unwrap();
        assert_eq!((c1.fx, c1.fy, c1.cx, c1.cy), (500.0, 500.0, 320.0, 240.0));
        let c2 = m.camera(2).unwrap();
        assert_eq!(c2.distortion(), &[0.1, -0.01, 0.001, 0.002]);
        let p2 = c2.to_pinhole().unwrap();
        assert_eq!((p2.fx, p2.fy, p2.cx, p2.cy), (80.0, 81.0, 49.5, 24.5));
        assert!(m.camera(3).unwrap().to_pinhole().is_err());
        assert!(m
            .report
            .warnings
            .iter()
            .any(|w| w.contains("OPENCV_FISHEYE")));

        let im = m.image(1).unwrap();
        assert_eq!(im.name, "a b.png");
        assert_eq!(
            im.points2d,
            vec![
                ColmapPoint2D {
                    x: 330.5,
                    y: 240.5,
                    point3d_id: Some(7)
                },
                ColmapPoint2D {
                    x: 1.0,
                    y: 2.0,
                    point3d_id: None
                },
            ]
        );
        let pose = im.pose().unwrap();
        assert!((pose.centre_world - Vector3::new(0.0, 0.0, -5.0)).norm() < 1e-12);
        // Point 7 = (0.1, 0, 0) is (0.1, 0, 5) in camera 1: u = 500·0.02 + 320 = 330 (OpenCV),
        // which is 330.5 in COLMAP's convention, as written.
        let pc = pose.cam_from_world_point(&m.points[0].xyz);
        let uv = c1.project(&pc).unwrap();
        assert!((uv.x - 330.0).abs() < 1e-9 && (uv.y - 240.0).abs() < 1e-9);
        let im2 = m.image(2).unwrap();
        assert!(im2.points2d.is_empty());
        assert_eq!(im2.name, "dir/c.jpg");
        // cam_from_world Rz(90°), t = (1,2,3): centre = -Rᵀt = -(2,-1,3).
        let p = im2.pose().unwrap();
        assert!((p.centre_world - Vector3::new(-2.0, 1.0, -3.0)).norm() < 1e-12);
        assert_eq!(
            m.points[0].track,
            vec![TrackElement {
                image_id: 1,
                point2d_idx: 0
            }]
        );
        assert_eq!(m.points[0].rgb, [255, 0, 10]);
    }

    #[test]
    fn text_and_binary_roundtrip() {
        let m = tiny();
        let txt = format_images_txt(&m.images);
        assert_eq!(parse_images_txt(&txt, "x").unwrap(), m.images);
        assert_eq!(
            parse_cameras_txt(&format_cameras_txt(&m.cameras), "x").unwrap(),
            m.cameras
        );
        assert_eq!(
            parse_points3d_txt(&format_points3d_txt(&m.points), "x").unwrap(),
            m.points
        );
        assert_eq!(
            parse_cameras_bin(&encode_cameras_bin(&m.cameras), "x").unwrap(),
            m.cameras
        );
        assert_eq!(
            parse_images_bin(&encode_images_bin(&m.images), "x").unwrap(),
            m.images
        );
        assert_eq!(
            parse_points3d_bin(&encode_points3d_bin(&m.points), "x").unwrap(),
            m.points
        );
        // Extreme values survive the text form.
        let mut c = m.cameras[0].clone();
        c.params = vec![1e-300, 1.5e200, -0.000001234];
        let back = parse_cameras_txt(&format_cameras_txt(&[c.clone()]), "x").unwrap();
        assert_eq!(back[0].params, c.params);
    }

    #[test]
    fn binary_layout_by_hand() {
        // One SIMPLE_PINHOLE camera, id 5, 4x3, params (2, 1.5, 1.0).
        let mut b = 1u64.to_le_bytes().to_vec();
        b.extend(5u32.to_le_bytes());
        b.extend(0i32.to_le_bytes());
        b.extend(4u64.to_le_bytes());
        b.extend(3u64.to_le_bytes());
        for p in [2.0f64, 1.5, 1.0] {
            b.extend(p.to_le_bytes());
        }
        let cams = parse_cameras_bin(&b, "c.bin").unwrap();
        assert_eq!(cams[0].id, 5);
        assert_eq!(cams[0].model, CameraModel::SimplePinhole);
        assert_eq!((cams[0].width, cams[0].height), (4, 3));
        assert_eq!(encode_cameras_bin(&cams), b);
        // Truncated: error names the offset and field of the missing parameter.
        match parse_cameras_bin(&b[..b.len() - 3], "c.bin") {
            Err(DataError::Binary { offset, field, .. }) => {
                assert_eq!((offset, field.as_str()), (48, "cameras[0].params[2]"));
            }
            other => panic!("{other:?}"),
        }
        let mut bad = b.clone();
        bad[12..16].copy_from_slice(&99i32.to_le_bytes());
        let e = parse_cameras_bin(&bad, "c.bin").unwrap_err().to_string();
        assert!(e.contains("offset 12") && e.contains("model id 99"), "{e}");
        let mut extra = b.clone();
        extra.push(0);
        assert!(parse_cameras_bin(&extra, "c.bin").is_err());
    }

    #[test]
    fn huge_binary_counts_do_not_allocate() {
        for parse in [
            |b: &[u8]| parse_cameras_bin(b, "h").map(|_| ()),
            |b: &[u8]| parse_images_bin(b, "h").map(|_| ()),
            |b: &[u8]| parse_points3d_bin(b, "h").map(|_| ()),
        ] {
            assert!(parse(&u64::MAX.to_le_bytes()).is_err());
        }
        // An image whose point count is huge.
        let mut b = 1u64.to_le_bytes().to_vec();
        b.extend(1u32.to_le_bytes());
        for v in [1.0f64, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] {
            b.extend(v.to_le_bytes());
        }
        b.extend(1u32.to_le_bytes());
        b.extend(b"x\0");
        b.extend(u64::MAX.to_le_bytes());
        let e = parse_images_bin(&b, "h").unwrap_err().to_string();
        assert!(e.contains("points2D[0].x"), "{e}");
    }

    #[test]
    fn all_camera_models_have_consistent_tables() {
        for (i, m) in CameraModel::ALL.iter().enumerate() {
            assert_eq!(m.id(), i as i32);
            assert_eq!(CameraModel::from_id(i as i32), Some(*m));
            assert_eq!(CameraModel::from_name(m.name()), Some(*m));
            assert!(m.num_intrinsic_params() <= m.num_params());
        }
        assert_eq!(CameraModel::from_id(18), None);
        assert_eq!(CameraModel::from_id(-1), None);
        assert_eq!(CameraModel::RadTanThinPrismFisheye.num_params(), 16);
    }

    #[test]
    fn malformed_text_names_line_and_field() {
        let cams: &[(&str, usize, &str)] = &[
            ("1 PINHOLE 10 10 1 1 1\n", 1, "PARAMS"),
            ("#\n1 NOPE 10 10 1 1 1\n", 2, "MODEL"),
            ("x PINHOLE 10 10 1 1 1 1\n", 1, "CAMERA_ID"),
            ("1 PINHOLE -10 10 1 1 1 1\n", 1, "WIDTH"),
            ("1 PINHOLE 10 10 1 1 inf 1\n", 1, "PARAMS[2]"),
            (
                "1 SIMPLE_PINHOLE 1 1 1 1 1\n1 SIMPLE_PINHOLE 1 1 1 1 1\n",
                2,
                "CAMERA_ID",
            ),
        ];
        for (text, line, field) in cams {
            check(
                parse_cameras_txt(text, "c.txt").map(|_| ()),
                *line,
                field,
                text,
            );
        }
        let imgs: &[(&str, usize, &str)] = &[
            ("1 1 0 0 0 0 0 0 1\n\n", 1, "NAME"),
            ("1 0 0 0 0 0 0 0 1 a\n\n", 1, "QW QX QY QZ"),
            ("1 1 0 0 0 0 0 0 1 a\n1 2\n", 2, "POINTS2D"),
            ("1 1 0 0 0 0 0 0 1 a\n1 2 -2\n", 2, "POINTS2D[0].POINT3D_ID"),
            ("1 1 0 0 x 0 0 0 1 a\n\n", 1, "QZ"),
            (
                "1 1 0 0 0 0 0 0 1 a\n\n1 1 0 0 0 0 0 0 1 b\n\n",
                3,
                "IMAGE_ID",
            ),
        ];
        for (text, line, field) in imgs {
            check(
                parse_images_txt(text, "i.txt").map(|_| ()),
                *line,
                field,
                text,
            );
        }
        let pts: &[(&str, usize, &str)] = &[
            ("1 0 0 0 1 2 3 0.5 1\n", 1, "TRACK"),
            ("1 0 0 0 1 2 256 0.5\n", 1, "B"),
            ("1 0 0 0 1 2 3 0.5 1 x\n", 1, "TRACK[0].POINT2D_IDX"),
        ];
        for (text, line, field) in pts {
            check(
                parse_points3d_txt(text, "p.txt").map(|_| ()),
                *line,
                field,
                text,
            );
        }
    }

    fn check(r: Result<(), DataError>, line: usize, field: &str, text: &str) {
        match r {
            Err(DataError::Parse {
                line: l,
                field: f,
                message,
                ..
            }) => {
                assert_eq!((l, f.as_str()), (line, field), "{text:?}: {message}");
            }
            other => panic!("{text:?}: expected a parse error, got {other:?}"),
        }
    }

    #[test]
    fn model_checks_references() {
        let mut images = parse_images_txt(IMAGES, "i").unwrap();
        images[0].camera_id = 42;
        let e = ColmapModel::from_parts(
            parse_cameras_txt(CAMERAS, "c").unwrap(),
            images,
            vec![],
            "m",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("camera 42"), "{e}");
        let mut images = parse_images_txt(IMAGES, "i").unwrap();
        images[1].qvec = [2.0, 0.0, 0.0, 0.0];
        let m = ColmapModel::from_parts(
            parse_cameras_txt(CAMERAS, "c").unwrap(),
            images,
            vec![],
            "m",
        )
        .unwrap();
        assert_eq!(m.report.non_unit_quaternions, 1);
    }

    #[test]
    fn depth_map_layout_by_hand() {
        // 3 wide, 2 high: row-major values 1..6, with an invalid NaN and a negative value.
        let mut b = b"3&2&1&".to_vec();
        for v in [1.0f32, 2.0, f32::NAN, 4.0, -5.0, 6.0] {
            b.extend(v.to_le_bytes());
        }
        let d = parse_depth_map(&b, "d.bin").unwrap();
        assert_eq!((d.width, d.height), (3, 2));
        assert_eq!(d.get(1, 0), 2.0);
        assert_eq!(d.get(0, 1), 4.0);
        assert_eq!(d.get(2, 1), 6.0);
        assert_eq!((d.get(2, 0), d.get(1, 1)), (0.0, 0.0));
        let again = parse_depth_map(&encode_depth_map(&d), "d.bin").unwrap();
        assert_eq!(again, d);
        for (bytes, field) in [
            (&b"3&2&3&"[..], "channels"),
            (&b"3&2&1&\0\0"[..], "data"),
            (&b"3&x&1&"[..], "height"),
            (&b"3&2"[..], "height"),
            (&b"0&2&1&"[..], "width"),
            (&b"99999999999999999999999&1&1&"[..], "width"),
            (&b"4294967296&1&1&"[..], "width"),
            (&b"65536&65536&1&"[..], "data"),
        ] {
            match parse_depth_map(bytes, "d.bin") {
                Err(DataError::Binary { field: f, .. }) => assert_eq!(f, field, "{bytes:?}"),
                other => panic!("{bytes:?}: {other:?}"),
            }
        }
    }

    #[test]
    fn open_scene_with_test_list_and_depth() {
        let tmp = tempfile::tempdir().unwrap();
        let dense = tmp.path().join("garden");
        let sparse = dense.join("sparse");
        let mut m = tiny();
        m.images.retain(|i| i.camera_id != 3);
        write_model_bin(&sparse, &m).unwrap();
        std::fs::write(
            sparse.join("test.txt"),
            "# test images\ndir/c.jpg\nmissing.png\n",
        )
        .unwrap();
        std::fs::create_dir_all(dense.join("images/dir")).unwrap();
        std::fs::write(dense.join("images/dir/c.jpg"), b"").unwrap();
        std::fs::create_dir_all(dense.join("stereo/depth_maps")).unwrap();
        write_depth_map(
            &dense.join("stereo/depth_maps/a b.png.photometric.bin"),
            &DepthMap::new(2, 2),
        )
        .unwrap();
        let s = open_scene(&sparse).unwrap();
        assert_eq!(s.name, "garden");
        assert_eq!(s.frames.len(), 2);
        assert_eq!((s.count(Split::Train), s.count(Split::Test)), (1, 1));
        let a = &s.frames[0];
        assert_eq!(a.name, "a b.png");
        assert_eq!(a.image_path, sparse.join("images/a b.png"));
        assert!(
            matches!(&a.depth, Some(DepthSource::ColmapBin { path }) if path.ends_with("a b.png.photometric.bin"))
        );
        let c = &s.frames[1];
        assert_eq!(c.split, Split::Test);
        assert_eq!(c.image_path, sparse.join("../images/dir/c.jpg"));
        assert!(c.depth.is_none());
        assert!(
            s.report
                .warnings
                .iter()
                .any(|w| w.contains("1 listed images")),
            "{:?}",
            s.report.warnings
        );
        assert!(s.report.warnings.iter().any(|w| w.contains("distortion")));
        assert!(read_model(&tmp.path().join("nothing")).is_err());
    }

    #[test]
    fn real_maupertuis_model() {
        let Some(root) = data_dir() else { return };
        let dir = root.join("reconstruction");
        let m = read_model(&dir).unwrap();
        assert_eq!(
            (m.cameras.len(), m.images.len(), m.points.len()),
            (1, 4, 1039)
        );
        assert_eq!(m.cameras[0].model, CameraModel::SimplePinhole);
        assert_eq!(m.report.non_unit_quaternions, 0);
        assert!(m.report.warnings.is_empty(), "{:?}", m.report.warnings);
        let cam = m.cameras[0].to_pinhole().unwrap();
        assert_eq!(
            (cam.width, cam.height, cam.cx, cam.cy),
            (1919, 1079, 959.0, 539.0)
        );
        // "mean observations per image: 838.75" counts the 2D points with a 3D point.
        let observed =
            |i: &ColmapImage| i.points2d.iter().filter(|p| p.point3d_id.is_some()).count();
        assert_eq!(m.images.iter().map(observed).sum::<usize>(), 4 * 838 + 3);
        // Project every 3D point into every image of its track (OpenCV convention) and compare
        // with the observed 2D point (COLMAP convention minus 0.5).
        let poses: HashMap<u32, Pose> =
            m.images.iter().map(|i| (i.id, i.pose().unwrap())).collect();
        let (mut n, mut close, mut errors) = (0usize, 0usize, Vec::new());
        for p in &m.points {
            for t in &p.track {
                let im = m.image(t.image_id).unwrap();
                let obs = im.points2d[t.point2d_idx as usize];
                assert_eq!(obs.point3d_id, Some(p.id));
                let uv = cam
                    .project(&poses[&t.image_id].cam_from_world_point(&p.xyz))
                    .unwrap();
                let e = ((uv.x - (obs.x - 0.5)).powi(2) + (uv.y - (obs.y - 0.5)).powi(2)).sqrt();
                n += 1;
                close += usize::from(e < 2.0);
                errors.push(e);
            }
        }
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        eprintln!("maupertuis: {n} observations, {close} within 2 px, median {median:.3} px");
        assert!(
            close as f64 >= 0.95 * n as f64,
            "{close}/{n}, median {median}"
        );
        assert!(median < 1.0, "{median}");

        // Round trip txt -> bin -> txt, and the Scene.
        let tmp = tempfile::tempdir().unwrap();
        write_model_bin(&tmp.path().join("bin"), &m).unwrap();
        let b = read_model(&tmp.path().join("bin")).unwrap();
        assert_eq!(
            detect_model_format(&tmp.path().join("bin")),
            Some(ModelFormat::Binary)
        );
        write_model_txt(&tmp.path().join("txt"), &b).unwrap();
        let t = read_model(&tmp.path().join("txt")).unwrap();
        assert_eq!(t, m);
        assert_eq!(b, m);
        let s = open_scene(&dir).unwrap();
        assert_eq!(s.name, "maupertuis");
        assert_eq!(s.frames.len(), 4);
        assert_eq!(s.count(Split::Train), 4);
        assert!(
            s.frames.iter().all(|f| f.image_path.is_file()),
            "{:?}",
            s.frames[0].image_path
        );
    }
}
