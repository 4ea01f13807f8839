//! Image retrieval for reloc: descriptors and an exact top-k index.
//!
//! Descriptors are plain L2-normalised `f32` vectors, so any source plugs in: the weight-free
//! [`WeightFree`] descriptors (spatial colour histogram, the default on a fresh machine, or the
//! tiny-image thumbnail), or GeM descriptors from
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

/// The second weight-free descriptor: a spatial colour histogram. The image is cut into a
/// `grid_x x grid_y` grid; in each cell the pixels are counted in `bins³` RGB bins (each channel
/// cut into `bins` equal ranges of 0..=255), the counts divided by the cell's pixel count and
/// square-rooted (Hellinger / RootSIFT-style), the cells concatenated and the whole vector
/// L2-normalised. Default 8 bins, 2x2 grid → 2048-d.
///
/// Unlike the thumbnail it is orderless inside a cell, so a view turned by tens of degrees
/// still shares most of its colour statistics with the view it was turned from. Measured as
/// retrieval-only localisation (the retrieved image's pose as the answer, median errors): on the
/// default demo street (600 queries, 1600 map images) 6.83 m / 26.5° (thumbnail 16x12: 39.21 m /
/// 35.3°); on 7-Scenes redkitchen (frames 0–599 map, 700–999 queries,
/// `tools/redkitchen_benchmark.sh`) 0.62 m / 31.5° (thumbnail 0.45 m / 32.1°): much better
/// where views turn, a little worse where they mostly translate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HistogramConfig {
    pub bins: u32,
    pub grid_x: u32,
    pub grid_y: u32,
}

impl Default for HistogramConfig {
    fn default() -> Self {
        Self {
            bins: 8,
            grid_x: 2,
            grid_y: 2,
        }
    }
}

impl HistogramConfig {
    /// Bins per channel actually used: `bins` clamped to 1..=64 (64³ = 262,144 per cell).
    pub fn bins_used(&self) -> u32 {
        self.bins.clamp(1, 64)
    }

    /// Grid actually used: each side clamped to 1..=16.
    pub fn grid_used(&self) -> (u32, u32) {
        (self.grid_x.clamp(1, 16), self.grid_y.clamp(1, 16))
    }

    /// Descriptor length `bins³ · grid_x · grid_y` (of the clamped values).
    pub fn dim(&self) -> usize {
        let b = self.bins_used() as usize;
        let (gx, gy) = self.grid_used();
        b * b * b * gx as usize * gy as usize
    }
}

/// Compute the spatial colour histogram descriptor (`[bins³ · grid_x · grid_y]`, unit norm).
pub fn histogram_descriptor(img: &RgbImage, cfg: &HistogramConfig) -> Vec<f32> {
    let (b, (gx, gy)) = (cfg.bins_used(), cfg.grid_used());
    let cell_len = (b * b * b) as usize;
    let (iw, ih) = img.dimensions();
    let mut out = vec![0f32; cfg.dim()];
    let bin = |v: u8| (v as u32 * b / 256) as usize;
    for cy in 0..gy {
        let (y0, y1) = (cy * ih / gy, (cy + 1) * ih / gy);
        for cx in 0..gx {
            let (x0, x1) = (cx * iw / gx, (cx + 1) * iw / gx);
            let cell = &mut out[(cy * gx + cx) as usize * cell_len..][..cell_len];
            for y in y0..y1 {
                for x in x0..x1 {
                    let [r, g, bl] = img.get_pixel(x, y).0;
                    cell[(bin(r) * b as usize + bin(g)) * b as usize + bin(bl)] += 1.0;
                }
            }
            let n = ((y1 - y0) * (x1 - x0)).max(1) as f32;
            cell.iter_mut().for_each(|v| *v = (*v / n).sqrt());
        }
    }
    l2_normalise(&mut out);
    out
}

/// A weight-free global descriptor: what `reloc index`, `reloc localize` and the training pair
/// mining use when no network descriptor is asked for.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum WeightFree {
    Thumbnail(ThumbnailConfig),
    Histogram(HistogramConfig),
}

impl Default for WeightFree {
    /// The spatial colour histogram (see [`HistogramConfig`] for the measurement that chose it).
    fn default() -> Self {
        Self::Histogram(HistogramConfig::default())
    }
}

impl WeightFree {
    /// Parse a command-line name: `histogram` or `thumbnail` (default sizes).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "histogram" | "hist" => Some(Self::Histogram(HistogramConfig::default())),
            "thumbnail" | "thumb" => Some(Self::Thumbnail(ThumbnailConfig::default())),
            _ => None,
        }
    }

    pub fn dim(&self) -> usize {
        match self {
            Self::Thumbnail(c) => (3 * c.width.max(1) * c.height.max(1)) as usize,
            Self::Histogram(c) => c.dim(),
        }
    }

    /// A short human name, saved with an index (e.g. `colour histogram 8 bins 2x2`).
    pub fn name(&self) -> String {
        match self {
            Self::Thumbnail(c) => format!("thumbnail {}x{} (weight-free)", c.width, c.height),
            Self::Histogram(c) => format!(
                "colour histogram {} bins {}x{} (weight-free)",
                c.bins, c.grid_x, c.grid_y
            ),
        }
    }

    pub fn describe(&self, img: &RgbImage) -> Vec<f32> {
        match self {
            Self::Thumbnail(c) => thumbnail_descriptor(img, c),
            Self::Histogram(c) => histogram_descriptor(img, c),
        }
    }

    /// An [`Index`] of the descriptors of `images`, in order (computed in parallel).
    pub fn index(&self, images: &[&RgbImage]) -> Index {
        let rows: Vec<Vec<f32>> = images.par_iter().map(|i| self.describe(i)).collect();
        // Every row is `describe`'s, of `self.dim()` entries (also right for no images).
        Index {
            dim: self.dim(),
            descriptors: rows.concat(),
            source: self.name(),
        }
    }
}

