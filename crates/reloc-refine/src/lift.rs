//! Lifting a map image's keypoints to 3-D world points with its metric depth.

use reloc_geometry::{DepthMap, PinholeCamera, Pose, Vector3};

/// The depth (m) at pixel `(x, y)` of an image of `camera`'s size, read from `depth` (any size
/// covering the same field of view: the pixel is scaled to the map's size, nearest pixel).
/// `None` where the map is invalid or where the 3x3 neighbourhood spans a depth edge (largest
/// over smallest above `1 + edge_tolerance`): a keypoint on an occlusion boundary has no
/// reliable depth.
pub fn depth_at(
    depth: &DepthMap,
    camera: &PinholeCamera,
    x: f64,
    y: f64,
    edge_tolerance: f64,
) -> Option<f64> {
    if depth.width == 0 || depth.height == 0 || !x.is_finite() || !y.is_finite() {
        return None;
    }
    let sx = depth.width as f64 / camera.width as f64;
    let sy = depth.height as f64 / camera.height as f64;
    // Pixel centres at integers in both images: x' = (x + 0.5) s - 0.5.
    let dx = ((x + 0.5) * sx - 0.5).round();
    let dy = ((y + 0.5) * sy - 0.5).round();
    if dx < 0.0 || dy < 0.0 || dx >= depth.width as f64 || dy >= depth.height as f64 {
        return None;
    }
    let (cx, cy) = (dx as i64, dy as i64);
    let centre = depth.get(cx as u32, cy as u32);
    if !(centre.is_finite() && centre > 0.0) {
        return None;
    }
    let (mut lo, mut hi) = (centre, centre);
    for oy in -1..=1i64 {
        for ox in -1..=1i64 {
            let (px, py) = (cx + ox, cy + oy);
            if px < 0 || py < 0 || px >= depth.width as i64 || py >= depth.height as i64 {
                continue;
            }
            let d = depth.get(px as u32, py as u32);
            if !(d.is_finite() && d > 0.0) {
                // An invalid neighbour: the pixel is at the edge of the measured region.
                return None;
            }
            lo = lo.min(d);
            hi = hi.max(d);
        }
    }
    if (hi / lo) as f64 > 1.0 + edge_tolerance {
        return None;
    }
    Some(centre as f64)
}

/// Sparse depth (most pixels empty, e.g. SfM points rendered into the map): the valid depth
/// pixel nearest to image pixel `(x, y)` within `radius_px` image pixels, as the image
/// coordinates of that pixel's centre and its depth (m). `None` when no valid pixel is that
/// near. `depth` may have another size than `camera` (the same field of view).
pub fn sparse_point_near(
    depth: &DepthMap,
    camera: &PinholeCamera,
    x: f64,
    y: f64,
    radius_px: f64,
) -> Option<(f64, f64, f64)> {
    if depth.width == 0 || depth.height == 0 || !x.is_finite() || !y.is_finite() {
        return None;
    }
    let sx = depth.width as f64 / camera.width as f64;
    let sy = depth.height as f64 / camera.height as f64;
    let (dx, dy) = ((x + 0.5) * sx - 0.5, (y + 0.5) * sy - 0.5);
    let r = (radius_px * sx.max(sy)).max(0.0);
    let (x0, x1) = ((dx - r).floor().max(0.0) as i64, (dx + r).ceil() as i64);
    let (y0, y1) = ((dy - r).floor().max(0.0) as i64, (dy + r).ceil() as i64);
    let mut best: Option<(f64, i64, i64)> = None;
    for py in y0..=y1.min(depth.height as i64 - 1) {
        for px in x0..=x1.min(depth.width as i64 - 1) {
            let d = depth.get(px as u32, py as u32);
            if !(d.is_finite() && d > 0.0) {
                continue;
            }
            // Distance in image pixels.
            let ex = (px as f64 - dx) / sx;
            let ey = (py as f64 - dy) / sy;
            let dist2 = ex * ex + ey * ey;
            if dist2 <= radius_px * radius_px && best.is_none_or(|b| dist2 < b.0) {
                best = Some((dist2, px, py));
            }
        }
    }
    let (_, px, py) = best?;
    let z = depth.get(px as u32, py as u32) as f64;
    Some((
        (px as f64 + 0.5) / sx - 0.5,
        (py as f64 + 0.5) / sy - 0.5,
        z,
    ))
}

