//! NVM_V3 reader and writer (VisualSFM): cameras and points, the format of Cambridge Landmarks'
//! `reconstruction.nvm`.
//!
//! # Format
//! ```text
//! NVM_V3 [FixedK fx cx fy cy]          header (NVM_V3_R9T: rotations as 3x3 matrices, see below)
//! <number of cameras>
//! <name> <focal> <qw qx qy qz> <cx cy cz> <radial distortion> 0     one camera per line
//! <number of points>
//! <x y z> <r g b> <n> n × (<image index> <feature index> <mx> <my>)  one point per line
//! [further models, then `0`, then a PLY section]
//! ```
//! * The quaternion (w first) is the **world-to-camera** rotation (`cam_from_world`), followed by
//!   the **camera centre** in world coordinates — not a translation. The camera axes are
//!   VisualSFM's: x right, y down, z forward, the same as `reloc-geometry`'s, so the pose is
//!   [`Pose`] `{ world_from_cam: q⁻¹, centre_world: c }`.
//! * With the header `NVM_V3_R9T` each camera has nine numbers (the `cam_from_world` rotation
//!   matrix, row-major) and then the `cam_from_world` **translation** `t` instead of the centre
//!   (as VisualSFM's and PBA's readers do).
//! * The radial distortion is VisualSFM's, which *undistorts measurements*
//!   (`m_undistorted = m (1 + k r²)` with `r` the measurement's distance from the image centre in
//!   focal units); it is kept as written. COLMAP's NVM import uses `-k` as the `SIMPLE_RADIAL`
//!   coefficient.
//! * Measurement coordinates `(mx, my)` are in pixels **relative to the image centre** (the
//!   principal point VisualSFM assumes), x right, y down: the pixel position is about
//!   `(mx + width / 2, my + height / 2)`. The image size is not in the file.
//! * A file may hold several models; the first is read and the others are reported in
//!   [`LoadReport::warnings`]. Blank lines are ignored anywhere; fields may be separated by any
//!   whitespace (tabs too), so image names cannot contain whitespace (VisualSFM's own reader has
//!   the same limit). Counts in the file never size an allocation beyond the number of lines
//!   (or fields) actually present.
//!
//! # Writing
//! [`format_nvm`] writes the layout above with the same conventions, so that [`parse_nvm`] reads
//! back the same model: header `NVM_V3` (with `FixedK fx cx fy cy` if
//! [`NvmModel::fixed_calibration`] is set), one line per camera `<name> <focal> <qw qx qy qz>
//! <cx cy cz> <radial distortion> 0` with the `cam_from_world` quaternion (w first, `w >= 0`) and
//! the camera **centre**, one line per point with its measurements (pixels relative to the image
//! centre, as stored in [`NvmMeasurement`]), then `0` (the empty model that ends the model list;
//! no PLY section). Numbers are written as the shortest text that reads back to the same `f64`.
//! [`write_nvm`] first checks that the model can be written and read back (names without
//! whitespace, finite numbers, positive focal lengths, measurement image indices in range).

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Vector3};
use reloc_geometry::{quaternion_to_wxyz, unit_quaternion_wxyz, Pose};

use crate::text::{fmt_f64, parse_f64, parse_int, read_text};
use crate::{DataError, LoadReport};

/// A parsed NVM file: the first model's cameras and points.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct NvmModel {
    pub cameras: Vec<NvmCamera>,
    pub points: Vec<NvmPoint>,
    /// The `FixedK fx cx fy cy` calibration of the header, if present.
    pub fixed_calibration: Option<NvmFixedK>,
    pub report: LoadReport,
}

/// The optional fixed calibration of the header line (`NVM_V3 FixedK fx cx fy cy`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NvmFixedK {
    pub fx: f64,
    pub cx: f64,
    pub fy: f64,
    pub cy: f64,
}

/// One camera (image) of an NVM model.
#[derive(Clone, Debug, PartialEq)]
pub struct NvmCamera {
    /// The image file name as written (e.g. `seq1/frame00001.png`).
    pub name: String,
    /// Focal length in pixels (the same for x and y).
    pub focal_px: f64,
    pub pose: Pose,
    /// VisualSFM's measurement radial distortion, as written (see the module documentation).
    pub radial_distortion: f64,
    /// Norm of the quaternion as written; `1.0` for `NVM_V3_R9T` files (rotation matrices).
    pub input_quaternion_norm: f64,
    /// 1-based line of the camera in the file.
    pub line: usize,
}

/// One 3D point with its observations.
#[derive(Clone, Debug, PartialEq)]
pub struct NvmPoint {
    pub xyz: Vector3<f64>,
    pub rgb: [u8; 3],
    pub measurements: Vec<NvmMeasurement>,
}

/// One observation of a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NvmMeasurement {
    /// Index into [`NvmModel::cameras`] (checked to be in range).
    pub image_index: usize,
    /// Index of the feature in the image's feature file.
    pub feature_index: u32,
    /// Pixels right of the image centre.
    pub x: f64,
    /// Pixels below the image centre.
    pub y: f64,
}

