//! The Zenoh key expressions of a run: `flock/<run id>/<topic>`, the iceoryx2 service names
//! of the same run (PROTOCOL.md documents each payload).

pub const STATE: &str = "state";
pub const BROADCAST: &str = "leader/broadcast";
/// Followers' host of a formation -> the leader's host: the roll each follower flew.
pub const COMMAND: &str = "follower/command";
pub const TRANSITION: &str = "learner/transition";
pub const WEIGHTS: &str = "learner/weights";
pub const METRICS: &str = "learner/metrics";
/// Learner side -> flock side: transitions it has taken from the network so far (u64 LE),
/// every 200 ms: what was sent and never acknowledged was lost in transit, and is counted.
pub const ACK: &str = "learner/ack";
/// Learner host -> flock host: the learner's acknowledgements to each follower process (a
/// `[DurableAck]` slice: what it took, what is in a checkpoint), put as the learner
/// publishes them; the flock host's gateway publishes them to its followers.
pub const DURABLE: &str = "learner/durable";

#[derive(Debug, Clone)]
pub struct Keys {
    run: String,
}

impl Keys {
    pub fn new(run: &str) -> Keys {
        Keys { run: run.to_string() }
    }

    pub fn of(&self, suffix: &str) -> String {
        format!("flock/{}/{suffix}", self.run)
    }
}
