//! Eq. 12: w_i = (N P(i))^-eta / (N P_min)^-eta with P_min over the whole buffer.

mod common;

use common::{eq10, tr};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use replay::PrioritizedBuffer;

fn buffer(priorities: &[f64], lambda: f64) -> PrioritizedBuffer {
    let mut buf = PrioritizedBuffer::new(priorities.len() + 3, 6, lambda).unwrap();
    for (i, &p) in priorities.iter().enumerate() {
        let slot = buf.push(tr(i).view());
        buf.update_priority(slot, p);
    }
    buf
}

/// Eq. 12 by hand, with N = number stored.
fn eq12(priorities: &[f64], lambda: f64, eta: f64, slot: usize) -> f64 {
    let probs = eq10(priorities, lambda);
    let n = priorities.len() as f64;
    let p_min = probs.iter().cloned().fold(f64::INFINITY, f64::min);
    (n * probs[slot]).powf(-eta) / (n * p_min).powf(-eta)
}

#[test]
fn weights_match_eq12_by_hand() {
    let p: Vec<f64> = (0..17).map(|i| 0.3 + (i * 5 % 17) as f64).collect();
    let lambda = 0.6;
    let buf = buffer(&p, lambda);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut out = Vec::new();
    for eta in [0.4, 0.7, 1.0] {
        for _ in 0..50 {
            buf.sample(32, eta, &mut rng, &mut out);
            for s in &out {
                let want = eq12(&p, lambda, eta, s.slot);
                let got = s.weight as f64;
                assert!((got - want).abs() <= 1e-6 * want, "slot {} eta {eta}: {got} vs {want}", s.slot);
            }
        }
    }
}

#[test]
fn normaliser_is_the_whole_buffer_minimum_not_the_batch() {
    // Slot 0 is almost never drawn (P ~ 1e-5); the batch max must stay < 1.
    let mut p = vec![1.0; 40];
    p[0] = 1e-7;
    p[1] = 4.0;
    let lambda = 0.6;
    let buf = buffer(&p, lambda);
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut out = Vec::new();
    buf.sample(32, 1.0, &mut rng, &mut out);
    assert!(out.iter().all(|s| s.slot != 0), "test needs slot 0 unsampled");
    let max = out.iter().map(|s| s.weight).fold(0.0f32, f32::max);
    let want = eq12(&p, lambda, 1.0, 2) as f32; // any slot with p = 1
    assert!(max < 0.01, "batch max weight {max}: normalised by the batch?");
    assert!((max - want).abs() <= 1e-6 * want, "{max} vs {want}");
}

#[test]
fn min_probability_slot_has_weight_one() {
    let p = [2.0, 0.5, 3.0, 1.0, 7.0];
    let buf = buffer(&p, 0.6);
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mut out = Vec::new();
    let mut seen_min = false;
    for _ in 0..200 {
        buf.sample(8, 0.5, &mut rng, &mut out);
        for s in &out {
            assert!(s.weight > 0.0 && s.weight <= 1.0, "weight {}", s.weight);
            if s.slot == 1 {
                assert_eq!(s.weight, 1.0);
                seen_min = true;
            } else {
                assert!(s.weight < 1.0);
            }
        }
    }
    assert!(seen_min);
}

#[test]
fn eta_zero_gives_all_ones() {
    let p = [2.0, 0.01, 3.0, 1.0, 70.0, 0.2];
    let buf = buffer(&p, 0.6);
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let mut out = Vec::new();
    for _ in 0..100 {
        buf.sample(32, 0.0, &mut rng, &mut out);
        assert!(out.iter().all(|s| s.weight == 1.0));
    }
}

#[test]
fn equal_priorities_give_all_ones() {
    let buf = buffer(&[3.0; 9], 0.6);
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let mut out = Vec::new();
    buf.sample(32, 1.0, &mut rng, &mut out);
    assert!(out.iter().all(|s| s.weight == 1.0));
}
