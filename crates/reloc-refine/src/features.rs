//! Local features and their matching: ORB (oriented FAST + rotated BRIEF, 256-bit descriptors,
//! Hamming distance) or SIFT (128-float descriptors, L2 distance) from kornia-imgproc, or XFeat
//! (64-float unit descriptors of a learned network; computed by `reloc_model::xfeat` and passed
//! in as [`Descriptors::Xfeat`]), matched by mutual nearest neighbours with Lowe's ratio test
//! (and, for XFeat, a least cosine similarity).

use image::GrayImage;
use serde::{Deserialize, Serialize};

use crate::RefineError;

/// Which local features the refinement uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Detector {
    /// ORB: fast, binary.
    Orb,
    /// SIFT: slower, more distinctive and more precisely located.
    Sift,
    /// XFeat (Potje et al., CVPR 2024): learned keypoints and 64-d descriptors, built for
    /// CPUs; its network runs outside this crate (`reloc_model::xfeat`).
    Xfeat,
    /// XFeat's features matched by LighterGlue (a small LightGlue trained on them: attention
    /// over both keypoint sets) instead of nearest neighbours; outside this crate too
    /// (`reloc_model::xfeat::lighterglue`, through [`crate::PairMatcher`]).
    #[serde(rename = "xfeat-lighterglue")]
    XfeatLighterglue,
}

impl Detector {
    /// The names `--refine-features` takes.
    pub const NAMES: [&'static str; 4] = ["orb", "sift", "xfeat", "xfeat-lighterglue"];

    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "orb" => Some(Self::Orb),
            "sift" => Some(Self::Sift),
            "xfeat" => Some(Self::Xfeat),
            "xfeat-lighterglue" => Some(Self::XfeatLighterglue),
            _ => None,
        }
    }

    /// The name for tables and messages (`ORB`, `SIFT`, `XFeat`, `XFeat+LighterGlue`).
    pub fn label(self) -> &'static str {
        match self {
            Self::Orb => "ORB",
            Self::Sift => "SIFT",
            Self::Xfeat => "XFeat",
            Self::XfeatLighterglue => "XFeat+LighterGlue",
        }
    }

    /// The name `--refine-features` takes (`orb`, …, `xfeat-lighterglue`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Orb => "orb",
            Self::Sift => "sift",
            Self::Xfeat => "xfeat",
            Self::XfeatLighterglue => "xfeat-lighterglue",
        }
    }

    /// Whether the features are matched by a learned matcher ([`crate::PairMatcher`]) rather
    /// than by nearest neighbours.
    pub fn learned_matcher(self) -> bool {
        matches!(self, Self::XfeatLighterglue)
    }

    /// Whether the features come from a network outside this crate ([`extract`] cannot make
    /// them).
    pub fn is_learned(self) -> bool {
        matches!(self, Self::Xfeat | Self::XfeatLighterglue)
    }
}

/// The descriptors of a feature set, one per keypoint.
#[derive(Clone, Debug)]
pub enum Descriptors {
    /// `[N]` 256-bit descriptors.
    Orb(Vec<[u8; 32]>),
    /// `[N * 128]`, row-major.
    Sift(Vec<f32>),
    /// `[N * 64]` unit vectors, row-major.
    Xfeat(Vec<f32>),
}

impl Default for Descriptors {
    fn default() -> Self {
        Self::Orb(Vec::new())
    }
}

/// Keypoints (pixel coordinates of the image they were found in, pixel centres at integers)
/// and their descriptors.
#[derive(Clone, Debug, Default)]
pub struct Features {
    /// `[N]` `(x, y)` in pixels.
    pub keypoints_xy: Vec<[f32; 2]>,
    pub descriptors: Descriptors,
}

/// SIFT starts from the image doubled when its short side is at most this (px).
pub const SIFT_DOUBLE_BELOW_PX: u32 = 240;

/// SIFT's descriptor length.
pub const SIFT_LEN: usize = kornia_imgproc::features::DESCR_LEN;

/// XFeat's descriptor length.
pub const XFEAT_LEN: usize = 64;

fn rows(d: &[f32], len: usize, keep: &[usize]) -> Vec<f32> {
    keep.iter()
        .flat_map(|&i| d[i * len..(i + 1) * len].iter().copied())
        .collect()
}

