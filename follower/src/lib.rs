//! What a follower does each control period: turn its observation z into a roll
//! setpoint: the baselines that need no training, and the trained actor of a policy file.

pub mod policy;

pub use policy::{Actor, Command, FollowerPolicy, PolicyError, PolicyKind, UnknownPolicy};
