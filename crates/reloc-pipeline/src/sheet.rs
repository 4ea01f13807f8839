//! Contact sheets: rows of images side by side (the paper's Fig. 6 style).

use image::{Rgb, RgbImage};

/// Compose rows of equally sized tiles with a 4-pixel white gutter. Tiles of another size are
/// resized to the first tile's size.
pub fn contact_sheet(rows: &[Vec<RgbImage>]) -> RgbImage {
    let Some(first) = rows.iter().flat_map(|r| r.iter()).next() else {
        return RgbImage::new(1, 1);
    };
    let (tw, th) = first.dimensions();
    let cols = rows.iter().map(|r| r.len()).max().unwrap_or(1) as u32;
    let g = 4u32;
    let mut out = RgbImage::from_pixel(
        cols * (tw + g) + g,
        rows.len() as u32 * (th + g) + g,
        Rgb([255, 255, 255]),
    );
    for (r, row) in rows.iter().enumerate() {
        for (c, tile) in row.iter().enumerate() {
            let t = if tile.dimensions() == (tw, th) {
                tile.clone()
            } else {
                image::imageops::resize(tile, tw, th, image::imageops::FilterType::Triangle)
            };
            image::imageops::overlay(
                &mut out,
                &t,
                (g + c as u32 * (tw + g)) as i64,
                (g + r as u32 * (th + g)) as i64,
            );
        }
    }
    out
}

/// A boolean mask as a black (hole) / grey (filled) image.
pub fn mask_image(mask: &[bool], width: u32, height: u32) -> RgbImage {
    RgbImage::from_fn(width, height, |x, y| {
        if mask[(y * width + x) as usize] {
            Rgb([200, 200, 200])
        } else {
            Rgb([0, 0, 0])
        }
    })
}

/// Depth as a false-colour image (near = warm, far = cold, invalid = black), log-scaled
/// between the 2nd and 98th percentiles.
pub fn depth_image(depth: &reloc_data::DepthMap) -> RgbImage {
    let mut v: Vec<f32> = depth
        .depth_m
        .iter()
        .copied()
        .filter(|d| *d > 0.0 && d.is_finite())
        .collect();
    v.sort_by(f32::total_cmp);
    let (lo, hi) = if v.is_empty() {
        (1.0, 2.0)
    } else {
        (v[v.len() / 50].max(1e-3), v[v.len() * 49 / 50].max(1e-3))
    };
    let (llo, lhi) = (lo.ln(), hi.ln().max(lo.ln() + 1e-3));
    RgbImage::from_fn(depth.width, depth.height, |x, y| {
        let d = depth.get(x, y);
        if !(d > 0.0 && d.is_finite()) {
            return Rgb([0, 0, 0]);
        }
        let t = ((d.ln() - llo) / (lhi - llo)).clamp(0.0, 1.0);
        // Simple turbo-like ramp: red -> yellow -> green -> blue.
        let (r, g, b) = if t < 0.33 {
            (1.0, t / 0.33, 0.0)
        } else if t < 0.66 {
            (1.0 - (t - 0.33) / 0.33, 1.0, (t - 0.33) / 0.33)
        } else {
            (0.0, 1.0 - (t - 0.66) / 0.34, 1.0)
        };
        Rgb([(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8])
    })
}