impl Features {
    pub fn len(&self) -> usize {
        self.keypoints_xy.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keypoints_xy.is_empty()
    }

    /// The features at `keep` (indices, in that order).
    pub fn select(&self, keep: &[usize]) -> Features {
        Features {
            keypoints_xy: keep.iter().map(|&i| self.keypoints_xy[i]).collect(),
            descriptors: match &self.descriptors {
                Descriptors::Orb(d) => Descriptors::Orb(keep.iter().map(|&i| d[i]).collect()),
                Descriptors::Sift(d) => Descriptors::Sift(rows(d, SIFT_LEN, keep)),
                Descriptors::Xfeat(d) => Descriptors::Xfeat(rows(d, XFEAT_LEN, keep)),
            },
        }
    }
}

/// Features of a grey image: up to `max_features` keypoints. ORB: an 8-level pyramid (scale
/// 1.2, kornia's defaults otherwise); SIFT: OpenCV's defaults (3 layers per octave, contrast
/// 0.04, edges 10), from the image doubled when its short side is at most
/// [`SIFT_DOUBLE_BELOW_PX`]. An image smaller than 64 px a side gives no
/// features (not an error).
pub fn extract(
    gray: &GrayImage,
    detector: Detector,
    max_features: usize,
) -> Result<Features, RefineError> {
    let (w, h) = gray.dimensions();
    // FAST's circle and the descriptor patches need a border of ~31 px.
    if w < 64 || h < 64 {
        return Ok(Features::default());
    }
    match detector {
        Detector::Orb => orb(gray, max_features),
        Detector::Sift => sift(gray, max_features),
        Detector::Xfeat | Detector::XfeatLighterglue => Err(RefineError::Features(
            "XFeat features come from its network (reloc_model::xfeat::detect), not from a grey image here: compute them and use MapFeatures::from_dense / from_sparse".into(),
        )),
    }
}

fn orb(gray: &GrayImage, max_features: usize) -> Result<Features, RefineError> {
    let (w, h) = gray.dimensions();
    let size = kornia_image::ImageSize {
        width: w as usize,
        height: h as usize,
    };
    let img = kornia_image::Image::<u8, 1>::new(size, gray.as_raw().clone())
        .map_err(|e| RefineError::Features(e.to_string()))?;
    let detector = kornia_imgproc::features::OrbDetector {
        n_keypoints: max_features,
        ..Default::default()
    };
    let orb = detector
        .detect_and_extract_u8(&img)
        .map_err(|e| RefineError::Features(e.to_string()))?;
    let mut keypoints_xy = Vec::with_capacity(orb.keypoints_xy.len());
    let mut descriptors = Vec::with_capacity(orb.keypoints_xy.len());
    for (xy, d) in orb.keypoints_xy.iter().zip(&orb.descriptors) {
        if xy[0].is_finite() && xy[1].is_finite() {
            keypoints_xy.push(*xy);
            descriptors.push(*d);
        }
    }
    Ok(Features {
        keypoints_xy,
        descriptors: Descriptors::Orb(descriptors),
    })
}

fn sift(gray: &GrayImage, max_features: usize) -> Result<Features, RefineError> {
    use kornia_imgproc::features::{
        sift_detect_and_compute, FirstOctave, SiftConfig, SiftWorkspace,
    };
    let (w, h) = gray.dimensions();
    // SIFT's thresholds are for 0..255 intensities.
    let img: Vec<f32> = gray.as_raw().iter().map(|&p| p as f32).collect();
    let cfg = SiftConfig {
        n_features: max_features,
        ..SiftConfig::default()
    };
    // Small images (the built-in worlds' 160x90 views) are searched from twice their size as
    // well, as OpenCV's SIFT does for every image: many more keypoints, ~4x the time.
    let first = if w.min(h) <= SIFT_DOUBLE_BELOW_PX {
        FirstOctave::Double
    } else {
        FirstOctave::Native
    };
    let mut ws = SiftWorkspace::new();
    let f = sift_detect_and_compute(
        &mut ws,
        &img,
        w as usize,
        h as usize,
        &cfg,
        first,
        usize::MAX,
        false,
    )
    .map_err(|e| RefineError::Features(e.to_string()))?;
    let n = f.keypoints.len().min(f.descriptors.len() / SIFT_LEN);
    let mut keypoints_xy = Vec::with_capacity(n);
    let mut descriptors = Vec::with_capacity(n * SIFT_LEN);
    for (i, k) in f.keypoints.iter().take(n).enumerate() {
        let d = &f.descriptors[i * SIFT_LEN..(i + 1) * SIFT_LEN];
        if k.x.is_finite() && k.y.is_finite() && d.iter().all(|v| v.is_finite()) {
            keypoints_xy.push([k.x, k.y]);
            descriptors.extend_from_slice(d);
        }
    }
    Ok(Features {
        keypoints_xy,
        descriptors: Descriptors::Sift(descriptors),
    })
}

