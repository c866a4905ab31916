//! Opening the run's services (the simulator created them) and the typed ports on them:
//! each process asks for the publishers, subscribers, notifiers and listeners it uses.

use super::qos::TRANSITION_BUFFER;
use super::{Bus, BusError, Ipc, Topic, iox};
use crate::types::{
    DurableAck, LeaderBroadcast, LearnerMetricsMsg, RollCommand, TransitionMsg, UavState, WeightsHeader,
};
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe as pubsub};

impl Bus {
    fn open_events(&self, t: Topic) -> Result<event::PortFactory<Ipc>, BusError> {
        self.node.service_builder(&self.name(t)?).event().open().map_err(iox(format!("open {} events", t.name())))
    }

    /// A notifier of topic `t`'s event service, to wake its readers after a send.
    pub fn notifier(&self, t: Topic) -> Result<Notifier<Ipc>, BusError> {
        self.open_events(t)?.notifier_builder().create().map_err(iox(format!("{} notifier", t.name())))
    }

    /// A listener of topic `t`'s event service, to block on (see [`wait`](super::wait)).
    pub fn listener(&self, t: Topic) -> Result<Listener<Ipc>, BusError> {
        self.open_events(t)?.listener_builder().create().map_err(iox(format!("{} listener", t.name())))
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

    /// A roll-command publisher (the leader's or a follower's; also carries [`Hello`](super::Hello)s).
    pub fn command_publisher(&self) -> Result<Publisher<Ipc, RollCommand, ()>, BusError> {
        let s = self.open::<RollCommand>(Topic::Command)?;
        s.publisher_builder().create().map_err(iox("command publisher"))
    }

    /// Commands for a reader other than the simulator (a gateway, a lockstep leader).
    pub fn command_subscriber(&self) -> Result<Subscriber<Ipc, RollCommand, ()>, BusError> {
        let s = self.open::<RollCommand>(Topic::Command)?;
        s.subscriber_builder().create().map_err(iox("command subscriber"))
    }

    // The learner's topics: transitions, metrics, acknowledgements, weights.

    /// A follower's transition publisher: a full learner buffer refuses the sample (see
    /// [`deliver`](super::deliver)), never overwrites one.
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
