//! Local features and their matching: ORB (oriented FAST + rotated BRIEF, 256-bit descriptors)
//! from kornia-imgproc, matched by mutual nearest neighbours in Hamming distance with Lowe's
//! ratio test.

use image::GrayImage;

use crate::RefineError;

/// ORB keypoints (pixel coordinates of the image they were found in, pixel centres at integers)
/// and their descriptors, one per keypoint.
#[derive(Clone, Debug, Default)]
pub struct Features {
    /// `[N]` `(x, y)` in pixels.
    pub keypoints_xy: Vec<[f32; 2]>,
    /// `[N]` 256-bit descriptors.
    pub descriptors: Vec<[u8; 32]>,
}

impl Features {
    pub fn len(&self) -> usize {
        self.keypoints_xy.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keypoints_xy.is_empty()
    }
}

/// ORB features of a grey image: up to `max_features` keypoints over an 8-level pyramid
/// (scale 1.2, kornia's defaults otherwise). An image smaller than the detector's border gives
/// no features (not an error).
pub fn extract(gray: &GrayImage, max_features: usize) -> Result<Features, RefineError> {
    let (w, h) = gray.dimensions();
    // FAST's circle and the BRIEF patch need a border of ~31 px on every pyramid level used.
    if w < 64 || h < 64 {
        return Ok(Features::default());
    }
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
    let n = orb.keypoints_xy.len().min(orb.descriptors.len());
    let mut out = Features {
        keypoints_xy: Vec::with_capacity(n),
        descriptors: Vec::with_capacity(n),
    };
    for (xy, d) in orb.keypoints_xy.iter().zip(&orb.descriptors).take(n) {
        if xy[0].is_finite() && xy[1].is_finite() {
            out.keypoints_xy.push(*xy);
            out.descriptors.push(*d);
        }
    }
    Ok(out)
}

/// Matches `(i, j)` between `a` and `b`: `j` is `i`'s nearest descriptor in `b` and `i` is
/// `j`'s in `a` (mutual), the nearest is closer than `ratio` times the second nearest, and its
/// Hamming distance is at most `max_hamming` bits (of 256).
pub fn match_mutual(a: &Features, b: &Features, ratio: f32, max_hamming: u32) -> Vec<(usize, usize)> {
    kornia_imgproc::features::match_descriptors(
        &a.descriptors,
        &b.descriptors,
        Some(max_hamming),
        true,
        Some(ratio),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feat(descs: &[[u8; 32]]) -> Features {
        Features {
            keypoints_xy: descs.iter().map(|_| [0.0, 0.0]).collect(),
            descriptors: descs.to_vec(),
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
        let m = match_mutual(&a, &b, 0.8, 64);
        assert_eq!(m, vec![(0, 1), (1, 0)]);
        // No ratio test: a2's nearest (b2, 4 bits; b3 ties) is mutual.
        let m = match_mutual(&a, &b, 1.0, 64);
        assert_eq!(m, vec![(0, 1), (1, 0), (2, 2)]);
        // A distance cap of 0 bits keeps only the exact match.
        assert_eq!(match_mutual(&a, &b, 0.8, 0), vec![(0, 1)]);
    }

    #[test]
    fn tiny_or_flat_images_give_no_features() {
        let tiny = GrayImage::from_pixel(40, 30, image::Luma([9]));
        assert!(extract(&tiny, 500).unwrap().is_empty());
        let flat = GrayImage::from_pixel(200, 150, image::Luma([128]));
        assert!(extract(&flat, 500).unwrap().is_empty());
    }
}
