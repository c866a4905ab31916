//! Sine and cosine in plain f64 arithmetic, written so that the compiler can
//! vectorise them across UAVs and so that results are the same bits on every
//! machine (the platform libm is neither: glibc picks code paths by CPU).
//!
//! Cody-Waite reduction by pi/2 with a three-part constant, then Taylor series on
//! [-pi/4, pi/4]: sin to x^15 and cos to x^16, whose truncation errors
//! (x^17/17! and x^18/18! at pi/4) are below 5e-17. Accurate to a few ulp for
//! |x| up to about 1e5, far beyond the headings and rolls the model meets.

/// 1.5 * 2^52: adding and subtracting it rounds an f64 of magnitude < 2^51 to an integer.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;
/// pi/2 split into a head of 31 significant bits (so k * head is exact for |k| < 2^22),
/// a middle part of 28 bits, and a tail: 1.5707963267341256, 6.0771005063039660e-11,
/// 2.0222662487959507e-21 (their sum is pi/2 to 1e-37).
const PIO2_HI: f64 = f64::from_bits(0x3ff9_21fb_5440_0000);
const PIO2_MID: f64 = f64::from_bits(0x3dd0_b461_1a60_0000);
const PIO2_LO: f64 = f64::from_bits(0x3ba3_198a_2e03_7073);

// Taylor coefficients (-1)^n / (2n+1)! and (-1)^n / (2n)!.
const S3: f64 = -1.0 / 6.0;
const S5: f64 = 1.0 / 120.0;
const S7: f64 = -1.0 / 5040.0;
const S9: f64 = 1.0 / 362_880.0;
const S11: f64 = -1.0 / 39_916_800.0;
const S13: f64 = 1.0 / 6_227_020_800.0;
const S15: f64 = -1.0 / 1_307_674_368_000.0;
const C4: f64 = 1.0 / 24.0;
const C6: f64 = -1.0 / 720.0;
const C8: f64 = 1.0 / 40_320.0;
const C10: f64 = -1.0 / 3_628_800.0;
const C12: f64 = 1.0 / 479_001_600.0;
const C14: f64 = -1.0 / 87_178_291_200.0;
const C16: f64 = 1.0 / 20_922_789_888_000.0;

/// Returns (sin x, cos x).
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    // k = round(x / (pi/2)); the low bits of `shifted` hold k as an integer.
    let shifted = x * std::f64::consts::FRAC_2_PI + ROUND_MAGIC;
    let k = shifted - ROUND_MAGIC;
    let q = shifted.to_bits();
    let r = ((x - k * PIO2_HI) - k * PIO2_MID) - k * PIO2_LO;

    let z = r * r;
    let sin_r = r + r * z * (S3 + z * (S5 + z * (S7 + z * (S9 + z * (S11 + z * (S13 + z * S15))))));
    let cos_r = 1.0 - 0.5 * z + z * z * (C4 + z * (C6 + z * (C8 + z * (C10 + z * (C12 + z * (C14 + z * C16))))));

    // Quadrant q mod 4: (sin, cos) = (s, c), (c, -s), (-s, -c), (-c, s).
    let swap = 0u64.wrapping_sub(q & 1); // all ones in odd quadrants
    let (sb, cb) = (sin_r.to_bits(), cos_r.to_bits());
    let sin_bits = (cb & swap) | (sb & !swap);
    let cos_bits = (sb & swap) | (cb & !swap);
    let sin_sign = (q & 2) << 62;
    let cos_sign = (q.wrapping_add(1) & 2) << 62;
    (f64::from_bits(sin_bits ^ sin_sign), f64::from_bits(cos_bits ^ cos_sign))
}

/// tan x as sin x / cos x.
#[inline(always)]
pub fn tan(x: f64) -> f64 {
    let (s, c) = sin_cos(x);
    s / c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_std_closely() {
        let mut worst = 0.0f64;
        let n = 200_000;
        for i in 0..=n {
            let x = -20.0 + 40.0 * i as f64 / n as f64;
            let (s, c) = sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        assert!(worst < 4e-16, "worst abs error {worst:e}");
    }

    #[test]
    fn tan_matches_std_over_roll_range() {
        for i in -1000..=1000 {
            let x = i as f64 * 1.2e-3; // +-69 degrees
            let t = tan(x);
            assert!((t - x.tan()).abs() <= 4e-16 * (1.0 + x.tan().abs()), "x {x}");
        }
    }

    #[test]
    fn quadrant_boundaries_and_signs() {
        use std::f64::consts::{FRAC_PI_2, PI};
        for &x in &[0.0, FRAC_PI_2, PI, -FRAC_PI_2, -PI, 3.0 * FRAC_PI_2, 1e-300, -1e-300] {
            let (s, c) = sin_cos(x);
            assert!((s - x.sin()).abs() < 1e-15 && (c - x.cos()).abs() < 1e-15, "x {x}: {s} {c}");
        }
    }
}