impl NvmModel {
    /// Index of the camera with the given image name, if any.
    pub fn camera_index(&self, name: &str) -> Option<usize> {
        self.cameras.iter().position(|c| c.name == name)
    }
}

/// Read an NVM file from disk.
pub fn read_nvm(path: &Path) -> Result<NvmModel, DataError> {
    let text = read_text(path)?;
    parse_nvm(&text, &path.display().to_string())
}

/// Non-blank lines with their 1-based numbers.
struct Lines<'a> {
    inner: std::iter::Enumerate<std::str::Lines<'a>>,
    total: usize,
    last_line: usize,
}

impl<'a> Lines<'a> {
    fn new(text: &'a str) -> Self {
        Self {
            inner: text.lines().enumerate(),
            total: text.lines().count(),
            last_line: 0,
        }
    }

    fn next_nonblank(&mut self) -> Option<(usize, &'a str)> {
        for (i, line) in self.inner.by_ref() {
            self.last_line = i + 1;
            let line = line.trim();
            if !line.is_empty() {
                return Some((i + 1, line));
            }
        }
        None
    }

    /// Upper bound on the number of lines still to come, to cap allocations.
    fn remaining(&self) -> usize {
        self.total.saturating_sub(self.last_line)
    }
}

/// Parse a count line: a single non-negative integer.
fn parse_count(source: &str, line_no: usize, field: &str, line: &str) -> Result<usize, DataError> {
    let mut tokens = line.split_whitespace();
    let n = parse_int::<usize>(source, line_no, field, tokens.next())?;
    if let Some(extra) = tokens.next() {
        return Err(DataError::parse(
            source,
            line_no,
            field,
            format!("expected a single count, found extra field `{extra}`"),
        ));
    }
    Ok(n)
}

/// Parse NVM_V3 text. `source` names the text in errors and warnings.
pub fn parse_nvm(text: &str, source: &str) -> Result<NvmModel, DataError> {
    let text = crate::text::strip_bom(text);
    let mut lines = Lines::new(text);
    let mut model = NvmModel::default();

    // Header.
    let (header_line, header) = lines
        .next_nonblank()
        .ok_or_else(|| DataError::parse(source, 1, "header", "empty file, expected `NVM_V3`"))?;
    let mut header_tokens = header.split_whitespace();
    let version = header_tokens.next().unwrap_or_default();
    if !version.starts_with("NVM_V3") {
        return Err(DataError::parse(
            source,
            header_line,
            "header",
            format!("expected `NVM_V3`, found `{}`", truncate(version)),
        ));
    }
    let r9t = version.contains("R9T");
    let rest: Vec<&str> = header_tokens.collect();
    if let Some(k) = rest.iter().position(|t| *t == "FixedK") {
        let mut v = [0.0; 4];
        for (j, name) in ["fx", "cx", "fy", "cy"].iter().enumerate() {
            v[j] = parse_f64(
                source,
                header_line,
                &format!("FixedK {name}"),
                rest.get(k + 1 + j).copied(),
            )?;
        }
        model.fixed_calibration = Some(NvmFixedK {
            fx: v[0],
            cx: v[1],
            fy: v[2],
            cy: v[3],
        });
        if rest.len() > k + 5 || k > 0 {
            model.report.warnings.push(format!(
                "{source}:{header_line}: header fields besides `FixedK fx cx fy cy` ignored"
            ));
        }
    } else if !rest.is_empty() {
        model.report.warnings.push(format!(
            "{source}:{header_line}: unknown header fields `{}` ignored",
            truncate(&rest.join(" "))
        ));
    }

    // Cameras.
    let Some((count_line, line)) = lines.next_nonblank() else {
        return Err(DataError::parse(
            source,
            lines.last_line.max(header_line) + 1,
            "camera count",
            "missing: the file ends after the header",
        ));
    };
    let n_cameras = parse_count(source, count_line, "camera count", line)?;
    if n_cameras == 0 {
        model.report.warnings.push(format!(
            "{source}:{count_line}: the first model has no cameras (end-of-models marker)"
        ));
        return Ok(model);
    }
    model.cameras = Vec::with_capacity(n_cameras.min(lines.remaining()));
    for k in 0..n_cameras {
        let Some((line_no, line)) = lines.next_nonblank() else {
            return Err(DataError::parse(
                source,
                lines.last_line + 1,
                format!("camera {k}"),
                format!(
                    "missing: the header announced {n_cameras} cameras, the file ends after {k}"
                ),
            ));
        };
        let cam = parse_camera(source, line_no, line, r9t, &mut model.report)?;
        model.cameras.push(cam);
    }

    // Points.
    let Some((count_line, line)) = lines.next_nonblank() else {
        model.report.warnings.push(format!(
            "{source}: the file ends after the cameras: no point count, no points"
        ));
        return Ok(model);
    };
    let n_points = parse_count(source, count_line, "point count", line)?;
    model.points = Vec::with_capacity(n_points.min(lines.remaining()));
    for k in 0..n_points {
        let Some((line_no, line)) = lines.next_nonblank() else {
            return Err(DataError::parse(
                source,
                lines.last_line + 1,
                format!("point {k}"),
                format!("missing: the header announced {n_points} points, the file ends after {k}"),
            ));
        };
        let point = parse_point(source, line_no, line, model.cameras.len())?;
        model.points.push(point);
    }

    // Further models.
    if let Some((line_no, line)) = lines.next_nonblank() {
        match parse_count(source, line_no, "camera count", line) {
            Ok(0) => {}
            Ok(n) => model.report.warnings.push(format!(
                "{source}:{line_no}: the file holds another model ({n} cameras); only the first model is read"
            )),
            Err(_) => model.report.warnings.push(format!(
                "{source}:{line_no}: unexpected content after the first model ignored"
            )),
        }
    }
    Ok(model)
}

