//! What a follower does each control period: turn its observation z into a roll
//! setpoint: the baselines that need no training, and the trained actor of a policy file.

pub mod cli;
pub mod policy;
pub mod process;
pub mod vehicle_flight;
pub mod weights;

pub use policy::{Actor, Command, FollowerPolicy, PolicyError, PolicyKind, UnknownPolicy};
