//! The Zenoh key expressions of a run: `flock/<run id>/<topic>`, the iceoryx2 service names
//! of the same run (PROTOCOL.md documents each payload).

pub const STATE: &str = "state";
pub const BROADCAST: &str = "leader/broadcast";
pub const TRANSITION: &str = "learner/transition";
pub const WEIGHTS: &str = "learner/weights";
pub const METRICS: &str = "learner/metrics";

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
