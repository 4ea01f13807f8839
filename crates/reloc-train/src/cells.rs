//! The geometry of an image's cells that the correspondence head reads from the NN
//! ([`reloc_model::correspondence`]): for each cell of a `gh x gw` grid over the image, the 3-D
//! point of its depth on the ray through its centre, whether it has depth, and that ray's
//! bearing. Pure.

use reloc_geometry::{DepthMap, PinholeCamera};
use reloc_model::correspondence::GEOMETRY_CHANNELS;

/// A cell has depth when at least this fraction of its pixels have.
pub const MIN_VALID_FRACTION: f64 = 0.25;

/// `[6, gh, gw]` channel-major (`X, Y, Z, valid, bx, by`; [`GEOMETRY_CHANNELS`]) for `depth` seen
/// by `camera` (both of one size; a depth map of another size is read at the camera's pixels
/// by nearest neighbour). Cell `(r, c)` covers pixels `[c·W/gw, (c+1)·W/gw) x [r·H/gh,
/// (r+1)·H/gh)`, as an average pooling of a map that spans the whole image does; its depth is the
/// median of its valid pixels, its point that depth on the ray through the cell centre
/// (continuous pixel `((c + ½)·W/gw − ½, (r + ½)·H/gh − ½)`, pixel centres at integers).
/// A cell under [`MIN_VALID_FRACTION`] valid pixels is `valid = 0` with a zero point.
pub fn cell_geometry(depth: &DepthMap, camera: &PinholeCamera, grid: [usize; 2]) -> Vec<f32> {
    let [gh, gw] = grid;
    let cells = gh * gw;
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut out = vec![0.0f32; GEOMETRY_CHANNELS * cells];
    let mut values = Vec::new();
    for r in 0..gh {
        for c in 0..gw {
            let cell = r * gw + c;
            let (x0, x1) = (c * w / gw, ((c + 1) * w / gw).max(c * w / gw + 1).min(w));
            let (y0, y1) = (r * h / gh, ((r + 1) * h / gh).max(r * h / gh + 1).min(h));
            values.clear();
            for y in y0..y1 {
                for x in x0..x1 {
                    let dx = (x * depth.width as usize / w.max(1)) as u32;
                    let dy = (y * depth.height as usize / h.max(1)) as u32;
                    if dx < depth.width && dy < depth.height && depth.is_valid(dx, dy) {
                        values.push(depth.get(dx, dy));
                    }
                }
            }
            let u = (c as f64 + 0.5) * w as f64 / gw as f64 - 0.5;
            let v = (r as f64 + 0.5) * h as f64 / gh as f64 - 0.5;
            let (bx, by) = ((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy);
            out[4 * cells + cell] = bx as f32;
            out[5 * cells + cell] = by as f32;
            let area = ((x1 - x0) * (y1 - y0)).max(1);
            if values.is_empty() || (values.len() as f64) < MIN_VALID_FRACTION * area as f64 {
                continue;
            }
            values.sort_by(f32::total_cmp);
            let d = values[values.len() / 2] as f64;
            for (k, p) in [bx * d, by * d, d, 1.0].into_iter().enumerate() {
                out[k * cells + cell] = p as f32;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4x2 image at depth 2 m on its left half and none on its right, worked by
    /// hand: camera fx = fy = 2, cx = 1.5, cy = 0.5; a [1, 2] grid; cell 0 covers x 0..2 (centre
    /// u = 0.5, bearing (0.5 − 1.5)/2 = −0.5, v = 0.5 → 0), depth 2 → point (−1, 0, 2), valid;
    /// cell 1 covers x 2..4 (bearing +0.5, 0), no depth → zeros, valid 0. Exact.
    #[test]
    fn cells_by_hand() {
        let camera = PinholeCamera {
            width: 4,
            height: 2,
            fx: 2.0,
            fy: 2.0,
            cx: 1.5,
            cy: 0.5,
        };
        let mut depth = DepthMap::new(4, 2);
        for y in 0..2 {
            for x in 0..2 {
                depth.depth_m[y * 4 + x] = 2.0;
            }
        }
        let g = cell_geometry(&depth, &camera, [1, 2]);
        // channel-major: X, Y, Z, valid, bx, by; two cells each.
        assert_eq!(
            g,
            vec![-1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 1.0, 0.0, -0.5, 0.5, 0.0, 0.0]
        );
    }

    /// The median resists a depth edge: a cell of 3 pixels at 4 m and 1 at 40 m reads 4 m; a cell
    /// with 1 valid pixel of 4 (exactly a quarter) is valid; one without depth is zeros.
    #[test]
    fn median_and_valid_fraction() {
        let camera = PinholeCamera {
            width: 2,
            height: 2,
            fx: 1.0,
            fy: 1.0,
            cx: 0.5,
            cy: 0.5,
        };
        let mut depth = DepthMap::new(2, 2);
        depth.depth_m = vec![4.0, 4.0, 4.0, 40.0];
        let g = cell_geometry(&depth, &camera, [1, 1]);
        assert_eq!(g[2], 4.0);
        assert_eq!(g[3], 1.0);
        depth.depth_m = vec![0.0, 0.0, 0.0, 3.0];
        assert_eq!(cell_geometry(&depth, &camera, [1, 1])[3], 1.0);
        depth.depth_m = vec![0.0; 4];
        let g = cell_geometry(&depth, &camera, [1, 1]);
        assert_eq!(&g[..4], &[0.0; 4]);
    }
}