/// The distance between feature `i` of `a` and feature `j` of `b` (Hamming bits for ORB, L2
/// for SIFT); `None` when the kinds differ.
pub fn distance(a: &Features, i: usize, b: &Features, j: usize) -> Option<f32> {
    match (&a.descriptors, &b.descriptors) {
        (Descriptors::Orb(da), Descriptors::Orb(db)) => {
            Some(kornia_imgproc::features::hamming_distance(&da[i], &db[j]) as f32)
        }
        (Descriptors::Sift(da), Descriptors::Sift(db)) => Some(
            l2_sq(
                &da[i * SIFT_LEN..(i + 1) * SIFT_LEN],
                &db[j * SIFT_LEN..(j + 1) * SIFT_LEN],
            )
            .sqrt(),
        ),
        (Descriptors::Xfeat(da), Descriptors::Xfeat(db)) => Some(
            da[i * XFEAT_LEN..(i + 1) * XFEAT_LEN]
                .iter()
                .zip(&db[j * XFEAT_LEN..(j + 1) * XFEAT_LEN])
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f32>()
                .sqrt(),
        ),
        _ => None,
    }
}

/// Matches `(i, j)` between `a` and `b`: `j` is `i`'s nearest descriptor in `b` and `i` is
/// `j`'s in `a` (mutual), and the nearest is closer than `ratio` times the second nearest; for
/// ORB also at most `max_hamming` bits (of 256) apart, for XFeat at least `min_cosine` similar.
/// Features of different kinds do not match.
pub fn match_mutual(
    a: &Features,
    b: &Features,
    ratio: f32,
    max_hamming: u32,
    min_cosine: f32,
) -> Vec<(usize, usize)> {
    match (&a.descriptors, &b.descriptors) {
        (Descriptors::Orb(da), Descriptors::Orb(db)) => {
            kornia_imgproc::features::match_descriptors(
                da,
                db,
                Some(max_hamming),
                true,
                Some(ratio),
            )
        }
        (Descriptors::Sift(da), Descriptors::Sift(db)) => match_l2(da, db, SIFT_LEN, ratio),
        (Descriptors::Xfeat(da), Descriptors::Xfeat(db)) => {
            match_unit_vectors(da, db, XFEAT_LEN, ratio, min_cosine)
        }
        _ => Vec::new(),
    }
}

/// The `[n, m]` (column-major) dot products of the rows of `da` (`[n * len]`) with those of
/// `db` (`[m * len]`), one matrix product; `None` when either has no row.
fn dot_products(
    da: &[f32],
    db: &[f32],
    len: usize,
) -> Option<(nalgebra::DMatrix<f32>, usize, usize)> {
    let (n, m) = (da.len() / len, db.len() / len);
    if n == 0 || m == 0 {
        return None;
    }
    let a = nalgebra::DMatrix::<f32>::from_row_slice(n, len, &da[..n * len]);
    let b = nalgebra::DMatrix::<f32>::from_row_slice(m, len, &db[..m * len]);
    Some((&a * b.transpose(), n, m))
}

