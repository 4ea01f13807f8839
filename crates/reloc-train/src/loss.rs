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
    let qn = normalise_quaternion(q); // [B, 4]
    let plus = (qn.clone() - q_star.clone()).abs().sum_dim(1); // [B, 1]
    let minus = (qn + q_star).abs().sum_dim(1); // [B, 1]
    let lq = plus.min_pair(minus); // [B, 1]
    let lt = (t - t_star).abs().sum_dim(1); // [B, 1]
    let per = lq.clone().mul_scalar(beta.exp()) + lt.clone().mul_scalar(gamma.exp()); // [B, 1]
    let wsum = weights.clone().sum().clamp_min(1e-6); // [1]
    let loss = (per * weights).sum() / wsum; // [1]
    (loss, lq, lt)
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
}