fn parse_camera(
    source: &str,
    line_no: usize,
    line: &str,
    r9t: bool,
    report: &mut LoadReport,
) -> Result<NvmCamera, DataError> {
    let tokens: Vec<&str> = line.split_whitespace().collect();
    let n_rot = if r9t { 9 } else { 4 };
    // name, focal, rotation, 3 numbers, radial distortion, optional trailing 0
    let expected = 1 + 1 + n_rot + 3 + 1;
    if tokens.len() < expected || tokens.len() > expected + 1 {
        let layout = if r9t {
            "<name> <focal> <R 9 numbers> <tx ty tz> <radial> 0"
        } else {
            "<name> <focal> <qw qx qy qz> <cx cy cz> <radial> 0"
        };
        return Err(DataError::parse(
            source,
            line_no,
            "camera",
            format!(
                "expected `{layout}` ({} fields), found {} fields (image names cannot contain spaces)",
                expected + 1,
                tokens.len()
            ),
        ));
    }
    let name = tokens[0].to_string();
    let num = |idx: usize, field: &str| parse_f64(source, line_no, field, tokens.get(idx).copied());
    let focal_px = num(1, "focal length")?;
    if focal_px <= 0.0 {
        return Err(DataError::parse(
            source,
            line_no,
            "focal length",
            format!("must be positive, found {focal_px}"),
        ));
    }
    let (pose, input_quaternion_norm) = if r9t {
        let mut r = [0.0; 9];
        for (j, v) in r.iter_mut().enumerate() {
            *v = num(2 + j, &format!("R[{}][{}]", j / 3, j % 3))?;
        }
        let t = Vector3::new(num(11, "tx")?, num(12, "ty")?, num(13, "tz")?);
        let cam_from_world = Matrix3::from_row_slice(&r);
        let world_from_cam = cam_from_world.transpose();
        let centre = -(world_from_cam * t);
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&world_from_cam);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&centre);
        let (pose, dev) = Pose::from_world_from_cam_matrix(&m)
            .map_err(|e| DataError::parse(source, line_no, "rotation matrix", e.to_string()))?;
        if dev > 1e-3 {
            report.warnings.push(format!(
                "{source}:{line_no}: {name}: rotation orthogonality error {dev:.2e}, projected onto SO(3)"
            ));
        }
        (pose, 1.0)
    } else {
        let q = [num(2, "qw")?, num(3, "qx")?, num(4, "qy")?, num(5, "qz")?];
        let c = Vector3::new(num(6, "cx")?, num(7, "cy")?, num(8, "cz")?);
        let nq = unit_quaternion_wxyz(q[0], q[1], q[2], q[3])
            .map_err(|e| DataError::parse(source, line_no, "quaternion", e.to_string()))?;
        if nq.was_non_unit(1e-3) {
            report.non_unit_quaternions += 1;
            report.warnings.push(format!(
                "{source}:{line_no}: {name}: quaternion norm {:.4}, normalised",
                nq.input_norm
            ));
        }
        (Pose::new(nq.quaternion.inverse(), c), nq.input_norm)
    };
    let radial_idx = 2 + n_rot + 3;
    let radial_distortion = num(radial_idx, "radial distortion")?;
    if let Some(last) = tokens.get(radial_idx + 1) {
        let v = parse_f64(source, line_no, "trailing 0", Some(last))?;
        if v != 0.0 {
            report.warnings.push(format!(
                "{source}:{line_no}: {name}: last camera field is {v}, expected 0"
            ));
        }
    }
    Ok(NvmCamera {
        name,
        focal_px,
        pose,
        radial_distortion,
        input_quaternion_norm,
        line: line_no,
    })
}

