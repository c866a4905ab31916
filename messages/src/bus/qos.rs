//! The limits each service of a run is created with, sized for its N UAVs (iceoryx2's
//! defaults of 2 publishers and a buffer of 2 would drop commands of a many-to-one channel).

/// Subscribers a topic may have beyond the ones the runtime needs (recorders, tools).
const SPARE_SUBSCRIBERS: usize = 4;
/// Samples one subscriber buffers per publisher in lockstep (one per tick, plus slack).
const BUFFER: usize = 4;
/// Transitions the learner buffers per follower before the follower has to wait.
pub(super) const TRANSITION_BUFFER: usize = 256;

/// The limits a service is created with.
pub(super) struct Qos {
    pub publishers: usize,
    pub subscribers: usize,
    /// Samples buffered per publisher-subscriber connection.
    pub buffer: usize,
    /// Whether a full buffer drops its oldest sample (else the new one is refused).
    pub overwrite: bool,
    pub nodes: usize,
    /// Samples a subscriber that connects late can ask for (None: iceoryx2's default).
    pub history: Option<usize>,
}

/// The limits of every service of a run of `uavs` UAVs (leader included).
pub(super) struct RunLimits {
    uavs: usize,
}

impl RunLimits {
    pub fn new(uavs: usize) -> Self {
        RunLimits { uavs }
    }

    /// Subscribers of a topic every process may read.
    fn subscribers(&self) -> usize {
        self.uavs + SPARE_SUBSCRIBERS
    }

    /// Every process opens every service it uses: the simulator, the learner, the leader,
    /// the followers, and spare tools (iceoryx2's default allows 20 nodes per service).
    pub fn nodes(&self) -> usize {
        self.uavs + 2 + SPARE_SUBSCRIBERS
    }

    /// Notifiers and listeners of each event service.
    pub fn event_ports(&self) -> usize {
        self.uavs + SPARE_SUBSCRIBERS
    }

    /// The longest state slice: one state per UAV.
    pub fn uavs(&self) -> usize {
        self.uavs
    }

    /// States: the simulator (or a gateway, or a vehicle leader), and in one plane on the
    /// plants every follower sharing its own state (`peer_state_publisher`).
    pub fn state(&self) -> Qos {
        self.lockstep(self.uavs + 1, self.subscribers(), BUFFER)
    }

    pub fn broadcast(&self) -> Qos {
        self.lockstep(2, self.subscribers(), BUFFER)
    }

    pub fn command(&self) -> Qos {
        self.lockstep(self.uavs + SPARE_SUBSCRIBERS, 1 + SPARE_SUBSCRIBERS, BUFFER * 2)
    }

    /// Transitions are never overwritten: a full buffer makes the follower wait.
    pub fn transition(&self) -> Qos {
        Qos {
            overwrite: false,
            ..self.lockstep(self.uavs + SPARE_SUBSCRIBERS, 1 + SPARE_SUBSCRIBERS, TRANSITION_BUFFER)
        }
    }

    /// Metrics feed recordings: newest wins if a reader falls behind.
    pub fn metrics(&self) -> Qos {
        self.lockstep(1 + SPARE_SUBSCRIBERS, 1 + SPARE_SUBSCRIBERS, 256)
    }

    /// Acknowledgements and weights: the newest is all a follower needs (history 1: a
    /// follower that starts late or again gets it at once).
    pub fn newest_only(&self) -> Qos {
        Qos { history: Some(1), ..self.lockstep(1 + SPARE_SUBSCRIBERS, self.subscribers(), 2) }
    }

    /// A one-per-step value: the oldest is overwritten when a reader's buffer is full.
    fn lockstep(&self, publishers: usize, subscribers: usize, buffer: usize) -> Qos {
        Qos { publishers, subscribers, buffer, overwrite: true, nodes: self.nodes(), history: None }
    }
}
