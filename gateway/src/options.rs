//! What a gateway is told: its side of the run (and the topics each side takes and sends),
//! and its options.

use crate::config::ZenohOptions;
use messages::bus::Topic;
use std::time::Duration;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Side {
    /// Simulator, leader and followers run here.
    Flock,
    /// The learner runs here.
    Learner,
    /// Followers run here (flying vehicles, or the simulator's UAVs), their leader on another
    /// host (whose gateway is a `flock` side: the simulator or the leader process creates
    /// the run's services there).
    Followers,
}

#[derive(Debug, Clone)]
pub struct GatewayOptions {
    pub run_id: String,
    pub side: Side,
    /// Learner side: the run's followers (the services are sized for them).
    pub followers: usize,
    pub zenoh: ZenohOptions,
    /// After the simulator's final state has passed: exit once nothing has moved for this long.
    pub idle_exit: Duration,
    /// How long to wait for the local services (flock side) at start.
    pub timeout: Duration,
    /// Flock side: transitions held until the learner host acknowledges them (bounded
    /// memory: about 130 bytes each); when full, the oldest is dropped and counted.
    pub outbox: usize,
    /// Learner side: take transitions put without a number (a third party's, no
    /// attachment); otherwise they are refused and counted.
    pub accept_unnumbered: bool,
}

/// The default `outbox`: 65,536 transitions (at most about 29 MB), over a minute of a 16-follower
/// flock training at full speed.
pub const DEFAULT_OUTBOX: usize = 65_536;

impl Side {
    /// The topics this side takes from the network into shared memory.
    pub(crate) fn from_network(self) -> &'static [Topic] {
        match self {
            Side::Flock => &[Topic::Weights, Topic::Metrics, Topic::Ack, Topic::Command],
            Side::Learner => &[Topic::State, Topic::Transition],
            // The states too: a follower in one plane (SPEC-FLOCK.md) sees its neighbours,
            // and a simulated follower on this host its own state.
            Side::Followers => &[Topic::Broadcast, Topic::State],
        }
    }

    /// The topics this side sends from shared memory to the network (besides the flock
    /// side's transitions, which go through the outbox).
    pub(crate) fn to_network(self) -> &'static [Topic] {
        match self {
            Side::Flock => &[Topic::State, Topic::Broadcast],
            Side::Learner => &[Topic::Weights, Topic::Metrics, Topic::Ack],
            Side::Followers => &[Topic::Command],
        }
    }
}
