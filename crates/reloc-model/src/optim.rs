//! Adam with one fused pass per parameter on the CPU.
//!
//! burn's [`Adam`] composes each step from whole-tensor operations: for one parameter about a
//! dozen passes over its elements (moments, square, bias corrections, square root, division,
//! the update), several of them into fresh allocations, each on one thread. On the flex (CPU)
//! backend that is a third or more of a head-only training step (`docs/experiments/training-speed.md`, "Adam in one pass"). [`FusedAdam`]
//! computes the same update in one multi-threaded pass over the parameter, its gradient and
//! its two moments, the way PyTorch's fused Adam does, with the same f32 operations in the same
//! order as burn's: the parameters and moments are burn's to the bit.
//!
//! The state is burn's [`AdamState`], so optimiser files saved by either load into the other;
//! on any other device, or for a non-f32 parameter, the step is burn's own. No weight decay,
//! no AMSGrad (reloc uses neither).

use burn::optim::{Adam, AdamConfig, AdamState, AdaptiveMomentumState, LearningRate, Optimizer};
use burn::tensor::{DType, Device, Tensor, TensorData};
use rayon::prelude::*;

/// Elements per task of the fused pass.
const CHUNK: usize = 1 << 15;

/// Adam (Kingma & Ba, with PyTorch's bias-corrected step) fused on the CPU; see the module
/// documentation.
#[derive(Clone)]
pub struct FusedAdam {
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    /// burn's Adam of the same settings: the step off the CPU and for non-f32 tensors.
    fallback: Adam,
}

impl Default for FusedAdam {
    /// `AdamConfig::new()`'s settings: β₁ 0.9, β₂ 0.999, ε 1e-5.
    fn default() -> Self {
        Self::new(0.9, 0.999, 1e-5)
    }
}

impl FusedAdam {
    pub fn new(beta_1: f32, beta_2: f32, epsilon: f32) -> Self {
        Self {
            beta_1,
            beta_2,
            epsilon,
            fallback: AdamConfig::new()
                .with_beta_1(beta_1)
                .with_beta_2(beta_2)
                .with_epsilon(epsilon)
                .build(),
        }
    }

    /// A whole-module optimiser of `AdamConfig::new()`'s settings (as `AdamConfig::new().init()`).
    pub fn module_optimizer() -> burn::optim::ModuleOptimizer {
        burn::optim::ModuleOptimizer::from(Self::default())
    }
}

/// One Adam step on slices: `p -= lr · m̂ / (√v̂ + ε)` with `m = β₁m + (1−β₁)g`,
/// `v = β₂v + (1−β₂)g²`, `m̂ = m / (1−β₁ᵗ)`, `v̂ = v / (1−β₂ᵗ)` (PyTorch's Adam), written as
/// burn's Adam computes it, operation for operation (so the result is the same to the bit):
/// `p -= (m·c / (√v + ε·b))·lr` with `b = √(1−β₂ᵗ)`, `c = b / (1−β₁ᵗ)`, the factors in f32.
#[allow(clippy::too_many_arguments)] // the step's operands
pub fn adam_step_slices(
    param: &mut [f32],
    grad: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    lr: f32,
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    time: i32,
) {
    let b = (1.0 - beta_2.powi(time)).sqrt();
    let c = b / (1.0 - beta_1.powi(time));
    let eps = epsilon * b;
    let (a1, a2) = (1.0 - beta_1, 1.0 - beta_2);
    param
        .par_chunks_mut(CHUNK)
        .zip(grad.par_chunks(CHUNK))
        .zip(m.par_chunks_mut(CHUNK))
        .zip(v.par_chunks_mut(CHUNK))
        .for_each(|(((p, g), m), v)| {
            for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = beta_1 * *m + a1 * g;
                *v = beta_2 * *v + a2 * (g * g);
                *p -= (*m * c) / (v.sqrt() + eps) * lr;
            }
        });
}

/// The elements of an f32 tensor (the caller checked its dtype).
fn f32_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    #[allow(clippy::expect_used)] // the dtype was checked: into_vec::<f32> cannot fail
    t.into_data()
        .try_into_vec::<f32>()
        .expect("the data of an f32 tensor is f32")
}

