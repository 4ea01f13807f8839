//! Inference: relative poses for (query, NN) image pairs.

use burn::tensor::Device;
use image::RgbImage;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use reloc_geometry::{compose_relative, translation_from_nn_frame, Pose, RelativePose};
use reloc_model::RelativePoseModel;
use serde::{Deserialize, Serialize};

use crate::tensor::{images_to_tensor, to_vec};
use crate::TranslationFrame;

/// A trained model ready for inference (eval mode, plain device; built by [`crate::load_predictor`]
/// with its backbone's BatchNorms folded, [`RelativePoseModel::fold_batchnorm`]) and its input
/// size.
pub struct Predictor {
    pub model: RelativePoseModel,
    pub width: u32,
    pub height: u32,
    pub device: Device,
    /// The frame the model regresses translations in (from its training config).
    pub translation_frame: TranslationFrame,
    /// The network input's size over the training views' ([`crate::TrainConfig::input_scale`]):
    /// the working size of the images it localises is `width x height` divided by this.
    pub input_scale: f64,
    /// Set when the backbone was frozen at known weights: models with the same key compute the
    /// same [`RelativePoseModel::pool_for_head`] features for an image, so those features can
    /// be computed once for all of them ([`frozen_features_key`], [`predict_relative_pooled`]).
    pub frozen_key: Option<String>,
}

/// The key under which a model's frozen-backbone features can be shared: the weights' sha256,
/// the backbone and the head's pooling grid, and the input size; `None` when any of the backbone
/// trains (or no weights file is known).
pub fn frozen_features_key(
    cfg: &crate::TrainConfig,
    weights_sha256: Option<&str>,
    width: u32,
    height: u32,
) -> Option<String> {
    if cfg.freeze_backbone != reloc_model::Freeze::All {
        return None;
    }
    let sha = weights_sha256?;
    let grid = cfg.model.head_grid();
    let backbone = serde_json::to_string(&cfg.model.backbone).ok()?;
    Some(format!("{sha}|{backbone}|{grid:?}|{width}x{height}"))
}

/// What of a predicted relative pose the absolute answer takes (`reloc localize --take`).
///
/// The paper composes both (`R = R_NN R_relᵀ`, `t = t_NN + t_rel`); a model whose rotation
/// generalises but whose translation does not is better used for its rotation alone, with the
/// NN's camera centre (measured per model in the demo's results table).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Take {
    /// Rotation and translation (the paper).
    #[default]
    Both,
    /// The predicted rotation with the NN's centre.
    Rotation,
    /// The predicted centre with the NN's rotation.
    Translation,
}

impl Take {
    /// Parses `both`, `rotation`, `translation`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "both" => Some(Self::Both),
            "rotation" => Some(Self::Rotation),
            "translation" => Some(Self::Translation),
            _ => None,
        }
    }
}

/// The absolute pose of a query from its NN's pose and the model's raw relative pose (its
/// translation in `frame`), taking what `take` says (paper Sec. 3.3 for [`Take::Both`] and the
/// world frame).
pub fn compose_prediction(
    nn: &Pose,
    rel: &RelativePose,
    frame: TranslationFrame,
    take: Take,
) -> Pose {
    let world = RelativePose {
        rotation: rel.rotation,
        translation_world: match frame {
            TranslationFrame::World => rel.translation_world,
            TranslationFrame::NnCamera => translation_from_nn_frame(nn, &rel.translation_world),
        },
    };
    let full = compose_relative(nn, &world);
    match take {
        Take::Both => full,
        Take::Rotation => Pose {
            world_from_cam: full.world_from_cam,
            centre_world: nn.centre_world,
        },
        Take::Translation => Pose {
            world_from_cam: nn.world_from_cam,
            centre_world: full.centre_world,
        },
    }
}

impl Predictor {
    /// [`compose_prediction`] in this model's translation frame.
    pub fn compose(&self, nn: &Pose, rel: &RelativePose, take: Take) -> Pose {
        compose_prediction(nn, rel, self.translation_frame, take)
    }
}

/// Relative poses of each query w.r.t. its NN, in batches of `batch`: `(t [B,3], q [B,4])` from
/// the model; `q` normalised; `RelativePose { rotation: q, translation_world: t }` with `t` in
/// the model's [`TranslationFrame`] (compose with [`Predictor::compose`]).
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
        out.extend(relative_poses(&to_vec(t), &to_vec(r)));
    }
    out
}

