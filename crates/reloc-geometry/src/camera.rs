use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::GeometryError;

/// A pinhole camera (no distortion): image size in pixels and intrinsics in pixels.
///
/// Pixel convention: the centre of pixel `(i, j)` (column, row) is at continuous coordinate
/// `(i, j)` (OpenCV). Depth is metric **along the optical axis** (camera `z`), not along the ray.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl PinholeCamera {
    /// A validated camera: positive size and finite positive focal lengths.
    pub fn new(
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
    ) -> Result<Self, GeometryError> {
        let cam = Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
        };
        cam.validate()?;
        Ok(cam)
    }

    pub fn validate(&self) -> Result<(), GeometryError> {
        if self.width == 0 || self.height == 0 {
            return Err(GeometryError::InvalidIntrinsics {
                reason: format!("image size {}x{}", self.width, self.height),
            });
        }
        if !(self.fx.is_finite() && self.fy.is_finite() && self.fx > 0.0 && self.fy > 0.0) {
            return Err(GeometryError::InvalidIntrinsics {
                reason: format!("focal lengths fx={} fy={}", self.fx, self.fy),
            });
        }
        if !(self.cx.is_finite() && self.cy.is_finite()) {
            return Err(GeometryError::InvalidIntrinsics {
                reason: format!("principal point ({}, {})", self.cx, self.cy),
            });
        }
        Ok(())
    }

    /// The calibration matrix `K`.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// `K⁻¹`.
    pub fn k_inv(&self) -> Matrix3<f64> {
        Matrix3::new(
            1.0 / self.fx,
            0.0,
            -self.cx / self.fx,
            0.0,
            1.0 / self.fy,
            -self.cy / self.fy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// Project a camera-frame point; `None` behind or on the camera plane (`z <= 0`).
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p_cam.z <= 0.0 || !p_cam.z.is_finite() {
            return None;
        }
        Some(Vector2::new(
            self.fx * p_cam.x / p_cam.z + self.cx,
            self.fy * p_cam.y / p_cam.z + self.cy,
        ))
    }

    /// Back-project pixel `(u, v)` with depth along the optical axis `depth_m`.
    pub fn unproject(&self, u: f64, v: f64, depth_m: f64) -> Vector3<f64> {
        Vector3::new(
            (u - self.cx) / self.fx * depth_m,
            (v - self.cy) / self.fy * depth_m,
            depth_m,
        )
    }

    /// Whether a continuous pixel coordinate falls inside the image (pixel centres `0..w-1`,
    /// each pixel covering `±0.5`).
    pub fn contains(&self, p: &Vector2<f64>) -> bool {
        p.x >= -0.5
            && p.y >= -0.5
            && p.x < self.width as f64 - 0.5
            && p.y < self.height as f64 - 0.5
    }

    /// Intrinsics of the image resized to `width x height` (each axis scaled independently).
    /// With pixel centres at integers, `c' = (c + 0.5) s − 0.5`.
    pub fn resized(&self, width: u32, height: u32) -> Self {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
        }
    }

    /// The size the image gets when its short side is resized to `short_side` pixels, keeping the
    /// aspect ratio (rounded to the nearest pixel), and the matching intrinsics.
    pub fn resized_to_short_side(&self, short_side: u32) -> Self {
        let short = self.width.min(self.height) as f64;
        let s = short_side as f64 / short;
        let w = ((self.width as f64 * s).round() as u32).max(1);
        let h = ((self.height as f64 * s).round() as u32).max(1);
        self.resized(w, h)
    }

    /// Intrinsics of the crop whose top-left pixel is `(x0, y0)` in this image.
    pub fn cropped(&self, x0: u32, y0: u32, width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx - x0 as f64,
            cy: self.cy - y0 as f64,
        }
    }

    /// Horizontal field of view in degrees.
    pub fn hfov_deg(&self) -> f64 {
        2.0 * (self.width as f64 / (2.0 * self.fx)).atan().to_degrees()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> PinholeCamera {
        PinholeCamera::new(640, 480, 585.0, 585.0, 320.0, 240.0).unwrap()
    }

    #[test]
    fn project_unproject_by_hand() {
        let c = cam();
        // (1, -0.5, 2) -> (585*0.5 + 320, 585*-0.25 + 240) = (612.5, 93.75)
        let p = c.project(&Vector3::new(1.0, -0.5, 2.0)).unwrap();
        assert!((p - Vector2::new(612.5, 93.75)).norm() < 1e-12);
        let back = c.unproject(612.5, 93.75, 2.0);
        assert!((back - Vector3::new(1.0, -0.5, 2.0)).norm() < 1e-12);
        assert!(c.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
        assert!((c.k() * c.k_inv() - Matrix3::identity()).norm() < 1e-12);
    }

    #[test]
    fn resize_keeps_rays() {
        let c = cam();
        let r = c.resized_to_short_side(240);
        assert_eq!((r.width, r.height), (320, 240));
        assert!((r.fx - 292.5).abs() < 1e-12);
        // Pixel centre (0,0) in the half image covers original pixels 0 and 1: centre 0.5.
        assert!((r.cx - (320.5 * 0.5 - 0.5)).abs() < 1e-12);
        let ray_full = c.unproject(0.5, 0.5, 1.0);
        let ray_half = r.unproject(0.0, 0.0, 1.0);
        assert!((ray_full - ray_half).norm() < 1e-12);
    }

    #[test]
    fn crop_shifts_principal_point() {
        let c = cam().cropped(10, 20, 100, 100);
        assert_eq!((c.cx, c.cy, c.width), (310.0, 220.0, 100));
    }

    #[test]
    fn invalid_intrinsics_rejected() {
        assert!(PinholeCamera::new(0, 10, 1.0, 1.0, 0.0, 0.0).is_err());
        assert!(PinholeCamera::new(10, 10, -1.0, 1.0, 0.0, 0.0).is_err());
        assert!(PinholeCamera::new(10, 10, 1.0, f64::NAN, 0.0, 0.0).is_err());
    }
}
