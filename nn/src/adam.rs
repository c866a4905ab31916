//! Adam (Kingma and Ba) exactly as PyTorch's `torch.optim.Adam` computes it.

pub use crate::loss::weighted_mse_grad;

/// Optimiser state for one parameter buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    pub m: Vec<f32>,
    pub v: Vec<f32>,
    pub t: u64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Adam {
    /// SPEC.md's constants: beta1 0.9, beta2 0.999, eps 1e-8.
    pub fn new(num_params: usize) -> Adam {
        Adam { m: vec![0.0; num_params], v: vec![0.0; num_params], t: 0, beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }

    /// One step with step size `lr`, following PyTorch:
    ///
    /// ```text
    /// t += 1
    /// m = lerp(m, g, 1 - beta1)            i.e. m + (1 - beta1) * (g - m)
    /// v = beta2 * v + (1 - beta2) * g * g
    /// p = p - (lr / (1 - beta1^t)) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
    /// ```
    ///
    /// The scalar corrections are formed in f64 (SPEC.md), then each is rounded once to
    /// f32, as PyTorch does with its Python-float scalars on f32 tensors.
    ///
    /// One deliberate difference: m and v entries that fall below `f32::MIN_POSITIVE`
    /// are set to 0. A parameter whose gradient stays 0 (a dead ReLU unit) has m and v
    /// decaying geometrically, and v spends ~16,000 steps among the subnormals, where
    /// each operation costs ~100x; measured, that made a training step of the deep net
    /// 3x slower. The update such values could cause is below lr * 1e-30.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32], lr: f64) {
        assert_eq!(params.len(), self.m.len(), "Adam: params length");
        assert_eq!(grads.len(), self.m.len(), "Adam: grads length");
        let k = self.begin_step(lr);
        self.update_range(&k, 0, params, grads);
    }

    /// Counts one step and forms its scalars; `update_range` then applies it to any
    /// part of the buffer, in any order (the update is elementwise), so a backward pass
    /// can update each strip of parameters as soon as its gradient is known.
    pub(crate) fn begin_step(&mut self, lr: f64) -> AdamStep {
        self.t += 1;
        let t = self.t as f64;
        let bc1 = 1.0 - self.beta1.powf(t);
        let bc2_sqrt = (1.0 - self.beta2.powf(t)).sqrt();
        AdamStep {
            step: (lr / bc1) as f32,
            bc2_sqrt: bc2_sqrt as f32,
            eps: self.eps as f32,
            w1: (1.0 - self.beta1) as f32,
            b2: self.beta2 as f32,
            w2: (1.0 - self.beta2) as f32,
        }
    }

    /// Step `k` on the parameters `offset..offset + params.len()`, whose gradient is `grads`.
    pub(crate) fn update_range(&mut self, k: &AdamStep, offset: usize, params: &mut [f32], grads: &[f32]) {
        let end = offset + params.len();
        assert_eq!(grads.len(), params.len(), "Adam: grads length");
        update(params, grads, &mut self.m[offset..end], &mut self.v[offset..end], k);
    }
}

/// Subnormal -> 0 (see `Adam::step`); branch-free so the loop stays vectorised.
#[inline(always)]
fn flush(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x }
}

/// The per-step scalars, already rounded to f32.
pub(crate) struct AdamStep {
    step: f32,
    bc2_sqrt: f32,
    eps: f32,
    w1: f32,
    b2: f32,
    w2: f32,
}

/// `DIVIDE`: whether `sqrt(v) / bc2_sqrt` needs its division. After about 16,600 steps
/// `1 - beta2^t` rounds so close to 1 that its square root is exactly 1.0 in f32, and x / 1
/// is x to the bit: from then on (most of a run) the loop skips one of its three long
/// operations (it is bound by the divider, not by memory).
#[inline(always)]
fn update_body<const DIVIDE: bool>(params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32], k: &AdamStep) {
    let iter = params.iter_mut().zip(grads).zip(m.iter_mut().zip(v));
    for ((p, &g), (m, v)) in iter {
        *m = flush(*m + k.w1 * (g - *m));
        *v = flush(k.b2 * *v + k.w2 * g * g);
        let root = if DIVIDE { v.sqrt() / k.bc2_sqrt } else { v.sqrt() };
        // PyTorch's addcdiv order: (step * m) / denom.
        *p -= k.step * *m / (root + k.eps);
    }
}

#[inline(always)]
fn update_any(params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32], k: &AdamStep) {
    if k.bc2_sqrt == 1.0 {
        update_body::<false>(params, grads, m, v, k)
    } else {
        update_body::<true>(params, grads, m, v, k)
    }
}

/// The update through 8-wide AVX registers where the CPU has them (sqrt and division are
/// correctly rounded at any width, so both paths give the same bits).
pub(crate) fn update(params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32], k: &AdamStep) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU was just checked to support AVX2.
        return unsafe { update_avx2(params, grads, m, v, k) };
    }
    update_any(params, grads, m, v, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn update_avx2(params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32], k: &AdamStep) {
    update_any(params, grads, m, v, k)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Late in a run the bias correction of v is exactly 1 and its division is skipped:
    /// the same bits as dividing by it, through the step where it first becomes 1.
    #[test]
    fn skipping_the_division_by_one_changes_no_bit() {
        let mut a = Adam::new(64);
        let (mut p, g): (Vec<f32>, Vec<f32>) =
            ((0..64).map(|i| i as f32 * 0.01).collect(), (0..64).map(|i| (i as f32 - 30.0) * 1e-3).collect());
        a.t = 16_500;
        a.v.iter_mut().enumerate().for_each(|(i, v)| *v = 1e-6 * (1 + i) as f32);
        let mut seen_one = false;
        for _ in 0..300 {
            let (mut p2, mut m2, mut v2) = (p.clone(), a.m.clone(), a.v.clone());
            let k = a.begin_step(1e-3);
            seen_one |= k.bc2_sqrt == 1.0;
            update_body::<true>(&mut p2, &g, &mut m2, &mut v2, &k);
            a.update_range(&k, 0, &mut p, &g);
            assert_eq!((p.clone(), a.m.clone(), a.v.clone()), (p2, m2, v2), "step {}", a.t);
        }
        assert!(seen_one, "the bias correction reached 1.0 within the steps tested");
    }
}
