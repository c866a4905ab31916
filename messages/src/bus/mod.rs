//! The iceoryx2 side: one node per process, services named by run id, each pub-sub
//! topic paired with an event service of the same name so that readers block on an event
//! instead of polling.
//!
//! The simulator creates every service, sized for its N followers (iceoryx2's defaults of
//! 2 publishers and a buffer of 2 would drop commands of a many-to-one channel). The other
//! processes open them; what they ask for is a minimum, so they need not know N.
//!
//! States, broadcasts and commands are one-per-step values in lockstep: a reader's buffer
//! holds several steps, and should it ever fill (a reader that died or stalls), the oldest
//! is overwritten rather than the writer blocked, since a publisher that retried on a dead
//! reader's full buffer would stall the whole flock; the simulator's command timeout counts
//! what goes missing. Transitions are different: never overwritten, a full buffer makes the
//! follower wait (backpressure), so every transition sent is received.
//!
//! The files, by job: `topic` (the topics and their service names), `domain` (shared-memory
//! domains and clean-up), `qos` and `services` (the simulator creates every service of its
//! run), `ports` (the typed ports each process opens on them), `send` and `wait`.

mod domain;
mod ports;
mod qos;
mod send;
mod services;
mod topic;
mod wait;

pub use domain::SHM_DOMAIN_ENV;
pub use send::{Hello, LEARNER_PATIENCE, deliver, publish_acks, publish_weights, refresh, send};
pub use services::SimulatorPorts;
pub use topic::Topic;
pub use wait::{WAIT_SLICE, wait};

use domain::{domain_config, shm_config};
use iceoryx2::prelude::*;
use std::fmt::Display;
use std::time::Duration;

/// The iceoryx2 service flavour of every port: inter-process, shared memory.
pub type Ipc = ipc::Service;

/// What can go wrong on the bus.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// An iceoryx2 call failed.
    #[error("{context}: {message}")]
    Iceoryx {
        /// What the process was doing.
        context: String,
        /// iceoryx2's error.
        message: String,
    },
    /// Nothing came from a peer process within the time allowed.
    #[error("{what} within {waited:?}: {hint}")]
    Timeout {
        /// What did not come.
        what: String,
        /// How long the process waited.
        waited: Duration,
        /// What to check.
        hint: String,
    },
    /// A shared-memory domain that cannot be used (its name, or its files in /dev/shm).
    #[error("shared-memory domain: {0}")]
    Domain(String),
    /// A run id that cannot be part of a service name.
    #[error("invalid run id '{0}': use letters, digits, '-' and '_' (at most 64)")]
    RunId(String),
    /// A message of another protocol version.
    #[error(transparent)]
    Protocol(#[from] crate::types::ProtocolMismatch),
    /// A follower's outbox file could not be read or written.
    #[error(transparent)]
    OutboxFile(#[from] crate::outbox_file::OutboxFileError),
}

fn iox<E: Display>(context: impl Into<String>) -> impl FnOnce(E) -> BusError {
    let context = context.into();
    move |e| BusError::Iceoryx { context, message: e.to_string() }
}

/// This process's iceoryx2 node in one run: it opens the run's services and their ports.
pub struct Bus {
    node: Node<Ipc>,
    run: String,
}

/// A run id becomes part of every service name: 1-64 letters, digits, '-' or '_'.
pub fn check_run_id(run: &str) -> Result<(), BusError> {
    let ok =
        !run.is_empty() && run.len() <= 64 && run.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok { Ok(()) } else { Err(BusError::RunId(run.to_string())) }
}

impl Bus {
    /// A node for this process in run `run`.
    /// The run's bus in this process's shared-memory domain (`FLOCK_SHM_DOMAIN`, if set).
    pub fn new(run: &str) -> Result<Bus, BusError> {
        Bus::with_config(run, shm_config()?)
    }

    /// The run's bus in shared-memory domain `domain`, whatever this process's own is (a
    /// process that plays a part on two "hosts" of one machine, as a benchmark does).
    pub fn in_domain(run: &str, domain: &str) -> Result<Bus, BusError> {
        Bus::with_config(run, &domain_config(Some(domain))?)
    }

    fn with_config(run: &str, config: &Config) -> Result<Bus, BusError> {
        check_run_id(run)?;
        set_log_level(LogLevel::Error);
        let node = NodeBuilder::new().config(config).create::<Ipc>().map_err(iox("cannot create the iceoryx2 node"))?;
        Ok(Bus { node, run: run.to_string() })
    }

    /// The run id its services are named by.
    pub fn run_id(&self) -> &str {
        &self.run
    }

    fn name(&self, t: Topic) -> Result<ServiceName, BusError> {
        let n = format!("flock/{}/{}", self.run, t.name());
        ServiceName::new(&n).map_err(iox(format!("service name {n}")))
    }
}
