//! Forward warping with a z-buffer: the paper's Eq. 1.
//!
//! For each source pixel `p` with depth `D(p)`: `x = C D(p) K⁻¹ p̃` (world point), then
//! `x̂ = K Ĉ⁻¹ x`, `p̂ = π(x̂)`; the target pixel keeps the colour of the source pixel with the
//! smallest `ẑ` (occlusions retained); pixels nothing lands on are white `(1, 1, 1)`.
//! With reloc's pixel convention (centres at integers) the paper's `⌊x̂/ẑ⌋` on corner-based
//! coordinates is `⌊x̂/ẑ + ½⌋` (round half up).
//!
//! Several sources fill one view in order, each only filling the pixels still empty
//! (supplementary), until `fill_target` of the pixels are filled or the sources run out.

use image::RgbImage;
use nalgebra::{Matrix3, Vector3};
use reloc_geometry::DepthMap;
use reloc_geometry::{PinholeCamera, Pose};

use crate::SynthConfig;

/// A source image with its fused depth (same size as the image), intrinsics and pose.
#[derive(Clone, Copy)]
pub struct SourceView<'a> {
    pub rgb: &'a RgbImage,
    pub depth: &'a DepthMap,
    pub camera: PinholeCamera,
    pub pose: Pose,
}

/// A synthesised view.
#[derive(Clone, Debug, PartialEq)]
pub struct WarpedView {
    /// `[H, W]` RGB; holes are white.
    pub rgb: RgbImage,
    /// `[H * W]`, true where some source pixel landed.
    pub mask: Vec<bool>,
    /// `[H, W]` depth of the kept points in the target camera (0 in holes).
    pub depth: DepthMap,
    pub filled_fraction: f64,
    /// Indices (into the caller's source list) of the sources that were projected.
    pub sources_used: Vec<usize>,
}

/// Scratch buffers reused across views (no allocation per pixel or per view after the first).
#[derive(Default)]
pub struct WarpBuffers {
    zbuf: Vec<f32>,
    colour: Vec<[u8; 3]>,
}

