//! Experience replay for CACER (Wang et al., ACML 2019): the uniform ring
//! buffer of Algorithm 2, proportional prioritised replay (Eqs. 10 to 12) for
//! CACER-P and for the double buffers D1/D2 of Algorithm 3, and the running
//! TD-error variance (Eq. 14) behind D1's priority (Eq. 13).
//!
//! Slots are stable indices in `0..len()`: the learner keeps the slots it
//! sampled and passes them back to `update_priority`.

mod error;
mod min_tree;
mod prioritized;
mod ring;
mod sum_tree;
mod transition;
mod uniform;
mod variance;

pub use error::ReplayError;
pub use min_tree::MinTree;
pub use prioritized::{PrioritizedBuffer, PrioritizedState, Sampled};
pub use ring::RingState;
pub use sum_tree::SumTree;
pub use transition::Transition;
pub use uniform::UniformBuffer;
pub use variance::RunningVariance;
