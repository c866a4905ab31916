//! Min tree over p^lambda: P_min for the importance-weight normaliser of
//! Eq. 12, taken over the whole buffer, in O(1) read and O(log N) update.

/// Same layout as [`crate::SumTree`]; empty leaves hold +inf so they never
/// win the minimum.
#[derive(Debug, Clone)]
pub struct MinTree {
    nodes: Vec<f64>,
    leaves: usize,
    capacity: usize,
}

impl MinTree {
    /// # Panics
    /// If `capacity` is 0.
    pub fn new(capacity: usize) -> Self {
        assert!(capacity > 0, "min tree capacity must be at least 1");
        let leaves = capacity.next_power_of_two();
        Self { nodes: vec![f64::INFINITY; 2 * leaves], leaves, capacity }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Sets leaf `i` (NaN is refused: it would poison every comparison above).
    pub fn set(&mut self, i: usize, value: f64) {
        assert!(i < self.capacity, "min tree leaf {i} out of range {}", self.capacity);
        assert!(!value.is_nan(), "min tree leaf must not be NaN");
        let mut k = self.leaves + i;
        self.nodes[k] = value;
        k /= 2;
        while k >= 1 {
            self.nodes[k] = self.nodes[2 * k].min(self.nodes[2 * k + 1]);
            k /= 2;
        }
    }

    pub fn get(&self, i: usize) -> f64 {
        assert!(i < self.capacity, "min tree leaf {i} out of range {}", self.capacity);
        self.nodes[self.leaves + i]
    }

    /// Minimum over all leaves (+inf when all are empty).
    pub fn min(&self) -> f64 {
        self.nodes[1]
    }
}
