//! The sum tree stays the sum of its leaves and the min tree their minimum
//! after many random updates; prefix search agrees with naive prefix sums.

mod common;

use common::tr;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use replay::{MinTree, PrioritizedBuffer, SumTree};

fn log_uniform(rng: &mut impl Rng, lo: f64, hi: f64) -> f64 {
    (rng.random_range(lo.ln()..hi.ln())).exp()
}

#[test]
fn sum_tree_total_is_sum_of_leaves() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    for cap in [1, 2, 3, 777, 1024, 1025] {
        let mut tree = SumTree::new(cap);
        let mut leaves = vec![0.0f64; cap];
        for step in 0..50_000 {
            let i = rng.random_range(0..cap);
            let v = log_uniform(&mut rng, 1e-6, 1e6);
            tree.set(i, v);
            leaves[i] = v;
            if step % 997 == 0 {
                let naive: f64 = leaves.iter().sum();
                let rel = (tree.total() - naive).abs() / naive;
                assert!(rel <= 1e-9, "cap {cap} step {step}: rel error {rel}");
            }
        }
        for (i, &v) in leaves.iter().enumerate() {
            assert_eq!(tree.get(i), v);
        }
        let naive: f64 = leaves.iter().sum();
        assert!((tree.total() - naive).abs() <= 1e-9 * naive);
    }
}

#[test]
fn min_tree_is_min_of_stored_leaves() {
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let cap = 300;
    let mut tree = MinTree::new(cap);
    assert_eq!(tree.min(), f64::INFINITY);
    let mut leaves = vec![f64::INFINITY; cap];
    for _ in 0..20_000 {
        let i = rng.random_range(0..cap);
        // Often raise the current minimum, so the tree must find the next one.
        let v = if rng.random_bool(0.3) { leaves[i] * 10.0 } else { log_uniform(&mut rng, 1e-3, 1e3) };
        let v = if v.is_finite() { v } else { 1.0 };
        tree.set(i, v);
        leaves[i] = v;
        let naive = leaves.iter().cloned().fold(f64::INFINITY, f64::min);
        assert_eq!(tree.min(), naive);
    }
}

#[test]
fn find_agrees_with_naive_prefix_sums() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let cap = 100;
    let mut tree = SumTree::new(cap);
    let leaves: Vec<f64> = (0..cap).map(|_| rng.random_range(0.1..10.0)).collect();
    for (i, &v) in leaves.iter().enumerate() {
        tree.set(i, v);
    }
    let prefix: Vec<f64> = leaves
        .iter()
        .scan(0.0, |acc, v| {
            *acc += v;
            Some(*acc)
        })
        .collect();
    for _ in 0..10_000 {
        let t = rng.random_range(0.0..tree.total());
        let i = tree.find(t);
        let lo = if i == 0 { 0.0 } else { prefix[i - 1] };
        let tol = 1e-9 * tree.total();
        assert!(lo - tol <= t && t < prefix[i] + tol, "t {t} in leaf {i} [{lo}, {})", prefix[i]);
    }
}

#[test]
fn buffer_probabilities_sum_to_one_after_churn() {
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    let mut buf = PrioritizedBuffer::new(513, 6, 0.6).unwrap();
    for i in 0..2000 {
        buf.push(tr(i).view());
        for _ in 0..3 {
            let s = rng.random_range(0..buf.len());
            buf.update_priority(s, log_uniform(&mut rng, 1e-4, 1e4));
        }
    }
    let total: f64 = (0..buf.len()).map(|s| buf.probability(s)).sum();
    assert!((total - 1.0).abs() < 1e-9, "sum of P = {total}");
}
