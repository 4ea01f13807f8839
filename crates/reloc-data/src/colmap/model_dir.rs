//! COLMAP model folders: which format a folder holds, reading a whole model (`.bin` preferred),
//! and writing one in either format after checking it can be read back.

use std::path::Path;

use super::binary::{
    encode_cameras_bin, encode_images_bin, encode_points3d_bin, parse_cameras_bin,
    parse_images_bin, parse_points3d_bin,
};
use super::text::{
    format_cameras_txt, format_images_txt, format_points3d_txt, parse_cameras_txt,
    parse_images_txt, parse_points3d_txt,
};
use super::{ColmapModel, ModelFormat};
use crate::reloc_layout::write_atomic;
use crate::text::read_text;
use crate::DataError;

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