fn parse_point(
    source: &str,
    line_no: usize,
    line: &str,
    n_cameras: usize,
) -> Result<NvmPoint, DataError> {
    let mut tokens = line.split_whitespace();
    let mut xyz = [0.0; 3];
    for (v, name) in xyz.iter_mut().zip(["x", "y", "z"]) {
        *v = parse_f64(source, line_no, name, tokens.next())?;
    }
    let mut rgb = [0u8; 3];
    for (v, name) in rgb.iter_mut().zip(["r", "g", "b"]) {
        *v = parse_int::<u8>(source, line_no, name, tokens.next())?;
    }
    let n = parse_int::<usize>(source, line_no, "number of measurements", tokens.next())?;
    let rest: Vec<&str> = tokens.collect();
    if Some(rest.len()) != n.checked_mul(4) {
        return Err(DataError::parse(
            source,
            line_no,
            "measurements",
            format!(
                "{n} measurements announced (4 fields each), found {} fields",
                rest.len()
            ),
        ));
    }
    let mut measurements = Vec::with_capacity(n);
    for (j, m) in rest.chunks_exact(4).enumerate() {
        let image_index = parse_int::<usize>(
            source,
            line_no,
            &format!("measurement {j} image index"),
            Some(m[0]),
        )?;
        if image_index >= n_cameras {
            return Err(DataError::parse(
                source,
                line_no,
                format!("measurement {j} image index"),
                format!("{image_index} out of range: the model has {n_cameras} cameras"),
            ));
        }
        let feature_index = parse_int::<u32>(
            source,
            line_no,
            &format!("measurement {j} feature index"),
            Some(m[1]),
        )?;
        let x = parse_f64(source, line_no, &format!("measurement {j} x"), Some(m[2]))?;
        let y = parse_f64(source, line_no, &format!("measurement {j} y"), Some(m[3]))?;
        measurements.push(NvmMeasurement {
            image_index,
            feature_index,
            x,
            y,
        });
    }
    Ok(NvmPoint {
        xyz: Vector3::from(xyz),
        rgb,
        measurements,
    })
}

/// NVM_V3 text of `model` (see the module documentation, *Writing*): the layout and conventions
/// [`parse_nvm`] reads, so that parsing the text gives back the same cameras (names, focal
/// lengths, poses, radial distortion) and points (positions, colours, measurements). Only
/// [`NvmModel::cameras`], [`NvmModel::points`] and [`NvmModel::fixed_calibration`] are written
/// (`report`, `line` and `input_quaternion_norm` describe a file read, not the model). The text
/// is not checked: a name with whitespace or a non-finite number gives a file that does not read
/// back; [`write_nvm`] checks first.
pub fn format_nvm(model: &NvmModel) -> String {
    let mut s = String::from("NVM_V3");
    if let Some(k) = &model.fixed_calibration {
        let _ = write!(
            s,
            " FixedK {} {} {} {}",
            fmt_f64(k.fx),
            fmt_f64(k.cx),
            fmt_f64(k.fy),
            fmt_f64(k.cy)
        );
    }
    s.push_str("\n\n");
    let _ = writeln!(s, "{}", model.cameras.len());
    for c in &model.cameras {
        // The quaternion is `cam_from_world` (the inverse of `Pose::world_from_cam`), w first;
        // then the camera centre, not the translation.
        let q = quaternion_to_wxyz(&c.pose.world_from_cam.inverse());
        let centre = c.pose.centre_world;
        let _ = write!(s, "{} {}", c.name, fmt_f64(c.focal_px));
        for v in q.iter().chain(centre.iter()) {
            let _ = write!(s, " {}", fmt_f64(*v));
        }
        let _ = writeln!(s, " {} 0", fmt_f64(c.radial_distortion));
    }
    if model.cameras.is_empty() {
        // A camera count of 0 is the end-of-models marker: nothing may follow.
        return s;
    }
    let _ = write!(s, "\n{}\n", model.points.len());
    for p in &model.points {
        let _ = write!(
            s,
            "{} {} {} {} {} {} {}",
            fmt_f64(p.xyz.x),
            fmt_f64(p.xyz.y),
            fmt_f64(p.xyz.z),
            p.rgb[0],
            p.rgb[1],
            p.rgb[2],
            p.measurements.len()
        );
        for m in &p.measurements {
            let _ = write!(
                s,
                " {} {} {} {}",
                m.image_index,
                m.feature_index,
                fmt_f64(m.x),
                fmt_f64(m.y)
            );
        }
        s.push('\n');
    }
    s.push_str("\n0\n");
    s
}