/// Warp one source into the target camera. Writes, for every target pixel not yet `filled`,
/// the nearest source point landing on it into `out_rgb`/`out_depth`, and marks it filled.
/// Returns the number of pixels newly filled.
#[allow(clippy::too_many_arguments)] // the outputs are three buffers the caller owns
pub fn warp_into(
    src: &SourceView,
    target_camera: &PinholeCamera,
    target_pose: &Pose,
    splat_radius_px: u32,
    bufs: &mut WarpBuffers,
    filled: &mut [bool],
    out_rgb: &mut RgbImage,
    out_depth: &mut DepthMap,
) -> usize {
    let (w, h) = (target_camera.width as usize, target_camera.height as usize);
    let n = w * h;
    // The colour is read at the depth pixel's index: both must have one size (the engine and
    // the readers guarantee it; a mismatched source is skipped rather than read wrongly).
    debug_assert_eq!(
        src.rgb.dimensions(),
        (src.depth.width, src.depth.height),
        "source image and depth sizes differ"
    );
    if src.rgb.dimensions() != (src.depth.width, src.depth.height) {
        return 0;
    }
    bufs.zbuf.clear();
    bufs.zbuf.resize(n, f32::INFINITY);
    bufs.colour.clear();
    bufs.colour.resize(n, [255, 255, 255]);
    // Target-from-source rigid transform: p_t = R p_s + t.
    let r_ws = src.pose.world_from_cam.to_rotation_matrix();
    let r_tw = target_pose.world_from_cam.inverse().to_rotation_matrix();
    let r: Matrix3<f64> = (r_tw * r_ws).into_inner();
    let t: Vector3<f64> = r_tw * (src.pose.centre_world - target_pose.centre_world);
    let (sw, sh) = (src.depth.width as usize, src.depth.height as usize);
    let c = &src.camera;
    let (tfx, tfy, tcx, tcy) = (
        target_camera.fx,
        target_camera.fy,
        target_camera.cx,
        target_camera.cy,
    );
    let rad = splat_radius_px as i64;
    // Per-pixel work, hoisted. The source ray of pixel (u, v) is (x_u, y_v, 1) with
    // x_u = (u − cx)/fx, y_v = (v − cy)/fy. With M = K_t R and m = K_t t (K_t the target
    // intrinsics, whose last row is (0, 0, 1)), the point at depth d projects to
    // q = d (x_u M₀ + y_v M₁ + M₂) + m: pixel (q_x/q_z, q_y/q_z) at target depth q_z.
    let kt = Matrix3::new(tfx, 0.0, tcx, 0.0, tfy, tcy, 0.0, 0.0, 1.0);
    let m = kt * r;
    let m_t = kt * t;
    let m1 = m.column(1).into_owned();
    let m2 = m.column(2).into_owned();
    let cols: Vec<Vector3<f64>> = (0..sw)
        .map(|u| m.column(0) * ((u as f64 - c.cx) / c.fx))
        .collect();
    let src_rgb = src.rgb.as_raw();
    let (wi, hi) = (w as i64, h as i64);
    let (wf, hf) = (w as f64, h as f64);
    for v in 0..sh {
        let y = (v as f64 - c.cy) / c.fy;
        let row = m1 * y + m2;
        let depth_row = &src.depth.depth_m[v * sw..(v + 1) * sw];
        for (u, (&d, col)) in depth_row.iter().zip(&cols).enumerate() {
            if !(d > 0.0 && d.is_finite()) {
                continue;
            }
            let d = d as f64;
            let q = (col + row) * d + m_t;
            if q.z <= 1e-6 {
                continue;
            }
            // Nearest pixel: ⌊x + 0.5⌋, by truncation once x + 0.5 is known to be ≥ 0 (a plain
            // cast, no libm call; points left of / above the image are dropped first).
            let inv_z = 1.0 / q.z;
            let fx_half = q.x * inv_z + 0.5;
            let fy_half = q.y * inv_z + 0.5;
            let z = q.z as f32;
            let k = 3 * (v * sw + u);
            let rgb = [src_rgb[k], src_rgb[k + 1], src_rgb[k + 2]];
            if rad == 0 {
                if fx_half >= 0.0 && fy_half >= 0.0 && fx_half < wf && fy_half < hf {
                    let i = fy_half as usize * w + fx_half as usize;
                    if z < bufs.zbuf[i] {
                        bufs.zbuf[i] = z;
                        bufs.colour[i] = rgb;
                    }
                }
                continue;
            }
            let px = fx_half.floor() as i64;
            let py = fy_half.floor() as i64;
            for oy in -rad..=rad {
                let yy = py + oy;
                if yy < 0 || yy >= hi {
                    continue;
                }
                for ox in -rad..=rad {
                    let xx = px + ox;
                    if xx < 0 || xx >= wi {
                        continue;
                    }
                    let i = yy as usize * w + xx as usize;
                    if z < bufs.zbuf[i] {
                        bufs.zbuf[i] = z;
                        bufs.colour[i] = rgb;
                    }
                }
            }
        }
    }
    let mut newly = 0;
    let out_raw: &mut [u8] = out_rgb.as_mut();
    for (i, f) in filled.iter_mut().enumerate().take(n) {
        if !*f && bufs.zbuf[i].is_finite() {
            *f = true;
            newly += 1;
            out_raw[3 * i..3 * i + 3].copy_from_slice(&bufs.colour[i]);
            out_depth.depth_m[i] = bufs.zbuf[i];
        }
    }
    newly
}

