//! Beyond the paper: a relative-pose head that reads the pose from soft correspondences and the
//! NN's metric depth.
//!
//! The paper's heads (and [`crate::correlation`]) regress `(t, q)` from appearance alone, so the
//! scale of a translation has to be learnt from pairs of one scene; on a CPU budget they learn
//! the rotation but not the translation (issue 35). Matching-based relative pose reads both
//! from correspondences instead. This head:
//!
//! 1. projects both images' dense descriptor maps (XFeat's, `[B, 64, gh, gw]`) by one learnt
//!    linear map (initialised to the identity), L2-normalised per cell;
//! 2. compares every query cell with every NN cell and turns the similarities into a soft
//!    assignment by the dual softmax (LoFTR's: the row softmax times the column softmax, at a
//!    learnt temperature), NN cells without depth masked out;
//! 3. lifts each query cell's soft match to a 3-D point in the NN camera, the assignment's
//!    average of the NN cells' points (their metric depth from the map, `nn_geometry`);
//! 4. weighs each correspondence by its assignment mass times a learnt factor (a small MLP on
//!    the mass, the matched depth and the cell's bearing);
//! 5. solves the relative pose by weighted, Cauchy-robust Gauss–Newton on the reprojection
//!    error in normalised image coordinates, from the identity, a fixed number of steps, every
//!    step differentiable (the 6x6 normal equations solved by Gauss–Jordan elimination on
//!    tensors), so the loss of Eq. 3 trains the matching and the weights through the solver.
//!
//! The output is the paper's `(t, q)` with the translation in the NN camera's frame (the query
//! centre `−Rᵀ t` in metres): the scale comes from the map's depth, not from the training pairs.
//! Query and NN are assumed to share their intrinsics (the bearings of the query's cells are the
//! NN's `bx, by` channels), as the training views and the queries of one dataset do.

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::{relu, sigmoid, softmax};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Channels of an NN cell's geometry (`nn_geometry`): the 3-D point `X, Y, Z` of the cell in
/// its camera (metres), `valid` (1 where the cell has depth, else 0, and the point 0), and the
/// cell centre's bearing `bx = (u − cx)/fx`, `by = (v − cy)/fy`.
pub const GEOMETRY_CHANNELS: usize = 6;

/// Inputs of the weight MLP per correspondence: log assignment mass, log matched depth, bearing.
const WEIGHT_INPUTS: usize = 4;

/// Sizes and solver settings of a [`CorrespondenceHead`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorrespondenceConfig {
    /// Channels of the descriptor map (XFeat: 64).
    pub embed_dim: usize,
    /// Grid `[rows, columns]` the descriptor map is average-pooled to.
    pub grid: [usize; 2],
    /// Initial temperature of the dual softmax (learnt from there, as its logarithm).
    pub temperature: f64,
    /// Gauss–Newton steps in training (each one unrolled for the gradient).
    pub iterations: usize,
    /// Gauss–Newton steps at inference (0: `iterations`), as RAFT iterates longer at test time
    /// than in training: the solver converges slowly from the identity, and on the demo the
    /// Out-of-Distribution model trained with 8 steps gave 4.17 m / 12.1° localised with 8,
    /// 3.76 / 9.6 with 16, 3.38 / 8.2 with 32, 3.13 / 7.6 with 64, 3.04 / 7.5 with 128 and
    /// 2.97 / 7.5 with 256 (docs/experiments/correspondence-head.md). Absent from a file: 0.
    #[serde(default)]
    pub eval_iterations: usize,
    /// Cauchy scale of the reprojection residual, normalised image units (`px / f`).
    pub robust_scale: f64,
    /// The Cauchy scale of the first Gauss–Newton step, lowered geometrically to
    /// `robust_scale` at the last (coarse to fine: from the identity, the residuals of a pose
    /// metres away are all far beyond `robust_scale`, and a fine scale from the start moves
    /// slowly). At or below `robust_scale` (and absent from a file): `robust_scale` throughout.
    #[serde(default)]
    pub robust_scale_start: f64,
    /// Width of the weight MLP's hidden layer.
    pub hidden: usize,
    /// A point nearer the query camera than this (metres, along its axis) gets no weight.
    pub min_depth_m: f64,
    /// Each query cell's match is the assignment's average over the NN cells within this many
    /// cells (rows and columns) of its best one, not over all NN cells (0: all). Averaging over
    /// every cell pulls an ambiguous match towards the middle of the NN image and its depth, and
    /// the solved pose towards the identity. Measured untrained on the demo's 600 GeM NN pairs
    /// (`correspondence_probe`, `MATCH_WINDOW`): 0 gave 4.06 m / 13.2°, 2 gave 4.23 / 12.5, 4
    /// gave 4.23 / 12.8, so the presets keep 0. Absent from a file: 0.
    #[serde(default)]
    pub match_window: usize,
}