impl Optimizer for FusedAdam {
    type State<const D: usize> = AdamState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        let device = tensor.device();
        let f32s = tensor.dtype() == DType::F32
            && grad.dtype() == DType::F32
            && state.as_ref().is_none_or(|s| {
                s.momentum.moment_1.dtype() == DType::F32
                    && s.momentum.moment_2.dtype() == DType::F32
            });
        if !(f32s && device == Device::flex()) {
            return self.fallback.step(lr, tensor, grad, state);
        }
        let shape = tensor.shape();
        let n = shape.num_elements();
        let (time, mut m, mut v) = match state {
            Some(s) => (
                s.momentum.time + 1,
                f32_vec(s.momentum.moment_1),
                f32_vec(s.momentum.moment_2),
            ),
            None => (1, vec![0.0; n], vec![0.0; n]),
        };
        let (mut p, g) = (f32_vec(tensor), f32_vec(grad));
        adam_step_slices(
            &mut p,
            &g,
            &mut m,
            &mut v,
            lr as f32,
            self.beta_1,
            self.beta_2,
            self.epsilon,
            time as i32,
        );
        let make =
            |data: Vec<f32>| Tensor::<D>::from_data(TensorData::new(data, shape.clone()), &device);
        let state = AdamState::new(AdaptiveMomentumState::new(time, make(m), make(v)));
        (make(p), Some(state))
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device) -> Self::State<D> {
        <Adam as Optimizer>::to_device(state, device)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

    use super::*;
    use burn::tensor::Distribution;

    fn values<const D: usize>(t: &Tensor<D>) -> Vec<f32> {
        t.clone().into_data().try_into_vec::<f32>().unwrap()
    }

    /// `a` equals `b` bit for bit.
    fn check(a: &[f32], b: &[f32], what: &str) {
        assert_eq!(a.len(), b.len(), "{what}");
        if let Some(i) = (0..a.len()).find(|&i| a[i].to_bits() != b[i].to_bits()) {
            panic!("{what}[{i}]: fused {} vs burn {}", a[i], b[i]);
        }
    }

    /// Five steps of both optimisers from one parameter of `shape`, compared after each.
    fn five_steps<const D: usize>(shape: [usize; D]) {
        let device = Device::flex();
        let (fused, burn_adam) = (FusedAdam::default(), AdamConfig::new().build());
        let p0 = Tensor::<D>::random(shape, Distribution::Normal(0.0, 1.0), &device);
        let (mut pf, mut pb) = (p0.clone(), p0);
        let (mut sf, mut sb) = (None, None);
        for scale in [1.0, -3.0, 0.01, 10.0, 0.5] {
            let g = Tensor::<D>::random(shape, Distribution::Normal(0.0, 1.0), &device)
                .mul_scalar(scale);
            (pf, sf) = fused.step(1e-3, pf, g.clone(), sf);
            (pb, sb) = burn_adam.step(1e-3, pb, g, sb);
            let (a, b) = (sf.as_ref().unwrap(), sb.as_ref().unwrap());
            assert_eq!(a.momentum.time, b.momentum.time);
            check(&values(&pf), &values(&pb), "parameter");
            check(
                &values(&a.momentum.moment_1),
                &values(&b.momentum.moment_1),
                "m",
            );
            check(
                &values(&a.momentum.moment_2),
                &values(&b.momentum.moment_2),
                "v",
            );
        }
    }

    /// Five steps of the fused Adam equal burn's Adam bit for bit: the parameters and both
    /// moments, on a tensor spanning several chunks of the parallel pass and a small 2-D one,
    /// with gradients of changing scale and sign (the same f32 operations in the same order;
    /// with ε unscaled by √(1−β₂ᵗ) it failed at 7e-4 of the largest parameter).
    #[test]
    fn five_steps_equal_burns_adam() {
        five_steps([3 * CHUNK + 17]);
        five_steps([7, 5]);
    }

    /// The slice step by hand, first step (t = 1): m = 0.1 g, v = 0.001 g², c = √0.001 / 0.1,
    /// so p -= lr · 0.1 g · c / (√0.001 |g| + ε) ≈ lr · sign(g).
    #[test]
    fn first_step_by_hand() {
        let (mut p, g) = (vec![1.0f32, -2.0, 0.5], vec![0.5f32, -4.0, 0.0]);
        let (mut m, mut v) = (vec![0.0; 3], vec![0.0; 3]);
        adam_step_slices(&mut p, &g, &mut m, &mut v, 0.01, 0.9, 0.999, 1e-8, 1);
        assert!((m[0] - 0.05).abs() < 1e-6 && (v[1] - 0.016).abs() < 1e-6);
        assert!((p[0] - 0.99).abs() < 1e-6, "{}", p[0]);
        assert!((p[1] + 1.99).abs() < 1e-6, "{}", p[1]);
        assert_eq!(p[2], 0.5); // a zero gradient moves nothing
    }
}
