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
//!
//! # Files
//! One job per file: `text` reads and writes the `.txt` model files, `binary` the `.bin`
//! ones, `depth_map` COLMAP's dense depth maps, `model_dir` model folders (detecting, reading
//! and writing a whole model), `scene` the conversion of a model folder to a [`Scene`]; this
//! file holds the shared model types and re-exports every public entry point.
//!
//! [`Scene`]: crate::Scene
//! [`Split::Train`]: crate::Split::Train
//! [`Split::Test`]: crate::Split::Test
//! [`DepthSource::ColmapBin`]: crate::DepthSource::ColmapBin

use std::collections::{HashMap, HashSet};

use nalgebra::{UnitQuaternion, Vector3};
use reloc_geometry::{unit_quaternion_wxyz, GeometryError, PinholeCamera, Pose};

use crate::{DataError, LoadReport};

mod binary;
mod depth_map;
#[cfg(test)]
mod fixtures;
mod model_dir;
mod scene;
mod text;

pub use binary::{
    encode_cameras_bin, encode_images_bin, encode_points3d_bin, parse_cameras_bin,
    parse_images_bin, parse_points3d_bin,
};
pub use depth_map::{encode_depth_map, parse_depth_map, read_depth_map, write_depth_map};
pub use model_dir::{
    detect_model_format, read_model, read_model_as, write_model_bin, write_model_txt,
};
pub use scene::open_scene;
pub use text::{
    format_cameras_txt, format_images_txt, format_points3d_txt, parse_cameras_txt,
    parse_images_txt, parse_points3d_txt,
};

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

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::colmap::fixtures::{data_dir, CAMERAS, IMAGES};
    use crate::Split;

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
