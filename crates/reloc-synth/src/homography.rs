//! Rotation-only augmentation: a pure rotation of the camera maps pixels by the homography
//! `p_src ~ K R_src_from_tgt K⁻¹ p_tgt`, so no depth is needed. Bilinear sampling; pixels whose
//! ray leaves the source image are white, like warping holes.

use image::RgbImage;
use nalgebra::Vector3;
use reloc_geometry::{PinholeCamera, Pose};

/// Render the view of `target` (same centre as `source`, another rotation) from the source
/// image by the rotation homography. Returns the image and the fraction of valid pixels.
pub fn rotate_view(
    rgb: &RgbImage,
    camera: &PinholeCamera,
    source: &Pose,
    target: &Pose,
) -> (RgbImage, f64) {
    let r_st = (source.world_from_cam.inverse() * target.world_from_cam).to_rotation_matrix();
    let h = camera.k() * r_st.matrix() * camera.k_inv();
    let (w, hh) = (rgb.width(), rgb.height());
    let mut out = RgbImage::from_pixel(w, hh, image::Rgb([255, 255, 255]));
    let mut valid = 0usize;
    for y in 0..hh {
        for x in 0..w {
            let p = h * Vector3::new(x as f64, y as f64, 1.0);
            if p.z <= 1e-9 {
                continue;
            }
            let (sx, sy) = (p.x / p.z, p.y / p.z);
            if let Some(c) = bilinear(rgb, sx, sy) {
                out.put_pixel(x, y, image::Rgb(c));
                valid += 1;
            }
        }
    }
    (out, valid as f64 / (w as f64 * hh as f64).max(1.0))
}

/// Bilinear sample at continuous pixel `(x, y)` (centres at integers); `None` outside.
pub fn bilinear(img: &RgbImage, x: f64, y: f64) -> Option<[u8; 3]> {
    let (w, h) = (img.width() as f64, img.height() as f64);
    if !(x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= h - 1.0) {
        return None;
    }
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = (
        (x0 + 1).min(img.width() - 1),
        (y0 + 1).min(img.height() - 1),
    );
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let mut out = [0u8; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let v = img.get_pixel(x0, y0).0[k] as f64 * (1.0 - fx) * (1.0 - fy)
            + img.get_pixel(x1, y0).0[k] as f64 * fx * (1.0 - fy)
            + img.get_pixel(x0, y1).0[k] as f64 * (1.0 - fx) * fy
            + img.get_pixel(x1, y1).0[k] as f64 * fx * fy;
        *o = v.round().clamp(0.0, 255.0) as u8;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn identity_rotation_is_identity_and_small_yaw_shifts() {
        let cam = PinholeCamera::new(16, 8, 10.0, 10.0, 7.5, 3.5).unwrap();
        let mut img = RgbImage::new(16, 8);
        for (x, _, p) in img.enumerate_pixels_mut() {
            *p = image::Rgb([x as u8 * 10, 0, 0]);
        }
        let p = Pose::identity();
        let (same, valid) = rotate_view(&img, &cam, &p, &p);
        assert_eq!(same, img);
        assert_eq!(valid, 1.0);
        // Rotate the camera about its y axis by atan(1/10): the centre pixel of the target sees
        // the ray of source pixel x = 7.5 + 1 (one focal-length unit right).
        let t = Pose::new(
            UnitQuaternion::from_axis_angle(&nalgebra::Vector3::y_axis(), (0.1f64).atan()),
            p.centre_world,
        );
        let (rot, _) = rotate_view(&img, &cam, &p, &t);
        assert_eq!(rot.get_pixel(7, 3).0[0], 80);
    }
}
