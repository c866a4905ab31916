//! Helpers shared by the integration tests.
#![allow(dead_code)] // each test file uses a different subset

use replay::Transition;

/// The values of a transition of width 6, owned, for tests to push views of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tr {
    pub z: [f32; 6],
    pub action: f32,
    pub reward: f32,
    pub z_next: [f32; 6],
}

impl Tr {
    pub fn view(&self) -> Transition<'_> {
        Transition { z: &self.z, action: self.action, reward: self.reward, z_next: &self.z_next }
    }
}

/// A transition tagged by `i` in every field, so eviction tests can tell
/// which push a slot holds.
pub fn tr(i: usize) -> Tr {
    let x = i as f32;
    Tr { z: [x; 6], action: (x / 1000.0).clamp(-1.0, 1.0), reward: x, z_next: [x + 0.5; 6] }
}

/// The rows of `tr(i)` for each i, as a ring state stores them.
pub fn rows(is: impl Iterator<Item = usize>) -> Vec<f32> {
    let mut out = Vec::new();
    for i in is {
        let t = tr(i);
        let mut row = [0.0; 14];
        t.view().write_row(6, &mut row);
        out.extend_from_slice(&row);
    }
    out
}

/// Pearson's statistic sum (O - E)^2 / E.
pub fn chi_square(observed: &[u64], expected: &[f64]) -> f64 {
    assert_eq!(observed.len(), expected.len());
    observed.iter().zip(expected).map(|(&o, &e)| (o as f64 - e).powi(2) / e).sum()
}

/// 0.999 quantile of chi-square with 29 degrees of freedom (30 cells),
/// from the regularised lower incomplete gamma function (tables: 58.30).
pub const CHI2_999_DF29: f64 = 58.301;

/// 30 varied raw priorities spanning two orders of magnitude, not sorted.
pub fn varied_priorities() -> Vec<f64> {
    (0..30).map(|i| 0.05 + ((i * 7) % 30) as f64 * 0.3).collect()
}

/// Eq. 10 by hand: P(i) = p_i^lambda / sum_k p_k^lambda.
pub fn eq10(priorities: &[f64], lambda: f64) -> Vec<f64> {
    let mass: Vec<f64> = priorities.iter().map(|p| p.powf(lambda)).collect();
    let total: f64 = mass.iter().sum();
    mass.iter().map(|m| m / total).collect()
}
