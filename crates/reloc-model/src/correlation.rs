//! Beyond the paper: a relative-pose head on the correlation volume of the two feature maps.
//!
//! Both images' last feature maps are average-pooled to a grid, projected by one learnt 1x1
//! convolution, L2-normalised per cell, and every query cell is compared with every NN cell
//! (cosine similarity). The `T x T` volume (`T` = grid cells) says where each part of the query
//! appears in the NN — a relative yaw shifts the matches sideways, a forward motion spreads them
//! — and an MLP regresses `(t, q)` from it. It is what frozen ImageNet features need to expose a
//! relative rotation: the paper's pooled embedding hides the image shift, and a head that has to
//! discover the matching itself from spatial tokens does not find it in a CPU budget
//! (docs/experiments/retrieval-and-regressor.md, "The correlation head", has the measurements). Correlation volumes are the usual input of
//! relative-pose and flow networks for the same reason.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::mlp::{MlpHead, MlpHeadConfig};
use crate::ModelError;

/// Sizes of a [`CorrelationHead`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorrelationConfig {
    /// Channels of the backbone's last feature map (the projection's input).
    pub embed_dim: usize,
    /// Channels of the learnt 1x1 projection whose cosine similarities form the volume.
    pub channels: usize,
    /// Grid `[rows, columns]` each feature map is average-pooled to (`T = rows·columns` cells).
    pub grid: [usize; 2],
    /// Fixed factor on the cosine similarities (in `[-1, 1]`) before the MLP.
    pub scale: f64,
    /// Hidden widths of the MLP on the flattened `T·T` volume (at least one).
    pub hidden: Vec<usize>,
    /// Dropout after each hidden ReLU (training only).
    #[serde(default)]
    pub dropout: f64,
}

impl CorrelationConfig {
    /// For a MobileNetV2 (1280-channel) map: 128-d projection, a 3x5 grid (the whole map of a
    /// 160x90 image), similarities x5, MLP `[512, 512]`, dropout 0.1.
    pub fn cpu() -> Self {
        Self {
            embed_dim: 1280,
            channels: 128,
            grid: [3, 5],
            scale: 5.0,
            hidden: vec![512, 512],
            dropout: 0.1,
        }
    }

    /// Cells per image.
    pub fn cells(&self) -> usize {
        self.grid[0] * self.grid[1]
    }

    /// Builds the head on `device`.
    pub fn init(&self, device: &Device) -> Result<CorrelationHead, ModelError> {
        if self.embed_dim == 0 || self.channels == 0 || self.grid.contains(&0) {
            return Err(ModelError::Config(format!(
                "a correlation head needs embed_dim, channels and grid above 0, got {self:?}"
            )));
        }
        if !self.scale.is_finite() || self.scale <= 0.0 {
            return Err(ModelError::Config(format!(
                "the correlation scale must be a positive number, got {}",
                self.scale
            )));
        }
        let mlp = MlpHeadConfig {
            embed_dim: self.embed_dim,
            hidden: self.hidden.clone(),
            dropout: self.dropout,
        }
        .init_with_input(self.cells() * self.cells(), device)?;
        Ok(CorrelationHead {
            projection: Conv2dConfig::new([self.embed_dim, self.channels], [1, 1]).init(device),
            mlp,
            scale: self.scale,
            grid_h: self.grid[0],
            grid_w: self.grid[1],
        })
    }
}

/// The correlation-volume head; see [`CorrelationConfig`] and the module documentation.
#[derive(Module, Debug)]
pub struct CorrelationHead {
    /// 1x1 projection of each cell before the cosine similarities.
    pub projection: Conv2d,
    /// MLP from the flattened volume to `(t, q)`.
    pub mlp: MlpHead,
    /// Factor on the similarities.
    pub scale: f64,
    /// Grid rows.
    pub grid_h: usize,
    /// Grid columns.
    pub grid_w: usize,
}

impl CorrelationHead {
    /// The grid the feature maps are pooled to, `[rows, columns]`.
    pub fn grid(&self) -> [usize; 2] {
        [self.grid_h, self.grid_w]
    }

    /// Projected, per-cell unit vectors: `[B, C, gh, gw] -> [B, D, T]`.
    fn unit_cells(&self, maps: Tensor<4>) -> Tensor<3> {
        let x = self.projection.forward(maps); // [B, D, gh, gw]
        let [b, d, gh, gw] = x.dims();
        let x = x.reshape([b, d, gh * gw]); // [B, D, T]
        let norm = x
            .clone()
            .powf_scalar(2.0)
            .sum_dim(1)
            .sqrt()
            .clamp_min(1e-12); // [B, 1, T]
        x / norm
    }

    /// The scaled correlation volume, flattened row-major (query cell, NN cell):
    /// `query [B, C, gh, gw]`, `nn [B, C, gh, gw]` → `[B, T·T]`.
    pub fn volume(&self, query: Tensor<4>, nn: Tensor<4>) -> Tensor<2> {
        let q = self.unit_cells(query); // [B, D, T]
        let n = self.unit_cells(nn); // [B, D, T]
        let corr = q.swap_dims(1, 2).matmul(n).mul_scalar(self.scale); // [B, T, T]
        let [b, t, u] = corr.dims();
        corr.reshape([b, t * u])
    }

