//! The weighted L1 loss, paper Eq. 3.

use burn::tensor::Tensor;

/// Eq. 3: `L = ‖q_rel − q*_rel‖₁ e^β + ‖t_rel − t*_rel‖₁ e^γ`, per sample, then averaged with
/// `weights` (0 for unusable synthetic views).
///
/// * The predicted quaternion is normalised before use.
/// * Sign ambiguity: `q` and `−q` are the same rotation, so the quaternion term is
///   `min(‖q − q*‖₁, ‖q + q*‖₁)`.
///
/// Shapes: `t, t_star [B, 3]`, `q, q_star [B, 4]`, `weights [B, 1]`. Returns the scalar loss
/// `[1]` and the per-sample terms `(quaternion [B, 1], translation [B, 1])`.
pub fn pose_loss(
    t: Tensor<2>,
    q: Tensor<2>,
    t_star: Tensor<2>,
    q_star: Tensor<2>,
    weights: Tensor<2>,
    beta: f64,
    gamma: f64,
) -> (Tensor<1>, Tensor<2>, Tensor<2>) {
    let wsum = weights.clone().sum().clamp_min(1e-6); // [1]
    let (sum, lq, lt) = weighted_sum(t, q, t_star, q_star, weights, beta, gamma);
    (sum / wsum, lq, lt)
}

/// Eq. 3 for a shard of a batch: the weighted sum over the shard's samples divided by
/// `batch_weight`, the weight of the *whole* batch (floored at 1e-6 as in [`pose_loss`]), so
/// that the shards' losses, and their gradients, add up to the whole batch's (data-parallel
/// training, [`crate::parallel`]). Given the batch's own weight it is [`pose_loss`].
#[allow(clippy::too_many_arguments)] // Eq. 3's operands, as pose_loss, and its normaliser
pub fn pose_loss_over(
    t: Tensor<2>,
    q: Tensor<2>,
    t_star: Tensor<2>,
    q_star: Tensor<2>,
    weights: Tensor<2>,
    beta: f64,
    gamma: f64,
    batch_weight: f32,
) -> (Tensor<1>, Tensor<2>, Tensor<2>) {
    let (sum, lq, lt) = weighted_sum(t, q, t_star, q_star, weights, beta, gamma);
    (sum.div_scalar(batch_weight.max(1e-6)), lq, lt)
}

/// Eq. 3's per-sample terms and their weighted sum `Σ w (‖q − q*‖₁ e^β + ‖t − t*‖₁ e^γ)` `[1]`.
fn weighted_sum(
    t: Tensor<2>,
    q: Tensor<2>,
    t_star: Tensor<2>,
    q_star: Tensor<2>,
    weights: Tensor<2>,
    beta: f64,
    gamma: f64,
) -> (Tensor<1>, Tensor<2>, Tensor<2>) {
    let qn = normalise_quaternion(q); // [B, 4]
    let plus = (qn.clone() - q_star.clone()).abs().sum_dim(1); // [B, 1]
    let minus = (qn + q_star).abs().sum_dim(1); // [B, 1]
    let lq = plus.min_pair(minus); // [B, 1]
    let lt = (t - t_star).abs().sum_dim(1); // [B, 1]
    let per = lq.clone().mul_scalar(beta.exp()) + lt.clone().mul_scalar(gamma.exp()); // [B, 1]
    ((per * weights).sum(), lq, lt) // [1], [B, 1], [B, 1]
}

/// Unit quaternions `[B, 4]` from raw network outputs.
pub fn normalise_quaternion(q: Tensor<2>) -> Tensor<2> {
    let norm = q.clone().powi_scalar(2).sum_dim(1).sqrt().clamp_min(1e-8); // [B, 1]
    q / norm
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, Tensor};

    fn scalar(t: Tensor<1>) -> f32 {
        t.into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .unwrap_or_default()[0]
    }

    #[test]
    fn loss_by_hand_with_sign_ambiguity_and_weights() {
        let d = Device::flex();
        // Sample 0: q = 2·(1,0,0,0) → normalised (1,0,0,0); q* = -(1,0,0,0) → sign-flipped 0.
        // t off by (1, -2, 0.5) → L1 3.5. Sample 1: weight 0 (ignored).
        let t = Tensor::<2>::from_floats([[1.0, -2.0, 0.5], [9.0, 9.0, 9.0]], &d);
        let q = Tensor::<2>::from_floats([[2.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]], &d);
        let ts = Tensor::<2>::zeros([2, 3], &d);
        let qs = Tensor::<2>::from_floats([[-1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]], &d);
        let w = Tensor::<2>::from_floats([[1.0], [0.0]], &d);
        let (l, _, _) = pose_loss(
            t.clone(),
            q.clone(),
            ts.clone(),
            qs.clone(),
            w.clone(),
            3.0,
            0.0,
        );
        assert!((scalar(l) - 3.5).abs() < 1e-5);
        // Quaternion off: q = (0,1,0,0) vs q* = (1,0,0,0): min(2, 2) = 2, weighted by e^3.
        let w2 = Tensor::<2>::from_floats([[0.0], [1.0]], &d);
        let (l2, _, _) = pose_loss(t, q, ts, qs, w2, 3.0, 0.0);
        let expect = 2.0 * 3f32.exp() + 27.0;
        assert!((scalar(l2) - expect).abs() < 1e-3, "{}", expect);
    }

    /// Shards normalised by the whole batch's weight add up to the batch's loss: weights
    /// (1, 3) and per-sample terms (3.5, 27 + 2e^3 from the test above): the batch loss is
    /// (3.5 + 3·(27 + 2e³)) / 4; the shards give 3.5 / 4 and 3·(27 + 2e³) / 4.
    #[test]
    fn shard_losses_sum_to_the_batch_loss() {
        let d = Device::flex();
        let row = |i: usize| i..i + 1;
        let t = Tensor::<2>::from_floats([[1.0, -2.0, 0.5], [9.0, 9.0, 9.0]], &d);
        let q = Tensor::<2>::from_floats([[2.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]], &d);
        let ts = Tensor::<2>::zeros([2, 3], &d);
        let qs = Tensor::<2>::from_floats([[-1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]], &d);
        let w = Tensor::<2>::from_floats([[1.0], [3.0]], &d);
        let (whole_t, _, _) = pose_loss(
            t.clone(),
            q.clone(),
            ts.clone(),
            qs.clone(),
            w.clone(),
            3.0,
            0.0,
        );
        let whole = scalar(whole_t);
        let shard = |i: usize| {
            let (l, _, _) = pose_loss_over(
                t.clone().slice([row(i)]),
                q.clone().slice([row(i)]),
                ts.clone().slice([row(i)]),
                qs.clone().slice([row(i)]),
                w.clone().slice([row(i)]),
                3.0,
                0.0,
                4.0,
            );
            scalar(l)
        };
        let second = 3.0 * (27.0 + 2.0 * 3f32.exp());
        assert!((shard(0) - 3.5 / 4.0).abs() < 1e-5);
        assert!((shard(1) - second / 4.0).abs() < 1e-3);
        assert!((shard(0) + shard(1) - whole).abs() < 1e-3);
        assert!((whole - (3.5 + second) / 4.0).abs() < 1e-3);
    }
}
