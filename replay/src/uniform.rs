//! Uniform experience replay D of CACER (Algorithm 2).

use crate::ring::Ring;
use crate::{ReplayError, RingState, Transition};

/// Uniform ring buffer (CACER, Algorithm 2): the oldest is overwritten when full.
#[derive(Debug, Clone)]
pub struct UniformBuffer {
    ring: Ring,
}

impl UniformBuffer {
    /// A buffer of `capacity` transitions whose z and z' hold `width` values each.
    /// Errors if either is 0.
    pub fn new(capacity: usize, width: usize) -> Result<Self, ReplayError> {
        Ok(Self { ring: Ring::new(capacity, width)? })
    }

    /// Stores `t`, evicting the oldest when full; returns the slot written.
    ///
    /// # Panics
    /// If `t` is not of the buffer's width.
    pub fn push(&mut self, t: Transition<'_>) -> usize {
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

    /// Values in each transition's z (and z').
    pub fn width(&self) -> usize {
        self.ring.width()
    }

    /// # Panics
    /// If `slot >= len()`.
    pub fn get(&self, slot: usize) -> Transition<'_> {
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

    /// Rebuilds a buffer from [`UniformBuffer::state`], of the state's width; errors if
    /// `s` could not have come from a buffer of this `capacity`.
    pub fn from_state(capacity: usize, s: RingState) -> Result<Self, ReplayError> {
        Ok(Self { ring: Ring::from_state(capacity, s)? })
    }
}