    /// `(t [B, 3], q [B, 4])` from both images' pooled maps (`[B, C, gh, gw]` each). The
    /// quaternion output is offset by the identity `(1, 0, 0, 0)`, so an untrained head starts
    /// at "no rotation" instead of a random one (`q` unnormalised).
    pub fn forward_maps(&self, query: Tensor<4>, nn: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        let device = query.device();
        let (t, q) = self.mlp.forward_flat(self.volume(query, nn)); // [B, 3], [B, 4]
        let identity = Tensor::<1>::from_floats([1.0, 0.0, 0.0, 0.0], &device).reshape([1, 4]);
        (t, q + identity)
    }

    /// [`forward_maps`](Self::forward_maps) on flattened pooled maps (`[B, C·gh·gw]` each, as
    /// [`crate::RelativePoseModel::embed`] returns them).
    pub fn forward(&self, query: Tensor<2>, nn: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let [b, flat] = query.dims();
        let c = flat / (self.grid_h * self.grid_w).max(1);
        let shape = [b, c, self.grid_h, self.grid_w];
        self.forward_maps(query.reshape(shape), nn.reshape(shape))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> CorrelationConfig {
        CorrelationConfig {
            embed_dim: 4,
            channels: 3,
            grid: [1, 2],
            scale: 2.0,
            hidden: vec![5],
            dropout: 0.0,
        }
    }

    /// The volume of a hand-built pair: with the projection set to the identity on the first
    /// three channels, cells (1,0,0) and (0,1,0) in the query against (0,1,0) and (1,1,0)/√2 in
    /// the NN give cosines [[0, 1/√2], [1, 1/√2]], times the scale 2. Tolerance 1e-5.
    #[test]
    fn volume_is_scaled_cosine_similarity_of_cells() {
        let device = Device::flex();
        let mut head = cfg().init(&device).unwrap();
        let mut w = vec![0.0f32; 3 * 4];
        for i in 0..3 {
            w[i * 4 + i] = 1.0;
        }
        head.projection.weight = burn::module::Param::from_tensor(
            Tensor::<1>::from_floats(w.as_slice(), &device).reshape([3, 4, 1, 1]),
        );
        if let Some(b) = head.projection.bias.as_mut() {
            *b = burn::module::Param::from_tensor(Tensor::<1>::zeros([3], &device));
        }
        // [B=1, C=4, 1, 2]: channel-major, cells (x0, x1).
        let q = Tensor::<1>::from_floats([1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 9.0, 9.0], &device)
            .reshape([1, 4, 1, 2]);
        let n = Tensor::<1>::from_floats([0.0, 3.0, 2.0, 3.0, 0.0, 0.0, -7.0, 5.0], &device)
            .reshape([1, 4, 1, 2]);
        let v: Vec<f32> = head.volume(q, n).into_data().try_to_vec().unwrap();
        let r = std::f32::consts::FRAC_1_SQRT_2;
        let want = [0.0, 2.0 * r, 2.0, 2.0 * r];
        for (a, b) in v.iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "{v:?} vs {want:?}");
        }
    }

    /// The flattened entry point equals the map one, and outputs have the stated shapes.
    #[test]
    fn flat_and_map_inputs_agree() {
        let device = Device::flex();
        let head = cfg().init(&device).unwrap();
        let q = Tensor::<1>::from_floats([0.3, -1.0, 2.0, 0.5, 0.1, 0.2, -0.4, 1.5], &device);
        let n = Tensor::<1>::from_floats([1.0, 0.0, -2.0, 0.5, 0.7, 0.2, 0.4, -1.5], &device);
        let (t1, q1) = head.forward_maps(
            q.clone().reshape([1, 4, 1, 2]),
            n.clone().reshape([1, 4, 1, 2]),
        );
        let (t2, q2) = head.forward(q.reshape([1, 8]), n.reshape([1, 8]));
        assert_eq!(t1.dims(), [1, 3]);
        assert_eq!(q1.dims(), [1, 4]);
        let v = |x: Tensor<2>| -> Vec<f32> { x.into_data().try_to_vec().unwrap() };
        let (a, b) = ([v(t1), v(q1)].concat(), [v(t2), v(q2)].concat());
        assert!(
            a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6),
            "{a:?} vs {b:?}"
        );
    }

    #[test]
    fn bad_sizes_are_config_errors() {
        let device = Device::flex();
        let mut c = cfg();
        c.grid = [0, 2];
        assert!(c.init(&device).is_err());
        let mut c = cfg();
        c.scale = 0.0;
        assert!(c.init(&device).is_err());
        let mut c = cfg();
        c.hidden.clear();
        assert!(c.init(&device).is_err());
    }
}
