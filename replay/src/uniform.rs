//! Uniform experience replay D of CACER (Algorithm 2).

use crate::ring::Ring;
use crate::{ReplayError, RingState, Transition};

/// Uniform ring buffer (CACER, Algorithm 2): the oldest is overwritten when full.
#[derive(Debug, Clone)]
pub struct UniformBuffer {
    ring: Ring,
}

impl UniformBuffer {
    /// Errors if `capacity` is 0.
    pub fn new(capacity: usize) -> Result<Self, ReplayError> {
        Ok(Self { ring: Ring::new(capacity)? })
    }

    /// Stores `t`, evicting the oldest when full; returns the slot written.
    pub fn push(&mut self, t: Transition) -> usize {
        self.ring.push(t)
    }

    pub fn len(&self) -> usize {
        self.ring.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ring.len() == 0
    }

    pub fn capacity(&self) -> usize {
        self.ring.capacity()
    }

    /// # Panics
    /// If `slot >= len()`.
    pub fn get(&self, slot: usize) -> &Transition {
        self.ring.get(slot)
    }

    /// n slots uniformly at random with replacement into out (cleared first).
    ///
    /// # Panics
    /// If `n > 0` and the buffer is empty.
    pub fn sample(&self, n: usize, rng: &mut impl rand::Rng, out: &mut Vec<usize>) {
        out.clear();
        if n == 0 {
            return;
        }
        let len = self.len();
        assert!(len > 0, "cannot sample {n} transitions from an empty buffer");
        out.extend((0..n).map(|_| rng.random_range(0..len)));
    }

    pub fn state(&self) -> RingState {
        self.ring.state()
    }

    /// Rebuilds a buffer from [`UniformBuffer::state`]; errors if `s` could
    /// not have come from a buffer of this `capacity`.
    pub fn from_state(capacity: usize, s: RingState) -> Result<Self, ReplayError> {
        Ok(Self { ring: Ring::from_state(capacity, s)? })
    }
}
