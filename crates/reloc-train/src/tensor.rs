//! Images to network input tensors.

use burn::tensor::{Device, Tensor, TensorData};
use image::RgbImage;
use rand::Rng;

/// Stack images into an ImageNet-normalised `[B, 3, H, W]` tensor, resizing any image that is
/// not `width x height` (bilinear). With `jitter = Some((j, rng))` each image gets brightness and
/// contrast factors drawn from `[1 − j, 1 + j]` (the colour jitter of training).
pub fn images_to_tensor(
    images: &[&RgbImage],
    width: u32,
    height: u32,
    jitter: Option<(f64, &mut dyn rand::RngCore)>,
    device: &Device,
) -> Tensor<4> {
    Tensor::<4>::from_data(
        TensorData::new(
            images_to_data(images, width, height, jitter),
            [images.len(), 3, height as usize, width as usize],
        ),
        device,
    )
}

/// [`images_to_tensor`]'s values on the host, `[B, 3, H, W]` in row-major order.
pub fn images_to_data(
    images: &[&RgbImage],
    width: u32,
    height: u32,
    mut jitter: Option<(f64, &mut dyn rand::RngCore)>,
) -> Vec<f32> {
    let plane = (width * height) as usize;
    let mut data = vec![0f32; images.len() * 3 * plane];
    for (b, img) in images.iter().enumerate() {
        let resized;
        let img: &RgbImage = if img.dimensions() == (width, height) {
            img
        } else {
            resized =
                image::imageops::resize(*img, width, height, image::imageops::FilterType::Triangle);
            &resized
        };
        let (bright, contrast) = match jitter.as_mut() {
            Some((j, rng)) if *j > 0.0 => (
                rng.gen_range(1.0 - *j..1.0 + *j) as f32,
                rng.gen_range(1.0 - *j..1.0 + *j) as f32,
            ),
            _ => (1.0, 1.0),
        };
        for (i, p) in img.pixels().enumerate() {
            for c in 0..3 {
                let v = p.0[c] as f32 / 255.0;
                let v = ((v - 0.5) * contrast + 0.5) * bright;
                let v = (v.clamp(0.0, 1.0) - reloc_model::IMAGENET_MEAN[c])
                    / reloc_model::IMAGENET_STD[c];
                data[(b * 3 + c) * plane + i] = v;
            }
        }
    }
    data
}

/// A `[B, N]` tensor from rows.
pub fn rows_to_tensor<const N: usize>(rows: &[[f32; N]], device: &Device) -> Tensor<2> {
    let data: Vec<f32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    Tensor::<2>::from_data(TensorData::new(data, [rows.len(), N]), device)
}

/// Tensor values as `f32`s.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .unwrap_or_default()
}
