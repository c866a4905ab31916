//! The elementwise parts of the passes, on feature-major buffers (unit-major rows of `ld`
//! lanes, see `workspace.rs`); the products are in `gemm.rs`.

use crate::Activation;

/// y = act(y + bias) for a single row (the batched passes add the bias and ReLU in the
/// products' epilogue, `gemm::Epilogue`).
pub(crate) fn bias_act(y: &mut [f32], bias: &[f32], act: Activation) {
    y.iter_mut().zip(bias).for_each(|(v, b)| *v += b);
    activate(y, act);
}

/// max(x, 0) with -0 and NaN giving +0, as `_mm256_max_ps(x, 0)` does in the epilogue.
#[inline(always)]
pub(crate) fn relu(x: f32) -> f32 {
    if x > 0.0 { x } else { 0.0 }
}

/// y = act(y), elementwise.
pub(crate) fn activate(y: &mut [f32], act: Activation) {
    match act {
        Activation::Relu => y.iter_mut().for_each(|v| *v = relu(*v)),
        Activation::Tanh => y.iter_mut().for_each(|v| *v = v.tanh()),
        Activation::Identity => {}
    }
}

/// dz *= act'(z), with the derivative written in terms of the activation's output `a`.
pub(crate) fn act_grad(dz: &mut [f32], a: &[f32], act: Activation) {
    match act {
        // PyTorch's convention: the derivative at 0 is 0. Written as a select over a
        // full store so it compiles to a mask, not a mispredicted branch per unit.
        Activation::Relu => dz.iter_mut().zip(a).for_each(|(d, &a)| *d = if a > 0.0 { *d } else { 0.0 }),
        Activation::Tanh => dz.iter_mut().zip(a).for_each(|(d, &a)| *d *= 1.0 - a * a),
        Activation::Identity => {}
    }
}

/// db[u] = the sum of unit u's first `batch` lanes of dz, added in batch order.
pub(crate) fn lane_sums(dz: &[f32], batch: usize, ld: usize, db: &mut [f32]) {
    if ld == 1 {
        // One row: the same sums (0 + v), as one pass.
        return db.iter_mut().zip(dz).for_each(|(s, v)| *s = 0.0 + v);
    }
    for (s, row) in db.iter_mut().zip(dz.chunks_exact(ld)) {
        *s = row[..batch].iter().fold(0.0, |s, v| s + v);
    }
}
