//! Bad parameters are errors whose messages name the parameter; misuse at
//! run time panics with a clear message.

mod common;

use common::tr;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use replay::{PrioritizedBuffer, ReplayError, Transition, UniformBuffer};

#[test]
fn zero_capacity() {
    let e = UniformBuffer::new(0, 6).unwrap_err();
    assert!(matches!(e, ReplayError::InvalidCapacity(0)));
    assert!(e.to_string().contains("capacity must be at least 1"), "{e}");
    let e = PrioritizedBuffer::new(0, 6, 0.6).unwrap_err();
    assert!(matches!(e, ReplayError::InvalidCapacity(0)));
}

#[test]
fn zero_width() {
    let e = UniformBuffer::new(10, 0).unwrap_err();
    assert!(matches!(e, ReplayError::InvalidWidth(0)));
    assert!(e.to_string().contains("width must be at least 1"), "{e}");
    assert!(matches!(PrioritizedBuffer::new(10, 0, 0.6), Err(ReplayError::InvalidWidth(0))));
}

#[test]
fn bad_lambda() {
    for lambda in [-0.1, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let e = PrioritizedBuffer::new(10, 6, lambda).unwrap_err();
        assert!(matches!(e, ReplayError::InvalidLambda(_)), "{lambda}");
        assert!(e.to_string().contains("lambda"), "{e}");
    }
    assert!(PrioritizedBuffer::new(10, 6, 0.0).is_ok());
}

fn one() -> PrioritizedBuffer {
    let mut buf = PrioritizedBuffer::new(4, 6, 0.6).unwrap();
    buf.push(tr(0).view());
    buf
}

#[test]
#[should_panic(expected = "priority of slot 0 must be finite and > 0")]
fn zero_priority_panics() {
    one().update_priority(0, 0.0);
}

#[test]
#[should_panic(expected = "priority of slot 0 must be finite and > 0")]
fn negative_priority_panics() {
    one().update_priority(0, -1.0);
}

#[test]
#[should_panic(expected = "priority of slot 0 must be finite and > 0")]
fn nan_priority_panics() {
    one().update_priority(0, f64::NAN);
}

#[test]
#[should_panic(expected = "priority of slot 0 must be finite and > 0")]
fn infinite_priority_panics() {
    one().update_priority(0, f64::INFINITY);
}

#[test]
#[should_panic(expected = "out of f64 range")]
fn priority_overflowing_lambda_panics() {
    let mut buf = PrioritizedBuffer::new(4, 6, 50.0).unwrap();
    buf.push(tr(0).view());
    buf.update_priority(0, 1e10);
}

#[test]
#[should_panic(expected = "slot 1 out of range")]
fn update_of_unstored_slot_panics() {
    one().update_priority(1, 1.0);
}

#[test]
#[should_panic(expected = "slot 3 out of range")]
fn get_of_unstored_slot_panics() {
    UniformBuffer::new(5, 6).unwrap().get(3);
}

#[test]
#[should_panic(expected = "empty buffer")]
fn sampling_empty_panics() {
    let buf = PrioritizedBuffer::new(4, 6, 0.6).unwrap();
    buf.sample(1, 0.4, &mut ChaCha8Rng::seed_from_u64(0), &mut Vec::new());
}

#[test]
#[should_panic(expected = "eta")]
fn bad_eta_panics() {
    one().sample(1, -0.5, &mut ChaCha8Rng::seed_from_u64(0), &mut Vec::new());
}

#[test]
#[should_panic(expected = "z of 6 and z' of 6 values, the buffer stores width 26")]
fn pushing_another_width_panics() {
    PrioritizedBuffer::new(4, 26, 0.6).unwrap().push(tr(0).view());
}

#[test]
#[should_panic(expected = "z of 6 and z' of 5 values, the buffer stores width 6")]
fn pushing_a_short_z_next_panics() {
    let t = tr(0);
    UniformBuffer::new(4, 6).unwrap().push(Transition { z_next: &t.z_next[..5], ..t.view() });
}
