//! state() / from_state() round trips: same contents, same sampling sequence
//! for the same seed, and impossible states are refused.

mod common;

use common::{rows, tr};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use replay::{PrioritizedBuffer, PrioritizedState, ReplayError, RingState, Transition, UniformBuffer};

fn churned(cap: usize, pushes: usize) -> PrioritizedBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(51);
    let mut buf = PrioritizedBuffer::new(cap, 6, 0.6).unwrap();
    for i in 0..pushes {
        let s = buf.push(tr(i).view());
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
        buf.push(tr(10_000 + i).view());
    }
    drawn
}

#[test]
fn prioritized_round_trip_samples_identically() {
    for (cap, pushes) in [(50, 30), (50, 50), (50, 137), (1000, 2500)] {
        let mut a = churned(cap, pushes);
        let s = a.state();
        assert_eq!(s.ring.len(), a.len());
        assert_eq!(s.priorities.len(), a.len());
        let mut b = PrioritizedBuffer::from_state(cap, 0.6, s.clone()).unwrap();
        assert_eq!(b.state(), s);
        assert_eq!(run(&mut a, 9), run(&mut b, 9));
        assert_eq!(a.state(), b.state());
    }
}

#[test]
fn uniform_round_trip_samples_identically() {
    let mut a = UniformBuffer::new(40, 6).unwrap();
    for i in 0..93 {
        a.push(tr(i).view());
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
        assert_eq!(a.push(tr(i).view()), b.push(tr(i).view()));
    }
    assert_eq!(a.state(), b.state());
}

fn is_state_error<T>(r: Result<T, ReplayError>) -> bool {
    matches!(r, Err(ReplayError::InvalidState(_)))
}

#[test]
fn impossible_ring_states_are_refused() {
    let data = rows(0..5);
    let state = |rows: &[f32], next| RingState { width: 6, rows: rows.to_vec(), next };
    // More than fits.
    assert!(is_state_error(UniformBuffer::from_state(4, state(&data, 0))));
    // Not full, but next is not len.
    assert!(is_state_error(UniformBuffer::from_state(8, state(&data, 2))));
    // Full, next out of range.
    assert!(is_state_error(UniformBuffer::from_state(5, state(&data, 5))));
    // Not a whole number of rows.
    assert!(is_state_error(UniformBuffer::from_state(9, state(&data[..data.len() - 1], 4))));
    // Rows of width 6 read as width 5 are no whole number of rows either (70 / 12).
    let s = RingState { width: 5, ..state(&data, 5) };
    assert!(is_state_error(UniformBuffer::from_state(9, s)));
    assert!(matches!(
        UniformBuffer::from_state(9, RingState { width: 0, ..state(&data, 5) }),
        Err(ReplayError::InvalidWidth(0))
    ));
    // Valid ones.
    assert!(UniformBuffer::from_state(5, state(&data, 3)).is_ok());
    assert!(UniformBuffer::from_state(9, state(&data, 5)).is_ok());
    assert!(UniformBuffer::from_state(9, RingState::empty(6)).is_ok());
}

/// Rows of any width: stored as (z, action, reward, z'), read back as pushed, and a
/// buffer restored from its state has the state's width.
#[test]
fn wide_rows_round_trip() {
    let width = 26;
    let row = |i: usize| -> (Vec<f32>, Vec<f32>) {
        ((0..width).map(|k| (i * 100 + k) as f32).collect(), (0..width).map(|k| -((i * 100 + k) as f32)).collect())
    };
    let mut a = PrioritizedBuffer::new(7, width, 0.6).unwrap();
    for i in 0..10 {
        let (z, z_next) = row(i);
        a.push(Transition { z: &z, action: 0.01 * i as f32, reward: i as f32, z_next: &z_next });
    }
    assert_eq!(a.width(), width);
    let s = a.state();
    assert_eq!((s.ring.width, s.ring.len(), s.ring.rows.len()), (width, 7, 7 * Transition::row_len(width)));
    let b = PrioritizedBuffer::from_state(7, 0.6, s.clone()).unwrap();
    assert_eq!(b.width(), width);
    for slot in 0..7 {
        // Pushes 7, 8, 9 overwrote slots 0, 1, 2.
        let i = if slot < 3 { slot + 7 } else { slot };
        let (z, z_next) = row(i);
        let want = Transition { z: &z, action: 0.01 * i as f32, reward: i as f32, z_next: &z_next };
        assert_eq!(a.get(slot), want);
        assert_eq!(b.get(slot), want);
        assert_eq!(s.ring.get(slot), want);
    }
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
