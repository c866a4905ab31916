//! Eq. 10: sampling frequencies follow p^lambda, checked by chi-square
//! goodness of fit, and the check has the power to reject uniform sampling.

mod common;

use common::{CHI2_999_DF29, chi_square, eq10, tr, varied_priorities};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use replay::{PrioritizedBuffer, Sampled, UniformBuffer};

const DRAWS: usize = 200_000;
const LAMBDA: f64 = 0.6;

fn buffer(priorities: &[f64], lambda: f64) -> PrioritizedBuffer {
    let mut buf = PrioritizedBuffer::new(priorities.len(), 6, lambda).unwrap();
    for (i, &p) in priorities.iter().enumerate() {
        let slot = buf.push(tr(i).view());
        buf.update_priority(slot, p);
    }
    buf
}

/// Slot counts over DRAWS draws taken `batch` at a time.
fn counts(buf: &PrioritizedBuffer, batch: usize, seed: u64) -> Vec<u64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out: Vec<Sampled> = Vec::new();
    let mut counts = vec![0u64; buf.len()];
    for _ in 0..DRAWS / batch {
        buf.sample(batch, 0.4, &mut rng, &mut out);
        assert_eq!(out.len(), batch);
        for s in &out {
            counts[s.slot] += 1;
        }
    }
    counts
}

fn expected(probabilities: &[f64], draws: usize) -> Vec<f64> {
    probabilities.iter().map(|p| p * draws as f64).collect()
}

#[test]
fn probability_matches_eq10() {
    let p = varied_priorities();
    let buf = buffer(&p, LAMBDA);
    for (slot, want) in eq10(&p, LAMBDA).iter().enumerate() {
        let got = buf.probability(slot);
        assert!((got - want).abs() <= 1e-12 * want, "slot {slot}: {got} vs {want}");
    }
}

#[test]
fn single_draws_follow_p_to_the_lambda() {
    let p = varied_priorities();
    let buf = buffer(&p, LAMBDA);
    let c = counts(&buf, 1, 1);
    let stat = chi_square(&c, &expected(&eq10(&p, LAMBDA), DRAWS));
    assert!(stat < CHI2_999_DF29, "chi-square {stat} >= {CHI2_999_DF29}");
}

#[test]
fn stratified_batches_follow_p_to_the_lambda() {
    // Stratification only lowers the variance of the counts, so the
    // multinomial threshold is conservative here.
    let p = varied_priorities();
    let buf = buffer(&p, LAMBDA);
    for batch in [32, 7] {
        let c = counts(&buf, batch, 2);
        let draws = DRAWS / batch * batch;
        let stat = chi_square(&c, &expected(&eq10(&p, LAMBDA), draws));
        assert!(stat < CHI2_999_DF29, "batch {batch}: chi-square {stat}");
    }
}

#[test]
fn lambda_one_and_zero() {
    let p = varied_priorities();
    // lambda = 1: fully proportional to p.
    let c = counts(&buffer(&p, 1.0), 32, 3);
    let stat = chi_square(&c, &expected(&eq10(&p, 1.0), DRAWS / 32 * 32));
    assert!(stat < CHI2_999_DF29, "lambda 1: chi-square {stat}");
    // lambda = 0: every p^0 = 1, so sampling is uniform.
    let c = counts(&buffer(&p, 0.0), 32, 4);
    let uniform = vec![(DRAWS / 32 * 32) as f64 / p.len() as f64; p.len()];
    let stat = chi_square(&c, &uniform);
    assert!(stat < CHI2_999_DF29, "lambda 0: chi-square {stat}");
}

#[test]
fn test_rejects_uniform_sampling() {
    let p = varied_priorities();
    let n = p.len();
    // Prioritised counts are far from uniform ...
    let c = counts(&buffer(&p, LAMBDA), 32, 5);
    let draws = DRAWS / 32 * 32;
    let stat = chi_square(&c, &vec![draws as f64 / n as f64; n]);
    assert!(stat > 100.0 * CHI2_999_DF29, "prioritised vs uniform: {stat}");

    // ... and uniform counts fail the Eq. 10 test the buffer passes above.
    let mut uni = UniformBuffer::new(n, 6).unwrap();
    for i in 0..n {
        uni.push(tr(i).view());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut out = Vec::new();
    let mut c = vec![0u64; n];
    for _ in 0..DRAWS / 32 {
        uni.sample(32, &mut rng, &mut out);
        for &s in &out {
            c[s] += 1;
        }
    }
    let stat = chi_square(&c, &expected(&eq10(&p, LAMBDA), draws));
    assert!(stat > 100.0 * CHI2_999_DF29, "uniform vs Eq. 10: {stat}");
    // The uniform buffer itself is uniform.
    let stat = chi_square(&c, &vec![draws as f64 / n as f64; n]);
    assert!(stat < CHI2_999_DF29, "uniform buffer: chi-square {stat}");
}

#[test]
fn frequencies_follow_updates_after_wrap() {
    // Priorities set through eviction and re-update, not a fresh fill: the
    // trees must track the live contents.
    let p = varied_priorities();
    let n = p.len();
    let mut buf = PrioritizedBuffer::new(n, 6, LAMBDA).unwrap();
    for i in 0..3 * n + 11 {
        let slot = buf.push(tr(i).view());
        buf.update_priority(slot, 100.0 / (1 + i % 13) as f64);
    }
    for (slot, &q) in p.iter().enumerate() {
        buf.update_priority(slot, q);
    }
    let c = counts(&buf, 32, 7);
    let stat = chi_square(&c, &expected(&eq10(&p, LAMBDA), DRAWS / 32 * 32));
    assert!(stat < CHI2_999_DF29, "chi-square {stat}");
}
