//! Proportional prioritised replay (Schaul et al.), Eqs. 10 to 12, used for
//! CACER-P's single buffer and for both buffers D1 and D2 of CACER-DP.

use crate::ring::Ring;
use crate::{MinTree, ReplayError, RingState, SumTree, Transition};

/// One drawn slot and its importance-sampling weight (Eq. 12).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sampled {
    pub slot: usize,
    pub weight: f32,
}

/// A prioritised buffer's contents for checkpoints.
#[derive(Debug, Clone, PartialEq)]
pub struct PrioritizedState {
    pub ring: RingState,
    /// Raw priority p of each stored slot (`priorities.len() == ring.len()`).
    pub priorities: Vec<f64>,
    pub max_priority: f64,
}

/// Proportional prioritised replay (Schaul et al.), Eqs. 10-12: a sum tree
/// over p^lambda and a min tree over p^lambda.
#[derive(Debug, Clone)]
pub struct PrioritizedBuffer {
    ring: Ring,
    lambda: f64,
    /// Raw p per slot; the trees hold p^lambda.
    priorities: Vec<f64>,
    sum: SumTree,
    min: MinTree,
    max_priority: f64,
}

impl PrioritizedBuffer {
    /// A buffer of `capacity` transitions whose z and z' hold `width` values each.
    /// Errors if `capacity` or `width` is 0 or `lambda` is negative or not finite.
    pub fn new(capacity: usize, width: usize, lambda: f64) -> Result<Self, ReplayError> {
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(ReplayError::InvalidLambda(lambda));
        }
        let ring = Ring::new(capacity, width)?;
        Ok(Self {
            ring,
            lambda,
            priorities: Vec::with_capacity(capacity),
            sum: SumTree::new(capacity),
            min: MinTree::new(capacity),
            // Schaul et al.: new transitions start at 1 until a priority is set.
            max_priority: 1.0,
        })
    }

    /// Insert with the largest priority seen so far in this buffer
    /// (Algorithm 3 lines 2 and 4; 1.0 before any priority was set); evicts
    /// the oldest when full, which also drops its old priority. Returns the slot.
    ///
    /// # Panics
    /// If `t` is not of the buffer's width.
    pub fn push(&mut self, t: Transition<'_>) -> usize {
        let slot = self.ring.push(t);
        let p = self.max_priority;
        if slot == self.priorities.len() {
            self.priorities.push(p);
        } else {
            self.priorities[slot] = p;
        }
        self.set_leaf(slot, p);
        slot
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

    pub fn lambda(&self) -> f64 {
        self.lambda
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

    /// Stratified proportional sampling: split the total mass into n equal
    /// segments and draw one slot uniformly within each (Schaul's method).
    /// Eq. 10: P(i) = p_i^lambda / sum_k p_k^lambda.
    ///
    /// Eq. 12 with the maximum weight over the whole buffer:
    /// `w_i = (len P(i))^-eta / (len P_min)^-eta`, computed as
    /// `(P_min / P(i))^eta`, which is at most 1 and exactly 1 for the
    /// least likely slot (and for every slot when eta = 0). `len` is the
    /// number stored, the N of Eq. 12; it cancels anyway.
    ///
    /// Never returns a slot >= len, even with float round-off at the top
    /// of the tree (see [`SumTree::find`]).
    ///
    /// # Panics
    /// If `n > 0` and the buffer is empty, or `eta` is negative or not finite.
    pub fn sample(&self, n: usize, eta: f64, rng: &mut impl rand::Rng, out: &mut Vec<Sampled>) {
        out.clear();
        if n == 0 {
            return;
        }
        assert!(!self.is_empty(), "cannot sample {n} transitions from an empty buffer");
        assert!(
            eta.is_finite() && eta >= 0.0,
            "eta (importance exponent of Eq. 12) must be finite and >= 0, got {eta}"
        );
        let segment = self.sum.total() / n as f64;
        let min_mass = self.min.min();
        let last = self.len() - 1;
        out.extend((0..n).map(|i| {
            let u: f64 = rng.random();
            // find() only returns leaves with mass, and only stored slots have
            // mass; the clamp just makes that invariant impossible to break.
            let slot = self.sum.find(segment * (i as f64 + u)).min(last);
            let weight = (min_mass / self.sum.get(slot)).powf(eta);
            Sampled { slot, weight: weight as f32 }
        }));
    }

    /// Set the raw priority p (> 0, finite; the caller passes |delta|+eps
    /// (Eq. 11) or Eq. 13's value) of a slot; O(log N); updates the running
    /// max priority.
    ///
    /// # Panics
    /// If `slot >= len()`, `priority` is not finite and positive, or
    /// `priority^lambda` over- or underflows f64. These are programming
    /// errors (a diverged learner or a wrong slot), so they stop the run.
    pub fn update_priority(&mut self, slot: usize, priority: f64) {
        self.ring.check_slot(slot);
        assert!(
            priority.is_finite() && priority > 0.0,
            "priority of slot {slot} must be finite and > 0, got {priority}"
        );
        self.priorities[slot] = priority;
        self.set_leaf(slot, priority);
        self.max_priority = self.max_priority.max(priority);
    }

    /// Raw priority p of a stored slot.
    pub fn priority(&self, slot: usize) -> f64 {
        self.ring.check_slot(slot);
        self.priorities[slot]
    }

    /// P(i) of Eq. 10.
    pub fn probability(&self, slot: usize) -> f64 {
        self.ring.check_slot(slot);
        self.sum.get(slot) / self.sum.total()
    }

    /// Largest raw priority seen so far (at least 1.0), what a push gets.
    pub fn max_priority(&self) -> f64 {
        self.max_priority
    }

    pub fn state(&self) -> PrioritizedState {
        PrioritizedState {
            ring: self.ring.state(),
            priorities: self.priorities.clone(),
            max_priority: self.max_priority,
        }
    }

    /// Rebuilds a buffer from [`PrioritizedBuffer::state`], of the state's width. The
    /// trees are rebuilt from the raw priorities with the same arithmetic as live
    /// updates, so the restored buffer samples bit for bit like the original.
    pub fn from_state(capacity: usize, lambda: f64, s: PrioritizedState) -> Result<Self, ReplayError> {
        let mut buf = Self::new(capacity, s.ring.width, lambda)?;
        let ring = Ring::from_state(capacity, s.ring)?;
        if s.priorities.len() != ring.len() {
            return Err(ReplayError::InvalidState(format!(
                "{} priorities for {} transitions",
                s.priorities.len(),
                ring.len()
            )));
        }
        if !(s.max_priority.is_finite() && s.max_priority > 0.0) {
            return Err(ReplayError::InvalidState(format!(
                "max_priority must be finite and > 0, got {}",
                s.max_priority
            )));
        }
        for (slot, &p) in s.priorities.iter().enumerate() {
            if !(p.is_finite() && p > 0.0 && p <= s.max_priority) {
                return Err(ReplayError::InvalidState(format!(
                    "priority {p} of slot {slot} must be finite, > 0 and <= max_priority {}",
                    s.max_priority
                )));
            }
            let mass = p.powf(lambda);
            if !(mass.is_finite() && mass > 0.0) {
                return Err(ReplayError::InvalidState(format!(
                    "priority {p} of slot {slot} to the power lambda {lambda} is out of f64 range"
                )));
            }
        }
        buf.ring = ring;
        for (slot, &p) in s.priorities.iter().enumerate() {
            buf.set_leaf(slot, p);
        }
        buf.priorities = s.priorities;
        buf.max_priority = s.max_priority;
        Ok(buf)
    }

    /// Both trees hold p^lambda (Eq. 10's numerator).
    fn set_leaf(&mut self, slot: usize, priority: f64) {
        let mass = priority.powf(self.lambda);
        assert!(
            mass.is_finite() && mass > 0.0,
            "priority {priority} of slot {slot} to the power lambda {} is out of f64 range",
            self.lambda
        );
        self.sum.set(slot, mass);
        self.min.set(slot, mass);
    }
}
