//! The follower as a process: reads the leader's broadcast and its own state over iceoryx2,
//! flies a policy (the `follower` crate, which knows no transport) or the learner's newest
//! weights, sends its transitions durably to the learner; or flies a MAVLink vehicle.

pub mod cli;
pub mod follower_loop;
pub mod vehicle_flight;
pub mod weights;

pub use follower_loop::{DEFAULT_OUTBOX, FollowerProcessOptions, FollowerReport, Mode, run};
