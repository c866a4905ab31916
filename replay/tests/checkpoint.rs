//! state() / from_state() round trips: same contents, same sampling sequence
//! for the same seed, and impossible states are refused.

mod common;

use common::tr;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use replay::{PrioritizedBuffer, PrioritizedState, ReplayError, RingState, UniformBuffer};

fn churned(cap: usize, pushes: usize) -> PrioritizedBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(51);
    let mut buf = PrioritizedBuffer::new(cap, 0.6).unwrap();
    for i in 0..pushes {
        let s = buf.push(tr(i));
        buf.update_priority(s, rng.random_range(0.01..3.0));
    }
    buf
}

/// Runs the same sample-update-push loop on a buffer and returns what it drew.
fn run(buf: &mut PrioritizedBuffer, seed: u64) -> Vec<(usize, f32)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    let mut drawn = Vec::new();
    for i in 0..200 {
        buf.sample(32, 0.5, &mut rng, &mut out);
        for s in &out {
            drawn.push((s.slot, s.weight));
            buf.update_priority(s.slot, 0.01 + (s.slot % 7) as f64 + i as f64 * 1e-3);
        }
        buf.push(tr(10_000 + i));
    }
    drawn
}

#[test]
fn prioritized_round_trip_samples_identically() {
    for (cap, pushes) in [(50, 30), (50, 50), (50, 137), (1000, 2500)] {
        let mut a = churned(cap, pushes);
        let s = a.state();
        assert_eq!(s.ring.data.len(), a.len());
        assert_eq!(s.priorities.len(), a.len());
        let mut b = PrioritizedBuffer::from_state(cap, 0.6, s.clone()).unwrap();
        assert_eq!(b.state(), s);
        assert_eq!(run(&mut a, 9), run(&mut b, 9));
        assert_eq!(a.state(), b.state());
    }
}

#[test]
fn uniform_round_trip_samples_identically() {
    let mut a = UniformBuffer::new(40).unwrap();
    for i in 0..93 {
        a.push(tr(i));
    }
    let s = a.state();
    assert_eq!(s.next, 93 % 40);
    let mut b = UniformBuffer::from_state(40, s.clone()).unwrap();
    assert_eq!(b.state(), s);
    let (mut ra, mut rb) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
    let (mut oa, mut ob) = (Vec::new(), Vec::new());
    for i in 0..50 {
        a.sample(32, &mut ra, &mut oa);
        b.sample(32, &mut rb, &mut ob);
        assert_eq!(oa, ob);
        assert_eq!(a.push(tr(i)), b.push(tr(i)));
    }
    assert_eq!(a.state(), b.state());
}

fn is_state_error<T>(r: Result<T, ReplayError>) -> bool {
    matches!(r, Err(ReplayError::InvalidState(_)))
}

#[test]
fn impossible_ring_states_are_refused() {
    let data: Vec<_> = (0..5).map(tr).collect();
    // More than fits.
    let s = RingState { data: data.clone(), next: 0 };
    assert!(is_state_error(UniformBuffer::from_state(4, s)));
    // Not full, but next is not len.
    let s = RingState { data: data.clone(), next: 2 };
    assert!(is_state_error(UniformBuffer::from_state(8, s)));
    // Full, next out of range.
    let s = RingState { data: data.clone(), next: 5 };
    assert!(is_state_error(UniformBuffer::from_state(5, s)));
    // Valid ones.
    assert!(UniformBuffer::from_state(5, RingState { data: data.clone(), next: 3 }).is_ok());
    assert!(UniformBuffer::from_state(9, RingState { data, next: 5 }).is_ok());
    assert!(UniformBuffer::from_state(9, RingState::default()).is_ok());
}

#[test]
fn impossible_priority_states_are_refused() {
    let good = churned(10, 14).state();
    assert!(PrioritizedBuffer::from_state(10, 0.6, good.clone()).is_ok());
    let bad = |f: &dyn Fn(&mut PrioritizedState)| {
        let mut s = good.clone();
        f(&mut s);
        is_state_error(PrioritizedBuffer::from_state(10, 0.6, s))
    };
    assert!(bad(&|s| {
        s.priorities.pop();
    }));
    assert!(bad(&|s| s.priorities[3] = 0.0));
    assert!(bad(&|s| s.priorities[3] = f64::NAN));
    assert!(bad(&|s| s.priorities[3] = s.max_priority * 2.0));
    assert!(bad(&|s| s.max_priority = f64::INFINITY));
    assert!(bad(&|s| s.ring.next = 11));
    assert!(matches!(PrioritizedBuffer::from_state(10, -1.0, good), Err(ReplayError::InvalidLambda(_))));
}
