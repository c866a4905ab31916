//! Slot bookkeeping shared by both buffers: fill in order, then overwrite
//! the oldest (Algorithm 3, lines 1 and 3).

use crate::{ReplayError, Transition};

/// A buffer's contents for checkpoints.
///
/// `data[slot]` is the transition in `slot`, so `data.len()` is the number
/// stored; `next` is the slot the next push writes (equal to `data.len()`
/// until the buffer is full, then the oldest slot).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RingState {
    pub data: Vec<Transition>,
    pub next: usize,
}

#[derive(Debug, Clone)]
pub(crate) struct Ring {
    data: Vec<Transition>,
    next: usize,
    capacity: usize,
}

impl Ring {
    pub(crate) fn new(capacity: usize) -> Result<Self, ReplayError> {
        if capacity == 0 {
            return Err(ReplayError::InvalidCapacity(capacity));
        }
        Ok(Self { data: Vec::with_capacity(capacity), next: 0, capacity })
    }

    /// Writes `t` over the oldest transition once full; returns its slot.
    pub(crate) fn push(&mut self, t: Transition) -> usize {
        let slot = self.next;
        if self.data.len() < self.capacity {
            self.data.push(t);
        } else {
            self.data[slot] = t;
        }
        self.next = (slot + 1) % self.capacity;
        slot
    }

    pub(crate) fn len(&self) -> usize {
        self.data.len()
    }

    pub(crate) fn capacity(&self) -> usize {
        self.capacity
    }

    pub(crate) fn get(&self, slot: usize) -> &Transition {
        self.check_slot(slot);
        &self.data[slot]
    }

    pub(crate) fn check_slot(&self, slot: usize) {
        assert!(
            slot < self.data.len(),
            "replay slot {slot} out of range: the buffer holds {} transitions",
            self.data.len()
        );
    }

    pub(crate) fn state(&self) -> RingState {
        RingState { data: self.data.clone(), next: self.next }
    }

    pub(crate) fn from_state(capacity: usize, s: RingState) -> Result<Self, ReplayError> {
        let mut ring = Self::new(capacity)?;
        let len = s.data.len();
        if len > capacity {
            return Err(ReplayError::InvalidState(format!("{len} transitions do not fit in capacity {capacity}")));
        }
        // Not full: pushes so far went to 0..len, so the next one goes to len.
        let next_ok = if len < capacity { s.next == len } else { s.next < capacity };
        if !next_ok {
            return Err(ReplayError::InvalidState(format!(
                "next slot {} impossible with {len} transitions in capacity {capacity} \
                 (must be {len} when not full, < capacity when full)",
                s.next
            )));
        }
        ring.data.extend_from_slice(&s.data);
        ring.next = s.next;
        Ok(ring)
    }
}