/// Mutual nearest neighbours of unit vectors (`[N * len]`, `[M * len]`) by cosine similarity
/// (one matrix product), with Lowe's ratio on their L2 distances `√(2 − 2·cos)` and a least
/// similarity; in `a`'s order.
fn match_unit_vectors(
    da: &[f32],
    db: &[f32],
    len: usize,
    ratio: f32,
    min_cosine: f32,
) -> Vec<(usize, usize)> {
    let Some((sim, n, m)) = dot_products(da, db, len) else {
        return Vec::new();
    };
    let (row_best, col_best) = best_of_similarities(sim.as_slice(), n, m);
    let dist = |c: f32| (2.0 - 2.0 * c).max(0.0).sqrt();
    row_best
        .iter()
        .enumerate()
        .filter_map(|(i, &(c1, c2, j))| {
            let mutual = j != usize::MAX && col_best[j] == i;
            let distinct = m < 2 || dist(c1) < ratio * dist(c2);
            (mutual && distinct && c1 >= min_cosine).then_some((i, j))
        })
        .collect()
}

/// Squared L2 distance of two equally long descriptors, in eight independent lanes (so that it
/// vectorises; a single running sum cannot be reordered by the compiler).
fn l2_sq(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| (x - y) * (x - y))
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            let d = x[k] - y[k];
            lanes[k] += d * d;
        }
    }
    lanes.iter().sum::<f32>() + tail
}

/// Mutual nearest neighbours by squared L2 distance (`[N * len]`, `[M * len]`, SIFT's 128-d
/// descriptors), with Lowe's ratio on the distances; in `a`'s order. The semantics of kornia's
/// brute-force SIFT matcher (squared distances, `d1² < ratio² · d2²`, a lone candidate kept,
/// the first of equals), computed from one matrix product, `‖a‖² + ‖b‖² − 2 a·b`: kornia's
/// scan sums each distance with `f32::mul_add`, which without a compile-time FMA target is a
/// call to the software `fmaf` per term, and was ~45% of a weight-free quick demo's time.
fn match_l2(da: &[f32], db: &[f32], len: usize, ratio: f32) -> Vec<(usize, usize)> {
    let Some((mut neg_d2, n, m)) = dot_products(da, db, len) else {
        return Vec::new();
    };
    let norm = |x: &[f32]| x.iter().map(|v| v * v).sum::<f32>();
    let na: Vec<f32> = da[..n * len].chunks_exact(len).map(norm).collect();
    let nb: Vec<f32> = db[..m * len].chunks_exact(len).map(norm).collect();
    // a·b, then −‖a − b‖²
    for (j, col) in neg_d2.as_mut_slice().chunks_exact_mut(n).enumerate() {
        for (v, &ni) in col.iter_mut().zip(&na) {
            *v = -(ni + nb[j] - 2.0 * *v).max(0.0);
        }
    }
    let (row_best, col_best) = best_of_similarities(neg_d2.as_slice(), n, m);
    let ratio2 = ratio * ratio;
    row_best
        .iter()
        .enumerate()
        .filter_map(|(i, &(c1, c2, j))| {
            let (d1, d2) = (-c1, -c2);
            let mutual = j != usize::MAX && col_best[j] == i;
            // A second best of +∞ (one candidate) keeps the match; ratio ≥ 1 turns the test off.
            let distinct = ratio2 >= 1.0 || d2 == f32::INFINITY || d1 < ratio2 * d2;
            (mutual && distinct).then_some((i, j))
        })
        .collect()
}

