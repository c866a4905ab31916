//! The simulator creates every service of its run (the others open them: what they ask for
//! is a minimum, so they need not know N), and holds them while the run lasts.

use super::qos::{Qos, RunLimits};
use super::{Bus, BusError, Ipc, SHM_DOMAIN_ENV, Topic, iox};
use crate::types::{
    DurableAck, LeaderBroadcast, LearnerMetricsMsg, RollCommand, TransitionMsg, UavState, WeightsHeader,
};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::Builder;
use iceoryx2::service::port_factory::{event, publish_subscribe as pubsub};
use std::fmt::Debug;
use std::time::{Duration, Instant};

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
    state: pubsub::PortFactory<Ipc, [UavState], ()>,
    _broadcast: pubsub::PortFactory<Ipc, LeaderBroadcast, ()>,
    command: pubsub::PortFactory<Ipc, RollCommand, ()>,
    _transition: pubsub::PortFactory<Ipc, TransitionMsg, ()>,
    _weights: pubsub::PortFactory<Ipc, [f32], WeightsHeader>,
    _metrics: pubsub::PortFactory<Ipc, LearnerMetricsMsg, ()>,
    _ack: pubsub::PortFactory<Ipc, [DurableAck], ()>,
    _events: Vec<event::PortFactory<Ipc>>,
}

/// The topics with an event service, in the order they are created: the weights' last,
/// which [`Bus::wait_for_services`] relies on.
const EVENT_TOPICS: [Topic; 5] = [Topic::State, Topic::Broadcast, Topic::Command, Topic::Transition, Topic::Weights];

/// A pub-sub service builder with the limits `q`.
fn limited<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend>(
    b: Builder<P, H, Ipc>,
    q: &Qos,
) -> Builder<P, H, Ipc> {
    let b = b
        .max_publishers(q.publishers)
        .max_subscribers(q.subscribers)
        .max_nodes(q.nodes)
        .subscriber_max_buffer_size(q.buffer);
    let b = match q.history {
        Some(h) => b.history_size(h),
        None => b,
    };
    b.enable_safe_overflow(q.overwrite)
}

impl Bus {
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

    /// Creates the services (pub-sub first, then the events), then the simulator's ports.
    fn try_create_services(&self, uavs: usize) -> Result<SimulatorPorts, BusError> {
        let limits = RunLimits::new(uavs);
        let services = self.create_pubsub_services(&limits)?;
        let services = Services { _events: self.create_event_services(&limits)?, ..services };
        Ok(SimulatorPorts {
            state: services
                .state
                .publisher_builder()
                .initial_max_slice_len(limits.uavs())
                .create()
                .map_err(iox("state publisher"))?,
            commands: services.command.subscriber_builder().create().map_err(iox("command subscriber"))?,
            state_ev: self.notifier(Topic::State)?,
            command_ev: self.listener(Topic::Command)?,
            transition_ev: self.notifier(Topic::Transition)?,
            _services: services,
        })
    }

    /// Every pub-sub service of the run, in the order: state, broadcast, command,
    /// transition, metrics, acknowledgements, weights.
    fn create_pubsub_services(&self, limits: &RunLimits) -> Result<Services, BusError> {
        let state = limited(
            self.node.service_builder(&self.name(Topic::State)?).publish_subscribe::<[UavState]>(),
            &limits.state(),
        )
        .create()
        .map_err(iox("cannot create the state service (is another simulator running with this run id?)"))?;
        let broadcast = self.create::<LeaderBroadcast>(Topic::Broadcast, &limits.broadcast())?;
        let command = self.create::<RollCommand>(Topic::Command, &limits.command())?;
        let transition = self.create::<TransitionMsg>(Topic::Transition, &limits.transition())?;
        let metrics = self.create::<LearnerMetricsMsg>(Topic::Metrics, &limits.metrics())?;
        // Acknowledgements: one slice of every follower's.
        let ack = limited(
            self.node.service_builder(&self.name(Topic::Ack)?).publish_subscribe::<[DurableAck]>(),
            &limits.newest_only(),
        )
        .create()
        .map_err(iox("cannot create the ack service"))?;
        // Weights: a new blob may replace an unread old one.
        let weights = limited(
            self.node
                .service_builder(&self.name(Topic::Weights)?)
                .publish_subscribe::<[f32]>()
                .user_header::<WeightsHeader>(),
            &limits.newest_only(),
        )
        .create()
        .map_err(iox("cannot create the weights service"))?;
        Ok(Services {
            state,
            _broadcast: broadcast,
            command,
            _transition: transition,
            _weights: weights,
            _metrics: metrics,
            _ack: ack,
            _events: Vec::new(),
        })
    }

    /// The event service of each topic that readers block on.
    fn create_event_services(&self, limits: &RunLimits) -> Result<Vec<event::PortFactory<Ipc>>, BusError> {
        let mut events = Vec::new();
        for t in EVENT_TOPICS {
            events.push(
                self.node
                    .service_builder(&self.name(t)?)
                    .event()
                    .max_notifiers(limits.event_ports())
                    .max_listeners(limits.event_ports())
                    .max_nodes(limits.nodes())
                    .create()
                    .map_err(iox(format!("cannot create the {} event service", t.name())))?,
            );
        }
        Ok(events)
    }

    /// Creates a pub-sub service of this run with the given limits.
    fn create<T: Debug + ZeroCopySend>(&self, t: Topic, q: &Qos) -> Result<pubsub::PortFactory<Ipc, T, ()>, BusError> {
        limited(self.node.service_builder(&self.name(t)?).publish_subscribe::<T>(), q)
            .create()
            .map_err(iox(format!("cannot create the {} service", t.name())))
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
}