/// Synthesise the view of `target_pose` from `sources` in the given order (callers order them
/// by pose distance, see [`crate::select_sources`]): each source fills only the remaining holes;
/// stop once `fill_target` is reached or `max_sources` were used.
pub fn synthesize(
    sources: &[SourceView],
    target_camera: &PinholeCamera,
    target_pose: &Pose,
    cfg: &SynthConfig,
    bufs: &mut WarpBuffers,
) -> WarpedView {
    let (w, h) = (target_camera.width, target_camera.height);
    let n = (w * h) as usize;
    let mut rgb = RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let mut depth = DepthMap::new(w, h);
    let mut mask = vec![false; n];
    let mut filled = 0usize;
    let mut used = Vec::new();
    for (k, src) in sources.iter().enumerate().take(cfg.max_sources) {
        if filled as f64 >= cfg.fill_target * n as f64 {
            break;
        }
        filled += warp_into(
            src,
            target_camera,
            target_pose,
            cfg.splat_radius_px,
            bufs,
            &mut mask,
            &mut rgb,
            &mut depth,
        );
        used.push(k);
    }
    WarpedView {
        rgb,
        mask,
        depth,
        filled_fraction: if n == 0 {
            0.0
        } else {
            filled as f64 / n as f64
        },
        sources_used: used,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn cam() -> PinholeCamera {
        PinholeCamera::new(8, 6, 4.0, 4.0, 3.5, 2.5).unwrap()
    }

    #[test]
    fn identity_warp_reproduces_the_source() {
        let mut img = RgbImage::new(8, 6);
        for (x, y, p) in img.enumerate_pixels_mut() {
            *p = image::Rgb([x as u8 * 20, y as u8 * 30, 7]);
        }
        let mut d = DepthMap::new(8, 6);
        d.depth_m.iter_mut().for_each(|v| *v = 2.0);
        d.depth_m[0] = 0.0; // invalid -> hole
        let pose = Pose::identity();
        let src = SourceView {
            rgb: &img,
            depth: &d,
            camera: cam(),
            pose,
        };
        let out = synthesize(
            &[src],
            &cam(),
            &pose,
            &SynthConfig::outdoor(),
            &mut WarpBuffers::default(),
        );
        assert_eq!(out.rgb.get_pixel(0, 0).0, [255, 255, 255]);
        assert!(!out.mask[0]);
        for y in 0..6 {
            for x in 0..8 {
                if (x, y) != (0, 0) {
                    assert_eq!(out.rgb.get_pixel(x, y), img.get_pixel(x, y));
                    assert_eq!(out.depth.get(x, y), 2.0);
                }
            }
        }
        assert!((out.filled_fraction - 47.0 / 48.0).abs() < 1e-12);
    }

    #[test]
    fn translation_shifts_by_disparity_and_zbuffer_keeps_nearest() {
        // Camera moved 0.5 m along +x: a point at depth 2 shifts by -f·0.5/2 = -1 px.
        let mut img = RgbImage::from_pixel(8, 6, image::Rgb([10, 10, 10]));
        img.put_pixel(5, 2, image::Rgb([200, 0, 0]));
        img.put_pixel(4, 2, image::Rgb([0, 200, 0]));
        let mut d = DepthMap::new(8, 6);
        d.depth_m.iter_mut().for_each(|v| *v = 2.0);
        // Pixel (4,2) is nearer (depth 1): it shifts by -2 px to (2,2); (5,2) at depth 2 -> (4,2).
        d.depth_m[2 * 8 + 4] = 1.0;
        let src = SourceView {
            rgb: &img,
            depth: &d,
            camera: cam(),
            pose: Pose::identity(),
        };
        let target = Pose::new(UnitQuaternion::identity(), Vector3::new(0.5, 0.0, 0.0));
        let out = synthesize(
            &[src],
            &cam(),
            &target,
            &SynthConfig::outdoor(),
            &mut WarpBuffers::default(),
        );
        assert_eq!(out.rgb.get_pixel(4, 2).0, [200, 0, 0]);
        assert_eq!(out.rgb.get_pixel(2, 2).0, [0, 200, 0]);
        // The near green point landed where the far pixel (3,2) also lands: z-buffer keeps it.
        assert!((out.depth.get(2, 2) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn second_source_fills_only_holes() {
        let a = RgbImage::from_pixel(8, 6, image::Rgb([1, 1, 1]));
        let b = RgbImage::from_pixel(8, 6, image::Rgb([2, 2, 2]));
        let mut da = DepthMap::new(8, 6);
        for y in 0..6 {
            for x in 0..4 {
                da.depth_m[y * 8 + x] = 3.0; // left half only
            }
        }
        let mut db = DepthMap::new(8, 6);
        db.depth_m.iter_mut().for_each(|v| *v = 1.0); // nearer everywhere
        let p = Pose::identity();
        let srcs = [
            SourceView {
                rgb: &a,
                depth: &da,
                camera: cam(),
                pose: p,
            },
            SourceView {
                rgb: &b,
                depth: &db,
                camera: cam(),
                pose: p,
            },
        ];
        let out = synthesize(
            &srcs,
            &cam(),
            &p,
            &SynthConfig::outdoor(),
            &mut WarpBuffers::default(),
        );
        assert_eq!(
            out.rgb.get_pixel(0, 0).0,
            [1, 1, 1],
            "first source keeps its pixels"
        );
        assert_eq!(
            out.rgb.get_pixel(7, 5).0,
            [2, 2, 2],
            "second fills the holes"
        );
        assert_eq!(out.sources_used, vec![0, 1]);
        assert_eq!(out.filled_fraction, 1.0);
        // With fill target 50% the first source (exactly half) is enough.
        let cfg = SynthConfig {
            fill_target: 0.5,
            ..SynthConfig::outdoor()
        };
        let out = synthesize(&srcs, &cam(), &p, &cfg, &mut WarpBuffers::default());
        assert_eq!(out.sources_used, vec![0]);
    }
}

/// Beyond the paper: the holes of a synthesised view (`mask` false) filled with the nearest
/// projected pixel of the same row (the nearer of left and right; rows with none take the
/// nearest filled row's pixel in the same column; a view with no filled pixel stays as it is).
/// A regressor trained on white holes can read the relative pose off the hole pattern, which
/// real query–NN pairs do not have; filled holes look like stretched image content instead.
pub fn fill_holes_nearest(rgb: &mut RgbImage, mask: &[bool]) {
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    if mask.len() != w * h || !mask.iter().any(|&m| m) {
        return;
    }
    let mut row_has = vec![false; h];
    for y in 0..h {
        let row = &mask[y * w..(y + 1) * w];
        row_has[y] = row.iter().any(|&m| m);
        if !row_has[y] {
            continue;
        }
        // Nearest filled column to the left and to the right of every pixel.
        let mut left = vec![usize::MAX; w];
        let mut last = usize::MAX;
        for x in 0..w {
            if row[x] {
                last = x;
            }
            left[x] = last;
        }
        let mut next = usize::MAX;
        for x in (0..w).rev() {
            if row[x] {
                next = x;
                continue;
            }
            let l = left[x];
            let src = match (l, next) {
                (usize::MAX, r) => r,
                (l, usize::MAX) => l,
                (l, r) => {
                    if x - l <= r - x {
                        l
                    } else {
                        r
                    }
                }
            };
            let p = *rgb.get_pixel(src as u32, y as u32);
            rgb.put_pixel(x as u32, y as u32, p);
        }
    }
    // Rows without any projected pixel: copy the nearest row that had one.
    for y in 0..h {
        if row_has[y] {
            continue;
        }
        let src = (0..h)
            .filter(|&r| row_has[r])
            .min_by_key(|&r| r.abs_diff(y))
            .unwrap_or(y);
        for x in 0..w {
            let p = *rgb.get_pixel(x as u32, src as u32);
            rgb.put_pixel(x as u32, y as u32, p);
        }
    }
}

#[cfg(test)]
mod fill_tests {
    use super::*;

    /// Row 0: filled at x = 0 (red) and x = 4 (blue); x = 1, 2 take red (ties go left), x = 3
    /// blue. Row 1 has nothing projected and copies row 0.
    #[test]
    fn holes_take_the_nearest_pixel_of_their_row() {
        let mut img = RgbImage::from_pixel(5, 2, image::Rgb([255, 255, 255]));
        img.put_pixel(0, 0, image::Rgb([200, 0, 0]));
        img.put_pixel(4, 0, image::Rgb([0, 0, 200]));
        let mut mask = vec![false; 10];
        mask[0] = true;
        mask[4] = true;
        fill_holes_nearest(&mut img, &mask);
        let row: Vec<[u8; 3]> = (0..5).map(|x| img.get_pixel(x, 0).0).collect();
        assert_eq!(
            row,
            vec![
                [200, 0, 0],
                [200, 0, 0],
                [200, 0, 0],
                [0, 0, 200],
                [0, 0, 200]
            ]
        );
        let row1: Vec<[u8; 3]> = (0..5).map(|x| img.get_pixel(x, 1).0).collect();
        assert_eq!(row, row1);
        // Nothing projected: unchanged.
        let mut blank = RgbImage::from_pixel(2, 2, image::Rgb([255, 255, 255]));
        fill_holes_nearest(&mut blank, &[false; 4]);
        assert_eq!(blank.get_pixel(1, 1).0, [255, 255, 255]);
    }
}
