//! Image and depth loading, resizing with intrinsics adjusted.

use std::path::Path;

use image::{imageops::FilterType, ImageBuffer, Luma, RgbImage};
use reloc_geometry::{DepthMap, PinholeCamera};

use crate::DataError;

/// reloc's 16-bit depth PNG encoding of a [`DepthMap`].
pub trait DepthPng {
    /// 16-bit image of `round(depth / scale_m)`; invalid or out-of-range depths become 0.
    fn to_u16(&self, scale_m: f64) -> ImageBuffer<Luma<u16>, Vec<u16>>;
}

impl DepthPng for DepthMap {
    fn to_u16(&self, scale_m: f64) -> ImageBuffer<Luma<u16>, Vec<u16>> {
        ImageBuffer::from_raw(self.width, self.height, self.to_u16_values(scale_m))
            .unwrap_or_else(|| ImageBuffer::new(self.width, self.height))
    }
}

/// Load a colour image (PNG or JPEG) as 8-bit RGB.
///
/// A JPEG without its end-of-image marker is refused as truncated: the JPEG decoder fills a cut
/// file's missing rows with grey and reports nothing (an interrupted download or copy).
pub fn load_rgb(path: &Path) -> Result<RgbImage, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    if let Some(message) = truncated_jpeg(&bytes) {
        return Err(DataError::Image {
            path: path.to_path_buf(),
            message,
        });
    }
    let reader = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| DataError::io(path, e))?;
    let img = reader.decode().map_err(|e| DataError::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(img.to_rgb8())
}

/// `Some(why)` when `bytes` start like a JPEG (SOI marker `FF D8`) but no end-of-image marker
/// (`FF D9`) lies in the last KiB: the file was cut. (Entropy-coded data never holds `FF D9`;
/// a little trailing data after the marker, as some cameras write, is accepted.)
fn truncated_jpeg(bytes: &[u8]) -> Option<String> {
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return None;
    }
    let tail = &bytes[bytes.len().saturating_sub(1024).max(2)..];
    let has_eoi = tail.windows(2).any(|w| w == [0xFF, 0xD9]);
    (!has_eoi).then(|| {
        format!(
            "JPEG without its end-of-image marker: the file is truncated ({} bytes)",
            bytes.len()
        )
    })
}

/// Load a colour image and resize it so that its short side is `short_side` pixels, returning the
/// image and the intrinsics of the resized image. `camera` describes the image as stored; if the
/// stored size differs from `camera`'s, `camera` is first rescaled to the stored size.
pub fn load_rgb_resized(
    path: &Path,
    camera: &PinholeCamera,
    short_side: u32,
) -> Result<(RgbImage, PinholeCamera), DataError> {
    let img = load_rgb(path)?;
    Ok(resize_rgb(&img, camera, short_side))
}

/// [`load_rgb_resized`] of an image in memory: `img` resized so that its short side is
/// `short_side` pixels (triangle filter), with the intrinsics of the result. `camera` describes
/// `img`; where their sizes differ, `camera` is first rescaled to `img`'s.
pub fn resize_rgb(
    img: &RgbImage,
    camera: &PinholeCamera,
    short_side: u32,
) -> (RgbImage, PinholeCamera) {
    let stored = if (img.width(), img.height()) != (camera.width, camera.height) {
        camera.resized(img.width(), img.height())
    } else {
        *camera
    };
    let target = stored.resized_to_short_side(short_side);
    let resized = image::imageops::resize(img, target.width, target.height, FilterType::Triangle);
    (resized, target)
}