/// [`predict_relative`] from features the predictor's model would compute itself
/// ([`RelativePoseModel::pool_for_head`] rows of `dims = [C, gh, gw]`, e.g. from
/// [`crate::cached::pooled_features`] of a model with the same [`Predictor::frozen_key`]):
/// only the head runs. Equal to `predict_relative` on the images the rows came from.
pub fn predict_relative_pooled(
    p: &Predictor,
    queries: &[&[f32]],
    nns: &[&[f32]],
    dims: [usize; 3],
    batch: usize,
) -> Vec<RelativePose> {
    let mut out = Vec::with_capacity(queries.len());
    for (qc, nc) in queries.chunks(batch.max(1)).zip(nns.chunks(batch.max(1))) {
        let q = crate::cached::stack_rows(qc, dims, &p.device); // [B, C, gh, gw]
        let n = crate::cached::stack_rows(nc, dims, &p.device); // [B, C, gh, gw]
        let (t, r) = p.model.forward_pooled(q, n);
        out.extend(relative_poses(&to_vec(t), &to_vec(r)));
    }
    out
}

/// `t [B·3]`, `r [B·4]` (w, x, y, z; normalised here, identity when ~0) as relative poses.
fn relative_poses(t: &[f32], r: &[f32]) -> Vec<RelativePose> {
    t.chunks_exact(3)
        .zip(r.chunks_exact(4))
        .map(|(t, r)| {
            let quat = Quaternion::new(r[0] as f64, r[1] as f64, r[2] as f64, r[3] as f64);
            let rotation = if quat.norm() > 1e-9 {
                UnitQuaternion::new_normalize(quat)
            } else {
                UnitQuaternion::identity()
            };
            RelativePose {
                rotation,
                translation_world: Vector3::new(t[0] as f64, t[1] as f64, t[2] as f64),
            }
        })
        .collect()
}

/// GeM retrieval descriptors (`[C]`, unit norm) of images from the model's backbone, in
/// batches: the paper's retrieval on the trained relative-pose backbone.
pub fn descriptors(p: &Predictor, images: &[&RgbImage], batch: usize) -> Vec<Vec<f32>> {
    batched_rows(images, batch, p.width, p.height, &p.device, |x| {
        p.model.descriptor(x)
    })
}

/// Run `f` (`[B, 3, H, W] -> [B, C]`) over `images` in batches of `batch` at `width x height`
/// and split the output into one row per image (the two halves of the batches at once:
/// [`crate::parallel::in_halves`]).
fn batched_rows(
    images: &[&RgbImage],
    batch: usize,
    width: u32,
    height: u32,
    device: &Device,
    f: impl Fn(burn::tensor::Tensor<4>) -> burn::tensor::Tensor<2> + Sync,
) -> Vec<Vec<f32>> {
    crate::parallel::in_halves(images, batch, |part| {
        let mut out = Vec::with_capacity(part.len());
        for chunk in part.chunks(batch.max(1)) {
            let x = images_to_tensor(chunk, width, height, None, device); // [B, 3, H, W]
            let d = f(x); // [B, C]
            let c = d.dims()[1];
            let v = to_vec(d);
            out.extend(v.chunks(c.max(1)).map(<[f32]>::to_vec));
        }
        out
    })
}

/// An off-the-shelf retrieval network: a torchvision ResNet (ResNet-50 in the paper's GeM
/// retrieval) or MobileNetV2 loaded from ImageNet weights, GeM-pooled with a fixed exponent and
/// L2-normalised. The classification layer of the file is ignored; the backbone runs with its
/// BatchNorms folded into its convolutions ([`reloc_model::Backbone::fold_batchnorm`]).
pub struct GemNetwork {
    pub backbone: reloc_model::Backbone,
    /// GeM exponent (3 in GeM).
    pub p: f64,
    pub width: u32,
    pub height: u32,
    pub device: Device,
}

impl GemNetwork {
    /// Load `weights` (`.pth`/`.pt`/`.safetensors`, torchvision names) into a backbone of
    /// `config` (e.g. `BackboneConfig::resnet(50)`, `BackboneConfig::mobilenet_v2()`); images are
    /// fed at `width x height`.
    pub fn load(
        config: &reloc_model::BackboneConfig,
        weights: &std::path::Path,
        p: f64,
        width: u32,
        height: u32,
    ) -> Result<Self, reloc_model::ModelError> {
        Self::load_on(config, weights, p, width, height, &Device::flex())
    }

