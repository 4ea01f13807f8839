//! ImageNet input normalisation (torchvision's pretrained-weights convention).

use burn::tensor::Tensor;

/// Per-channel RGB mean of ImageNet (torchvision).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// Per-channel RGB standard deviation of ImageNet (torchvision).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// `(x - mean) / std` per channel, for RGB images with values in `[0, 1]`:
/// `[B, 3, H, W] -> [B, 3, H, W]`. This is what torchvision ImageNet weights expect.
pub fn imagenet_normalize(images: Tensor<4>) -> Tensor<4> {
    let device = images.device();
    let mean = Tensor::<1>::from_floats(IMAGENET_MEAN, &device).reshape([1, 3, 1, 1]);
    let std = Tensor::<1>::from_floats(IMAGENET_STD, &device).reshape([1, 3, 1, 1]);
    (images - mean) / std
}

/// Inverse of [`imagenet_normalize`]: `[B, 3, H, W] -> [B, 3, H, W]` in `[0, 1]` units.
pub fn imagenet_denormalize(images: Tensor<4>) -> Tensor<4> {
    let device = images.device();
    let mean = Tensor::<1>::from_floats(IMAGENET_MEAN, &device).reshape([1, 3, 1, 1]);
    let std = Tensor::<1>::from_floats(IMAGENET_STD, &device).reshape([1, 3, 1, 1]);
    images * std + mean
}
