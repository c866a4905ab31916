//! The project's own matrix products, for the few shapes its networks have.
//!
//! One product serves every pass: `C (m x n) = A (m x k) B (k x n)` with A read as
//! scalars at any strides (so a weight matrix is read where it lies in the flat parameter
//! buffer, transposed or not: nothing is ever repacked) and B's rows contiguous, the
//! vector lanes running along n. Forward and the input gradient put the batch in the lanes
//! (activations are kept feature-major, see `workspace.rs`); the weight gradient puts the
//! layer's inputs in the lanes.
//!
//! Every entry of C is one fused multiply-add chain over k = 0, 1, ..., k-1 from zero, in
//! that order, on every path: the AVX2 + FMA kernel and the portable one (`f32::mul_add`,
//! a correctly rounded FMA everywhere) give the same bits, on any CPU.

use crate::kernels::relu;

/// Lanes of one vector register of the AVX2 kernel; B's rows are read in whole vectors.
pub(crate) const LANES: usize = 8;
/// Rows of C per register tile (6 x 2 vectors = 12 accumulators, 2 loads of B and one
/// broadcast of A per step: 15 of the 16 AVX2 registers).
pub(crate) const MR: usize = 6;
/// Vectors of C per register tile.
const NV: usize = 2;

/// `n` rounded up to whole vectors: the row stride a B operand needs.
pub(crate) fn padded(n: usize) -> usize {
    n.div_ceil(LANES) * LANES
}

/// How A is read: `A(i, p) = a[i * row + p * col]`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Strides {
    pub row: usize,
    pub col: usize,
}

/// `C = A B`, C overwritten. A (m x k) at `a_strides`; B (k x n) row p at `b[p * ldb..]`,
/// read up to `padded(n)` lanes per row (so `ldb >= padded(n)` and those lanes must exist);
/// C row i at `c[i * ldc..]`, exactly n entries written per row.
pub(crate) fn gemm(
    shape: (usize, usize, usize),
    a: &[f32],
    a_strides: Strides,
    b: &[f32],
    ldb: usize,
    c: &mut [f32],
    ldc: usize,
) {
    gemm_then(shape, a, a_strides, b, ldb, c, ldc, Epilogue::default())
}

/// What is done to each entry of C as it leaves the registers: + bias[row], then
/// max(0, x) (ReLU; -0 and NaN give +0).
#[derive(Clone, Copy, Default)]
pub(crate) struct Epilogue<'a> {
    pub bias: Option<&'a [f32]>,
    pub relu: bool,
}

impl Epilogue<'_> {
    #[inline(always)]
    fn scalar(&self, row: usize, x: f32) -> f32 {
        let x = match self.bias {
            Some(b) => x + b[row],
            None => x,
        };
        if self.relu { relu(x) } else { x }
    }
}

/// `gemm`, then `epilogue` on each entry of C (a layer's bias and activation, in the same
/// pass as the product).
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm_then(
    (m, n, k): (usize, usize, usize),
    a: &[f32],
    a_strides: Strides,
    b: &[f32],
    ldb: usize,
    c: &mut [f32],
    ldc: usize,
    epilogue: Epilogue,
) {
    if let Some(bias) = epilogue.bias {
        assert!(bias.len() >= m, "gemm: a bias per row of C");
    }
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        for (i, row) in c.chunks_mut(ldc).take(m).enumerate() {
            row[..n].iter_mut().for_each(|x| *x = epilogue.scalar(i, 0.0));
        }
        return;
    }
    // Every access below stays inside these bounds.
    assert!((m - 1) * a_strides.row + (k - 1) * a_strides.col < a.len(), "gemm: A too short");
    assert!(ldb >= padded(n) && (k - 1) * ldb + padded(n) <= b.len(), "gemm: B too short or rows too narrow");
    assert!(ldc >= n && (m - 1) * ldc + n <= c.len(), "gemm: C too short");
    #[cfg(target_arch = "x86_64")]
    if has_avx2_fma() {
        // SAFETY: the CPU has AVX2 and FMA; the asserts above bound every access.
        unsafe { avx2::gemm((m, n, k), a.as_ptr(), a_strides, b.as_ptr(), ldb, c.as_mut_ptr(), ldc, epilogue) };
        return;
    }
    portable((m, n, k), a, a_strides, b, ldb, c, ldc, epilogue);
}

