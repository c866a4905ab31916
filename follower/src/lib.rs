//! What a follower does each control period: turn its observation z into a roll
//! setpoint: the baselines that need no training, and the trained actor of a policy file.

pub mod policy;

pub use policy::{
    Actor, Blind, FollowerPolicy, LAYOUT_KEY, PolicyError, PolicyKind, RollDecision, SeparationRule, UnknownPolicy,
    environment_metadata, observation_layout,
};