/// Check that [`format_nvm`] gives text that [`parse_nvm`] reads back to `model`: image names
/// non-empty and without whitespace, focal lengths finite and positive, every number finite,
/// measurement image indices in range, and no points without cameras. `source` names the model
/// in the error.
pub fn check_writable(model: &NvmModel, source: &str) -> Result<(), DataError> {
    let invalid = |message: String| DataError::Invalid {
        file: source.to_string(),
        message,
    };
    if let Some(k) = &model.fixed_calibration {
        if ![k.fx, k.cx, k.fy, k.cy].iter().all(|v| v.is_finite()) {
            return Err(invalid("FixedK calibration: non-finite value".into()));
        }
    }
    for (i, c) in model.cameras.iter().enumerate() {
        if c.name.is_empty() || c.name.chars().any(char::is_whitespace) {
            return Err(invalid(format!(
                "camera {i}: name {:?} cannot be written (NVM names are one whitespace-free field)",
                truncate(&c.name)
            )));
        }
        if !(c.focal_px.is_finite() && c.focal_px > 0.0) {
            return Err(invalid(format!(
                "camera {i} ({}): focal length {} is not finite and positive",
                truncate(&c.name),
                c.focal_px
            )));
        }
        let finite = c.radial_distortion.is_finite()
            && c.pose.centre_world.iter().all(|v| v.is_finite())
            && c.pose.world_from_cam.coords.iter().all(|v| v.is_finite());
        if !finite {
            return Err(invalid(format!(
                "camera {i} ({}): non-finite pose or radial distortion",
                truncate(&c.name)
            )));
        }
    }
    if model.cameras.is_empty() && !model.points.is_empty() {
        return Err(invalid(format!(
            "{} points but no cameras: a model without cameras ends the file",
            model.points.len()
        )));
    }
    let n_cameras = model.cameras.len();
    for (k, p) in model.points.iter().enumerate() {
        if !p.xyz.iter().all(|v| v.is_finite()) {
            return Err(invalid(format!("point {k}: non-finite position")));
        }
        for (j, m) in p.measurements.iter().enumerate() {
            if m.image_index >= n_cameras {
                return Err(invalid(format!(
                    "point {k} measurement {j}: image index {} out of range ({n_cameras} cameras)",
                    m.image_index
                )));
            }
            if !(m.x.is_finite() && m.y.is_finite()) {
                return Err(invalid(format!(
                    "point {k} measurement {j}: non-finite coordinates"
                )));
            }
        }
    }
    Ok(())
}

