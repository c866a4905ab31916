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

use crate::types::{
    DurableAck, LeaderBroadcast, LearnerMetricsMsg, RollCommand, TransitionMsg, UavState, WeightsHeader,
};
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe as pubsub};
use std::fmt::Display;
use std::time::{Duration, Instant};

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

/// Subscribers a topic may have beyond the ones the runtime needs (recorders, tools).
const SPARE_SUBSCRIBERS: usize = 4;
/// Samples one subscriber buffers per publisher in lockstep (one per tick, plus slack).
const BUFFER: usize = 4;
/// Transitions the learner buffers per follower before the follower has to wait.
const TRANSITION_BUFFER: usize = 256;

/// The limits a service is created with.
struct Qos {
    publishers: usize,
    subscribers: usize,
    /// Samples buffered per publisher-subscriber connection.
    buffer: usize,
    /// Whether a full buffer drops its oldest sample (else the new one is refused).
    overwrite: bool,
    nodes: usize,
}

/// This process's iceoryx2 node in one run: it opens the run's services and their ports.
pub struct Bus {
    node: Node<Ipc>,
    run: String,
}

/// The environment variable that separates shared-memory domains: processes with different
/// values (or one with and one without) never see each other's services, as if they ran
/// on different hosts (the network tests run two "hosts" on one machine this way).
pub const SHM_DOMAIN_ENV: &str = "FLOCK_SHM_DOMAIN";

/// iceoryx2's configuration for this process: the default one, with the file prefix of
/// the shared-memory domain if `FLOCK_SHM_DOMAIN` is set.
fn shm_config() -> Result<&'static Config, BusError> {
    static CONFIG: std::sync::OnceLock<Result<Config, String>> = std::sync::OnceLock::new();
    CONFIG
        .get_or_init(|| domain_config(std::env::var(SHM_DOMAIN_ENV).ok().as_deref()).map_err(|e| e.to_string()))
        .as_ref()
        .map_err(|m| BusError::Domain(m.clone()))
}