    /// [`GemNetwork::load`] on `device` (e.g. from [`crate::select_device`]).
    pub fn load_on(
        config: &reloc_model::BackboneConfig,
        weights: &std::path::Path,
        p: f64,
        width: u32,
        height: u32,
        device: &Device,
    ) -> Result<Self, reloc_model::ModelError> {
        use burn::module::Module;
        let device = device.clone();
        let mut backbone = config.build(&device)?;
        reloc_model::import::load_torchvision_backbone(&mut backbone, weights)?;
        Ok(Self {
            backbone: backbone.valid().fold_batchnorm(),
            p,
            width,
            height,
            device,
        })
    }

    /// Descriptors of an ImageNet-normalised batch: `[B, 3, H, W] -> [B, C]`, unit rows.
    pub fn describe_tensor(&self, x: burn::tensor::Tensor<4>) -> burn::tensor::Tensor<2> {
        let features = self.backbone.features(x); // [B, C, h, w]
        reloc_model::l2_normalize(reloc_model::gem(features, self.p, 1e-6)) // [B, C]
    }

    /// Descriptors (`[C]`, unit norm) of images, in batches of `batch`.
    pub fn descriptors(&self, images: &[&RgbImage], batch: usize) -> Vec<Vec<f32>> {
        batched_rows(images, batch, self.width, self.height, &self.device, |x| {
            self.describe_tensor(x)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Tensor, TensorData};

    /// GeM on user weights, checked against PyTorch: the tiny Bottleneck ResNet fixture of
    /// reloc-model (`tools/make_resnet_fixture.py`) gives the torch feature map of a fixed input;
    /// GeM (p = 3) of those features, L2-normalised, computed here by hand in f64, must equal
    /// the network's descriptor within 1e-4 (f32 network vs f64 reference).
    #[test]
    fn gem_on_torchvision_weights_matches_pytorch_features() {
        use safetensors::SafeTensors;
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../reloc-model/tests/fixtures");
        let config = reloc_model::BackboneConfig::resnet(50)
            .with_width(1.0 / 32.0)
            .with_blocks([1, 1, 1, 1]);
        let net = GemNetwork::load(
            &config,
            &dir.join("tiny_bottleneck.safetensors"),
            3.0,
            48,
            32,
        )
        .unwrap();
        let io = std::fs::read(dir.join("tiny_resnet_io.safetensors")).unwrap();
        let io = SafeTensors::deserialize(&io).unwrap();
        let read = |name: &str| {
            let t = io.tensor(name).unwrap();
            let v: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            (v, t.shape().to_vec())
        };
        let (input, in_shape) = read("input"); // [2, 3, 32, 48]
        let (feat, fs) = read("tiny_bottleneck.features"); // [2, C, h, w]
        let x = Tensor::<4>::from_data(
            TensorData::new(input, [in_shape[0], in_shape[1], in_shape[2], in_shape[3]]),
            &net.device,
        );
        let got = to_vec(net.describe_tensor(x));
        let (b, c, hw) = (fs[0], fs[1], fs[2] * fs[3]);
        assert_eq!(got.len(), b * c);
        for bi in 0..b {
            let mut want: Vec<f64> = (0..c)
                .map(|ci| {
                    let s: f64 = (0..hw)
                        .map(|k| (feat[(bi * c + ci) * hw + k] as f64).max(1e-6).powi(3))
                        .sum();
                    (s / hw as f64).cbrt()
                })
                .collect();
            let n = want.iter().map(|v| v * v).sum::<f64>().sqrt();
            want.iter_mut().for_each(|v| *v /= n);
            for ci in 0..c {
                let (g, w) = (got[bi * c + ci] as f64, want[ci]);
                assert!((g - w).abs() < 1e-4, "[{bi},{ci}] {g} vs {w}");
            }
        }
        // A missing file is an error naming it, not a panic.
        let err = GemNetwork::load(&config, &dir.join("nope.safetensors"), 3.0, 48, 32)
            .err()
            .unwrap();
        assert!(err.to_string().contains("nope.safetensors"), "{err}");
    }
}
