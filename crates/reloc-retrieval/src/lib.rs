//! Image retrieval for reloc: descriptors and an exact top-k index.
//!
//! Descriptors are plain L2-normalised `f32` vectors, so any source plugs in: the weight-free
//! [`thumbnail_descriptor`] (below, the default on a fresh machine), or GeM descriptors from
//! `reloc-model` (`RelativePoseModel::descriptor`, the paper's retrieval) copied out of the
//! tensor. Similarity is the dot product (cosine for unit vectors); search is exact, by blocked
//! dot products over the database, parallel over queries.

use image::RgbImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The weight-free baseline descriptor: the image reduced to a `width x height` colour
/// thumbnail (area averaging), each channel made zero-mean, the whole vector L2-normalised —
/// the classic "tiny image" descriptor (Torralba et al. 2008), robust to global brightness and
/// good at telling apart views that face different ways. Default 16x12 → 576-d.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThumbnailConfig {
    pub width: u32,
    pub height: u32,
}

impl Default for ThumbnailConfig {
    fn default() -> Self {
        Self {
            width: 16,
            height: 12,
        }
    }
}

/// Compute the thumbnail descriptor of an image (`[3 * width * height]`, unit norm).
pub fn thumbnail_descriptor(img: &RgbImage, cfg: &ThumbnailConfig) -> Vec<f32> {
    let (w, h) = (cfg.width.max(1), cfg.height.max(1));
    let (iw, ih) = img.dimensions();
    let mut out = vec![0f32; (3 * w * h) as usize];
    for ty in 0..h {
        let y0 = ty * ih / h;
        let y1 = ((ty + 1) * ih / h).max(y0 + 1).min(ih);
        for tx in 0..w {
            let x0 = tx * iw / w;
            let x1 = ((tx + 1) * iw / w).max(x0 + 1).min(iw);
            let mut s = [0f32; 3];
            let mut n = 0f32;
            for y in y0..y1 {
                for x in x0..x1 {
                    let p = img.get_pixel(x, y).0;
                    for k in 0..3 {
                        s[k] += p[k] as f32;
                    }
                    n += 1.0;
                }
            }
            for k in 0..3 {
                out[(k as u32 * w * h + ty * w + tx) as usize] = s[k] / n.max(1.0);
            }
        }
    }
    let plane = (w * h) as usize;
    for k in 0..3 {
        let ch = &mut out[k * plane..(k + 1) * plane];
        let m = ch.iter().sum::<f32>() / plane as f32;
        ch.iter_mut().for_each(|v| *v -= m);
    }
    l2_normalise(&mut out);
    out
}

/// An [`Index`] of the thumbnail descriptors of `images`, in order.
pub fn thumbnail_index<'a>(
    images: impl IntoIterator<Item = &'a RgbImage>,
    cfg: &ThumbnailConfig,
) -> Index {
    let mut index = Index::new(
        (3 * cfg.width * cfg.height) as usize,
        format!(
            "thumbnail {}x{} (weight-free baseline)",
            cfg.width, cfg.height
        ),
    );
    for img in images {
        index.push(&thumbnail_descriptor(img, cfg));
    }
    index
}

/// Scale a vector to unit L2 norm (zero vectors are left as they are).
pub fn l2_normalise(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 1e-12 {
        v.iter_mut().for_each(|x| *x /= n);
    }
}

/// A database of descriptors `[N, dim]`, row-major.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Index {
    pub dim: usize,
    pub descriptors: Vec<f32>,
    /// What made the descriptors (e.g. `thumbnail 16x12`), saved with them.
    pub source: String,
}

impl Index {
    pub fn new(dim: usize, source: impl Into<String>) -> Self {
        Self {
            dim,
            descriptors: Vec::new(),
            source: source.into(),
        }
    }

    pub fn len(&self) -> usize {
        self.descriptors.len().checked_div(self.dim).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Append one descriptor (must have `dim` entries).
    pub fn push(&mut self, d: &[f32]) {
        debug_assert_eq!(d.len(), self.dim);
        self.descriptors
            .extend_from_slice(&d[..self.dim.min(d.len())]);
        self.descriptors.resize(self.len().max(1) * self.dim, 0.0);
    }

    pub fn row(&self, i: usize) -> &[f32] {
        &self.descriptors[i * self.dim..(i + 1) * self.dim]
    }

    /// Exact top-`k` database rows by dot product for one query, best first; ties by index.
    pub fn top_k(&self, query: &[f32], k: usize) -> Vec<(usize, f32)> {
        let mut scores: Vec<(usize, f32)> = (0..self.len())
            .map(|i| {
                (
                    i,
                    self.row(i)
                        .iter()
                        .zip(query)
                        .map(|(a, b)| a * b)
                        .sum::<f32>(),
                )
            })
            .collect();
        let k = k.min(scores.len());
        if k == 0 {
            return Vec::new();
        }
        scores.select_nth_unstable_by(k - 1, |a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        scores.truncate(k);
        scores.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        scores
    }

    /// Top-`k` for many queries (`[M, dim]` row-major), parallel over queries.
    pub fn top_k_batch(&self, queries: &[f32], k: usize) -> Vec<Vec<(usize, f32)>> {
        queries
            .par_chunks(self.dim.max(1))
            .map(|q| self.top_k(q, k))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_k_by_hand() {
        let mut idx = Index::new(2, "test");
        for v in [[1.0, 0.0], [0.0, 1.0], [0.6, 0.8], [-1.0, 0.0]] {
            idx.push(&v);
        }
        let r = idx.top_k(&[0.8, 0.6], 2);
        // Scores: 0.8, 0.6, 0.96, -0.8 -> rows 2 then 0.
        assert_eq!(r.iter().map(|x| x.0).collect::<Vec<_>>(), vec![2, 0]);
        assert!((r[0].1 - 0.96).abs() < 1e-6);
        let b = idx.top_k_batch(&[0.8, 0.6, -1.0, 0.0], 1);
        assert_eq!(b[1][0].0, 3);
        assert_eq!(idx.top_k(&[1.0, 0.0], 10).len(), 4);
    }

    #[test]
    fn thumbnail_is_unit_and_brightness_invariant() {
        let img = RgbImage::from_fn(64, 48, |x, y| {
            image::Rgb([(x * 3) as u8, (y * 5) as u8, 100])
        });
        let brighter = RgbImage::from_fn(64, 48, |x, y| {
            image::Rgb([(x * 3 + 20) as u8, (y * 5 + 20) as u8, 120])
        });
        let cfg = ThumbnailConfig::default();
        let a = thumbnail_descriptor(&img, &cfg);
        let b = thumbnail_descriptor(&brighter, &cfg);
        assert_eq!(a.len(), 576);
        assert!((a.iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-5);
        let dot: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert!(dot > 0.999, "{dot}");
    }
}
