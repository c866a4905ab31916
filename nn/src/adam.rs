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
        self.t += 1;
        let t = self.t as f64;
        let bc1 = 1.0 - self.beta1.powf(t);
        let bc2_sqrt = (1.0 - self.beta2.powf(t)).sqrt();
        let k = Consts {
            step: (lr / bc1) as f32,
            bc2_sqrt: bc2_sqrt as f32,
            eps: self.eps as f32,
            w1: (1.0 - self.beta1) as f32,
            b2: self.beta2 as f32,
            w2: (1.0 - self.beta2) as f32,
        };
        update(params, grads, &mut self.m, &mut self.v, &k);
    }
}

/// Subnormal -> 0 (see `Adam::step`); branch-free so the loop stays vectorised.
#[inline(always)]
fn flush(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x }
}

/// The per-step scalars, already rounded to f32.
struct Consts {
    step: f32,
    bc2_sqrt: f32,
    eps: f32,
    w1: f32,
    b2: f32,
    w2: f32,
}

#[inline(always)]
fn update_body(params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32], k: &Consts) {
    let iter = params.iter_mut().zip(grads).zip(m.iter_mut().zip(v));
    for ((p, &g), (m, v)) in iter {
        *m = flush(*m + k.w1 * (g - *m));
        *v = flush(k.b2 * *v + k.w2 * g * g);
        // PyTorch's addcdiv order: (step * m) / denom.
        *p -= k.step * *m / (v.sqrt() / k.bc2_sqrt + k.eps);
    }
}

/// The update through 8-wide AVX registers where the CPU has them (sqrt and division are
/// correctly rounded at any width, so both paths give the same bits).
fn update(params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32], k: &Consts) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU was just checked to support AVX2.
        return unsafe { update_avx2(params, grads, m, v, k) };
    }
    update_body(params, grads, m, v, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn update_avx2(params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32], k: &Consts) {
    update_body(params, grads, m, v, k)
}