/// Load a 16-bit PNG depth image: metres = value × `scale_m`; values in `invalid` become `0.0`.
/// 8-bit or colour PNGs are rejected (they cannot be metric depth).
pub fn load_depth_png(path: &Path, scale_m: f64, invalid: &[u16]) -> Result<DepthMap, DataError> {
    let reader = image::ImageReader::open(path).map_err(|e| DataError::io(path, e))?;
    let img = reader.decode().map_err(|e| DataError::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let luma = match img {
        image::DynamicImage::ImageLuma16(l) => l,
        other => {
            return Err(DataError::Image {
                path: path.to_path_buf(),
                message: format!(
                    "depth must be a single-channel 16-bit PNG, found {:?}",
                    other.color()
                ),
            })
        }
    };
    let (width, height) = luma.dimensions();
    let depth_m = luma
        .into_raw()
        .into_iter()
        .map(|v| {
            if v == 0 || invalid.contains(&v) {
                0.0
            } else {
                (v as f64 * scale_m) as f32
            }
        })
        .collect();
    Ok(DepthMap {
        width,
        height,
        depth_m,
    })
}

/// Load the metric depth a frame's [`crate::DepthSource`] points to.
pub fn load_depth(source: &crate::DepthSource) -> Result<DepthMap, DataError> {
    match source {
        crate::DepthSource::Png16 {
            path,
            scale_m,
            invalid,
            registration,
            ..
        } => {
            let d = load_depth_png(path, *scale_m, invalid)?;
            Ok(match registration {
                Some(r) => r.register(&d),
                None => d,
            })
        }
        crate::DepthSource::ColmapBin { path } => crate::colmap::read_depth_map(path),
        crate::DepthSource::RawF32 {
            path,
            width,
            height,
            registration,
        } => {
            let d = crate::kapture::read_raw_depth(path, *width, *height)?;
            Ok(match registration {
                Some(r) => r.register(&d),
                None => d,
            })
        }
    }
}

/// Load a frame's metric depth ([`load_depth`]) and check that it can belong to the frame's
/// image: the map may be stored at another resolution (it is resampled where it is used) but
/// must have the image's aspect ratio within 2%; another shape (a map of another frame, a
/// truncated write, a thumbnail) is an error naming the depth file and both sizes.
///
/// # Errors
/// No depth source, unreadable depth, or a map whose shape does not fit the image.
pub fn load_frame_depth(frame: &crate::Frame) -> Result<DepthMap, DataError> {
    let source = frame.depth.as_ref().ok_or_else(|| DataError::Invalid {
        file: frame.image_path.display().to_string(),
        message: format!("frame {} has no depth map", frame.name),
    })?;
    let d = load_depth(source)?;
    let (w, h) = (frame.camera.width, frame.camera.height);
    let image_aspect = w as f64 / h.max(1) as f64;
    let depth_aspect = d.width as f64 / d.height.max(1) as f64;
    if d.width == 0 || d.height == 0 || (depth_aspect / image_aspect - 1.0).abs() > 0.02 {
        let path = match source {
            crate::DepthSource::Png16 { path, .. }
            | crate::DepthSource::ColmapBin { path }
            | crate::DepthSource::RawF32 { path, .. } => path,
        };
        return Err(DataError::Image {
            path: path.clone(),
            message: format!(
                "depth map is {}x{} but the image of frame {} is {w}x{h} (another aspect ratio: not this frame's depth)",
                d.width, d.height, frame.name
            ),
        });
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_depth_of_another_shape_is_an_error_naming_the_file_and_both_sizes() {
        let dir = tempfile::tempdir().unwrap();
        let save = |name: &str, w: u32, h: u32| {
            let path = dir.path().join(name);
            let img: ImageBuffer<Luma<u16>, Vec<u16>> =
                ImageBuffer::from_raw(w, h, vec![1000u16; (w * h) as usize]).unwrap();
            img.save(&path).unwrap();
            path
        };
        let frame = |path: std::path::PathBuf| crate::Frame {
            name: "seq/f1".into(),
            image_path: dir.path().join("f1.png"),
            pose: reloc_geometry::Pose::identity(),
            camera: reloc_geometry::PinholeCamera {
                width: 96,
                height: 54,
                fx: 80.0,
                fy: 80.0,
                cx: 47.5,
                cy: 26.5,
            },
            depth: Some(crate::DepthSource::Png16 {
                path,
                scale_m: 0.001,
                invalid: vec![0],
                registered: true,
                registration: None,
            }),
            split: crate::Split::Train,
            sequence: None,
        };
        // The image's size, and half of it (same aspect): read.
        assert_eq!(
            load_frame_depth(&frame(save("same.png", 96, 54)))
                .unwrap()
                .width,
            96
        );
        assert_eq!(
            load_frame_depth(&frame(save("half.png", 48, 27)))
                .unwrap()
                .depth_m[0],
            1.0
        );
        // 10x10 against 96x54: refused, naming the file and both sizes.
        let e = load_frame_depth(&frame(save("square.png", 10, 10)))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("square.png") && e.contains("10x10") && e.contains("96x54"),
            "{e}"
        );
        // No depth at all.
        let mut none = frame(save("x.png", 96, 54));
        none.depth = None;
        assert!(load_frame_depth(&none)
            .unwrap_err()
            .to_string()
            .contains("no depth"));
    }

    #[test]
    fn a_truncated_jpeg_is_refused_and_a_whole_one_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.jpg");
        let img = RgbImage::from_fn(64, 48, |x, y| image::Rgb([x as u8 * 4, y as u8 * 5, 90]));
        img.save(&path).unwrap();
        assert_eq!(load_rgb(&path).unwrap().dimensions(), (64, 48));
        // Trailing bytes after the end-of-image marker are accepted.
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.extend_from_slice(&[0u8; 16]);
        std::fs::write(&path, &bytes).unwrap();
        assert!(load_rgb(&path).is_ok());
        // Cut at two thirds: refused, naming the file.
        std::fs::write(&path, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let e = load_rgb(&path).unwrap_err().to_string();
        assert!(e.contains("a.jpg") && e.contains("truncated"), "{e}");
        // Not a JPEG: the check does not apply.
        assert_eq!(truncated_jpeg(b"\x89PNG...."), None);
    }

    #[test]
    fn depth_png_roundtrip_with_invalid_values() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.png");
        let img: ImageBuffer<Luma<u16>, Vec<u16>> =
            ImageBuffer::from_raw(3, 1, vec![0u16, 1500, 65535]).unwrap();
        img.save(&path).unwrap();
        let d = load_depth_png(&path, 0.001, &[65535]).unwrap();
        assert_eq!(d.depth_m, vec![0.0, 1.5, 0.0]);
        assert!((d.valid_fraction() - 1.0 / 3.0).abs() < 1e-12);
        let enc = d.to_u16(0.001);
        assert_eq!(enc.into_raw(), vec![0, 1500, 0]);
    }

    #[test]
    fn eight_bit_depth_is_rejected_and_missing_file_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d8.png");
        image::GrayImage::new(2, 2).save(&path).unwrap();
        let err = load_depth_png(&path, 0.001, &[]).unwrap_err().to_string();
        assert!(err.contains("d8.png") && err.contains("16-bit"), "{err}");
        let err = load_rgb(&dir.path().join("nope.jpg"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("nope.jpg"), "{err}");
    }

    #[test]
    fn resize_to_short_side_adjusts_intrinsics() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.png");
        RgbImage::new(64, 48).save(&path).unwrap();
        let cam = PinholeCamera::new(64, 48, 60.0, 60.0, 32.0, 24.0).unwrap();
        let (img, c) = load_rgb_resized(&path, &cam, 24).unwrap();
        assert_eq!((img.width(), img.height()), (32, 24));
        assert!((c.fx - 30.0).abs() < 1e-12 && (c.cx - 15.75).abs() < 1e-12);
    }
}
