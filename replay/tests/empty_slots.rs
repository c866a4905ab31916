//! Sampling never returns a slot that holds nothing, in partially filled
//! buffers whose sizes are not powers of two, even when a target reaches
//! the top of the tree through round-off.

mod common;

use common::tr;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use replay::{PrioritizedBuffer, SumTree, UniformBuffer};

#[test]
fn find_at_or_beyond_the_total_lands_on_a_stored_leaf() {
    // Leaves [1, 1, 1, empty]: a target equal to the total would walk into
    // the empty fourth leaf without the guard.
    let mut tree = SumTree::new(4);
    for i in 0..3 {
        tree.set(i, 1.0);
    }
    let total = tree.total();
    for t in [total, total * (1.0 + 1e-12), f64::INFINITY, 1e300] {
        assert_eq!(tree.find(t), 2, "target {t}");
    }
    assert_eq!(tree.find(f64::NAN), 0);
    assert_eq!(tree.find(-1.0), 0);
    assert_eq!(tree.find(0.0), 0);
}

#[test]
fn find_skips_leaves_lost_in_round_off() {
    // Leaf 1 is too small to change the total; leaves 2 and 3 are empty.
    let mut tree = SumTree::new(5);
    tree.set(0, 1.0);
    tree.set(1, 1e-20);
    assert_eq!(tree.total(), 1.0);
    let i = tree.find(1.0);
    assert!(i < 2 && tree.get(i) > 0.0, "leaf {i}");
}

#[test]
fn prioritized_never_samples_beyond_len() {
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let mut out = Vec::new();
    for cap in [1usize, 3, 5, 7, 100, 1000, 1023, 1025] {
        for fill in [1, cap / 2 + 1, cap.saturating_sub(1).max(1), cap] {
            let mut buf = PrioritizedBuffer::new(cap, 6, 0.6).unwrap();
            for i in 0..fill {
                let s = buf.push(tr(i).view());
                // Wild magnitudes, the last stored slot tiny, so the top of
                // the cumulative mass is where round-off bites.
                let p = if i + 1 == fill { 1e-12 } else { (rng.random_range(-8.0..8.0f64)).exp() };
                buf.update_priority(s, p);
            }
            for n in [1, 2, 32, 33] {
                for _ in 0..200 {
                    buf.sample(n, 0.4, &mut rng, &mut out);
                    assert_eq!(out.len(), n);
                    for s in &out {
                        assert!(s.slot < fill, "cap {cap} fill {fill}: slot {}", s.slot);
                        assert!(s.weight > 0.0 && s.weight <= 1.0, "weight {}", s.weight);
                    }
                }
            }
        }
    }
}

#[test]
fn uniform_never_samples_beyond_len() {
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    let mut out = Vec::new();
    let mut buf = UniformBuffer::new(1000, 6).unwrap();
    for i in 0..37 {
        buf.push(tr(i).view());
    }
    for _ in 0..1000 {
        buf.sample(32, &mut rng, &mut out);
        assert_eq!(out.len(), 32);
        assert!(out.iter().all(|&s| s < 37));
    }
    buf.sample(0, &mut rng, &mut out);
    assert!(out.is_empty());
}
