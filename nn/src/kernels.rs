//! The numeric inner loops. Large batches go through `matrixmultiply::sgemm` (its
//! strides make the transposes free); small batches use the plain loops of `loops.rs`,
//! because sgemm packs the whole weight matrix on every call, which costs more than the
//! product itself when there are only a few rows.

use crate::Activation;
use crate::loops;

/// Batches up to these sizes take the loop path. Measured on the deep net (2.6 GHz Xeon,
/// AVX-512): forward loops 8/33/50 us at batch 1/4/6 against sgemm's ~65 us at any batch
/// below 8; backward loops 26/65/83 us at batch 1/3/4 against sgemm's ~80 us.
pub(crate) const SMALL_FORWARD: usize = 6;
pub(crate) const SMALL_BACKWARD: usize = 3;

/// y = act(y + bias) for every row of `y` (rows of width `bias.len()`).
pub(crate) fn bias_act(y: &mut [f32], bias: &[f32], act: Activation) {
    for row in y.chunks_exact_mut(bias.len()) {
        for (v, b) in row.iter_mut().zip(bias) {
            *v += b;
        }
        match act {
            Activation::Relu => row.iter_mut().for_each(|v| *v = v.max(0.0)),
            Activation::Tanh => row.iter_mut().for_each(|v| *v = v.tanh()),
            Activation::Identity => {}
        }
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

/// db = column sums of dz (rows of width `db.len()`).
pub(crate) fn col_sums(dz: &[f32], db: &mut [f32]) {
    db.fill(0.0);
    for row in dz.chunks_exact(db.len()) {
        for (s, v) in db.iter_mut().zip(row) {
            *s += v;
        }
    }
}

/// C (m x n) = A (m x k) B (k x n), C overwritten; strides in elements.
fn sgemm(
    (m, k, n): (usize, usize, usize),
    a: &[f32],
    (rsa, csa): (usize, usize),
    b: &[f32],
    (rsb, csb): (usize, usize),
    c: &mut [f32],
    (rsc, csc): (usize, usize),
) {
    // Highest element each operand touches must be inside its slice.
    let last = |rows: usize, cols: usize, rs: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs;
    assert!(m > 0 && k > 0 && n > 0);
    assert!(last(m, k, rsa, csa) < a.len());
    assert!(last(k, n, rsb, csb) < b.len());
    assert!(last(m, n, rsc, csc) < c.len());
    // SAFETY: the asserts above keep every access in bounds; c does not alias a or b
    // (it is a distinct &mut slice).
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa as isize,
            csa as isize,
            b.as_ptr(),
            rsb as isize,
            csb as isize,
            0.0,
            c.as_mut_ptr(),
            rsc as isize,
            csc as isize,
        );
    }
}

/// Y (batch x out) = X (batch x in) W^T, W row-major [out, in].
pub(crate) fn x_wt(x: &[f32], w: &[f32], y: &mut [f32], batch: usize, fan_in: usize, out: usize) {
    assert_eq!((x.len(), w.len(), y.len()), (batch * fan_in, out * fan_in, batch * out));
    if batch <= SMALL_FORWARD {
        loops::x_wt(x, w, y, fan_in, out);
    } else {
        sgemm((batch, fan_in, out), x, (fan_in, 1), w, (1, fan_in), y, (out, 1));
    }
}

/// dW (out x in) = dY^T (out x batch) X (batch x in).
pub(crate) fn dyt_x(dy: &[f32], x: &[f32], dw: &mut [f32], batch: usize, fan_in: usize, out: usize) {
    assert_eq!((dy.len(), x.len(), dw.len()), (batch * out, batch * fan_in, out * fan_in));
    if batch <= SMALL_BACKWARD {
        loops::dyt_x(dy, x, dw, batch, fan_in, out);
    } else {
        sgemm((out, batch, fan_in), dy, (1, out), x, (fan_in, 1), dw, (fan_in, 1));
    }
}

/// dX (batch x in) = dY (batch x out) W (out x in).
pub(crate) fn dy_w(dy: &[f32], w: &[f32], dx: &mut [f32], batch: usize, fan_in: usize, out: usize) {
    assert_eq!((dy.len(), w.len(), dx.len()), (batch * out, out * fan_in, batch * fan_in));
    if batch <= SMALL_BACKWARD {
        loops::dy_w(dy, w, dx, fan_in, out);
    } else {
        sgemm((batch, out, fan_in), dy, (out, 1), w, (fan_in, 1), dx, (fan_in, 1));
    }
}