impl CorrespondenceConfig {
    /// For XFeat's 64-d map of a 320x192 input (40x24 cells) pooled to 20x12: temperature 0.05 (measured better than 0.1 and 0.02 untrained on the demo),
    /// 8 Gauss–Newton steps, Cauchy scale 0.05 (7 px at the demo's focal length of 144 px),
    /// a 16-wide weight MLP, points nearer than 5 cm ignored.
    pub fn cpu() -> Self {
        Self {
            embed_dim: crate::xfeat::DESCRIPTOR_DIM,
            grid: [12, 20],
            temperature: 0.05,
            iterations: 8,
            eval_iterations: 128,
            robust_scale: 0.05,
            robust_scale_start: 0.0,
            hidden: 16,
            min_depth_m: 0.05,
            match_window: 0,
        }
    }

    /// This config as inference runs it: `iterations` set to `eval_iterations` where that is
    /// given (the solver has no weights, so a checkpoint loads into either).
    pub fn for_inference(&self) -> Self {
        let mut c = self.clone();
        if c.eval_iterations > 0 {
            c.iterations = c.eval_iterations;
        }
        c
    }

    /// Cells per image.
    pub fn cells(&self) -> usize {
        self.grid[0] * self.grid[1]
    }

    /// Builds the head on `device`: the projection the identity, the weight MLP at random.
    pub fn init(&self, device: &Device) -> Result<CorrespondenceHead, ModelError> {
        if self.embed_dim == 0 || self.grid.contains(&0) || self.hidden == 0 {
            return Err(ModelError::Config(format!(
                "a correspondence head needs embed_dim, grid and hidden above 0, got {self:?}"
            )));
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let start_ok = self.robust_scale_start.is_finite() && self.robust_scale_start >= 0.0;
        if !(positive(self.temperature)
            && positive(self.robust_scale)
            && positive(self.min_depth_m)
            && start_ok)
        {
            return Err(ModelError::Config(format!(
                "the correspondence head's temperature, robust_scale and min_depth_m must be positive numbers and robust_scale_start 0 or more, got {self:?}"
            )));
        }
        let d = self.embed_dim;
        let mut projection = LinearConfig::new(d, d).init(device);
        let mut eye = vec![0.0f32; d * d];
        for i in 0..d {
            eye[i * d + i] = 1.0;
        }
        projection.weight =
            Param::from_tensor(Tensor::from_data(TensorData::new(eye, [d, d]), device));
        if let Some(b) = projection.bias.as_mut() {
            *b = Param::from_tensor(Tensor::zeros([d], device));
        }
        Ok(CorrespondenceHead {
            projection,
            log_temperature: Param::from_tensor(Tensor::from_floats(
                [self.temperature.ln() as f32],
                device,
            )),
            weight_in: LinearConfig::new(WEIGHT_INPUTS, self.hidden).init(device),
            weight_out: LinearConfig::new(self.hidden, 1).init(device),
            iterations: self.iterations,
            robust_scale: self.robust_scale,
            robust_scale_start: self.robust_scale_start,
            min_depth_m: self.min_depth_m,
            grid_h: self.grid[0],
            grid_w: self.grid[1],
            match_window: self.match_window,
        })
    }
}

/// The correspondence head; see [`CorrespondenceConfig`] and the module documentation.
#[derive(Module, Debug)]
pub struct CorrespondenceHead {
    /// Learnt linear map of each descriptor (identity at start).
    pub projection: Linear,
    /// Logarithm of the dual softmax's temperature (`[1]`).
    pub log_temperature: Param<Tensor<1>>,
    /// Weight MLP, hidden layer.
    pub weight_in: Linear,
    /// Weight MLP, output (one logit per correspondence).
    pub weight_out: Linear,
    /// Gauss–Newton steps.
    pub iterations: usize,
    /// Cauchy scale of the residual (at the last step).
    pub robust_scale: f64,
    /// [`CorrespondenceConfig::robust_scale_start`].
    pub robust_scale_start: f64,
    /// Nearest point depth in the query camera that counts.
    pub min_depth_m: f64,
    /// Grid rows.
    pub grid_h: usize,
    /// Grid columns.
    pub grid_w: usize,
    /// [`CorrespondenceConfig::match_window`].
    pub match_window: usize,
}

/// What the head found for a batch, beside the pose: for inspection and tests.
#[derive(Debug, Clone)]
pub struct CorrespondenceOutput {
    /// Translation: the query centre in the NN camera, metres `[B, 3]`.
    pub translation: Tensor<2>,
    /// Rotation `query_cam_from_nn_cam` as a quaternion `(w, x, y, z)`, `[B, 4]`.
    pub quaternion: Tensor<2>,
    /// Per query cell: the weight the solver gave it `[B, T, 1]`.
    pub weights: Tensor<3>,
}

impl CorrespondenceHead {
    /// Channels of the descriptors the head reads.
    pub fn embed_dim(&self) -> usize {
        self.projection.weight.dims()[0]
    }

