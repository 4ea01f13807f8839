//! Simulation of real depth for built-in worlds, so that the fusion path runs and its error
//! against the exact depth can be measured: MVS-like sparse depth (denser on texture, with
//! relative noise) and a dense prior under an unknown affine map in inverse depth, blurred and
//! noisy (like a monocular network's relative disparity).

use image::RgbImage;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use reloc_data::DepthMap;
use serde::{Deserialize, Serialize};

use crate::{DenseKind, RelativeDepth};

/// Simulation parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimulationConfig {
    /// Mean fraction of pixels with sparse depth (MVS on Cambridge keeps a few percent).
    pub sparse_density: f64,
    /// Relative depth noise (σ) of the sparse depth.
    pub sparse_noise_rel: f64,
    /// Scale and shift of the hidden affine map: prior `r = (1/d − shift) / scale`.
    pub prior_scale: f64,
    pub prior_shift: f64,
    /// Box-blur radius of the prior, pixels.
    pub prior_blur_px: u32,
    /// Additive noise on the prior, as a fraction of its range.
    pub prior_noise: f64,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        Self {
            sparse_density: 0.05,
            sparse_noise_rel: 0.01,
            prior_scale: 0.37,
            prior_shift: 0.013,
            prior_blur_px: 2,
            prior_noise: 0.01,
        }
    }
}

/// MVS-like sparse depth: each valid pixel kept with probability proportional to
/// `0.2 + local gradient magnitude` (normalised so the mean density is `sparse_density`), with
/// multiplicative Gaussian noise.
pub fn simulate_sparse(
    exact: &DepthMap,
    rgb: &RgbImage,
    cfg: &SimulationConfig,
    rng: &mut impl Rng,
) -> DepthMap {
    let (w, h) = (exact.width as usize, exact.height as usize);
    let lum: Vec<f32> = rgb
        .pixels()
        .map(|p| 0.299 * p.0[0] as f32 + 0.587 * p.0[1] as f32 + 0.114 * p.0[2] as f32)
        .collect();
    let grad: Vec<f32> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let gx = if x + 1 < w && x > 0 {
                lum[i + 1] - lum[i - 1]
            } else {
                0.0
            };
            let gy = if y + 1 < h && y > 0 {
                lum[i + w] - lum[i - w]
            } else {
                0.0
            };
            (gx * gx + gy * gy).sqrt() / 255.0
        })
        .collect();
    let score: Vec<f64> = grad
        .iter()
        .zip(&exact.depth_m)
        .map(|(g, d)| if *d > 0.0 { 0.2 + *g as f64 } else { 0.0 })
        .collect();
    let mean = score.iter().sum::<f64>() / score.len().max(1) as f64;
    let k = if mean > 0.0 {
        cfg.sparse_density / mean
    } else {
        0.0
    };
    let mut out = DepthMap::new(exact.width, exact.height);
    for i in 0..w * h {
        if score[i] > 0.0 && rng.gen::<f64>() < k * score[i] {
            let z: f64 = StandardNormal.sample(rng);
            out.depth_m[i] =
                (exact.depth_m[i] as f64 * (1.0 + cfg.sparse_noise_rel * z)).max(1e-3) as f32;
        }
    }
    out
}

/// A dense relative inverse-depth prior from exact depth: `r = (1/d − shift) / scale`, box
/// blurred, plus noise. Pixels without depth (sky) get the prior's far value (`1/d = 0`).
pub fn simulate_prior(
    exact: &DepthMap,
    cfg: &SimulationConfig,
    rng: &mut impl Rng,
) -> RelativeDepth {
    let (w, h) = (exact.width as usize, exact.height as usize);
    let raw: Vec<f32> = exact
        .depth_m
        .iter()
        .map(|d| {
            let inv = if *d > 0.0 { 1.0 / *d as f64 } else { 0.0 };
            ((inv - cfg.prior_shift) / cfg.prior_scale) as f32
        })
        .collect();
    let r = cfg.prior_blur_px as i64;
    let mut blurred = vec![0.0f32; w * h];
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let (mut s, mut n) = (0.0f32, 0.0f32);
            for dy in -r..=r {
                for dx in -r..=r {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx >= 0 && yy >= 0 && xx < w as i64 && yy < h as i64 {
                        s += raw[yy as usize * w + xx as usize];
                        n += 1.0;
                    }
                }
            }
            blurred[y as usize * w + x as usize] = s / n;
        }
    }
    let (lo, hi) = blurred
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    let range = (hi - lo).max(1e-6) as f64;
    for v in blurred.iter_mut() {
        let z: f64 = StandardNormal.sample(rng);
        *v += (cfg.prior_noise * range * z) as f32;
    }
    RelativeDepth {
        width: exact.width,
        height: exact.height,
        values: blurred,
        kind: DenseKind::InverseDepth,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fuse::{depth_error, fuse};
    use crate::AlignConfig;
    use rand::SeedableRng;

    #[test]
    fn simulated_fusion_is_close_to_exact() {
        // A slanted plane 2..6 m with a textured image.
        let (w, h) = (64u32, 48u32);
        let exact = DepthMap {
            width: w,
            height: h,
            depth_m: (0..w * h)
                .map(|i| 2.0 + 4.0 * (i % w) as f32 / w as f32)
                .collect(),
        };
        let rgb = RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([((x * 37 + y * 11) % 255) as u8, 90, 40])
        });
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let cfg = SimulationConfig::default();
        let sparse = simulate_sparse(&exact, &rgb, &cfg, &mut rng);
        let density = sparse.valid_fraction();
        assert!((density - 0.05).abs() < 0.02, "density {density}");
        let prior = simulate_prior(&exact, &cfg, &mut rng);
        let (fused, rep) = fuse(&sparse, &prior, &AlignConfig::default()).unwrap();
        let (med, _, cov) = depth_error(&fused, &exact);
        assert!(med < 0.03, "median relative error {med}, {rep:?}");
        assert!(cov > 0.99);
    }
}
