//! Batch-1 products as plain loops: the batched kernel of `gemm.rs` puts the batch in the
//! vector lanes, which a single row would leave 7/8 empty (policy inference, CACLA).
//!
//! Each loop exists in a portable and an AVX2 version, picked at run time. Neither uses
//! fused multiply-add and both keep one summation order, so these paths give the same
//! bits on every x86-64 CPU (and batch-1 inference of a policy is reproducible across
//! machines).

/// A dot product is summed in 32 lanes (four 8-wide vectors), lane `8k + j` taking
/// elements `32c + 8k + j`; then the lanes are added in a fixed tree, then the tail.
/// The AVX2 and portable versions follow exactly this order, so they agree to the bit.
const LANES: usize = 32;

/// The fixed reduction of four 8-lane accumulators `acc[8k + j]`.
#[inline(always)]
fn reduce(acc: &[f32; LANES]) -> f32 {
    let mut s = [0.0f32; 8];
    for (j, s) in s.iter_mut().enumerate() {
        *s = (acc[j] + acc[8 + j]) + (acc[16 + j] + acc[24 + j]);
    }
    ((s[0] + s[4]) + (s[1] + s[5])) + ((s[2] + s[6]) + (s[3] + s[7]))
}

#[inline(always)]
fn tail(a: &[f32], b: &[f32]) -> f32 {
    let start = a.len() / LANES * LANES;
    let mut t = 0.0f32;
    for (x, y) in a[start..].iter().zip(&b[start..]) {
        t += x * y;
    }
    t
}

#[inline(always)]
fn dot_portable(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    for (x, y) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for j in 0..LANES {
            acc[j] += x[j] * y[j];
        }
    }
    reduce(&acc) + tail(a, b)
}

/// Same order as `dot_portable`, with the four accumulators in AVX registers
/// (mul then add: no FMA, so the rounding is the portable one).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn dot_avx2(a: &[f32], b: &[f32]) -> f32 {
    use std::arch::x86_64::*;
    assert_eq!(a.len(), b.len());
    let mut acc = [_mm256_setzero_ps(); 4];
    for c in 0..a.len() / LANES {
        // SAFETY: c * 32 + 31 < a.len() == b.len(); unaligned loads.
        unsafe {
            let (pa, pb) = (a.as_ptr().add(c * LANES), b.as_ptr().add(c * LANES));
            for (k, acc) in acc.iter_mut().enumerate() {
                let prod = _mm256_mul_ps(_mm256_loadu_ps(pa.add(8 * k)), _mm256_loadu_ps(pb.add(8 * k)));
                *acc = _mm256_add_ps(*acc, prod);
            }
        }
    }
    let mut lanes = [0.0f32; LANES];
    for (k, acc) in acc.iter().enumerate() {
        // SAFETY: lanes has room for 8 floats at 8k.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr().add(8 * k), *acc) };
    }
    reduce(&lanes) + tail(a, b)
}

/// y[r] = x[r] W^T, each entry one dot product.
pub(crate) fn x_wt(x: &[f32], w: &[f32], y: &mut [f32], fan_in: usize, out: usize) {
    if fan_in < LANES {
        return short_rows(x, w, y, fan_in, out);
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU was just checked to support AVX2.
        return unsafe { x_wt_avx2(x, w, y, fan_in, out) };
    }
    for (xr, yr) in x.chunks_exact(fan_in).zip(y.chunks_exact_mut(out)) {
        for (yo, wo) in yr.iter_mut().zip(w.chunks_exact(fan_in)) {
            *yo = dot_portable(xr, wo);
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn x_wt_avx2(x: &[f32], w: &[f32], y: &mut [f32], fan_in: usize, out: usize) {
    for (xr, yr) in x.chunks_exact(fan_in).zip(y.chunks_exact_mut(out)) {
        for (yo, wo) in yr.iter_mut().zip(w.chunks_exact(fan_in)) {
            // SAFETY: this function only runs on AVX2 CPUs.
            *yo = unsafe { dot_avx2(xr, wo) };
        }
    }
}

/// Rows shorter than one lane block (the first layer, fan_in 6): a plain sequential sum
/// per output, eight outputs at a time so that their dependency chains overlap.
fn short_rows(x: &[f32], w: &[f32], y: &mut [f32], fan_in: usize, out: usize) {
    const GROUP: usize = 8;
    for (xr, yr) in x.chunks_exact(fan_in).zip(y.chunks_exact_mut(out)) {
        for (yg, wg) in yr.chunks_mut(GROUP).zip(w.chunks(GROUP * fan_in)) {
            let mut acc = [0.0f32; GROUP];
            for (i, &xi) in xr.iter().enumerate() {
                for (a, wo) in acc.iter_mut().zip(wg.chunks_exact(fan_in)) {
                    *a += xi * wo[i];
                }
            }
            yg.copy_from_slice(&acc[..yg.len()]);
        }
    }
}

/// y += s * x
#[inline(always)]
fn axpy(s: f32, x: &[f32], y: &mut [f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += s * x;
    }
}

#[inline(always)]
fn dyt_x_body(dy: &[f32], x: &[f32], dw: &mut [f32], batch: usize, fan_in: usize, out: usize) {
    dw.fill(0.0);
    for r in 0..batch {
        let xr = &x[r * fan_in..(r + 1) * fan_in];
        for (o, dwo) in dw.chunks_exact_mut(fan_in).enumerate() {
            axpy(dy[r * out + o], xr, dwo);
        }
    }
}

#[inline(always)]
fn dy_w_body(dy: &[f32], w: &[f32], dx: &mut [f32], fan_in: usize, out: usize) {
    dx.fill(0.0);
    for (dyr, dxr) in dy.chunks_exact(out).zip(dx.chunks_exact_mut(fan_in)) {
        for (&s, wo) in dyr.iter().zip(w.chunks_exact(fan_in)) {
            axpy(s, wo, dxr);
        }
    }
}

/// Defines `pub(crate) fn $name` that runs `$body` through an AVX2 copy when the CPU has
/// AVX2 (the compiler vectorises these elementwise loops well by itself; the per-element
/// operations are the same at any width).
macro_rules! multiversion {
    ($name:ident, $avx2:ident, $body:ident, ($($arg:ident: $ty:ty),*)) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $avx2($($arg: $ty),*) {
            $body($($arg),*)
        }

        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU was just checked to support AVX2.
                return unsafe { $avx2($($arg),*) };
            }
            $body($($arg),*)
        }
    };
}

multiversion!(dyt_x, dyt_x_avx2, dyt_x_body, (dy: &[f32], x: &[f32], dw: &mut [f32], batch: usize, fan_in: usize, out: usize));
multiversion!(dy_w, dy_w_avx2, dy_w_body, (dy: &[f32], w: &[f32], dx: &mut [f32], fan_in: usize, out: usize));

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 and portable dot products agree to the bit, at every length class.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx2_and_portable_paths_agree_bitwise() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        // A cheap deterministic spread of magnitudes and signs.
        let val = |i: usize| ((i * 2_654_435_761) % 1000) as f32 / 37.0 - 13.0;
        for n in [1, 6, 31, 32, 33, 64, 100, 256] {
            let a: Vec<f32> = (0..n).map(val).collect();
            let b: Vec<f32> = (0..n).map(|i| val(i + 7) * 1e-3).collect();
            // SAFETY: AVX2 checked above.
            let fast = unsafe { dot_avx2(&a, &b) };
            assert_eq!(fast.to_bits(), dot_portable(&a, &b).to_bits(), "length {n}");
        }
    }
}