/// Per row of the column-major `[n, m]` similarities `sim`: its best and second-best
/// similarity and the best column (the first of equals), and per column its best row (the
/// first of equals); `usize::MAX` where nothing beats −∞. Written without branches in the
/// inner loops, so that they vectorise (a pair of 1,500-keypoint XFeat images is 2.25 M
/// similarities: the scan was most of the refinement's matching time).
fn best_of_similarities(sim: &[f32], n: usize, m: usize) -> (Vec<(f32, f32, usize)>, Vec<usize>) {
    let (mut best, mut second) = (vec![f32::NEG_INFINITY; n], vec![f32::NEG_INFINITY; n]);
    let mut arg = vec![usize::MAX; n];
    let mut col_best = vec![usize::MAX; m];
    for (j, col) in sim.chunks_exact(n.max(1)).take(m).enumerate() {
        for (((&c, b1), b2), a) in col
            .iter()
            .zip(best.iter_mut())
            .zip(second.iter_mut())
            .zip(arg.iter_mut())
        {
            // A new best moves the old one to second; otherwise c may be the new second
            // (second <= best always, so both cases are max(second, min(best, c))).
            *b2 = b2.max(b1.min(c));
            *a = if c > *b1 { j } else { *a };
            *b1 = b1.max(c);
        }
        let top = col.iter().fold(f32::NEG_INFINITY, |t, &c| t.max(c));
        if top > f32::NEG_INFINITY {
            col_best[j] = col.iter().position(|&c| c == top).unwrap_or(usize::MAX);
        }
    }
    let rows = best
        .into_iter()
        .zip(second)
        .zip(arg)
        .map(|((b1, b2), a)| (b1, b2, a))
        .collect();
    (rows, col_best)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feat(descs: &[[u8; 32]]) -> Features {
        Features {
            keypoints_xy: descs.iter().map(|_| [0.0, 0.0]).collect(),
            descriptors: Descriptors::Orb(descs.to_vec()),
        }
    }

    /// The SIFT matcher against kornia's brute-force scan it replaced, on shapes 1x1, 1xM,
    /// Nx1 and larger, with true matches, exact copies, many ties and the ratio test off.
    #[test]
    fn sift_matching_equals_kornias_scan() {
        // SIFT descriptors are integers in 0..=255 (kornia rounds and saturates them), so
        // every distance is an exact integer in f32 either way: the same pairs, ties included.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let desc = |rng: &mut rand_chacha::ChaCha8Rng, n: usize, hi: u8| -> Vec<f32> {
            (0..n * SIFT_LEN)
                .map(|_| f32::from(rng.gen_range(0..=hi)))
                .collect()
        };
        for (n, m, hi, ratio) in [
            (1, 1, 255, 0.85),
            (1, 7, 255, 0.85),
            (7, 1, 255, 0.85),
            (60, 45, 3, 0.85), // few values: many ties
            (300, 280, 255, 0.85),
            (300, 280, 255, 0.95),
            (40, 40, 255, 1.0),
        ] {
            let (da, mut db) = (desc(&mut rng, n, hi), desc(&mut rng, m, hi));
            // Half of `db` noisy copies of `da`'s rows (true matches), a few of them exact
            // (distance 0, the best possible).
            for k in 0..m.min(n) / 2 {
                let src = (2 * k) % n;
                for t in 0..SIFT_LEN {
                    let noise = if k < 5 { 0 } else { rng.gen_range(-3i16..=3) };
                    db[k * SIFT_LEN + t] =
                        (da[src * SIFT_LEN + t] as i16 + noise).clamp(0, 255) as f32;
                }
            }
            let want: Vec<(usize, usize)> =
                kornia_imgproc::features::sift_match_descriptors(&da, n, &db, m, ratio, true)
                    .into_iter()
                    .map(|p| (p[0] as usize, p[1] as usize))
                    .collect();
            assert_eq!(match_l2(&da, &db, SIFT_LEN, ratio), want, "{n}x{m} hi {hi}");
            if n == 300 {
                assert!(
                    want.len() > 100,
                    "{} matches: the case proves little",
                    want.len()
                );
            }
        }
        assert!(match_l2(&[], &desc(&mut rng, 3, 9), SIFT_LEN, 0.8).is_empty());
    }

    #[test]
    fn l2_sq_by_hand() {
        // 130 values (16 lanes of 8 and a tail of 2): differences 1 everywhere, 3 at the end.
        let a = vec![2.0f32; 130];
        let mut b = vec![1.0f32; 130];
        b[129] = -1.0;
        assert_eq!(l2_sq(&a, &b), 129.0 + 9.0);
        assert_eq!(l2_sq(&[], &[]), 0.0);
    }

    /// The branch-free scan against the plain one it replaced (best, second best and first
    /// best column per row; first best row per column), on similarities with many ties
    /// (values on a coarse grid) and on shapes 1x1, 1xM, Nx1 and 37x23.
    #[test]
    fn best_of_similarities_equals_the_plain_scan() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for (n, m) in [(1, 1), (1, 9), (9, 1), (37, 23), (64, 64)] {
            let sim: Vec<f32> = (0..n * m)
                .map(|_| f32::from(rng.gen_range(-4i8..=4)) / 4.0)
                .collect();
            let mut row_best = vec![(f32::NEG_INFINITY, f32::NEG_INFINITY, usize::MAX); n];
            let mut col_best = vec![(f32::NEG_INFINITY, usize::MAX); m];
            for j in 0..m {
                for i in 0..n {
                    let c = sim[j * n + i];
                    let r = &mut row_best[i];
                    if c > r.0 {
                        *r = (c, r.0, j);
                    } else if c > r.1 {
                        r.1 = c;
                    }
                    if c > col_best[j].0 {
                        col_best[j] = (c, i);
                    }
                }
            }
            let (rows, cols) = best_of_similarities(&sim, n, m);
            assert_eq!(rows, row_best, "{n}x{m}");
            assert_eq!(
                cols,
                col_best.iter().map(|c| c.1).collect::<Vec<_>>(),
                "{n}x{m}"
            );
        }
    }

    /// Hand-made descriptors: `a0` equals `b1`, `a1` is 1 bit from `b0`; `a2` is equally near to
    /// `b2` and `b3` (ratio test drops it).
    #[test]
    fn mutual_ratio_matching_by_hand() {
        let z = [0u8; 32];
        let mut one = z;
        one[0] = 0b1;
        let mut ff = z;
        ff[5] = 0xff;
        ff[6] = 0xff;
        let mut near_a = ff;
        near_a[7] = 0x0f;
        let mut near_b = ff;
        near_b[7] = 0xf0;
        let mut far = z;
        far.iter_mut().for_each(|b| *b = 0xaa);
        // a: [far, zero, ff]; b: [one, far, near_a, near_b]
        let a = feat(&[far, z, ff]);
        let b = feat(&[one, far, near_a, near_b]);
        let m = match_mutual(&a, &b, 0.8, 64, 0.0);
        assert_eq!(m, vec![(0, 1), (1, 0)]);
        // No ratio test: a2's nearest (b2, 4 bits; b3 ties) is mutual.
        let m = match_mutual(&a, &b, 1.0, 64, 0.0);
        assert_eq!(m, vec![(0, 1), (1, 0), (2, 2)]);
        // A distance cap of 0 bits keeps only the exact match.
        assert_eq!(match_mutual(&a, &b, 0.8, 0, 0.0), vec![(0, 1)]);
    }

    /// Unit vectors by hand: a0 = b1 exactly (cos 1), a1 is near b0 (cos 0.8) and b2 (cos 0.6),
    /// a2 = (b2 + b3)/|·| ties between them. Mutual NN keeps (0, 1), (1, 0); the ratio test on
    /// L2 distances √(2 − 2·cos) drops the tie; a least cosine of 0.9 keeps only the exact match.
    #[test]
    fn unit_vector_matching_by_hand() {
        let e = |k: usize| {
            let mut v = vec![0.0f32; XFEAT_LEN];
            v[k] = 1.0;
            v
        };
        let mix = |p: &[f32], q: &[f32], a: f32, b: f32| -> Vec<f32> {
            p.iter().zip(q).map(|(x, y)| a * x + b * y).collect()
        };
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let (b0, b1, b2, b3) = (e(0), e(1), e(2), e(3));
        let a0 = b1.clone();
        let a1 = mix(&mix(&b0, &b2, 0.8, 0.6), &e(4), 1.0, 0.0); // cos 0.8 with b0, 0.6 with b2
        let a2 = mix(&b2, &b3, s, s);
        let feats = |v: Vec<Vec<f32>>| Features {
            keypoints_xy: v.iter().map(|_| [0.0, 0.0]).collect(),
            descriptors: Descriptors::Xfeat(v.concat()),
        };
        let a = feats(vec![a0, a1, a2]);
        let b = feats(vec![b0, b1, b2, b3]);
        assert_eq!(match_mutual(&a, &b, 0.9, 0, -1.0), vec![(0, 1), (1, 0)]);
        // Without the ratio test the tie goes to the first column (b2), which a2 is mutual with.
        assert_eq!(
            match_mutual(&a, &b, 1.01, 0, -1.0),
            vec![(0, 1), (1, 0), (2, 2)]
        );
        assert_eq!(match_mutual(&a, &b, 0.9, 0, 0.9), vec![(0, 1)]);
        // Distances: |a1 - b0| = √(2 − 1.6).
        assert!((distance(&a, 1, &b, 0).unwrap() - 0.4f32.sqrt()).abs() < 1e-6);
        // An empty side, and kinds that differ, give no matches.
        assert!(match_mutual(&a, &feats(vec![]), 0.9, 0, -1.0).is_empty());
        assert!(match_mutual(&a, &feat(&[[0u8; 32]]), 0.9, 64, -1.0).is_empty());
        // XFeat features are not extracted here.
        let g = GrayImage::from_pixel(100, 100, image::Luma([9]));
        assert!(extract(&g, Detector::Xfeat, 10).is_err());
    }

    #[test]
    fn tiny_or_flat_images_give_no_features() {
        for d in [Detector::Orb, Detector::Sift] {
            let tiny = GrayImage::from_pixel(40, 30, image::Luma([9]));
            assert!(extract(&tiny, d, 500).unwrap().is_empty());
            let flat = GrayImage::from_pixel(200, 150, image::Luma([128]));
            assert!(extract(&flat, d, 500).unwrap().is_empty());
        }
    }

    /// A textured image and the same image shifted by (7, 3) px: both detectors find features
    /// and their matches have that shift (at least 90% of them within 1 px for SIFT, 2.5 px for
    /// ORB).
    #[test]
    fn a_shifted_image_matches_with_its_shift() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        // Random blobs on a gradient.
        let (w, h) = (260u32, 200u32);
        let mut base =
            GrayImage::from_fn(w + 20, h + 20, |x, y| image::Luma([((x + y) / 4) as u8]));
        for _ in 0..300 {
            let (cx, cy, r) = (
                rng.gen_range(0..w + 20),
                rng.gen_range(0..h + 20),
                rng.gen_range(2..7),
            );
            let v: u8 = rng.gen();
            for y in cy.saturating_sub(r)..(cy + r).min(h + 20) {
                for x in cx.saturating_sub(r)..(cx + r).min(w + 20) {
                    base.put_pixel(x, y, image::Luma([v]));
                }
            }
        }
        let a = image::imageops::crop_imm(&base, 10, 10, w, h).to_image();
        let b = image::imageops::crop_imm(&base, 17, 13, w, h).to_image();
        for d in [Detector::Orb, Detector::Sift] {
            let fa = extract(&a, d, 1000).unwrap();
            let fb = extract(&b, d, 1000).unwrap();
            let m = match_mutual(&fa, &fb, 0.8, 64, 0.0);
            assert!(m.len() >= 30, "{d:?}: {} matches", m.len());
            let off: Vec<f32> = m
                .iter()
                .map(|(i, j)| {
                    let (p, q) = (fa.keypoints_xy[*i], fb.keypoints_xy[*j]);
                    ((p[0] - q[0] - 7.0).powi(2) + (p[1] - q[1] - 3.0).powi(2)).sqrt()
                })
                .collect();
            // ORB's keypoints sit on the pixel grid of their pyramid level (1.2^level px in this
            // image); SIFT's are sub-pixel.
            let tolerance_px = match d {
                Detector::Orb | Detector::Xfeat | Detector::XfeatLighterglue => 2.5,
                Detector::Sift => 1.0,
            };
            let good = off.iter().filter(|e| **e <= tolerance_px).count();
            assert!(
                good as f64 >= 0.9 * m.len() as f64,
                "{d:?}: {good} of {}",
                m.len()
            );
            // Kinds do not mix; a selection keeps keypoints and descriptors together.
            let other = extract(
                &a,
                if d == Detector::Orb {
                    Detector::Sift
                } else {
                    Detector::Orb
                },
                100,
            )
            .unwrap();
            assert!(match_mutual(&fa, &other, 0.8, 64, 0.0).is_empty());
            let sub = fa.select(&[2, 0]);
            assert_eq!(
                sub.keypoints_xy,
                vec![fa.keypoints_xy[2], fa.keypoints_xy[0]]
            );
            assert_eq!(match_mutual(&sub, &fa, 0.99, 256, 0.0)[0], (0, 2));
        }
    }
}
