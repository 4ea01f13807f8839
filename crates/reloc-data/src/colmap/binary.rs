//! COLMAP's binary model files (`cameras.bin`, `images.bin`, `points3D.bin`; layout in the
//! module documentation): parsing through a bounds-checked little-endian cursor whose errors name
//! the file, offset and field, and encoding.

use std::collections::HashMap;

use nalgebra::Vector3;
use reloc_geometry::unit_quaternion_wxyz;

use super::{CameraModel, ColmapCamera, ColmapImage, ColmapPoint2D, ColmapPoint3D, TrackElement};
use crate::DataError;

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

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::colmap::fixtures::tiny;

    #[test]
    fn binary_roundtrip() {
        let m = tiny();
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
}
