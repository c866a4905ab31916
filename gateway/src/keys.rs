//! The Zenoh key expressions of a run: `flock/<run id>/<topic name>`, the names of the
//! iceoryx2 services of the same run (PROTOCOL.md documents each payload), plus the one key
//! only gateways use.

use messages::bus::Topic;

/// Learner side -> flock side: transitions it has taken from the network so far (an `Ack`),
/// every 200 ms: what was sent and never acknowledged was lost in transit, and is counted.
/// Between gateways only: no local service carries it.
pub const TRANSIT_ACK: &str = "learner/ack";

/// A run's keys.
#[derive(Debug, Clone)]
pub struct Keys {
    run: String,
}

impl Keys {
    pub fn new(run: &str) -> Keys {
        Keys { run: run.to_string() }
    }

    /// The key that carries a topic.
    pub fn topic(&self, t: Topic) -> String {
        self.of(t.name())
    }

    /// The key of a name under the run.
    pub fn of(&self, name: &str) -> String {
        format!("flock/{}/{name}", self.run)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_the_topic_names_under_the_run_and_the_transit_ack_is_no_topic() {
        let k = Keys::new("r1");
        assert_eq!(k.topic(Topic::State), "flock/r1/state");
        assert_eq!(k.topic(Topic::Command), "flock/r1/follower/command");
        assert_eq!(k.topic(Topic::Ack), "flock/r1/learner/durable");
        assert!(Topic::ALL.iter().all(|t| t.name() != TRANSIT_ACK));
    }
}
