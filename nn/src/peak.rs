//! The machine's fused multiply-add peak on one core: independent FMA chains on the
//! widest vector unit the kernels use, long enough that the loop is all FMA. The figure a
//! network update's FLOP rate is measured against (`flock bench peak`, the learner bench).

use std::time::{Duration, Instant};

/// What one peak measurement found.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Peak {
    /// Floating-point operations per second on one core (an FMA counts two).
    pub flops_per_second: f64,
    /// f32 lanes of the vector unit measured (8 for AVX2, 1 for the scalar fallback).
    pub lanes: usize,
    /// Independent accumulator chains (enough to cover the FMA latency twice over).
    pub chains: usize,
}

/// Chains of the measurement loop: 2 FMA units x 4 cycles latency needs 8; 12 leaves slack.
const CHAINS: usize = 12;

/// The best of `repeats` runs of about `each` each (the best, because a run can only be
/// slowed by the machine, never sped up).
pub fn measure(each: Duration, repeats: usize) -> Peak {
    let lanes = if crate::gemm::has_avx2_fma() { 8 } else { 1 };
    let mut best = 0.0f64;
    for _ in 0..repeats.max(1) {
        // Calibrate the iteration count to `each`, then time one run of it.
        let mut iters = 1u64 << 16;
        loop {
            let start = Instant::now();
            std::hint::black_box(chains(iters));
            let took = start.elapsed();
            if took >= each / 4 {
                let flops = (iters * CHAINS as u64 * lanes as u64 * 2) as f64;
                best = best.max(flops / took.as_secs_f64());
                break;
            }
            iters *= 2;
        }
    }
    Peak { flops_per_second: best, lanes, chains: CHAINS }
}

/// `iters` FMAs on each of the chains; returns their sum so nothing is optimised away.
fn chains(iters: u64) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if crate::gemm::has_avx2_fma() {
        // SAFETY: the CPU has AVX2 and FMA.
        return unsafe { chains_avx2(iters) };
    }
    let mut acc = [0.0f32; CHAINS];
    let (a, b) = (std::hint::black_box(0.999_999f32), std::hint::black_box(1e-7f32));
    for _ in 0..iters {
        for x in acc.iter_mut() {
            *x = x.mul_add(a, b);
        }
    }
    acc.iter().sum()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn chains_avx2(iters: u64) -> f32 {
    use std::arch::x86_64::*;
    let a = _mm256_set1_ps(std::hint::black_box(0.999_999));
    let b = _mm256_set1_ps(std::hint::black_box(1e-7));
    let mut acc = [_mm256_setzero_ps(); CHAINS];
    for _ in 0..iters {
        for x in acc.iter_mut() {
            *x = _mm256_fmadd_ps(*x, a, b);
        }
    }
    let mut sum = _mm256_setzero_ps();
    for x in acc {
        sum = _mm256_add_ps(sum, x);
    }
    let mut out = [0.0f32; 8];
    // SAFETY: out has room for 8 floats.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum) };
    out.iter().sum()
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_peak_is_positive_and_counts_its_lanes() {
        let p = super::measure(std::time::Duration::from_millis(20), 1);
        assert!(p.flops_per_second > 1e8, "{p:?}");
        assert!(p.lanes == 8 || p.lanes == 1);
    }
}
