//! Scale-and-shift alignment of a relative prior to metric sparse depth.
//!
//! MiDaS-style: in inverse-depth space find `(s, b)` minimising `Σ (s·r_i + b − 1/d_i)²` over
//! pixels with valid sparse depth `d_i` and prior value `r_i` (the prior is first converted to
//! inverse-depth-like values: used as is for inverse-depth priors, inverted for depth priors).
//! Closed form: the 2x2 normal equations. The robust variant refits on the pixels whose
//! residual is below the `keep_fraction` quantile, `iterations` times (trimmed least squares).

use serde::{Deserialize, Serialize};

use crate::DepthError;

/// Alignment settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AlignConfig {
    /// Fraction of pixels kept in each trimmed refit (1.0 = plain least squares).
    pub keep_fraction: f64,
    /// Number of trimmed refits after the first fit.
    pub iterations: usize,
    /// Fewest valid correspondences for a fit.
    pub min_points: usize,
}

impl Default for AlignConfig {
    fn default() -> Self {
        Self {
            keep_fraction: 0.8,
            iterations: 3,
            min_points: 20,
        }
    }
}

/// A fitted alignment `1/d ≈ scale · r + shift`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Alignment {
    pub scale: f64,
    pub shift: f64,
    /// Correspondences used in the final fit.
    pub inliers: usize,
    /// Correspondences available.
    pub points: usize,
    /// RMS of the inverse-depth residual over the final inliers, 1/m.
    pub rms_inverse_residual: f64,
    /// Median of |d_aligned − d| / d over all correspondences.
    pub median_relative_error: f64,
}

fn fit(r: &[f64], y: &[f64], idx: &[usize]) -> Option<(f64, f64)> {
    let n = idx.len() as f64;
    let (mut sr, mut sy, mut srr, mut sry) = (0.0, 0.0, 0.0, 0.0);
    for &i in idx {
        sr += r[i];
        sy += y[i];
        srr += r[i] * r[i];
        sry += r[i] * y[i];
    }
    let det = n * srr - sr * sr;
    if det.abs() < 1e-12 * (n * srr).max(1e-300) {
        return None;
    }
    let s = (n * sry - sr * sy) / det;
    let b = (sy - s * sr) / n;
    Some((s, b))
}

/// Align prior values `r` (inverse-depth-like) to metric depths `d` (same length; `d <= 0` or
/// non-finite entries are ignored).
pub fn align_scale_shift(r: &[f64], d: &[f64], cfg: &AlignConfig) -> Result<Alignment, DepthError> {
    let mut rr = Vec::new();
    let mut y = Vec::new();
    let mut dd = Vec::new();
    for (a, b) in r.iter().zip(d) {
        if a.is_finite() && b.is_finite() && *b > 0.0 {
            rr.push(*a);
            y.push(1.0 / b);
            dd.push(*b);
        }
    }
    if rr.len() < cfg.min_points.max(2) {
        return Err(DepthError::Alignment(format!(
            "{} sparse depths, need {}",
            rr.len(),
            cfg.min_points.max(2)
        )));
    }
    let mut idx: Vec<usize> = (0..rr.len()).collect();
    let (mut s, mut b) = fit(&rr, &y, &idx)
        .ok_or_else(|| DepthError::Alignment("prior is constant on the sparse pixels".into()))?;
    let keep = ((rr.len() as f64 * cfg.keep_fraction.clamp(0.05, 1.0)).ceil() as usize).max(2);
    for _ in 0..cfg.iterations {
        if keep >= rr.len() {
            break;
        }
        let mut all: Vec<usize> = (0..rr.len()).collect();
        all.sort_by(|&i, &j| {
            (s * rr[i] + b - y[i])
                .abs()
                .total_cmp(&(s * rr[j] + b - y[j]).abs())
        });
        all.truncate(keep);
        match fit(&rr, &y, &all) {
            Some(sb) => {
                (s, b) = sb;
                idx = all;
            }
            None => break,
        }
    }
    let rms = (idx
        .iter()
        .map(|&i| (s * rr[i] + b - y[i]).powi(2))
        .sum::<f64>()
        / idx.len() as f64)
        .sqrt();
    let mut rel: Vec<f64> = (0..rr.len())
        .map(|i| {
            let inv = s * rr[i] + b;
            if inv > 0.0 {
                ((1.0 / inv) - dd[i]).abs() / dd[i]
            } else {
                f64::INFINITY
            }
        })
        .collect();
    rel.sort_by(f64::total_cmp);
    Ok(Alignment {
        scale: s,
        shift: b,
        inliers: idx.len(),
        points: rr.len(),
        rms_inverse_residual: rms,
        median_relative_error: rel[rel.len() / 2],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_affine_is_recovered() {
        // 1/d = 0.5 r + 0.1 exactly.
        let r: Vec<f64> = (0..50).map(|i| i as f64 * 0.1 + 0.2).collect();
        let d: Vec<f64> = r.iter().map(|r| 1.0 / (0.5 * r + 0.1)).collect();
        let a = align_scale_shift(
            &r,
            &d,
            &AlignConfig {
                keep_fraction: 1.0,
                ..Default::default()
            },
        )
        .unwrap();
        assert!((a.scale - 0.5).abs() < 1e-9 && (a.shift - 0.1).abs() < 1e-9);
        assert!(a.median_relative_error < 1e-9);
    }

    #[test]
    fn trimmed_fit_ignores_outliers() {
        let r: Vec<f64> = (0..100).map(|i| i as f64 * 0.05 + 0.1).collect();
        let mut d: Vec<f64> = r.iter().map(|r| 1.0 / (2.0 * r + 0.05)).collect();
        for i in (0..100).step_by(10) {
            d[i] *= 5.0; // 10% gross outliers
        }
        let plain = align_scale_shift(
            &r,
            &d,
            &AlignConfig {
                keep_fraction: 1.0,
                ..Default::default()
            },
        )
        .unwrap();
        let robust = align_scale_shift(&r, &d, &AlignConfig::default()).unwrap();
        assert!((robust.scale - 2.0).abs() < 1e-6, "robust {robust:?}");
        assert!((plain.scale - 2.0).abs() > 0.05, "plain {plain:?}");
        assert!(align_scale_shift(&r[..3], &d[..3], &AlignConfig::default()).is_err());
    }
}