    /// The grid the descriptor maps are pooled to, `[rows, columns]`.
    pub fn grid(&self) -> [usize; 2] {
        [self.grid_h, self.grid_w]
    }

    /// Projected, unit descriptors per cell: `[B, C, gh, gw] -> [B, T, C]`.
    fn unit_cells(&self, maps: Tensor<4>) -> Tensor<3> {
        let [b, c, gh, gw] = maps.dims();
        let x = self
            .projection
            .forward(maps.reshape([b, c, gh * gw]).swap_dims(1, 2)); // [B, T, C]
        let norm = x.clone().powi_scalar(2).sum_dim(2).sqrt().clamp_min(1e-12); // [B, T, 1]
        x / norm
    }

    /// `(t [B, 3], q [B, 4])` from the query's and the NN's descriptor maps (`[B, C, gh, gw]`
    /// each) and the NN's cell geometry (`[B, 6, gh, gw]`, [`GEOMETRY_CHANNELS`]).
    pub fn forward(
        &self,
        query: Tensor<4>,
        nn: Tensor<4>,
        nn_geometry: Tensor<4>,
    ) -> (Tensor<2>, Tensor<2>) {
        let out = self.forward_full(query, nn, nn_geometry);
        (out.translation, out.quaternion)
    }

    /// [`forward`](Self::forward) with the correspondence weights.
    pub fn forward_full(
        &self,
        query: Tensor<4>,
        nn: Tensor<4>,
        nn_geometry: Tensor<4>,
    ) -> CorrespondenceOutput {
        let [b, _, gh, gw] = query.dims();
        let t = gh * gw;
        let q = self.unit_cells(query); // [B, T, C]
        let n = self.unit_cells(nn); // [B, T, C]
        let g = nn_geometry
            .reshape([b, GEOMETRY_CHANNELS, t])
            .swap_dims(1, 2); // [B, T, 6]
        let points = g.clone().narrow(2, 0, 3); // [B, T, 3]
        let valid = g.clone().narrow(2, 3, 1); // [B, T, 1]
        let bearing = g.narrow(2, 4, 2); // [B, T, 2]
        let inv_temperature = self.log_temperature.val().neg().exp().reshape([1, 1, 1]); // [1, 1, 1]
                                                                                         // NN cells without depth take no mass: a large negative logit in their column.
        let mask = valid
            .clone()
            .swap_dims(1, 2)
            .sub_scalar(1.0)
            .mul_scalar(1e4); // [B, 1, T]
        let logits = q.matmul(n.swap_dims(1, 2)) * inv_temperature + mask; // [B, Tq, Tn]
        let assignment = softmax(logits.clone(), 2) * softmax(logits, 1); // [B, Tq, Tn]
        let assignment = if self.match_window > 0 {
            self.around_peak(assignment)
        } else {
            assignment
        }; // [B, Tq, Tn]
        let mass = assignment.clone().sum_dim(2).clamp_min(1e-9); // [B, Tq, 1]
        let matched = assignment.matmul(points) / mass.clone(); // [B, Tq, 3]
        let log_depth = matched.clone().narrow(2, 2, 1).clamp_min(1e-3).log(); // [B, Tq, 1]
        let inputs = Tensor::cat(vec![mass.clone().log(), log_depth, bearing.clone()], 2); // [B, Tq, 4]
        let learnt = sigmoid(
            self.weight_out
                .forward(relu(self.weight_in.forward(inputs))),
        ); // [B, Tq, 1]
        let weights = mass * learnt.mul_scalar(2.0); // [B, Tq, 1]
        let (rotation, translation) = gauss_newton(
            matched,
            bearing,
            weights.clone(),
            self.iterations,
            [self.robust_scale_start, self.robust_scale],
            self.min_depth_m,
        ); // [B, 3, 3], [B, 3]
           // The query centre in the NN camera: −Rᵀ t.
        let centre = rotation
            .clone()
            .swap_dims(1, 2)
            .matmul(translation.reshape([b, 3, 1]))
            .reshape([b, 3])
            .neg(); // [B, 3]
        CorrespondenceOutput {
            translation: centre,
            quaternion: quaternion_from_matrix(rotation),
            weights,
        }
    }
}

impl CorrespondenceHead {
    /// `assignment` (`[B, Tq, Tn]`) kept only within `match_window` cells (rows and columns of
    /// the NN grid) of each query cell's largest entry; zero elsewhere. The peak's position is
    /// not differentiated; the kept entries are.
    fn around_peak(&self, assignment: Tensor<3>) -> Tensor<3> {
        let [_, _, tn] = assignment.dims();
        let device = assignment.device();
        let gw = self.grid_w as f64;
        let peak = assignment.clone().argmax(2).float(); // [B, Tq, 1]
        let peak_row = peak.clone().div_scalar(gw).floor(); // [B, Tq, 1]
        let peak_col = peak - peak_row.clone().mul_scalar(gw); // [B, Tq, 1]
        let cell = Tensor::<1, burn::tensor::Int>::arange(0..tn as i64, &device)
            .float()
            .reshape([1, 1, tn]); // [1, 1, Tn]
        let row = cell.clone().div_scalar(gw).floor(); // [1, 1, Tn]
        let col = cell - row.clone().mul_scalar(gw); // [1, 1, Tn]
        let reach = self.match_window as f64 + 0.5;
        let near = (row - peak_row).abs().lower_equal_elem(reach).float()
            * (col - peak_col).abs().lower_equal_elem(reach).float(); // [B, Tq, Tn]
        assignment * near
    }
}

/// Weighted Gauss–Newton for the pose `P = R X + t` that projects the 3-D points `points`
/// (`[B, T, 3]`, NN camera) onto the bearings `bearing` (`[B, T, 2]`, normalised query image
/// coordinates), from `R = I, t = 0`, `iterations` steps; each step re-weighs the residuals by
/// `weights / (1 + r²/s²)` (Cauchy; `s` from `robust_scale[0]` at the first step down to
/// `robust_scale[1]` at the last, geometrically, or `robust_scale[1]` throughout where the first
/// is not above it), drops points nearer than `min_depth`,
/// and updates `R ← exp(ω) R, t ← exp(ω) t + δ` by the damped normal equations. Returns
/// `(R [B, 3, 3], t [B, 3])`.
pub fn gauss_newton(
    points: Tensor<3>,
    bearing: Tensor<3>,
    weights: Tensor<3>,
    iterations: usize,
    robust_scale: [f64; 2],
    min_depth: f64,
) -> (Tensor<3>, Tensor<2>) {
    let [start, end] = robust_scale;
    let scale_at = |i: usize| -> f64 {
        if iterations <= 1 || start <= end {
            end
        } else {
            start * (end / start).powf(i as f64 / (iterations - 1) as f64)
        }
    };
    let [b, _, _] = points.dims();
    let device = points.device();
    let mut rotation = eye3(&device).reshape([1, 3, 3]).repeat_dim(0, b); // [B, 3, 3]
    let mut translation = Tensor::<2>::zeros([b, 3], &device); // [B, 3]
    let bu = bearing.clone().narrow(2, 0, 1); // [B, T, 1]
    let bv = bearing.narrow(2, 1, 1); // [B, T, 1]
    let eye6 = eye(6, &device).reshape([1, 6, 6]); // [1, 6, 6]
    for i in 0..iterations {
        let robust_scale = scale_at(i);
        let p = points.clone().matmul(rotation.clone().swap_dims(1, 2))
            + translation.clone().reshape([b, 1, 3]); // [B, T, 3]
        let z_raw = p.clone().narrow(2, 2, 1); // [B, T, 1]
        let in_front = z_raw.clone().greater_elem(min_depth).float(); // [B, T, 1]
        let z = z_raw.clamp_min(min_depth);
        let iz = z.recip(); // [B, T, 1]
        let u = p.clone().narrow(2, 0, 1) * iz.clone(); // [B, T, 1]
        let v = p.narrow(2, 1, 1) * iz.clone(); // [B, T, 1]
        let ru = u.clone() - bu.clone();
        let rv = v.clone() - bv.clone();
        let r2 = ru.clone().powi_scalar(2) + rv.clone().powi_scalar(2);
        let w = weights.clone() * in_front
            / (r2.div_scalar(robust_scale * robust_scale).add_scalar(1.0)); // [B, T, 1]
        let zero = u.clone().zeros_like();
        let one = zero.clone().add_scalar(1.0);
        let uv = u.clone() * v.clone();
        // d(u, v)/d(δ, ω), δ the translation and ω the rotation increment.
        let ju = Tensor::cat(
            vec![
                iz.clone(),
                zero.clone(),
                (u.clone() * iz.clone()).neg(),
                uv.clone().neg(),
                one.clone() + u.clone().powi_scalar(2),
                v.clone().neg(),
            ],
            2,
        ); // [B, T, 6]
        let jv = Tensor::cat(
            vec![
                zero,
                iz.clone(),
                (v.clone() * iz).neg(),
                (one + v.clone().powi_scalar(2)).neg(),
                uv,
                u,
            ],
            2,
        ); // [B, T, 6]
        let wju = ju.clone() * w.clone();
        let wjv = jv.clone() * w;
        let h = wju.clone().swap_dims(1, 2).matmul(ju) + wjv.clone().swap_dims(1, 2).matmul(jv); // [B, 6, 6]
        let g = wju.swap_dims(1, 2).matmul(ru) + wjv.swap_dims(1, 2).matmul(rv); // [B, 6, 1]
                                                                                 // Levenberg–Marquardt damping: 1e-3 of the mean diagonal, plus a floor for empty sums.
        let diag_mean = (h.clone() * eye6.clone())
            .sum_dim(2)
            .sum_dim(1)
            .div_scalar(6.0); // [B, 1, 1]
        let damped = h + eye6.clone() * diag_mean.mul_scalar(1e-3).add_scalar(1e-6);
        let delta = solve(damped, g.neg()).reshape([b, 6]); // [B, 6]
        let step_rotation = rodrigues(delta.clone().narrow(1, 3, 3)); // [B, 3, 3]
        translation = step_rotation
            .clone()
            .matmul(translation.reshape([b, 3, 1]))
            .reshape([b, 3])
            + delta.narrow(1, 0, 3);
        rotation = step_rotation.matmul(rotation);
    }
    (rotation, translation)
}

/// `n x n` identity.
fn eye(n: usize, device: &Device) -> Tensor<2> {
    let mut v = vec![0.0f32; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    Tensor::from_data(TensorData::new(v, [n, n]), device)
}

fn eye3(device: &Device) -> Tensor<2> {
    eye(3, device)
}

/// `a x = b` for a batch of symmetric positive definite `a` (`[B, n, n]`, `b` `[B, n, 1]`) by
/// Gauss–Jordan elimination without pivoting (the damped normal equations have a positive
/// diagonal throughout), as tensor operations so that gradients flow through it.
pub fn solve(a: Tensor<3>, b: Tensor<3>) -> Tensor<3> {
    let [_, n, _] = a.dims();
    let device = a.device();
    let mut m = Tensor::cat(vec![a, b], 2); // [B, n, n+1]
    for k in 0..n {
        let mut e = vec![0.0f32; n];
        e[k] = 1.0;
        let e = Tensor::<1>::from_floats(e.as_slice(), &device).reshape([1, n, 1]); // [1, n, 1]
        let row = m.clone().narrow(1, k, 1); // [B, 1, n+1]
        let pivot = row.clone().narrow(2, k, 1); // [B, 1, 1]
        let row = row / pivot; // [B, 1, n+1]
        let column = m.clone().narrow(2, k, 1); // [B, n, 1]
        let others = e.clone().neg().add_scalar(1.0); // [1, n, 1]
        m = m - (column * others.clone()) * row.clone();
        m = m * others + e * row;
    }
    m.narrow(2, n, 1) // [B, n, 1]
}

/// Rotation matrices of axis-angle vectors `w` (`[B, 3]`) by Rodrigues' formula.
pub fn rodrigues(w: Tensor<2>) -> Tensor<3> {
    let [b, _] = w.dims();
    let device = w.device();
    let theta2 = w.clone().powi_scalar(2).sum_dim(1).add_scalar(1e-12); // [B, 1]
    let theta = theta2.clone().sqrt(); // [B, 1]
    let a = theta.clone().sin() / theta.clone(); // [B, 1]
    let c = (theta.cos().neg().add_scalar(1.0)) / theta2; // [B, 1]
    let x = w.clone().narrow(1, 0, 1);
    let y = w.clone().narrow(1, 1, 1);
    let z = w.narrow(1, 2, 1);
    let zero = x.clone().zeros_like();
    let k = Tensor::cat(
        vec![
            zero.clone(),
            z.clone().neg(),
            y.clone(),
            z,
            zero.clone(),
            x.clone().neg(),
            y.neg(),
            x,
            zero,
        ],
        1,
    )
    .reshape([b, 3, 3]); // [B, 3, 3]
    let k2 = k.clone().matmul(k.clone());
    eye3(&device).reshape([1, 3, 3]) + k * a.reshape([b, 1, 1]) + k2 * c.reshape([b, 1, 1])
}

/// Unit quaternions `(w, x, y, z)` of rotation matrices `[B, 3, 3]` (`w ≥ 0`; the trace form,
/// exact for rotations below 180°, which relative poses between overlapping views are).
pub fn quaternion_from_matrix(r: Tensor<3>) -> Tensor<2> {
    let [b, _, _] = r.dims();
    let e = |i: usize, j: usize| r.clone().narrow(1, i, 1).narrow(2, j, 1).reshape([b, 1]);
    let trace = e(0, 0) + e(1, 1) + e(2, 2);
    let w = trace.add_scalar(1.0).clamp_min(1e-8).sqrt().mul_scalar(0.5); // [B, 1]
    let four_w = w.clone().mul_scalar(4.0);
    let x = (e(2, 1) - e(1, 2)) / four_w.clone();
    let y = (e(0, 2) - e(2, 0)) / four_w.clone();
    let z = (e(1, 0) - e(0, 1)) / four_w;
    Tensor::cat(vec![w, x, y, z], 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, UnitQuaternion, Vector3};

    fn v(t: Tensor<2>) -> Vec<f32> {
        t.into_data().try_to_vec().unwrap()
    }

    /// A hand-built 3x3 system, `[[4,1,0],[1,3,1],[0,1,2]] x = [1,2,3]`, against nalgebra's LU;
    /// tolerance 1e-5.
    #[test]
    fn solve_matches_a_direct_solution() {
        let device = Device::flex();
        let a = Tensor::<1>::from_floats([4.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 2.0], &device)
            .reshape([1, 3, 3]);
        let b = Tensor::<1>::from_floats([1.0, 2.0, 3.0], &device).reshape([1, 3, 1]);
        let x: Vec<f32> = solve(a, b).into_data().try_to_vec().unwrap();
        let m = nalgebra::Matrix3::new(4.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 2.0);
        let want = m.lu().solve(&Vector3::new(1.0, 2.0, 3.0)).unwrap();
        for i in 0..3 {
            assert!((x[i] as f64 - want[i]).abs() < 1e-5, "{x:?} vs {want:?}");
        }
    }

    /// Rodrigues and the quaternion agree with nalgebra for a 40° turn about (1, 2, 2)/3, and
    /// the zero vector is the identity; tolerance 1e-5.
    #[test]
    fn rodrigues_and_quaternion_match_nalgebra() {
        let device = Device::flex();
        let axis = Vector3::new(1.0, 2.0, 2.0) / 3.0;
        let w = axis * 40f64.to_radians();
        let t =
            Tensor::<1>::from_floats([w.x as f32, w.y as f32, w.z as f32, 0.0, 0.0, 0.0], &device)
                .reshape([2, 3]);
        let r = rodrigues(t);
        let got: Vec<f32> = r.clone().into_data().try_to_vec().unwrap();
        let want = Rotation3::new(w);
        for i in 0..3 {
            for j in 0..3 {
                assert!((got[i * 3 + j] as f64 - want[(i, j)]).abs() < 1e-5);
                let id = if i == j { 1.0 } else { 0.0 };
                assert!((got[9 + i * 3 + j] - id).abs() < 1e-6);
            }
        }
        let q = v(quaternion_from_matrix(r));
        let wq = UnitQuaternion::from_rotation_matrix(&want);
        let wq = [wq.w, wq.i, wq.j, wq.k];
        for i in 0..4 {
            assert!((q[i] as f64 - wq[i]).abs() < 1e-5, "{q:?} vs {wq:?}");
        }
        assert!((q[4] - 1.0).abs() < 1e-6 && q[5..].iter().all(|x| x.abs() < 1e-6));
    }

    /// Exact correspondences: 30 points 4–12 m in front of the NN camera seen by a query turned
    /// 20° about the vertical and moved (0.8, −0.2, 1.5) m; the solver recovers the pose to
    /// 1e-3 (f32) from the identity.
    #[test]
    fn gauss_newton_recovers_a_known_pose() {
        let device = Device::flex();
        let rot = Rotation3::from_axis_angle(&Vector3::y_axis(), 20f64.to_radians());
        let tr = Vector3::new(0.8, -0.2, 1.5);
        let (mut pts, mut brg) = (Vec::new(), Vec::new());
        for i in 0..30 {
            let f = i as f64;
            let x = Vector3::new(
                (f * 0.37).sin() * 3.0,
                (f * 0.91).cos() * 1.5,
                4.0 + (f * 0.53).sin().abs() * 8.0,
            );
            let p = rot * x + tr;
            pts.extend([x.x as f32, x.y as f32, x.z as f32]);
            brg.extend([(p.x / p.z) as f32, (p.y / p.z) as f32]);
        }
        let points = Tensor::<1>::from_floats(pts.as_slice(), &device).reshape([1, 30, 3]);
        let bearing = Tensor::<1>::from_floats(brg.as_slice(), &device).reshape([1, 30, 2]);
        let weights = Tensor::<3>::ones([1, 30, 1], &device);
        let (r, t) = gauss_newton(points, bearing, weights, 10, [0.0, 0.05], 0.05);
        let r: Vec<f32> = r.into_data().try_to_vec().unwrap();
        let t = v(t);
        for i in 0..3 {
            assert!((t[i] as f64 - tr[i]).abs() < 1e-3, "{t:?} vs {tr:?}");
            for j in 0..3 {
                assert!((r[i * 3 + j] as f64 - rot[(i, j)]).abs() < 1e-3);
            }
        }
    }

    /// The head on one-hot descriptors (each query cell matching one NN cell exactly) and
    /// exact NN points gives the pose those points and bearings imply: the query centre in the
    /// NN camera and `q` of `query_cam_from_nn_cam`, to 1e-2.
    #[test]
    fn head_reads_the_pose_of_exact_matches() {
        let device = Device::flex();
        let cfg = CorrespondenceConfig {
            embed_dim: 12,
            grid: [3, 4],
            temperature: 0.01,
            iterations: 10,
            eval_iterations: 0,
            robust_scale: 0.05,
            robust_scale_start: 0.0,
            hidden: 4,
            min_depth_m: 0.05,
            match_window: 0,
        };
        let head = cfg.init(&device).unwrap();
        let rot = Rotation3::from_axis_angle(&Vector3::y_axis(), 10f64.to_radians());
        let tr = Vector3::new(0.5, 0.0, 0.7);
        let t = 12;
        // Query cell i is NN cell (i * 5) % 12: one-hot descriptors on those channels.
        let mut qd = vec![0.0f32; 12 * t];
        let mut nd = vec![0.0f32; 12 * t];
        let mut geo = vec![0.0f32; GEOMETRY_CHANNELS * t];
        for i in 0..t {
            let j = (i * 5) % t;
            qd[i * t + i] = 1.0; // channel i, cell i (channel-major [C, T])
            nd[i * t + j] = 1.0; // channel i at NN cell j
            let f = i as f64;
            let x = Vector3::new(
                (f * 0.7).sin() * 2.0,
                (f * 1.3).cos(),
                5.0 + (f * 0.4).sin() * 3.0,
            );
            let p = rot * x + tr;
            for (c, val) in [x.x, x.y, x.z, 1.0].iter().enumerate() {
                geo[c * t + j] = *val as f32;
            }
            // The bearing channels are per cell: the query's cell i.
            geo[4 * t + i] = (p.x / p.z) as f32;
            geo[5 * t + i] = (p.y / p.z) as f32;
        }
        let shape = |c: usize| [1, c, 3, 4];
        let q = Tensor::<1>::from_floats(qd.as_slice(), &device).reshape(shape(12));
        let n = Tensor::<1>::from_floats(nd.as_slice(), &device).reshape(shape(12));
        let g = Tensor::<1>::from_floats(geo.as_slice(), &device).reshape(shape(6));
        // The same with the match taken around each cell's peak only.
        for head in [
            head,
            CorrespondenceConfig {
                match_window: 1,
                ..cfg
            }
            .init(&device)
            .unwrap(),
        ] {
            let (centre, quat) = head.forward(q.clone(), n.clone(), g.clone());
            let centre = v(centre);
            let want = -(rot.inverse() * tr);
            for i in 0..3 {
                assert!(
                    (centre[i] as f64 - want[i]).abs() < 1e-2,
                    "window {}: {centre:?} vs {want:?}",
                    head.match_window
                );
            }
            let quat = v(quat);
            let wq = UnitQuaternion::from_rotation_matrix(&rot);
            for (a, b) in quat.iter().zip([wq.w, wq.i, wq.j, wq.k]) {
                assert!((*a as f64 - b).abs() < 1e-2, "{quat:?}");
            }
        }
    }

    /// Inference runs the solver's `eval_iterations` (the preset's 128 against 8 in training);
    /// 0 keeps `iterations`; other heads are untouched.
    #[test]
    fn inference_runs_the_eval_iterations() {
        let cfg = crate::ModelConfig::cpu_xfeat();
        let crate::HeadConfig::Correspondence(train) = &cfg.head else {
            panic!("cpu_xfeat has the correspondence head");
        };
        assert_eq!((train.iterations, train.eval_iterations), (8, 128));
        let crate::HeadConfig::Correspondence(infer) = cfg.for_inference().head else {
            panic!("still the correspondence head");
        };
        assert_eq!(infer.iterations, 128);
        let plain = CorrespondenceConfig {
            eval_iterations: 0,
            ..CorrespondenceConfig::cpu()
        };
        assert_eq!(plain.for_inference(), plain);
        let other = crate::ModelConfig::cpu();
        assert_eq!(other.for_inference(), other);
        let head = CorrespondenceConfig::cpu()
            .for_inference()
            .init(&Device::flex())
            .unwrap();
        assert_eq!(head.iterations, 128);
    }

    /// On a 3x4 grid, a query cell whose largest entry is NN cell 5 (row 1, column 1) keeps,
    /// with a window of 1, the cells of rows 0–2 and columns 0–2 and nothing of column 3; a
    /// second query cell peaking at cell 3 (row 0, column 3) keeps cells 2, 3, 6, 7. Exact.
    #[test]
    fn the_match_window_keeps_the_cells_around_the_peak() {
        let device = Device::flex();
        let head = CorrespondenceConfig {
            grid: [3, 4],
            match_window: 1,
            ..CorrespondenceConfig::cpu()
        }
        .init(&device)
        .unwrap();
        let mut a = vec![0.01f32; 24];
        a[5] = 0.5;
        a[12 + 3] = 0.4;
        let kept = v(head
            .around_peak(Tensor::<1>::from_floats(a.as_slice(), &device).reshape([1, 2, 12]))
            .reshape([1, 24]));
        let mut want = vec![0.0f32; 24];
        for j in [0, 1, 2, 4, 5, 6, 8, 9, 10] {
            want[j] = a[j];
        }
        for j in [2, 3, 6, 7] {
            want[12 + j] = a[12 + j];
        }
        assert_eq!(kept, want);
    }

    /// In the model, rows that carry the geometry after the descriptors (`[C + 6, gh, gw]`)
    /// give the head's answer on the split inputs (the query's geometry never read); rows
    /// without it give the identity (no NN depth). Tolerance 1e-5.
    #[test]
    fn the_model_reads_the_geometry_from_the_nn_rows() {
        let device = Device::flex();
        let mut cfg = crate::ModelConfig::cpu_xfeat();
        if let crate::HeadConfig::Correspondence(c) = &mut cfg.head {
            c.grid = [2, 3];
        }
        let model = cfg.init(&device).unwrap();
        let crate::PoseHead::Correspondence(head) = &model.head else {
            panic!("not a correspondence head")
        };
        let rows = |seed: f32| {
            let n = 70 * 6;
            let mut v: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37 + seed).sin()).collect();
            // Geometry channels 64..70 of each of the 6 cells: a point 5 m ahead, valid, bearing.
            for cell in 0..6 {
                let at = |c: usize| c * 6 + cell;
                v[at(64)] = 0.1 * cell as f32;
                v[at(65)] = -0.2;
                v[at(66)] = 5.0 + cell as f32;
                v[at(67)] = 1.0;
                v[at(68)] = 0.02 * cell as f32;
                v[at(69)] = -0.04;
            }
            Tensor::<1>::from_floats(v.as_slice(), &device).reshape([1, 70, 2, 3])
        };
        let (q, n) = (rows(0.3), rows(1.7));
        let (t, r) = model.forward_pooled(q.clone(), n.clone());
        let (t2, r2) = head.forward(
            q.clone().narrow(1, 0, 64),
            n.clone().narrow(1, 0, 64),
            n.clone().narrow(1, 64, 6),
        );
        let close = |a: Vec<f32>, b: Vec<f32>| a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5);
        assert!(close(v(t.clone()), v(t2)) && close(v(r), v(r2)));
        // The query's own geometry is never read.
        let q_other = Tensor::cat(
            vec![
                q.clone().narrow(1, 0, 64),
                n.clone().narrow(1, 64, 6).mul_scalar(3.0),
            ],
            1,
        );
        let (t3, _) = model.forward_pooled(q_other, n.clone());
        assert!(close(v(t), v(t3)));
        let (t0, r0) = model.forward_pooled(q.narrow(1, 0, 64), n.narrow(1, 0, 64));
        assert!(v(t0).iter().all(|x| x.abs() < 1e-6));
        assert!(close(v(r0), vec![1.0, 0.0, 0.0, 0.0]));
    }

    #[test]
    fn bad_settings_are_config_errors() {
        let device = Device::flex();
        for f in [
            |c: &mut CorrespondenceConfig| c.grid = [0, 1],
            |c: &mut CorrespondenceConfig| c.temperature = 0.0,
            |c: &mut CorrespondenceConfig| c.robust_scale = f64::NAN,
            |c: &mut CorrespondenceConfig| c.hidden = 0,
        ] {
            let mut c = CorrespondenceConfig::cpu();
            f(&mut c);
            assert!(c.init(&device).is_err(), "{c:?}");
        }
    }
}
