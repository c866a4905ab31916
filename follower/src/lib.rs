//! What a follower does each control period: turn its observation z into a roll
//! setpoint. The policies here need no training; the learned actor joins them later.

pub mod policy;

pub use policy::{Command, FollowerPolicy, PolicyKind, UnknownPolicy};
