//! The topics of the runtime and their service names.

/// The topics of the runtime.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// Simulator -> everyone: every UAV's state at the start of a step.
    State,
    /// Leader -> followers: its state and setpoint.
    Broadcast,
    /// Leader and followers -> simulator: roll setpoints.
    Command,
    /// Followers -> learner: transitions.
    Transition,
    /// Learner -> followers: actor weights.
    Weights,
    /// Learner -> recorders: training metrics.
    Metrics,
    /// Learner -> followers: what it took, and what is in a checkpoint (durable).
    Ack,
}

impl Topic {
    /// Every topic.
    pub const ALL: [Topic; 7] =
        [Topic::State, Topic::Broadcast, Topic::Command, Topic::Transition, Topic::Weights, Topic::Metrics, Topic::Ack];

    /// The topic's name: its iceoryx2 service is `flock/<run>/<name>`, and a gateway
    /// carries it on the Zenoh key of the same name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::State => "state",
            Topic::Broadcast => "leader/broadcast",
            Topic::Command => "follower/command",
            Topic::Transition => "learner/transition",
            Topic::Weights => "learner/weights",
            Topic::Metrics => "learner/metrics",
            Topic::Ack => "learner/durable",
        }
    }
}
