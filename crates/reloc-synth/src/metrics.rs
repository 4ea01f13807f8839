//! Image comparison on masked pixels.

use image::RgbImage;

/// Peak signal-to-noise ratio (dB, peak 255) of `a` against `b` over the pixels where `mask` is
/// true (`mask` is `[H * W]` row-major). `None` when the mask is empty; identical pixels give
/// `f64::INFINITY`.
pub fn masked_psnr(a: &RgbImage, b: &RgbImage, mask: &[bool]) -> Option<f64> {
    let mse = masked_mse(a, b, mask)?;
    Some(if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0f64 * 255.0 / mse).log10()
    })
}

/// Mean squared error per channel over the masked pixels.
pub fn masked_mse(a: &RgbImage, b: &RgbImage, mask: &[bool]) -> Option<f64> {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for ((pa, pb), m) in a.pixels().zip(b.pixels()).zip(mask) {
        if *m {
            for k in 0..3 {
                let d = pa.0[k] as f64 - pb.0[k] as f64;
                sum += d * d;
            }
            n += 3;
        }
    }
    (n > 0).then(|| sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psnr_by_hand() {
        let a = RgbImage::from_pixel(2, 1, image::Rgb([10, 10, 10]));
        let mut b = a.clone();
        b.put_pixel(1, 0, image::Rgb([20, 10, 10])); // masked out
        assert_eq!(masked_psnr(&a, &b, &[true, false]), Some(f64::INFINITY));
        // One channel off by 15 over 3 channels: mse = 75, psnr = 10 log10(65025/75) = 29.38 dB.
        let c = RgbImage::from_pixel(2, 1, image::Rgb([25, 10, 10]));
        let p = masked_psnr(&a, &c, &[true, false]).unwrap();
        assert!((p - 29.380).abs() < 1e-3, "{p}");
        assert_eq!(masked_psnr(&a, &c, &[false, false]), None);
    }
}
