//! Sum tree over p^lambda: the denominator of Eq. 10 and the prefix-sum
//! search of proportional sampling, both O(log N).

/// Array-based binary tree: node `k` has children `2k` and `2k + 1`, leaf `i`
/// sits at `leaves + i`, the root (the total) at 1. Empty leaves hold 0.
#[derive(Debug, Clone)]
pub struct SumTree {
    nodes: Vec<f64>,
    leaves: usize,
    capacity: usize,
}

impl SumTree {
    /// # Panics
    /// If `capacity` is 0.
    pub fn new(capacity: usize) -> Self {
        assert!(capacity > 0, "sum tree capacity must be at least 1");
        let leaves = capacity.next_power_of_two();
        Self { nodes: vec![0.0; 2 * leaves], leaves, capacity }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Sets leaf `i` to `value` (>= 0, finite) and refreshes its ancestors.
    ///
    /// Each ancestor is recomputed as left + right rather than patched by a
    /// difference, so round-off never accumulates over many updates.
    pub fn set(&mut self, i: usize, value: f64) {
        assert!(i < self.capacity, "sum tree leaf {i} out of range {}", self.capacity);
        assert!(value >= 0.0 && value.is_finite(), "sum tree leaf must be finite and >= 0, got {value}");
        let mut k = self.leaves + i;
        self.nodes[k] = value;
        k /= 2;
        while k >= 1 {
            self.nodes[k] = self.nodes[2 * k] + self.nodes[2 * k + 1];
            k /= 2;
        }
    }

    pub fn get(&self, i: usize) -> f64 {
        assert!(i < self.capacity, "sum tree leaf {i} out of range {}", self.capacity);
        self.nodes[self.leaves + i]
    }

    /// Sum of all leaves.
    pub fn total(&self) -> f64 {
        self.nodes[1]
    }

    /// The leaf whose cumulative interval [sum before i, sum through i)
    /// contains `target`.
    ///
    /// Always returns a leaf with a positive value: a target at or beyond the
    /// total (float round-off in the caller, or in the stored partial sums)
    /// lands on the last positive leaf instead of an empty one, because the
    /// descent never enters a subtree whose sum is 0.
    ///
    /// # Panics
    /// If the total is not positive.
    pub fn find(&self, target: f64) -> usize {
        assert!(self.total() > 0.0, "prefix search in a sum tree with no mass");
        // NaN and negatives go to the first positive leaf.
        let mut t = if target > 0.0 { target } else { 0.0 };
        let mut k = 1;
        while k < self.leaves {
            let left = self.nodes[2 * k];
            if t < left || self.nodes[2 * k + 1] <= 0.0 {
                k *= 2;
            } else {
                t -= left;
                k = 2 * k + 1;
            }
        }
        k - self.leaves
    }
}
