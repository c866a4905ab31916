//! Angle conventions of SPEC.md: radians inside, every stored angle in [-pi, pi).

use std::f64::consts::{PI, TAU};

/// Wraps an angle to [-pi, pi).
#[inline]
pub fn wrap(a: f64) -> f64 {
    let r = a - TAU * ((a + PI) / TAU).floor();
    // Rounding can land exactly on +pi (or a hair above); the interval is half-open.
    if r >= PI {
        r - TAU
    } else if r < -PI {
        r + TAU
    } else {
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_half_open_interval() {
        for &(a, want) in &[
            (0.0, 0.0),
            (PI, -PI),
            (-PI, -PI),
            (3.0 * PI / 2.0, -PI / 2.0),
            (-3.0 * PI / 2.0, PI / 2.0),
            (7.0 * TAU + 0.25, 0.25),
        ] {
            let w = wrap(a);
            assert!((w - want).abs() < 1e-12, "wrap({a}) = {w}, want {want}");
        }
        for i in -2000..2000 {
            let w = wrap(i as f64 * 0.0137 - 1e-13);
            assert!((-PI..PI).contains(&w), "{w}");
        }
        assert!(wrap(-PI - 1e-17) >= -PI && wrap(-PI - 1e-17) < PI);
        assert!(wrap(PI - 1e-16) < PI);
    }
}