/// Write `model` as an NVM_V3 file at `path` ([`format_nvm`]), after [`check_writable`];
/// atomically (a temporary sibling, then a rename).
pub fn write_nvm(path: &Path, model: &NvmModel) -> Result<(), DataError> {
    check_writable(model, &path.display().to_string())?;
    crate::reloc_layout::write_atomic(path, format_nvm(model).as_bytes())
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
    use reloc_geometry::{quaternion_to_wxyz, PinholeCamera};

    fn real_file() -> Option<std::path::PathBuf> {
        reloc_testdata::data("nvm/aachen-sample/aachen_cvpr2018_db.nvm", "nvm real file")
    }

    const TINY: &str = "NVM_V3\n\n2\n\
        a.jpg 100 1 0 0 0 0 0 -5 0.01 0\n\
        b.jpg\t200 0.7071067811865476 0 0 0.7071067811865476 1 2 3 0 0\n\
        \n1\n1 2 5 10 20 30 2 0 7 10 20 1 3 -1.5 2.5\n\n0\n";

    #[test]
    fn tiny_file_by_hand() {
        let m = parse_nvm(TINY, "tiny.nvm").unwrap();
        assert_eq!(m.cameras.len(), 2);
        assert_eq!(m.points.len(), 1);
        assert!(m.report.warnings.is_empty(), "{:?}", m.report.warnings);
        let a = &m.cameras[0];
        assert_eq!(
            (a.name.as_str(), a.focal_px, a.radial_distortion),
            ("a.jpg", 100.0, 0.01)
        );
        assert_eq!(a.line, 4);
        assert!((a.pose.centre_world - Vector3::new(0.0, 0.0, -5.0)).norm() < 1e-12);
        // Identity rotation, centre (0,0,-5): point (1,2,5) is (1,2,10) in the camera and projects
        // to (10, 20) relative to the centre with f = 100, which is the measurement written.
        let p = &m.points[0];
        assert_eq!(p.rgb, [10, 20, 30]);
        let pc = a.pose.cam_from_world_point(&p.xyz);
        assert!((pc - Vector3::new(1.0, 2.0, 10.0)).norm() < 1e-12);
        let cam = PinholeCamera::new(1, 1, a.focal_px, a.focal_px, 0.0, 0.0).unwrap();
        let uv = cam.project(&pc).unwrap();
        let m0 = p.measurements[0];
        assert_eq!((m0.image_index, m0.feature_index), (0, 7));
        assert!((uv.x - m0.x).abs() < 1e-9 && (uv.y - m0.y).abs() < 1e-9);
        assert_eq!(
            p.measurements[1],
            NvmMeasurement {
                image_index: 1,
                feature_index: 3,
                x: -1.5,
                y: 2.5
            }
        );
        // b: world-to-camera rotation of +90° about z. The camera x axis therefore points along
        // world -y (Rz(90°) maps world (0,-1,0) to (1,0,0)), and the centre is kept as written.
        let b = &m.cameras[1];
        let x_world = b.pose.world_from_cam * Vector3::x();
        assert!((x_world - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        assert!((b.pose.centre_world - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
        let (r, t) = b.pose.cam_from_world();
        let w = quaternion_to_wxyz(&r);
        assert!((w[0] - 0.5f64.sqrt()).abs() < 1e-12 && (w[3] - 0.5f64.sqrt()).abs() < 1e-12);
        // t = -R c = -Rz(90)(1,2,3) = -(-2,1,3)
        assert!((t - Vector3::new(2.0, -1.0, -3.0)).norm() < 1e-12);
    }

    #[test]
    fn non_unit_quaternion_counted_and_extra_models_warned() {
        let text = "NVM_V3_SOMETHING\n1\nc.png 50 2 0 0 0 1 1 1 0 0\n0\n1\nd.png 50 1 0 0 0 1 1 1 0 0\n0\n";
        let m = parse_nvm(text, "x.nvm").unwrap();
        assert_eq!(m.report.non_unit_quaternions, 1);
        assert!((m.cameras[0].input_quaternion_norm - 2.0).abs() < 1e-12);
        assert!(m.points.is_empty());
        assert_eq!(m.cameras.len(), 1);
        assert!(
            m.report
                .warnings
                .iter()
                .any(|w| w.contains("x.nvm:5") && w.contains("another model")),
            "{:?}",
            m.report.warnings
        );
    }

    #[test]
    fn fixed_k_and_r9t() {
        // R = Rz(90°) as cam_from_world, t = (2,-1,-3): centre = -Rᵀt = (1,2,3), same as `b` above.
        let text = "NVM_V3_R9T FixedK 500 320 501 240\r\n1\r\n\
            b.jpg 200 0 -1 0 1 0 0 0 0 1 2 -1 -3 0 0\r\n0\r\n";
        let m = parse_nvm(text, "r9t.nvm").unwrap();
        assert_eq!(
            m.fixed_calibration,
            Some(NvmFixedK {
                fx: 500.0,
                cx: 320.0,
                fy: 501.0,
                cy: 240.0
            })
        );
        let b = &m.cameras[0];
        assert!((b.pose.centre_world - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
        let x_world = b.pose.world_from_cam * Vector3::x();
        assert!(
            (x_world - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-9,
            "{x_world:?}"
        );
        assert_eq!(b.input_quaternion_norm, 1.0);
    }

    #[test]
    fn malformed_input_names_line_and_field() {
        let cases: &[(&str, usize, &str)] = &[
            ("", 1, "header"),
            ("NVM_V2\n1\n", 1, "header"),
            ("NVM_V3\n", 2, "camera count"),
            ("NVM_V3\nthree\n", 2, "camera count"),
            ("NVM_V3\n2 3\n", 2, "camera count"),
            ("NVM_V3\n2\na 1 1 0 0 0 0 0 0 0 0\n", 4, "camera 1"),
            ("NVM_V3\n1\na 1 1 0 0 0 0 0 0 0 0 extra\n", 3, "camera"),
            ("NVM_V3\n1\na x 1 0 0 0 0 0 0 0 0\n", 3, "focal length"),
            ("NVM_V3\n1\na -1 1 0 0 0 0 0 0 0 0\n", 3, "focal length"),
            ("NVM_V3\n1\na 1 1 0 nan 0 0 0 0 0 0\n", 3, "qy"),
            ("NVM_V3\n1\na 1 0 0 0 0 0 0 0 0 0\n", 3, "quaternion"),
            (
                "NVM_V3\n1\na 1 1 0 0 0 0 0 0 0 0\n\n1\n0 0 0 1 2 3 1 1 0 1 1\n",
                6,
                "measurement 0 image index",
            ),
            (
                "NVM_V3\n1\na 1 1 0 0 0 0 0 0 0 0\n1\n0 0 0 1 2 300 0\n",
                5,
                "b",
            ),
            (
                "NVM_V3\n1\na 1 1 0 0 0 0 0 0 0 0\n1\n0 0 0 1 2 3 2 0 0 1 1\n",
                5,
                "measurements",
            ),
            (
                "NVM_V3\n1\na 1 1 0 0 0 0 0 0 0 0\n1\n0 0 0 1 2 3 1 0 -4 1 1\n",
                5,
                "measurement 0 feature index",
            ),
            (
                "NVM_V3\n1\na 1 1 0 0 0 0 0 0 0 0\n2\n0 0 0 1 2 3 0\n",
                6,
                "point 1",
            ),
            (
                "NVM_V3_R9T\n1\na 1 1 0 0 0 1 0 0 0 -1 0 0 0 0 0\n",
                3,
                "rotation matrix",
            ),
        ];
        for (text, line, field) in cases {
            match parse_nvm(text, "bad.nvm") {
                Err(DataError::Parse {
                    file,
                    line: l,
                    field: f,
                    message,
                }) => {
                    assert_eq!(file, "bad.nvm");
                    assert_eq!((l, f.as_str()), (*line, *field), "{text:?}: {message}");
                }
                other => panic!("{text:?}: expected a parse error, got {other:?}"),
            }
        }
    }

    #[test]
    fn huge_counts_do_not_allocate() {
        let text = format!("NVM_V3\n{}\n", usize::MAX);
        assert!(parse_nvm(&text, "h.nvm").is_err());
        let text = "NVM_V3\n1\na 1 1 0 0 0 0 0 0 0 0\n18446744073709551615\n";
        let err = parse_nvm(text, "h.nvm").unwrap_err().to_string();
        assert!(err.contains("h.nvm:5") && err.contains("point 0"), "{err}");
        let text = "NVM_V3\n1\na 1 1 0 0 0 0 0 0 0 0\n1\n0 0 0 1 2 3 4611686018427387904\n";
        assert!(parse_nvm(text, "h.nvm").is_err());
    }

    #[test]
    fn empty_model_and_missing_points_are_warnings() {
        let m = parse_nvm("NVM_V3\n0\n", "e.nvm").unwrap();
        assert!(m.cameras.is_empty() && m.report.warnings.len() == 1);
        let m = parse_nvm("NVM_V3\n1\na 1 1 0 0 0 0 0 0 0\n", "e.nvm").unwrap();
        assert_eq!(m.cameras.len(), 1);
        assert!(m.report.warnings[0].contains("no point count"));
    }

    /// A model with awkward numbers: rotations about every axis (so `w` of `cam_from_world`
    /// is sometimes negative before canonicalisation), large and tiny coordinates, negative
    /// zero, points with zero to three measurements.
    fn model_for_round_trip() -> NvmModel {
        use nalgebra::UnitQuaternion;
        let mut cameras = Vec::new();
        for i in 0..5 {
            let t = i as f64;
            let rot = UnitQuaternion::from_euler_angles(0.3 * t - 0.7, 1.1 * t, -2.9 + 1.7 * t);
            let centre = Vector3::new(738.038 + t * 1e3, -6.17486e-7 * t, -41.8371 * t - 0.0);
            cameras.push(NvmCamera {
                name: format!("seq{}/frame{:05}.png", i % 2 + 1, i + 1),
                focal_px: 1670.0 + 0.123456789 * t,
                pose: Pose::new(rot, centre),
                radial_distortion: if i == 2 { -0.0810989 } else { 0.0 },
                input_quaternion_norm: 1.0,
                line: 0,
            });
        }
        let points = (0..7)
            .map(|k| NvmPoint {
                xyz: Vector3::new(k as f64 / 3.0, -1e-9 * k as f64, 1e7 + k as f64 * 0.1),
                rgb: [k as u8 * 30, 255 - k as u8, 7],
                measurements: (0..k % 4)
                    .map(|j| NvmMeasurement {
                        image_index: (k + j) % 5,
                        feature_index: (k * 100 + j) as u32,
                        x: -959.5 + k as f64 * 0.25,
                        y: 539.5 - j as f64 / 7.0,
                    })
                    .collect(),
            })
            .collect();
        NvmModel {
            cameras,
            points,
            fixed_calibration: None,
            report: LoadReport::default(),
        }
    }

    fn assert_same_model(a: &NvmModel, b: &NvmModel) {
        assert_eq!(a.cameras.len(), b.cameras.len());
        for (x, y) in a.cameras.iter().zip(&b.cameras) {
            assert_eq!(x.name, y.name);
            assert_eq!(x.focal_px, y.focal_px);
            assert_eq!(x.radial_distortion, y.radial_distortion);
            assert!((x.pose.centre_world - y.pose.centre_world).norm() < 1e-9);
            assert!(x.pose.world_from_cam.angle_to(&y.pose.world_from_cam) < 1e-9);
            assert!((y.input_quaternion_norm - 1.0).abs() < 1e-12);
        }
        assert_eq!(a.points, b.points);
        assert_eq!(a.fixed_calibration, b.fixed_calibration);
    }

    #[test]
    fn format_then_parse_gives_the_same_model() {
        let mut model = model_for_round_trip();
        let text = format_nvm(&model);
        assert!(text.starts_with("NVM_V3\n\n5\n"), "{text}");
        assert!(text.ends_with("\n0\n"), "{text}");
        let back = parse_nvm(&text, "rt.nvm").unwrap();
        assert!(
            back.report.warnings.is_empty(),
            "{:?}",
            back.report.warnings
        );
        assert_same_model(&model, &back);
        // The camera lines follow the documented convention: the `cam_from_world` quaternion,
        // w first and w >= 0, then the centre (not the translation).
        let line: Vec<f64> = text
            .lines()
            .nth(3)
            .unwrap()
            .split_whitespace()
            .collect::<Vec<_>>()[1..]
            .iter()
            .map(|t| t.parse().unwrap())
            .collect();
        let c = &model.cameras[0];
        let q = quaternion_to_wxyz(&c.pose.cam_from_world().0);
        assert_eq!(&line[1..5], &q[..]);
        assert!(line[1] >= 0.0);
        assert_eq!(
            &line[5..8],
            &[
                c.pose.centre_world.x,
                c.pose.centre_world.y,
                c.pose.centre_world.z
            ]
        );
        assert_eq!(line[9], 0.0);
        // Formatting what was parsed reads back the same again (the text itself may differ in the
        // last digit of a quaternion component, which the reader normalises); FixedK too.
        assert_same_model(&back, &parse_nvm(&format_nvm(&back), "rt2.nvm").unwrap());
        model.fixed_calibration = Some(NvmFixedK {
            fx: 500.0,
            cx: 320.0,
            fy: 501.5,
            cy: 239.5,
        });
        let text = format_nvm(&model);
        assert!(
            text.starts_with("NVM_V3 FixedK 500 320 501.5 239.5\n"),
            "{text}"
        );
        assert_same_model(&model, &parse_nvm(&text, "rt.nvm").unwrap());
    }

    #[test]
    fn written_measurements_reproject_like_the_tiny_file() {
        // The same camera and point as `TINY`'s `a.jpg`: the writer's measurement is the
        // projection relative to the image centre, and writing then reading keeps it.
        let m = parse_nvm(TINY, "tiny.nvm").unwrap();
        let back = parse_nvm(&format_nvm(&m), "again.nvm").unwrap();
        assert_same_model(&m, &back);
        let a = &back.cameras[0];
        let p = &back.points[0];
        let pc = a.pose.cam_from_world_point(&p.xyz);
        let (u, v) = (a.focal_px * pc.x / pc.z, a.focal_px * pc.y / pc.z);
        assert!((u - p.measurements[0].x).abs() < 1e-9 && (v - p.measurements[0].y).abs() < 1e-9);
    }

    #[test]
    fn write_nvm_checks_and_writes_atomically() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("reconstruction.nvm");
        let model = model_for_round_trip();
        write_nvm(&path, &model).unwrap();
        assert_same_model(&model, &read_nvm(&path).unwrap());
        assert!(!crate::reloc_layout::temp_sibling(&path).exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);

        let bad = |f: &dyn Fn(&mut NvmModel), needle: &str| {
            let mut m = model_for_round_trip();
            f(&mut m);
            let err = write_nvm(&dir.path().join("bad.nvm"), &m).unwrap_err();
            assert!(matches!(err, DataError::Invalid { .. }), "{err}");
            assert!(err.to_string().contains(needle), "{err}");
            assert!(!dir.path().join("bad.nvm").exists());
        };
        bad(&|m| m.cameras[1].name = "with space.png".into(), "camera 1");
        bad(&|m| m.cameras[0].name.clear(), "camera 0");
        bad(&|m| m.cameras[2].focal_px = 0.0, "focal length");
        bad(&|m| m.cameras[3].radial_distortion = f64::NAN, "non-finite");
        bad(
            &|m| m.cameras[4].pose.centre_world.y = f64::INFINITY,
            "camera 4",
        );
        bad(&|m| m.points[5].xyz.z = f64::NAN, "point 5");
        bad(
            &|m| m.points[3].measurements[2].image_index = 5,
            "out of range",
        );
        bad(
            &|m| m.points[2].measurements[0].y = f64::NEG_INFINITY,
            "point 2 measurement 0",
        );
        bad(&|m| m.cameras.clear(), "no cameras");
        bad(
            &|m| {
                m.fixed_calibration = Some(NvmFixedK {
                    fx: f64::NAN,
                    cx: 0.0,
                    fy: 1.0,
                    cy: 0.0,
                })
            },
            "FixedK",
        );
        // An empty model is the end-of-models marker alone and reads back empty.
        let empty = NvmModel::default();
        write_nvm(&path, &empty).unwrap();
        let back = read_nvm(&path).unwrap();
        assert!(back.cameras.is_empty() && back.points.is_empty());
    }

    #[test]
    fn real_aachen_sample() {
        let Some(path) = real_file() else { return };
        let m = read_nvm(&path).unwrap();
        assert_eq!(m.cameras.len(), 3);
        assert_eq!(m.points.len(), 5);
        assert_eq!(m.report.non_unit_quaternions, 0, "{:?}", m.report.warnings);
        let c = &m.cameras[0];
        assert_eq!(c.name, "db/1045.jpg");
        assert!((c.focal_px - 1084.59).abs() < 1e-9);
        assert!((c.radial_distortion - 0.0810989).abs() < 1e-9);
        assert!((c.pose.centre_world - Vector3::new(738.038, -6.17486, -41.8371)).norm() < 1e-9);
        // cam_from_world quaternion as written, w first.
        let w = quaternion_to_wxyz(&c.pose.cam_from_world().0);
        let written = [-0.0305504, -0.212047, 0.12058, 0.969311];
        let n = written.iter().map(|v| v * v).sum::<f64>().sqrt();
        let sign = if written[0] < 0.0 { -1.0 } else { 1.0 };
        for k in 0..4 {
            assert!((w[k] - sign * written[k] / n).abs() < 1e-9, "{w:?}");
        }
        assert_eq!(m.camera_index("db/1135.jpg"), Some(2));
        let track_lengths: Vec<usize> = m.points.iter().map(|p| p.measurements.len()).collect();
        assert_eq!(track_lengths, vec![4, 4, 3, 3, 13]);
        assert_eq!(m.points[0].rgb, [64, 57, 51]);
        let m0 = m.points[0].measurements[0];
        assert_eq!((m0.image_index, m0.feature_index), (1, 333));
        assert!((m0.x - 980.898).abs() < 1e-9 && (m0.y - 247.696).abs() < 1e-9);
        // The trimmed sample's point tracks were re-indexed when it was cut down and do not
        // reproject onto these cameras, so the measurement convention is checked on `TINY` only.
    }
}