/// Whether the AVX2 + FMA kernel runs on this CPU.
pub(crate) fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The reference path: the same FMA chain per entry as the vector kernel.
#[allow(clippy::too_many_arguments)]
pub(crate) fn portable(
    (m, n, k): (usize, usize, usize),
    a: &[f32],
    s: Strides,
    b: &[f32],
    ldb: usize,
    c: &mut [f32],
    ldc: usize,
    epilogue: Epilogue,
) {
    for i in 0..m {
        let row = &mut c[i * ldc..i * ldc + n];
        row.fill(0.0);
        for p in 0..k {
            let av = a[i * s.row + p * s.col];
            for (cv, bv) in row.iter_mut().zip(&b[p * ldb..p * ldb + n]) {
                *cv = av.mul_add(*bv, *cv);
            }
        }
        row.iter_mut().for_each(|x| *x = epilogue.scalar(i, *x));
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Epilogue, LANES, MR, NV, Strides};
    use std::arch::x86_64::*;

    /// Tiles of MR x NV vectors over C; the edges take smaller tiles of the same kernel.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn gemm(
        (m, n, k): (usize, usize, usize),
        a: *const f32,
        s: Strides,
        b: *const f32,
        ldb: usize,
        c: *mut f32,
        ldc: usize,
        epilogue: Epilogue,
    ) {
        // One tile of C at rows i.., columns j...
        let at = |i: usize, j: usize| {
            let rows = (m - i).min(MR);
            let width = (n - j).min(NV * LANES);
            // SAFETY (all arms): the tile's rows i..i+rows, columns j..j+width and lanes
            // up to padded(n) are inside the bounds `super::gemm_then` asserted.
            unsafe {
                let (a, b, c) = (a.add(i * s.row), b.add(j), c.add(i * ldc + j));
                let bias = epilogue.bias.map_or(std::ptr::null(), |b| b.as_ptr().add(i));
                let e = (bias, epilogue.relu);
                if width > LANES {
                    tile_of_rows::<2>(rows, k, a, s, b, ldb, c, ldc, width, e)
                } else {
                    tile_of_rows::<1>(rows, k, a, s, b, ldb, c, ldc, width, e)
                }
            }
        };
        // The smaller operand is the one read again: a row panel of A serves every column
        // of C when A is the larger (forward: the weights), a column panel of B every
        // row when B is (the weight gradient: the layer's input).
        if m >= n {
            for i in (0..m).step_by(MR) {
                for j in (0..n).step_by(NV * LANES) {
                    at(i, j);
                }
            }
        } else {
            for j in (0..n).step_by(NV * LANES) {
                for i in (0..m).step_by(MR) {
                    at(i, j);
                }
            }
        }
    }

    /// `tile` with R = `rows` (1..=6) picked at run time.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    #[inline]
    unsafe fn tile_of_rows<const V: usize>(
        rows: usize,
        k: usize,
        a: *const f32,
        s: Strides,
        b: *const f32,
        ldb: usize,
        c: *mut f32,
        ldc: usize,
        width: usize,
        e: (*const f32, bool),
    ) {
        // SAFETY: the caller's bounds, passed on unchanged.
        unsafe {
            match rows {
                6 => tile::<6, V>(k, a, s, b, ldb, c, ldc, width, e),
                5 => tile::<5, V>(k, a, s, b, ldb, c, ldc, width, e),
                4 => tile::<4, V>(k, a, s, b, ldb, c, ldc, width, e),
                3 => tile::<3, V>(k, a, s, b, ldb, c, ldc, width, e),
                2 => tile::<2, V>(k, a, s, b, ldb, c, ldc, width, e),
                _ => tile::<1, V>(k, a, s, b, ldb, c, ldc, width, e),
            }
        }
    }

    /// One R x V-vector tile of C: `width` columns (the last vector may be partial: its
    /// lanes past `width` are computed from B's padding and not stored).
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    #[inline]
    unsafe fn tile<const R: usize, const V: usize>(
        k: usize,
        a: *const f32,
        s: Strides,
        b: *const f32,
        ldb: usize,
        c: *mut f32,
        ldc: usize,
        width: usize,
        (bias, relu): (*const f32, bool),
    ) {
        let mut acc = [[_mm256_setzero_ps(); V]; R];
        // SAFETY: the caller keeps p < k, rows < R and lanes < V * 8 inside the operands.
        unsafe {
            // One pointer per row of A and one running offset along k: each broadcast is
            // a base + index address, not an addition per row and step.
            let rows: [*const f32; R] = std::array::from_fn(|r| a.add(r * s.row));
            let mut brow = b;
            let mut at = 0;
            for _ in 0..k {
                let mut bv = [_mm256_setzero_ps(); V];
                for (v, bv) in bv.iter_mut().enumerate() {
                    *bv = _mm256_loadu_ps(brow.add(v * LANES));
                }
                for (acc, row) in acc.iter_mut().zip(&rows) {
                    let av = _mm256_broadcast_ss(&*row.add(at));
                    for v in 0..V {
                        acc[v] = _mm256_fmadd_ps(av, bv[v], acc[v]);
                    }
                }
                brow = brow.add(ldb);
                at += s.col;
            }
            let full = width / LANES;
            let rest = width % LANES;
            let mask = tail_mask(rest);
            for (r, acc) in acc.iter_mut().enumerate() {
                if !bias.is_null() {
                    let b = _mm256_set1_ps(*bias.add(r));
                    acc.iter_mut().for_each(|x| *x = _mm256_add_ps(*x, b));
                }
                if relu {
                    // maxps returns its second operand (+0) for NaN and for -0 vs +0.
                    acc.iter_mut().for_each(|x| *x = _mm256_max_ps(*x, _mm256_setzero_ps()));
                }
                let crow = c.add(r * ldc);
                for (v, acc) in acc.iter().enumerate() {
                    if v < full {
                        _mm256_storeu_ps(crow.add(v * LANES), *acc);
                    } else if v == full && rest > 0 {
                        _mm256_maskstore_ps(crow.add(v * LANES), mask, *acc);
                    }
                }
            }
        }
    }

    /// A mask of the first `lanes` lanes.
    #[target_feature(enable = "avx2")]
    fn tail_mask(lanes: usize) -> __m256i {
        let idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        _mm256_cmpgt_epi32(_mm256_set1_epi32(lanes as i32), idx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn val(i: usize) -> f32 {
        ((i * 2_654_435_761) % 1000) as f32 / 37.0 - 13.0
    }

    /// The vector kernel and the portable chain agree to the bit, for every edge shape,
    /// both ways of reading A, and C rows narrower than B's padding.
    #[test]
    fn vector_and_portable_paths_agree_bitwise() {
        for (m, n, k) in [(1, 1, 1), (6, 16, 5), (7, 17, 33), (13, 6, 32), (256, 32, 6), (1, 32, 128), (5, 9, 1)] {
            for transposed in [false, true] {
                let s = if transposed { Strides { row: 1, col: m } } else { Strides { row: k, col: 1 } };
                let a: Vec<f32> = (0..m * k).map(val).collect();
                let ldb = padded(n) + 8;
                let b: Vec<f32> = (0..k * ldb).map(|i| val(i + 3) * 1e-2).collect();
                let ldc = n + 3;
                let mut fast = vec![7.0f32; m * ldc];
                let mut slow = fast.clone();
                gemm((m, n, k), &a, s, &b, ldb, &mut fast, ldc);
                portable((m, n, k), &a, s, &b, ldb, &mut slow, ldc, Epilogue::default());
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&fast), bits(&slow), "{m}x{n}x{k} transposed {transposed}");
                // With a bias and ReLU on the way out: the same on both paths, and the
                // same as adding and clamping afterwards.
                let bias: Vec<f32> = (0..m).map(|i| val(i + 11) * 0.1).collect();
                let e = Epilogue { bias: Some(&bias), relu: true };
                let (mut fast_e, mut slow_e) = (vec![7.0f32; m * ldc], vec![7.0f32; m * ldc]);
                gemm_then((m, n, k), &a, s, &b, ldb, &mut fast_e, ldc, e);
                portable((m, n, k), &a, s, &b, ldb, &mut slow_e, ldc, e);
                assert_eq!(bits(&fast_e), bits(&slow_e));
                for i in 0..m {
                    for j in 0..n {
                        let x = slow[i * ldc + j] + bias[i];
                        assert_eq!(fast_e[i * ldc + j].to_bits(), if x > 0.0 { x } else { 0.0 }.to_bits());
                    }
                }
                // Entries past n of each row are left alone.
                assert!(fast.chunks(ldc).all(|r| r[n..].iter().all(|x| *x == 7.0)));
                // And the result is the product.
                for i in 0..m {
                    for j in 0..n {
                        let want: f64 =
                            (0..k).map(|p| f64::from(a[i * s.row + p * s.col]) * f64::from(b[p * ldb + j])).sum();
                        let got = f64::from(fast[i * ldc + j]);
                        assert!((got - want).abs() <= 1e-4 * (1.0 + want.abs()), "{got} vs {want}");
                    }
                }
            }
        }
    }
}