/// iceoryx2's default configuration, with the file prefix of shared-memory `domain` if any.
fn domain_config(domain: Option<&str>) -> Result<Config, BusError> {
    set_log_level(LogLevel::Error); // before iceoryx2 warns that it found no config file
    let mut c = Config::global_config().clone();
    if let Some(domain) = domain {
        let bad = BusError::Domain;
        let ok =
            !domain.is_empty() && domain.len() <= 32 && domain.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !ok {
            return Err(bad(format!("{SHM_DOMAIN_ENV}={domain:?}: use 1-32 letters, digits or '_'")));
        }
        c.global.prefix = FileName::new(format!("iox2_{domain}_").as_bytes()).map_err(|e| bad(format!("{e:?}")))?;
    }
    Ok(c)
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

    /// Removes what processes that died without cleaning up (SIGKILL, a crash) left in
    /// shared memory; returns how many dead nodes it removed.
    pub fn clean_dead_nodes() -> usize {
        let mut dead = Vec::new();
        let Ok(config) = shm_config() else { return 0 };
        let _ = Node::<Ipc>::list(config, |state| {
            if let NodeState::Dead(view) = state {
                dead.push(view);
            }
            CallbackProgression::Continue
        });
        dead.into_iter().filter(|v| v.clone().try_remove_stale_resources().is_ok()).count()
    }

    /// The files shared-memory domain `domain` holds in /dev/shm (iceoryx2 names them
    /// `iox2_<domain>_...`).
    pub fn domain_files(domain: &str) -> std::io::Result<Vec<std::path::PathBuf>> {
        domain_config(Some(domain))
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string()))?;
        let prefix = format!("iox2_{domain}_");
        let mut files = Vec::new();
        for e in std::fs::read_dir("/dev/shm")? {
            let e = e?;
            if e.file_name().to_str().is_some_and(|n| n.starts_with(&prefix)) {
                files.push(e.path());
            }
        }
        files.sort();
        Ok(files)
    }

    /// Removes a shared-memory domain that no process uses any more: its dead nodes'
    /// resources, then the one file iceoryx2 keeps per domain (`..._node.global_mgmt`), which
    /// a domain made for one run or one test would otherwise leave behind. Refuses while a
    /// node of the domain lives. Returns how many files it removed.
    pub fn remove_domain(domain: &str) -> Result<usize, BusError> {
        let config = domain_config(Some(domain))?;
        let (mut alive, mut dead) = (0, Vec::new());
        let _ = Node::<Ipc>::list(&config, |state| {
            match state {
                NodeState::Dead(view) => dead.push(view),
                _ => alive += 1,
            }
            CallbackProgression::Continue
        });
        if alive > 0 {
            return Err(BusError::Domain(format!("cannot remove {domain}: {alive} node(s) of it still live")));
        }
        for v in dead {
            let _ = v.try_remove_stale_resources();
        }
        let io = |e: std::io::Error| BusError::Domain(format!("remove {domain}: {e}"));
        let files = Bus::domain_files(domain).map_err(io)?;
        for f in &files {
            std::fs::remove_file(f).map_err(io)?;
        }
        Ok(files.len())
    }

    /// Simulator side: creates every service for `uavs` UAVs (leader included). A crashed
    /// run's services that are still in the way are cleaned up first.
    pub fn create_services(&self, uavs: usize) -> Result<SimulatorPorts, BusError> {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            Self::clean_dead_nodes();
            match self.try_create_services(uavs) {
                Err(e) if Instant::now() < deadline && e.to_string().contains("AlreadyExists") => {
                    // Another process may be in the middle of removing the same dead node.
                    std::thread::sleep(Duration::from_millis(50));
                }
                other => return other,
            }
        }
    }

    fn try_create_services(&self, uavs: usize) -> Result<SimulatorPorts, BusError> {
        let subs = uavs + SPARE_SUBSCRIBERS;
        // Every process opens every service it uses: the simulator, the learner, the leader,
        // the followers, and spare tools (iceoryx2's default allows 20 nodes per service).
        let nodes = uavs + 2 + SPARE_SUBSCRIBERS;
        let state = self
            .node
            .service_builder(&self.name(Topic::State)?)
            .publish_subscribe::<[UavState]>()
            // The simulator (or a gateway, or a vehicle leader), and in one plane on the
            // plants every follower sharing its own state (`peer_state_publisher`).
            .max_publishers(uavs + 1)
            .max_subscribers(subs)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(BUFFER)
            .enable_safe_overflow(true)
            .create()
            .map_err(iox("cannot create the state service (is another simulator running with this run id?)"))?;
        let broadcast = self.create::<LeaderBroadcast>(
            Topic::Broadcast,
            Qos { publishers: 2, subscribers: subs, buffer: BUFFER, overwrite: true, nodes },
        )?;
        let command = self.create::<RollCommand>(
            Topic::Command,
            Qos {
                publishers: uavs + SPARE_SUBSCRIBERS,
                subscribers: 1 + SPARE_SUBSCRIBERS,
                buffer: BUFFER * 2,
                overwrite: true,
                nodes,
            },
        )?;
        let transition = self.create::<TransitionMsg>(
            Topic::Transition,
            Qos {
                publishers: uavs + SPARE_SUBSCRIBERS,
                subscribers: 1 + SPARE_SUBSCRIBERS,
                buffer: TRANSITION_BUFFER,
                overwrite: false,
                nodes,
            },
        )?;
        // Metrics feed recordings: newest wins if a reader falls behind.
        let metrics = self.create::<LearnerMetricsMsg>(
            Topic::Metrics,
            Qos {
                publishers: 1 + SPARE_SUBSCRIBERS,
                subscribers: 1 + SPARE_SUBSCRIBERS,
                buffer: 256,
                overwrite: true,
                nodes,
            },
        )?;
        // Acknowledgements: one slice of every follower's; the newest is all a follower needs
        // (history 1: a follower that starts late or again gets it at once).
        let ack = self
            .node
            .service_builder(&self.name(Topic::Ack)?)
            .publish_subscribe::<[DurableAck]>()
            .max_publishers(1 + SPARE_SUBSCRIBERS)
            .max_subscribers(subs)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(2)
            .history_size(1)
            .enable_safe_overflow(true)
            .create()
            .map_err(iox("cannot create the ack service"))?;
        // Weights: the newest blob is all a follower needs, so a new one may replace an
        // unread old one; history 1 hands the newest to a follower that joins late.
        let weights = self
            .node
            .service_builder(&self.name(Topic::Weights)?)
            .publish_subscribe::<[f32]>()
            .user_header::<WeightsHeader>()
            .max_publishers(1 + SPARE_SUBSCRIBERS)
            .max_subscribers(subs)
            .max_nodes(nodes)
            .subscriber_max_buffer_size(2)
            .history_size(1)
            .enable_safe_overflow(true)
            .create()
            .map_err(iox("cannot create the weights service"))?;
        let mut events = Vec::new();
        for t in [Topic::State, Topic::Broadcast, Topic::Command, Topic::Transition, Topic::Weights] {
            events.push(
                self.node
                    .service_builder(&self.name(t)?)
                    .event()
                    .max_notifiers(uavs + SPARE_SUBSCRIBERS)
                    .max_listeners(uavs + SPARE_SUBSCRIBERS)
                    .max_nodes(nodes)
                    .create()
                    .map_err(iox(format!("cannot create the {} event service", t.name())))?,
            );
        }
        let state_pub =
            state.publisher_builder().initial_max_slice_len(uavs).create().map_err(iox("state publisher"))?;
        let command_sub = command.subscriber_builder().create().map_err(iox("command subscriber"))?;
        Ok(SimulatorPorts {
            state: state_pub,
            state_ev: self.notifier(Topic::State)?,
            commands: command_sub,
            command_ev: self.listener(Topic::Command)?,
            transition_ev: self.notifier(Topic::Transition)?,
            _services: Services {
                _state: state,
                _broadcast: broadcast,
                _command: command,
                _transition: transition,
                _weights: weights,
                _metrics: metrics,
                _ack: ack,
                _events: events,
            },
        })
    }

    /// Waits (up to `timeout`) until the simulator has created the services of this run.
    pub fn wait_for_services(&self, timeout: Duration) -> Result<(), BusError> {
        self.wait_for_services_unless(timeout, || false).map(|_| ())
    }

    /// [`Bus::wait_for_services`], giving up early (`Ok(false)`) once `stopped` says so: a
    /// process asked to stop (SIGTERM) before its run began does not wait out the timeout.
    pub fn wait_for_services_unless(&self, timeout: Duration, stopped: impl Fn() -> bool) -> Result<bool, BusError> {
        let start = Instant::now();
        loop {
            if stopped() {
                return Ok(false);
            }
            // The weights event is the last service `create_services` makes: once it can be
            // opened, every service of the run can (opening an earlier one raced with the
            // simulator still creating the rest).
            let r = self.node.service_builder(&self.name(Topic::Weights)?).event().open();
            match r {
                Ok(_) => return Ok(true),
                Err(e) if start.elapsed() >= timeout => {
                    return Err(BusError::Timeout {
                        what: format!("no simulator of run '{}' appeared", self.run),
                        waited: timeout,
                        hint: format!("start it (same run id and {SHM_DOMAIN_ENV}); iceoryx2 says {e}"),
                    });
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }

    fn open_events(&self, t: Topic) -> Result<event::PortFactory<Ipc>, BusError> {
        self.node.service_builder(&self.name(t)?).event().open().map_err(iox(format!("open {} events", t.name())))
    }

    /// A notifier of topic `t`'s event service, to wake its readers after a send.
    pub fn notifier(&self, t: Topic) -> Result<Notifier<Ipc>, BusError> {
        self.open_events(t)?.notifier_builder().create().map_err(iox(format!("{} notifier", t.name())))
    }

    /// A listener of topic `t`'s event service, to block on (see [`wait`]).
    pub fn listener(&self, t: Topic) -> Result<Listener<Ipc>, BusError> {
        self.open_events(t)?.listener_builder().create().map_err(iox(format!("{} listener", t.name())))
    }

    /// Creates a pub-sub service of this run with the given limits.
    fn create<T: std::fmt::Debug + ZeroCopySend>(
        &self,
        t: Topic,
        q: Qos,
    ) -> Result<pubsub::PortFactory<Ipc, T, ()>, BusError> {
        self.node
            .service_builder(&self.name(t)?)
            .publish_subscribe::<T>()
            .max_publishers(q.publishers)
            .max_subscribers(q.subscribers)
            .max_nodes(q.nodes)
            .subscriber_max_buffer_size(q.buffer)
            .enable_safe_overflow(q.overwrite)
            .create()
            .map_err(iox(format!("cannot create the {} service", t.name())))
    }

    /// Opens an existing pub-sub service of this run (the simulator created it).
    fn open<T: std::fmt::Debug + ZeroCopySend>(&self, t: Topic) -> Result<pubsub::PortFactory<Ipc, T, ()>, BusError> {
        self.node
            .service_builder(&self.name(t)?)
            .publish_subscribe::<T>()
            .open()
            .map_err(iox(format!("open the {} service", t.name())))
    }

    /// The state service (a slice type, which `open` cannot name).
    fn open_states(&self) -> Result<pubsub::PortFactory<Ipc, [UavState], ()>, BusError> {
        self.node
            .service_builder(&self.name(Topic::State)?)
            .publish_subscribe::<[UavState]>()
            .open()
            .map_err(iox("open the state service"))
    }

    /// Every UAV's state of each step, as one slice (leader first).
    pub fn state_subscriber(&self) -> Result<Subscriber<Ipc, [UavState], ()>, BusError> {
        let s = self.open_states()?;
        s.subscriber_builder().create().map_err(iox("state subscriber"))
    }

    /// For a follower flying a vehicle in one plane: its own state of each step, a slice
    /// of one, for the other followers' neighbour slots.
    pub fn peer_state_publisher(&self) -> Result<Publisher<Ipc, [UavState], ()>, BusError> {
        let s = self.open_states()?;
        s.publisher_builder().initial_max_slice_len(1).create().map_err(iox("peer state publisher"))
    }

    /// For the leader process: one broadcast per control step.
    pub fn broadcast_publisher(&self) -> Result<Publisher<Ipc, LeaderBroadcast, ()>, BusError> {
        let s = self.open::<LeaderBroadcast>(Topic::Broadcast)?;
        s.publisher_builder().create().map_err(iox("broadcast publisher"))
    }

    /// The leader's broadcast, for the followers (and observers).
    pub fn broadcast_subscriber(&self) -> Result<Subscriber<Ipc, LeaderBroadcast, ()>, BusError> {
        let s = self.open::<LeaderBroadcast>(Topic::Broadcast)?;
        s.subscriber_builder().create().map_err(iox("broadcast subscriber"))
    }

    /// A roll-command publisher (the leader's or a follower's; also carries [`Hello`]s).
    pub fn command_publisher(&self) -> Result<Publisher<Ipc, RollCommand, ()>, BusError> {
        let s = self.open::<RollCommand>(Topic::Command)?;
        s.publisher_builder().create().map_err(iox("command publisher"))
    }

    /// Commands for a reader other than the simulator (a gateway, a lockstep leader).
    pub fn command_subscriber(&self) -> Result<Subscriber<Ipc, RollCommand, ()>, BusError> {
        let s = self.open::<RollCommand>(Topic::Command)?;
        s.subscriber_builder().create().map_err(iox("command subscriber"))
    }
}

impl Bus {
    /// A follower's transition publisher: a full learner buffer refuses the sample (see
    /// [`deliver`]), never overwrites one.
    pub fn transition_publisher(&self) -> Result<Publisher<Ipc, TransitionMsg, ()>, BusError> {
        let s = self.open::<TransitionMsg>(Topic::Transition)?;
        // Never overwritten: a full buffer refuses the sample, and the follower decides
        // (see `deliver`): wait while the learner is alive, drop and count when it is not.
        s.publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(iox("transition publisher"))
    }

    /// The learner's transition subscriber, buffering 256 per follower.
    pub fn transition_subscriber(&self) -> Result<Subscriber<Ipc, TransitionMsg, ()>, BusError> {
        let s = self.open::<TransitionMsg>(Topic::Transition)?;
        s.subscriber_builder().buffer_size(TRANSITION_BUFFER).create().map_err(iox("transition subscriber"))
    }

    /// The learner's metrics publisher (one message per follower-episode).
    pub fn metrics_publisher(&self) -> Result<Publisher<Ipc, LearnerMetricsMsg, ()>, BusError> {
        self.open::<LearnerMetricsMsg>(Topic::Metrics)?.publisher_builder().create().map_err(iox("metrics publisher"))
    }

    /// Metrics for recorders; a reader that falls behind loses the oldest.
    pub fn metrics_subscriber(&self) -> Result<Subscriber<Ipc, LearnerMetricsMsg, ()>, BusError> {
        self.open::<LearnerMetricsMsg>(Topic::Metrics)?.subscriber_builder().create().map_err(iox("metrics subscriber"))
    }

    fn open_acks(&self) -> Result<pubsub::PortFactory<Ipc, [DurableAck], ()>, BusError> {
        self.node
            .service_builder(&self.name(Topic::Ack)?)
            .publish_subscribe::<[DurableAck]>()
            .open()
            .map_err(iox("open the ack service"))
    }

    /// The learner's acknowledgements publisher, for `followers` followers.
    pub fn ack_publisher(&self, followers: usize) -> Result<Publisher<Ipc, [DurableAck], ()>, BusError> {
        self.open_acks()?
            .publisher_builder()
            .initial_max_slice_len(followers.max(1))
            .create()
            .map_err(iox("ack publisher"))
    }

    /// A follower's view of the learner's acknowledgements: the newest slice, also to a
    /// follower that joins late.
    pub fn ack_subscriber(&self) -> Result<Subscriber<Ipc, [DurableAck], ()>, BusError> {
        self.open_acks()?.subscriber_builder().history_request(1).create().map_err(iox("ack subscriber"))
    }

    fn open_weights(&self) -> Result<pubsub::PortFactory<Ipc, [f32], WeightsHeader>, BusError> {
        self.node
            .service_builder(&self.name(Topic::Weights)?)
            .publish_subscribe::<[f32]>()
            .user_header::<WeightsHeader>()
            .open()
            .map_err(iox("open the weights service"))
    }

    /// The learner's weights publisher for a network of `len` parameters.
    pub fn weights_publisher(&self, len: usize) -> Result<Publisher<Ipc, [f32], WeightsHeader>, BusError> {
        self.open_weights()?.publisher_builder().initial_max_slice_len(len).create().map_err(iox("weights publisher"))
    }

    /// A follower's weights subscriber: the newest blob, also to a follower that joins late.
    pub fn weights_subscriber(&self) -> Result<Subscriber<Ipc, [f32], WeightsHeader>, BusError> {
        self.open_weights()?.subscriber_builder().history_request(1).create().map_err(iox("weights subscriber"))
    }
}

/// Publishes one weights blob (loaned from shared memory, written once) and wakes readers.
pub fn publish_weights(
    p: &Publisher<Ipc, [f32], WeightsHeader>,
    ev: &Notifier<Ipc>,
    header: WeightsHeader,
    params: &[f32],
) -> Result<(), BusError> {
    let mut sample = p.loan_slice_uninit(params.len()).map_err(iox("loan a weights blob"))?;
    *sample.user_header_mut() = header;
    let sample = sample.write_from_slice(params);
    sample.send().map_err(iox("send weights"))?;
    ev.notify().map_err(iox("notify weights"))?;
    Ok(())
}

/// Publishes every follower's acknowledgement as one slice.
pub fn publish_acks(p: &Publisher<Ipc, [DurableAck], ()>, acks: &[DurableAck]) -> Result<(), BusError> {
    if acks.is_empty() {
        return Ok(());
    }
    let sample = p.loan_slice_uninit(acks.len()).map_err(iox("loan an ack slice"))?;
    sample.write_from_fn(|i| acks[i]).send().map_err(iox("send acks"))?;
    Ok(())
}

/// The simulator's ports.
pub struct SimulatorPorts {
    /// Every UAV's state, one slice per step.
    pub state: Publisher<Ipc, [UavState], ()>,
    /// Wakes the state's readers.
    pub state_ev: Notifier<Ipc>,
    /// The roll commands and hellos of the leader and the followers.
    pub commands: Subscriber<Ipc, RollCommand, ()>,
    /// Woken by a command.
    pub command_ev: Listener<Ipc>,
    /// Wakes the learner (at shutdown, so that it sees the final state).
    pub transition_ev: Notifier<Ipc>,
    /// A service lives while someone holds it: the simulator holds all of its run's.
    _services: Services,
}

struct Services {
    _state: pubsub::PortFactory<Ipc, [UavState], ()>,
    _broadcast: pubsub::PortFactory<Ipc, LeaderBroadcast, ()>,
    _command: pubsub::PortFactory<Ipc, RollCommand, ()>,
    _transition: pubsub::PortFactory<Ipc, TransitionMsg, ()>,
    _weights: pubsub::PortFactory<Ipc, [f32], WeightsHeader>,
    _metrics: pubsub::PortFactory<Ipc, LearnerMetricsMsg, ()>,
    _ack: pubsub::PortFactory<Ipc, [DurableAck], ()>,
    _events: Vec<event::PortFactory<Ipc>>,
}

/// Sends one value and wakes the topic's listeners.
pub fn send<T: std::fmt::Debug + ZeroCopySend + Copy>(
    p: &Publisher<Ipc, T, ()>,
    ev: &Notifier<Ipc>,
    value: T,
) -> Result<(), BusError> {
    p.send_copy(value).map_err(iox("send"))?;
    ev.notify().map_err(iox("notify"))?;
    Ok(())
}

/// How long a follower waits for room in the learner's buffer before it takes the learner
/// for gone (a learner killed with SIGKILL keeps its full buffer forever).
pub const LEARNER_PATIENCE: Duration = Duration::from_secs(2);

/// Delivers one transition to the learner. While the learner's buffer is full the follower
/// waits (backpressure: nothing is lost while the learner lives); after `LEARNER_PATIENCE`
/// without room it returns false, and the caller counts the transition as dropped and stops
/// waiting (`patient = false`) until a delivery succeeds again (a restarted learner).
pub fn deliver(
    p: &Publisher<Ipc, TransitionMsg, ()>,
    ev: &Notifier<Ipc>,
    t: TransitionMsg,
    patient: &mut bool,
) -> Result<bool, BusError> {
    let start = Instant::now();
    loop {
        let n = p.send_copy(t).map_err(iox("send a transition"))?;
        if n > 0 {
            ev.notify().map_err(iox("notify"))?;
            *patient = true;
            return Ok(true);
        }
        if !*patient || start.elapsed() >= LEARNER_PATIENCE {
            *patient = false;
            // Look for a (new) learner before the next try.
            refresh(p)?;
            return Ok(false);
        }
        std::thread::sleep(Duration::from_micros(100));
    }
}

/// A process's hello to the simulator (the start-up handshake). A new publisher can count
/// the simulator's subscriber before the connection is really up, and a sample sent then is
/// dropped without a word (the field notes saw it; so did our tests under load): callers
/// repeat the hello until the simulator's first message shows it was heard.
pub struct Hello {
    uav: u32,
    last: Option<Instant>,
}

/// How often an unanswered hello is repeated.
const HELLO_EVERY: Duration = Duration::from_millis(100);

impl Hello {
    /// A hello from UAV `uav` (0 the leader, 1..N a follower), not yet sent.
    pub fn new(uav: u32) -> Self {
        Hello { uav, last: None }
    }

    /// Sends the hello if it is due (the first time, then every 100 ms until `answered`).
    pub fn poke(&mut self, p: &Publisher<Ipc, RollCommand, ()>, ev: &Notifier<Ipc>) -> Result<(), BusError> {
        if self.last.is_none_or(|t| t.elapsed() >= HELLO_EVERY) {
            refresh(p)?;
            let tick = crate::types::Tick {
                protocol: crate::types::PROTOCOL_VERSION,
                flags: crate::types::flags::HELLO,
                ..Default::default()
            };
            send(p, ev, RollCommand { tick, uav: self.uav, ..Default::default() })?;
            self.last = Some(Instant::now());
        }
        Ok(())
    }
}

/// Refreshes a publisher's view of its subscribers (after a handshake: a subscriber that
/// connected since the last send would otherwise miss the next sample).
pub fn refresh<P: UpdateConnections>(p: &P) -> Result<(), BusError> {
    p.update_connections().map_err(iox("update connections"))
}

/// The longest a reader sleeps on an event before it looks at its buffers anyway.
///
/// Seen here: after a process of a run was killed with SIGKILL and another process on the
/// machine created a node (which cleans up dead nodes), a live listener could miss a
/// notification while the sample sat in its subscriber's buffer. Readers therefore wait in
/// slices and check their buffers after each: a lost wake-up costs at most one slice,
/// never a stalled flock, and an idle reader still wakes only 20 times a second.
pub const WAIT_SLICE: Duration = Duration::from_millis(50);

/// Blocks until the listener is notified or `timeout` (at most [`WAIT_SLICE`]) passes;
/// true if notified. Callers check their subscribers either way.
pub fn wait(l: &Listener<Ipc>, timeout: Duration) -> Result<bool, BusError> {
    match l.timed_wait(|_| {}, timeout.min(WAIT_SLICE)) {
        Ok(n) => Ok(n > 0),
        // A signal cut the wait short: not a failure of the bus. A process that handles the
        // signal has set its stop flag, and its loop looks at it (and at its buffers) as
        // after any wake-up; one that does not was ended by the signal already.
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(false),
        Err(e) => Err(iox("wait for an event")(e)),
    }
}
