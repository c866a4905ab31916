//! The simulator as a process: steps the flocking world (the `simulator` crate, which knows
//! no transport) in lockstep with the commands the leader and follower processes send over
//! iceoryx2, records it as MCAP, and bridges the model's types and the bus messages.

pub mod bridge;
pub mod cli;
pub mod record;
pub mod sim_loop;

pub use bridge::{PhaseFlags, episode_of, kinematic, leader_kinematic, tick_of};
pub use sim_loop::{OnePlaneReport, ProcessError, SimProcessOptions, SimReport, run};
