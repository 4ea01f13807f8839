//! Inference: relative poses for (query, NN) image pairs.

use burn::tensor::Device;
use image::RgbImage;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use reloc_geometry::RelativePose;
use reloc_model::RelativePoseModel;

use crate::tensor::{images_to_tensor, to_vec};

/// A trained model ready for inference (eval mode, plain device) and its input size.
pub struct Predictor {
    pub model: RelativePoseModel,
    pub width: u32,
    pub height: u32,
    pub device: Device,
}

/// Relative poses of each query w.r.t. its NN, in batches of `batch`: `(t [B,3], q [B,4])` from
/// the model; `q` normalised; `RelativePose { rotation: q, translation_world: t }`.
pub fn predict_relative(
    p: &Predictor,
    queries: &[&RgbImage],
    nns: &[&RgbImage],
    batch: usize,
) -> Vec<RelativePose> {
    let mut out = Vec::with_capacity(queries.len());
    for (qc, nc) in queries.chunks(batch.max(1)).zip(nns.chunks(batch.max(1))) {
        let q = images_to_tensor(qc, p.width, p.height, None, &p.device);
        let n = images_to_tensor(nc, p.width, p.height, None, &p.device);
        let (t, r) = p.model.forward(q, n);
        let (t, r) = (to_vec(t), to_vec(r));
        for b in 0..qc.len() {
            let quat = Quaternion::new(
                r[4 * b] as f64,
                r[4 * b + 1] as f64,
                r[4 * b + 2] as f64,
                r[4 * b + 3] as f64,
            );
            let rotation = if quat.norm() > 1e-9 {
                UnitQuaternion::new_normalize(quat)
            } else {
                UnitQuaternion::identity()
            };
            out.push(RelativePose {
                rotation,
                translation_world: Vector3::new(
                    t[3 * b] as f64,
                    t[3 * b + 1] as f64,
                    t[3 * b + 2] as f64,
                ),
            });
        }
    }
    out
}

/// GeM retrieval descriptors (`[C]`, unit norm) of images from the model's backbone, in
/// batches: the paper's retrieval on the trained relative-pose backbone.
pub fn descriptors(p: &Predictor, images: &[&RgbImage], batch: usize) -> Vec<Vec<f32>> {
    let mut out = Vec::with_capacity(images.len());
    for chunk in images.chunks(batch.max(1)) {
        let x = images_to_tensor(chunk, p.width, p.height, None, &p.device); // [B, 3, H, W]
        let d = p.model.descriptor(x); // [B, C]
        let c = d.dims()[1];
        let v = to_vec(d);
        for b in 0..chunk.len() {
            out.push(v[b * c..(b + 1) * c].to_vec());
        }
    }
    out
}