/// The world point seen at pixel `(x, y)` of a camera at `pose` with depth `depth_m` along the
/// optical axis.
pub fn world_point(
    camera: &PinholeCamera,
    pose: &Pose,
    x: f64,
    y: f64,
    depth_m: f64,
) -> Vector3<f64> {
    pose.world_from_cam_point(&camera.unproject(x, y, depth_m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use reloc_geometry::UnitQuaternion;

    fn cam() -> PinholeCamera {
        PinholeCamera::new(8, 6, 10.0, 10.0, 3.5, 2.5).unwrap()
    }

    #[test]
    fn the_nearest_sparse_point_within_the_radius_is_taken() {
        // An 8x6 map for the 8x6 camera with two points: (2, 1) at 4 m, (5, 4) at 9 m.
        let mut d = DepthMap::new(8, 6);
        d.depth_m[8 + 2] = 4.0;
        d.depth_m[4 * 8 + 5] = 9.0;
        let c = cam();
        // (2.6, 1.4): 0.72 px from (2, 1), 3.5 px from (5, 4).
        assert_eq!(
            sparse_point_near(&d, &c, 2.6, 1.4, 2.0),
            Some((2.0, 1.0, 4.0))
        );
        assert_eq!(
            sparse_point_near(&d, &c, 4.2, 3.5, 2.0),
            Some((5.0, 4.0, 9.0))
        );
        // Nothing within 1 px of (3.6, 2.5).
        assert_eq!(sparse_point_near(&d, &c, 3.6, 2.5, 1.0), None);
        // A 16x12 map of the same view: pixel (5, 3) of it is image pixel (2.25, 1.25).
        let mut big = DepthMap::new(16, 12);
        big.depth_m[3 * 16 + 5] = 6.0;
        assert_eq!(
            sparse_point_near(&big, &c, 2.0, 1.0, 1.0),
            Some((2.25, 1.25, 6.0))
        );
    }

    #[test]
    fn depth_is_read_at_the_scaled_pixel_and_refused_at_edges() {
        // A 4x3 map for the 8x6 camera: pixel (5, 3) of the image is map pixel
        // ((5.5)/2 - 0.5, (3.5)/2 - 0.5) = (2.25, 1.25) -> (2, 1).
        let mut d = DepthMap::new(4, 3);
        d.depth_m.iter_mut().for_each(|v| *v = 2.0);
        d.depth_m[4 + 2] = 2.1; // row 1, column 2
        assert_eq!(depth_at(&d, &cam(), 5.0, 3.0, 0.1), Some(2.1f32 as f64));
        // 2.1 / 2.0 = 1.05 > 1.02: a depth edge.
        assert_eq!(depth_at(&d, &cam(), 5.0, 3.0, 0.02), None);
        // An invalid neighbour.
        d.depth_m[0] = 0.0;
        assert_eq!(depth_at(&d, &cam(), 1.0, 1.0, 0.1), None);
        // Outside the image.
        assert_eq!(depth_at(&d, &cam(), -3.0, 1.0, 0.1), None);
        assert_eq!(depth_at(&d, &cam(), 1.0, f64::NAN, 0.1), None);
    }

    #[test]
    fn world_point_by_hand() {
        // Camera at (1, 2, 3) looking along world +x (camera z -> world x).
        let r = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let pose = Pose::new(r, Vector3::new(1.0, 2.0, 3.0));
        // The principal point at depth 2 m is 2 m in front: (3, 2, 3).
        let p = world_point(&cam(), &pose, 3.5, 2.5, 2.0);
        assert!((p - Vector3::new(3.0, 2.0, 3.0)).norm() < 1e-12, "{p}");
    }
}
