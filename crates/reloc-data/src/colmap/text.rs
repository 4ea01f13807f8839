//! COLMAP's text model files (`cameras.txt`, `images.txt`, `points3D.txt`): parsing, with errors
//! that name the line and field, and formatting that reads back to the same values.

use std::collections::HashMap;
use std::fmt::Write as _;

use nalgebra::Vector3;
use reloc_geometry::unit_quaternion_wxyz;

use super::{CameraModel, ColmapCamera, ColmapImage, ColmapPoint2D, ColmapPoint3D, TrackElement};
use crate::text::{fmt_f64, parse_f64, parse_int, strip_bom};
use crate::DataError;

/// Data lines of a COLMAP text file: 1-based number and trimmed content, without blank and `#`
/// lines.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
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
    use crate::colmap::fixtures::tiny;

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
    fn text_roundtrip() {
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
        // Extreme values survive the text form.
        let mut c = m.cameras[0].clone();
        c.params = vec![1e-300, 1.5e200, -0.000001234];
        let back = parse_cameras_txt(&format_cameras_txt(&[c.clone()]), "x").unwrap();
        assert_eq!(back[0].params, c.params);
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
}
