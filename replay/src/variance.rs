//! Running variance of the actor's TD errors (Eq. 14) and the D1 priority
//! built on it (Eq. 13), with the bias correction SPEC.md asks for.

/// Eq. 14, running variance of TD errors with tau, var_0 = 0, and the
/// bias-corrected value SPEC.md asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunningVariance {
    pub tau: f64,
    /// Raw Eq. 14 value var_t (biased towards var_0 = 0 for small t).
    pub var: f64,
    /// t, the number of Eq. 14 updates so far.
    pub updates: u64,
}

impl RunningVariance {
    /// # Panics
    /// If `tau` is not in (0, 1].
    pub fn new(tau: f64) -> Self {
        assert!(tau > 0.0 && tau <= 1.0, "tau (rate of Eq. 14) must be in (0, 1], got {tau}");
        Self { tau, var: 0.0, updates: 0 }
    }

    /// Eq. 14: var = (1 - tau) var + tau delta^2.
    ///
    /// # Panics
    /// If `delta` is not finite (one NaN would freeze var at NaN forever).
    pub fn update(&mut self, delta: f64) {
        assert!(delta.is_finite(), "TD error must be finite, got {delta}");
        self.var = (1.0 - self.tau) * self.var + self.tau * (delta * delta);
        self.updates += 1;
    }

    /// `var_t / (1 - (1 - tau)^t)`; 0 before any update.
    pub fn corrected(&self) -> f64 {
        if self.updates == 0 {
            return 0.0;
        }
        self.var / (self.tau * self.weight_sum())
    }

    /// Eq. 13: `max(delta / sqrt(corrected), eps)`; `eps` when the corrected
    /// variance is 0 (no update yet, or only zero TD errors).
    ///
    /// Computed as `sqrt(tau delta^2 S_t / var_t)` with
    /// `S_t = (1 - (1 - tau)^t) / tau`, which equals `delta / sqrt(corrected)`
    /// for delta > 0; at t = 1, `tau delta^2` is bit for bit the var_1 that
    /// `update(delta)` stored and S_1 = 1, so the first priority is exactly 1
    /// (SPEC.md), where dividing by `var_1 / (1 - (1 - tau))` is off by an ulp.
    ///
    /// # Panics
    /// If `delta` is not finite or `eps` is not finite and positive.
    pub fn priority(&self, delta: f64, eps: f64) -> f64 {
        assert!(delta.is_finite(), "TD error must be finite, got {delta}");
        assert!(eps.is_finite() && eps > 0.0, "eps (floor of Eq. 13) must be finite and > 0, got {eps}");
        if delta <= 0.0 || self.updates == 0 || self.var <= 0.0 {
            return eps;
        }
        let ratio = (self.tau * (delta * delta)) * self.weight_sum() / self.var;
        ratio.sqrt().max(eps)
    }

    /// Eq. 13 read literally, with the raw var_t of Eq. 14 from var_0 = 0 (no bias
    /// correction): `max(delta / sqrt(var_t), eps)`. Early priorities are inflated by up
    /// to `1 / sqrt(tau)` (about 31.6 at tau = 0.001) and decay towards `priority`'s as
    /// t grows past a few `1 / tau`; a reading the paper's text allows, kept for ablation.
    ///
    /// # Panics
    /// As `priority`.
    pub fn raw_priority(&self, delta: f64, eps: f64) -> f64 {
        assert!(delta.is_finite(), "TD error must be finite, got {delta}");
        assert!(eps.is_finite() && eps > 0.0, "eps (floor of Eq. 13) must be finite and > 0, got {eps}");
        if delta <= 0.0 || self.var <= 0.0 {
            return eps;
        }
        (delta / self.var.sqrt()).max(eps)
    }

    /// S_t = sum_{k<t} (1 - tau)^k = (1 - (1 - tau)^t) / tau, so the bias
    /// correction is tau S_t. S_1 = 1 exactly; for t > 1 expm1/ln_1p keep it
    /// accurate when tau t is small.
    fn weight_sum(&self) -> f64 {
        match self.updates {
            0 => 0.0,
            1 => 1.0,
            t => -(t as f64 * (-self.tau).ln_1p()).exp_m1() / self.tau,
        }
    }
}
