//! Slot bookkeeping shared by both buffers: fill in order, then overwrite
//! the oldest (Algorithm 3, lines 1 and 3).

use crate::{ReplayError, Transition};

/// A buffer's contents for checkpoints.
///
/// `rows` holds the transition of each slot in turn, [`Transition::row_len`]`(width)`
/// f32 each (z, action, reward, z'), so `len()` is the number stored; `next` is the slot
/// the next push writes (equal to `len()` until the buffer is full, then the oldest slot).
#[derive(Debug, Clone, PartialEq)]
pub struct RingState {
    /// Values in z and in z'.
    pub width: usize,
    pub rows: Vec<f32>,
    pub next: usize,
}

impl RingState {
    /// No transitions of `width`.
    pub fn empty(width: usize) -> Self {
        RingState { width, rows: Vec::new(), next: 0 }
    }

    /// Transitions stored (whole rows; see `Ring::from_state` for the check).
    pub fn len(&self) -> usize {
        self.rows.len() / Transition::row_len(self.width).max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The transition in `slot`.
    ///
    /// # Panics
    /// If `slot >= len()`.
    pub fn get(&self, slot: usize) -> Transition<'_> {
        let stride = Transition::row_len(self.width);
        Transition::from_row(&self.rows[slot * stride..(slot + 1) * stride], self.width)
    }
}

#[derive(Debug, Clone)]
pub(crate) struct Ring {
    rows: Vec<f32>,
    width: usize,
    /// `Transition::row_len(width)`.
    stride: usize,
    len: usize,
    next: usize,
    capacity: usize,
}

impl Ring {
    pub(crate) fn new(capacity: usize, width: usize) -> Result<Self, ReplayError> {
        if capacity == 0 {
            return Err(ReplayError::InvalidCapacity(capacity));
        }
        if width == 0 {
            return Err(ReplayError::InvalidWidth(width));
        }
        let stride = Transition::row_len(width);
        Ok(Self { rows: Vec::with_capacity(capacity * stride), width, stride, len: 0, next: 0, capacity })
    }

    /// Writes `t` over the oldest transition once full; returns its slot.
    ///
    /// # Panics
    /// If `t` is not of the ring's width.
    #[inline]
    pub(crate) fn push(&mut self, t: Transition<'_>) -> usize {
        t.check_width(self.width);
        let slot = self.next;
        let start = slot * self.stride;
        if self.len < self.capacity {
            self.rows.resize(start + self.stride, 0.0);
            self.len += 1;
        }
        t.write_row(self.width, &mut self.rows[start..start + self.stride]);
        self.next = (slot + 1) % self.capacity;
        slot
    }

    pub(crate) fn len(&self) -> usize {
        self.len
    }

    pub(crate) fn capacity(&self) -> usize {
        self.capacity
    }

    pub(crate) fn width(&self) -> usize {
        self.width
    }

    #[inline]
    pub(crate) fn get(&self, slot: usize) -> Transition<'_> {
        self.check_slot(slot);
        Transition::from_row(&self.rows[slot * self.stride..(slot + 1) * self.stride], self.width)
    }

    #[inline]
    pub(crate) fn check_slot(&self, slot: usize) {
        assert!(slot < self.len, "replay slot {slot} out of range: the buffer holds {} transitions", self.len);
    }

    pub(crate) fn state(&self) -> RingState {
        RingState { width: self.width, rows: self.rows.clone(), next: self.next }
    }

    /// A ring of the state's width.
    pub(crate) fn from_state(capacity: usize, s: RingState) -> Result<Self, ReplayError> {
        let mut ring = Self::new(capacity, s.width)?;
        if !s.rows.len().is_multiple_of(ring.stride) {
            return Err(ReplayError::InvalidState(format!(
                "{} values are no whole number of rows of {} (width {})",
                s.rows.len(),
                ring.stride,
                s.width
            )));
        }
        let len = s.rows.len() / ring.stride;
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
        ring.rows.extend_from_slice(&s.rows);
        ring.len = len;
        ring.next = s.next;
        Ok(ring)
    }
}