/// Scale a vector to unit L2 norm (zero vectors are left as they are).
pub fn l2_normalise(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 1e-12 {
        v.iter_mut().for_each(|x| *x /= n);
    }
}

/// A descriptor that does not fit the index.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum IndexError {
    #[error("descriptor {row} of `{source_name}` has {got} values; the index's have {dim}")]
    WrongLength {
        row: usize,
        got: usize,
        dim: usize,
        source_name: String,
    },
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

    /// An index of `rows` (all of one length, which becomes `dim`), in order; a row of
    /// another length is an error naming it.
    pub fn from_rows(rows: &[Vec<f32>], source: impl Into<String>) -> Result<Self, IndexError> {
        let mut index = Self::new(rows.first().map(|r| r.len()).unwrap_or(0), source);
        for r in rows {
            index.push(r)?;
        }
        Ok(index)
    }

    /// Append one descriptor; one that does not have `dim` entries is an error (the index is
    /// left as it was).
    pub fn push(&mut self, d: &[f32]) -> Result<(), IndexError> {
        if d.len() != self.dim {
            return Err(IndexError::WrongLength {
                row: self.len(),
                got: d.len(),
                dim: self.dim,
                source_name: self.source.clone(),
            });
        }
        self.descriptors.extend_from_slice(d);
        Ok(())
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
            idx.push(&v).unwrap();
        }
        // A descriptor of the wrong length is refused and leaves the index as it was.
        assert_eq!(
            idx.push(&[1.0, 2.0, 3.0]),
            Err(IndexError::WrongLength {
                row: 4,
                got: 3,
                dim: 2,
                source_name: "test".into()
            })
        );
        assert_eq!(idx.len(), 4);
        assert!(Index::from_rows(&[vec![1.0, 0.0], vec![1.0]], "x").is_err());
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
    #[test]
    fn histogram_by_hand() {
        // 2x1 image, 2 bins, 1x1 grid: pixel (0,0,0) -> bin 0; pixel (255,0,255) -> r=1,g=0,b=1
        // -> bin (1*2+0)*2+1 = 5. Counts/2 = 0.5 each, sqrt = 0.7071 each, already unit norm.
        let img = RgbImage::from_fn(2, 1, |x, _| {
            if x == 0 {
                image::Rgb([0, 0, 0])
            } else {
                image::Rgb([255, 0, 255])
            }
        });
        let cfg = HistogramConfig {
            bins: 2,
            grid_x: 1,
            grid_y: 1,
        };
        let d = histogram_descriptor(&img, &cfg);
        assert_eq!(d.len(), 8);
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let want = [h, 0.0, 0.0, 0.0, 0.0, h, 0.0, 0.0];
        for (a, b) in d.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{d:?}");
        }
        // 2x1 grid: each cell holds one pixel (count 1 -> 1.0), two cells -> 1/sqrt(2) each, the
        // second cell's entry at offset 8 + 5.
        let d2 = histogram_descriptor(&img, &HistogramConfig { grid_x: 2, ..cfg });
        assert_eq!(d2.len(), 16);
        assert!((d2[0] - h).abs() < 1e-6 && (d2[13] - h).abs() < 1e-6);
        assert!((d2.iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn histogram_ignores_order_within_a_cell() {
        // A horizontal flip keeps a 1x1-grid histogram exactly and a 2x2 one not.
        let img = RgbImage::from_fn(40, 30, |x, y| {
            image::Rgb([(x * 6) as u8, (y * 8) as u8, ((x + y) * 3) as u8])
        });
        let flipped = image::imageops::flip_horizontal(&img);
        let one = HistogramConfig {
            grid_x: 1,
            grid_y: 1,
            ..Default::default()
        };
        assert_eq!(
            histogram_descriptor(&img, &one),
            histogram_descriptor(&flipped, &one)
        );
        let w = WeightFree::default();
        assert_eq!(w.dim(), 2048);
        assert_ne!(w.describe(&img), w.describe(&flipped));
        let idx = w.index(&[&img, &flipped]);
        assert_eq!(idx.len(), 2);
        assert_eq!(idx.top_k(&w.describe(&flipped), 1)[0].0, 1);
        assert_eq!(
            WeightFree::from_name("thumbnail").map(|w| w.dim()),
            Some(576)
        );
        assert!(WeightFree::from_name("sift").is_none());
    }
}
