//! Fusion of sparse metric depth and an aligned dense prior.

use reloc_data::DepthMap;
use serde::{Deserialize, Serialize};

use crate::{align_scale_shift, AlignConfig, Alignment, DepthError, RelativeDepth};

/// What the fusion did for one image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FusionReport {
    pub alignment: Alignment,
    /// Fraction of pixels with valid sparse depth (kept as is).
    pub sparse_fraction: f64,
    /// Fraction of pixels with valid fused depth.
    pub valid_fraction: f64,
}

/// Keep valid sparse depth, fill the rest with the dense prior aligned by scale and shift in
/// inverse depth; pixels where the aligned inverse depth is not positive stay invalid (0).
pub fn fuse(
    sparse: &DepthMap,
    prior: &RelativeDepth,
    cfg: &AlignConfig,
) -> Result<(DepthMap, FusionReport), DepthError> {
    if (prior.width, prior.height) != (sparse.width, sparse.height) {
        return Err(DepthError::Size {
            what: "dense prior".into(),
            got_w: prior.width,
            got_h: prior.height,
            want_w: sparse.width,
            want_h: sparse.height,
        });
    }
    let r = prior.inverse_like();
    let d: Vec<f64> = sparse.depth_m.iter().map(|v| *v as f64).collect();
    let a = align_scale_shift(&r, &d, cfg)?;
    let mut out = DepthMap::new(sparse.width, sparse.height);
    let mut sparse_n = 0usize;
    for i in 0..out.depth_m.len() {
        let s = sparse.depth_m[i];
        if s > 0.0 && s.is_finite() {
            out.depth_m[i] = s;
            sparse_n += 1;
        } else {
            let inv = a.scale * r[i] + a.shift;
            if inv.is_finite() && inv > 1e-6 {
                out.depth_m[i] = (1.0 / inv) as f32;
            }
        }
    }
    let n = out.depth_m.len().max(1) as f64;
    let valid_fraction = out.valid_fraction();
    Ok((
        out,
        FusionReport {
            alignment: a,
            sparse_fraction: sparse_n as f64 / n,
            valid_fraction,
        },
    ))
}

/// Error of a depth map against the exact one on the pixels both have: `(median |Δ|/d,
/// mean |Δ|/d, fraction of exact pixels covered)`.
pub fn depth_error(estimate: &DepthMap, exact: &DepthMap) -> (f64, f64, f64) {
    let mut rel: Vec<f64> = Vec::new();
    let mut exact_n = 0usize;
    for (e, x) in estimate.depth_m.iter().zip(&exact.depth_m) {
        if *x > 0.0 && x.is_finite() {
            exact_n += 1;
            if *e > 0.0 && e.is_finite() {
                rel.push(((e - x).abs() / x) as f64);
            }
        }
    }
    if rel.is_empty() {
        return (f64::NAN, f64::NAN, 0.0);
    }
    let mean = rel.iter().sum::<f64>() / rel.len() as f64;
    rel.sort_by(f64::total_cmp);
    (
        rel[rel.len() / 2],
        mean,
        rel.len() as f64 / exact_n.max(1) as f64,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DenseKind;

    #[test]
    fn fusion_keeps_sparse_and_fills_with_aligned_prior() {
        let (w, h) = (10u32, 10u32);
        let exact: Vec<f32> = (0..100).map(|i| 1.0 + (i % 10) as f32 * 0.5).collect();
        // Prior: inverse depth under 1/d = 0.25 r + 0.05  =>  r = (1/d - 0.05) / 0.25.
        let prior = RelativeDepth {
            width: w,
            height: h,
            values: exact.iter().map(|d| (1.0 / d - 0.05) / 0.25).collect(),
            kind: DenseKind::InverseDepth,
        };
        let mut sparse = DepthMap::new(w, h);
        for i in (0..100).step_by(3) {
            sparse.depth_m[i] = exact[i];
        }
        let (fused, rep) = fuse(
            &sparse,
            &prior,
            &AlignConfig {
                min_points: 5,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(
            (rep.alignment.scale - 0.25).abs() < 1e-5 && (rep.alignment.shift - 0.05).abs() < 1e-5
        );
        assert!((rep.sparse_fraction - 0.34).abs() < 1e-12);
        let exact_map = DepthMap {
            width: w,
            height: h,
            depth_m: exact,
        };
        let (med, _, cov) = depth_error(&fused, &exact_map);
        assert!(med < 1e-5 && cov == 1.0);
    }
}
