//! Capacity, ring order, eviction of the oldest, and max-priority insertion
//! (Algorithm 3, lines 1 to 4).

mod common;

use common::tr;
use replay::{PrioritizedBuffer, UniformBuffer};

#[test]
fn uniform_ring_order_and_eviction() {
    let mut buf = UniformBuffer::new(5, 6).unwrap();
    assert!(buf.is_empty());
    assert_eq!(buf.capacity(), 5);
    for i in 0..5 {
        assert_eq!(buf.push(tr(i).view()), i);
        assert_eq!(buf.len(), i + 1);
    }
    // Full: pushes 5..12 overwrite slots 0, 1, 2, 3, 4, 0, 1 in turn.
    for i in 5..12 {
        assert_eq!(buf.push(tr(i).view()), i % 5);
        assert_eq!(buf.len(), 5);
    }
    let held: Vec<f32> = (0..5).map(|s| buf.get(s).reward).collect();
    assert_eq!(held, vec![10.0, 11.0, 7.0, 8.0, 9.0]);
    assert_eq!(buf.get(1), tr(11).view());
}

#[test]
fn capacity_one() {
    let mut buf = PrioritizedBuffer::new(1, 6, 0.6).unwrap();
    for i in 0..4 {
        assert_eq!(buf.push(tr(i).view()), 0);
        assert_eq!(buf.len(), 1);
        assert_eq!(buf.get(0), tr(i).view());
        buf.update_priority(0, 0.5 + i as f64);
    }
}

#[test]
fn prioritized_eviction_resets_priority_to_max() {
    let mut buf = PrioritizedBuffer::new(4, 6, 0.6).unwrap();
    for i in 0..4 {
        let slot = buf.push(tr(i).view());
        assert_eq!(slot, i);
        buf.update_priority(slot, 0.1 * (i + 1) as f64);
    }
    buf.update_priority(2, 9.0);
    buf.update_priority(2, 0.2);
    // The oldest (slot 0, p = 0.1) goes; the newcomer gets the max seen, 9.
    assert_eq!(buf.push(tr(100).view()), 0);
    assert_eq!(buf.len(), 4);
    assert_eq!(buf.get(0), tr(100).view());
    assert_eq!(buf.priority(0), 9.0);
    // The others keep theirs, and P follows.
    assert_eq!(buf.priority(1), 0.2);
    assert_eq!(buf.priority(2), 0.2);
    assert_eq!(buf.priority(3), 0.4);
    let mass = |p: f64| p.powf(0.6);
    let total = mass(9.0) + 2.0 * mass(0.2) + mass(0.4);
    assert!((buf.probability(0) - mass(9.0) / total).abs() < 1e-12);
    assert_eq!(buf.push(tr(101).view()), 1);
    assert_eq!(buf.priority(1), 9.0);
}

#[test]
fn max_priority_is_the_largest_seen_so_far() {
    let mut buf = PrioritizedBuffer::new(10, 6, 0.6).unwrap();
    // 1.0 before any priority was set.
    assert_eq!(buf.max_priority(), 1.0);
    let s = buf.push(tr(0).view());
    assert_eq!(buf.priority(s), 1.0);
    buf.update_priority(s, 5.0);
    assert_eq!(buf.max_priority(), 5.0);
    let t = buf.push(tr(1).view());
    assert_eq!(buf.priority(t), 5.0);
    // Lowering every stored priority keeps the max: it is "seen so far".
    buf.update_priority(s, 0.3);
    buf.update_priority(t, 0.2);
    assert_eq!(buf.max_priority(), 5.0);
    let u = buf.push(tr(2).view());
    assert_eq!(buf.priority(u), 5.0);
    buf.update_priority(u, 7.5);
    assert_eq!(buf.push(tr(3).view()), 3);
    assert_eq!(buf.priority(3), 7.5);
}

#[test]
fn priorities_below_one_keep_the_initial_max() {
    // Schaul et al.: the max starts at 1 and only grows.
    let mut buf = PrioritizedBuffer::new(3, 6, 0.6).unwrap();
    let s = buf.push(tr(0).view());
    buf.update_priority(s, 0.5);
    assert_eq!(buf.max_priority(), 1.0);
    let t = buf.push(tr(1).view());
    assert_eq!(buf.priority(t), 1.0);
}

#[test]
fn max_priority_survives_eviction_of_its_slot() {
    let mut buf = PrioritizedBuffer::new(2, 6, 1.0).unwrap();
    let s = buf.push(tr(0).view());
    buf.update_priority(s, 42.0);
    buf.update_priority(s, 0.01);
    buf.push(tr(1).view());
    buf.push(tr(2).view()); // evicts slot 0
    assert_eq!(buf.max_priority(), 42.0);
    assert_eq!(buf.priority(0), 42.0);
}
