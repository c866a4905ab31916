//! One stored experience tuple (z, a_r, g, z') of Algorithms 2 and 3.

/// A state transition as the learner saves it.
///
/// `z` and `z_next` are raw MDP states (normalisation is the learner's
/// business, so a change of normaliser never invalidates a buffer); `action`
/// is in actor units [-1, 1]; `reward` is the immediate reward g.
/// `repr(C)` keeps the layout plain (14 f32, 56 bytes) for checkpoints.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct Transition {
    pub z: [f32; 6],
    pub action: f32,
    pub reward: f32,
    pub z_next: [f32; 6],
}
