//! Adam against values computed outside this crate: numpy float32 running PyTorch's
//! formula (`m + 0.1 (g - m)`, `0.999 v + 0.001 g g`, `p - (lr/bc1) m / (sqrt(v)/sqrt(bc2) + eps)`).

use nn::Adam;

#[test]
fn one_and_two_steps_match_numpy_float32() {
    let mut p = vec![1.0f32, -2.0, 0.5];
    let mut adam = Adam::new(3);
    adam.step(&mut p, &[0.5, -1e-3, 0.0], 0.1);
    assert_eq!(adam.t, 1);
    // The first step moves each parameter by about lr against the gradient's sign; eps
    // shows in the second (sqrt(v) is only 1e-3 there).
    assert_eq!(p, [0.900_000_04, -1.900_001, 0.5]);
    assert_eq!(adam.m, [0.05, -0.000_100_000_005, 0.0]);

    adam.step(&mut p, &[-0.25, 2.0, 0.0], 0.01);
    assert_eq!(adam.t, 2);
    assert_eq!(p, [0.897_336_66, -1.907_439_1, 0.5]);
    assert_eq!(adam.m, [0.02, 0.19990999, 0.0]);
}

/// The same two steps by hand in f64, written out term by term.
#[test]
fn two_steps_match_the_formula_in_f64() {
    let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
    let (g1, g2, lr1, lr2) = (0.5f64, -0.25f64, 0.1f64, 0.01f64);
    let m1 = (1.0 - b1) * g1;
    let v1 = (1.0 - b2) * g1 * g1;
    let p1 = 1.0 - lr1 / (1.0 - b1) * m1 / (v1.sqrt() / (1.0 - b2).sqrt() + eps);
    let m2 = b1 * m1 + (1.0 - b1) * g2;
    let v2 = b2 * v1 + (1.0 - b2) * g2 * g2;
    let p2 = p1 - lr2 / (1.0 - b1 * b1) * m2 / (v2.sqrt() / (1.0 - b2 * b2).sqrt() + eps);

    let mut p = [1.0f32];
    let mut adam = Adam::new(1);
    adam.step(&mut p, &[g1 as f32], lr1);
    assert!((f64::from(p[0]) - p1).abs() < 1e-7, "{} vs {p1}", p[0]);
    adam.step(&mut p, &[g2 as f32], lr2);
    assert!((f64::from(p[0]) - p2).abs() < 1e-7, "{} vs {p2}", p[0]);
    assert!((p2 - 0.897_336_6).abs() < 1e-6);
}

#[test]
fn defaults_are_specs() {
    let a = Adam::new(4);
    assert_eq!((a.beta1, a.beta2, a.eps, a.t), (0.9, 0.999, 1e-8, 0));
    assert_eq!((a.m.len(), a.v.len()), (4, 4));
    assert!(a.m.iter().chain(&a.v).all(|&x| x == 0.0));
}

/// A parameter whose gradient goes to zero keeps decaying m and v; they are flushed to
/// zero instead of lingering among the (slow) subnormals, and the parameter settles.
#[test]
fn decayed_moments_flush_to_zero_not_subnormal() {
    let mut p = [0.3f32];
    let mut adam = Adam::new(1);
    adam.step(&mut p, &[1.0], 1e-3);
    let mut seen_zero_v = false;
    // v shrinks by 0.999 a step: ~80,000 steps from 1e-3 down to f32::MIN_POSITIVE.
    for _ in 0..100_000 {
        adam.step(&mut p, &[0.0], 1e-3);
        assert!(!adam.m[0].is_subnormal() && !adam.v[0].is_subnormal());
        seen_zero_v |= adam.v[0] == 0.0;
    }
    assert!(seen_zero_v, "v = {} never reached 0", adam.v[0]);
    assert_eq!(adam.m[0], 0.0);
    assert!(p[0].is_finite() && p[0] < 0.3);
}

#[test]
#[should_panic(expected = "Adam: grads length")]
fn wrong_length_panics() {
    Adam::new(2).step(&mut [0.0, 0.0], &[1.0], 0.1);
}
