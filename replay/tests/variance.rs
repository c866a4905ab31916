//! Eq. 14 running variance with var_0 = 0, its bias correction, and Eq. 13.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use replay::RunningVariance;

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs()
}

#[test]
fn hand_values() {
    let mut v = RunningVariance::new(0.1);
    assert_eq!((v.var, v.updates, v.corrected()), (0.0, 0, 0.0));
    v.update(1.0);
    assert!(close(v.var, 0.1, 1e-15));
    v.update(2.0);
    assert!(close(v.var, 0.9 * 0.1 + 0.1 * 4.0, 1e-15)); // 0.49
    v.update(-3.0);
    assert!(close(v.var, 0.9 * 0.49 + 0.1 * 9.0, 1e-15)); // 1.341
    assert_eq!(v.updates, 3);
    // 1 - 0.9^3 = 0.271
    assert!(close(v.corrected(), 1.341 / 0.271, 1e-12));
    // Eq. 13 with the corrected variance.
    let want = 2.5 / (1.341f64 / 0.271).sqrt();
    assert!(close(v.priority(2.5, 0.01), want, 1e-12));
}

#[test]
fn first_priority_is_exactly_one() {
    // A naive var_1 / (1 - (1 - tau)) is off by an ulp for most deltas.
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    for tau in [0.001, 0.01, 0.1, 0.3, 1.0] {
        for _ in 0..20_000 {
            let delta = rng.random_range(-14.0..14.0f64).exp();
            let mut v = RunningVariance::new(tau);
            v.update(delta);
            assert_eq!(v.priority(delta, 0.01), 1.0, "tau {tau} delta {delta}");
        }
    }
}

#[test]
fn bias_correction_matches_formula() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let tau = 0.001;
    let mut v = RunningVariance::new(tau);
    let mut raw = 0.0f64;
    for t in 1..=20_000u64 {
        let d = rng.random_range(-3.0..3.0);
        v.update(d);
        raw = (1.0 - tau) * raw + tau * d * d;
        if t % 333 == 0 || t < 10 {
            let want = raw / (1.0 - (1.0 - tau).powf(t as f64));
            assert!(close(v.corrected(), want, 1e-10), "t {t}");
            let p = v.priority(0.7, 1e-9);
            assert!(close(p, 0.7 / want.sqrt(), 1e-10), "t {t}");
        }
    }
}

#[test]
fn constant_errors_are_unbiased_from_the_start() {
    // Raw var_t = d^2 (1 - (1 - tau)^t) starts near 0; corrected is d^2.
    let mut v = RunningVariance::new(0.001);
    for t in 1..=5000u64 {
        v.update(-4.0);
        assert!(close(v.corrected(), 16.0, 1e-9), "t {t}: {}", v.corrected());
        assert!(close(v.priority(4.0, 0.01), 1.0, 1e-9));
    }
    assert!(v.var < 16.0 * 0.995);
}

#[test]
fn tau_one_tracks_the_last_error() {
    let mut v = RunningVariance::new(1.0);
    for d in [3.0, -0.5, 8.0] {
        v.update(d);
        assert_eq!(v.corrected(), d * d);
    }
}

#[test]
fn eps_floor() {
    let mut v = RunningVariance::new(0.001);
    let eps = 0.01;
    // No variance yet, or non-positive delta: eps (Eq. 13's max).
    assert_eq!(v.priority(1.0, eps), eps);
    v.update(0.0);
    assert_eq!(v.priority(1.0, eps), eps);
    v.update(10.0);
    assert_eq!(v.priority(-5.0, eps), eps);
    assert_eq!(v.priority(0.0, eps), eps);
    // Tiny positive delta against a large variance.
    assert_eq!(v.priority(1e-6, eps), eps);
    assert!(v.priority(20.0, eps) > eps);
}

#[test]
#[should_panic(expected = "tau")]
fn bad_tau_panics() {
    RunningVariance::new(0.0);
}

#[test]
#[should_panic(expected = "eps")]
fn bad_eps_panics() {
    RunningVariance::new(0.1).priority(1.0, 0.0);
}

#[test]
#[should_panic(expected = "TD error must be finite")]
fn nan_delta_panics() {
    RunningVariance::new(0.1).update(f64::NAN);
}

#[test]
fn raw_priority_reads_eq_13_without_bias_correction() {
    let mut v = RunningVariance::new(0.001);
    assert_eq!(v.raw_priority(1.0, 0.01), 0.01);
    v.update(2.0);
    // var_1 = tau delta^2, so the first raw priority is 1 / sqrt(tau), the corrected one 1.
    assert!(close(v.raw_priority(2.0, 0.01), 1.0 / 0.001f64.sqrt(), 1e-12));
    assert!(close(v.priority(2.0, 0.01), 1.0, 1e-12));
    assert_eq!(v.raw_priority(-2.0, 0.01), 0.01);
    // Long after 1 / tau updates the two readings agree.
    for _ in 0..20_000 {
        v.update(2.0);
    }
    assert!(close(v.raw_priority(2.0, 0.01), v.priority(2.0, 0.01), 1e-6));
}
