//! The critic's loss: a (possibly importance-weighted) mean squared error.

/// `d_out[i] = -2 * w[i] * (target[i] - pred[i]) / denom`; returns the loss
/// `sum_i w[i] * (target[i] - pred[i])^2 / denom` (w = 1 when `weights` is None).
/// The sum is accumulated in f64 so long batches do not lose the small terms.
pub fn weighted_mse_grad(pred: &[f32], target: &[f32], weights: Option<&[f32]>, denom: f32, d_out: &mut [f32]) -> f32 {
    let n = pred.len();
    assert_eq!(target.len(), n, "weighted_mse_grad: target length");
    assert_eq!(d_out.len(), n, "weighted_mse_grad: d_out length");
    if let Some(w) = weights {
        assert_eq!(w.len(), n, "weighted_mse_grad: weights length");
    }
    let mut loss = 0.0f64;
    for i in 0..n {
        let w = weights.map_or(1.0, |w| w[i]);
        let err = target[i] - pred[i];
        d_out[i] = -2.0 * w * err / denom;
        loss += f64::from(w) * f64::from(err) * f64::from(err);
    }
    (loss / f64::from(denom)) as f32
}
