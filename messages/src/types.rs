//! The messages. Units: metres, radians, seconds; `f64` throughout the plant state.

use iceoryx2::prelude::*;

/// Bumped whenever any message below changes layout or meaning.
pub const PROTOCOL_VERSION: u32 = 4;

/// Bits of `flags`.
pub mod flags {
    /// The first control step of an episode.
    pub const EPISODE_START: u32 = 1;
    /// The simulator is shutting down: no more steps follow.
    pub const SHUTDOWN: u32 = 2;
    /// A command that only announces its sender (the start-up handshake).
    pub const HELLO: u32 = 4;
    /// The state after an episode's last control step: no command is due, but followers
    /// that learn send the episode's last transition.
    pub const EPISODE_END: u32 = 8;
    /// A step of a flight's MISSION phase (the paper's Section 4.3: every UAV flies its own
    /// predefined path). Neither phase bit: OFFBOARD, the formation flies (as in training).
    pub const PHASE_MISSION: u32 = 16;
    /// A step of a flight's RETURN phase: every UAV flies home.
    pub const PHASE_RETURN: u32 = 32;
}

/// Which seed family an episode belongs to (mirrors `simulator::Family`).
pub const FAMILY_TRAIN: u32 = 1;
/// Family of a test episode (the test seeds of the Table 2 protocol); training is [`FAMILY_TRAIN`].
pub const FAMILY_TEST: u32 = 2;

/// Where one episode step stands: sent with every state, broadcast and command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
pub struct Tick {
    /// [`PROTOCOL_VERSION`] of the sender; a reader refuses any other ([`check_protocol`]).
    pub protocol: u32,
    /// [`FAMILY_TRAIN`] or [`FAMILY_TEST`].
    pub family: u32,
    /// Run seed (training) or test seed (test episodes).
    pub seed: u64,
    /// Episode index within its family and seed, from 0.
    pub episode: u64,
    /// Control step within the episode, from 0.
    pub step: u32,
    /// Bits of the `flags` module: episode start and end, shutdown, hello, flight phase.
    pub flags: u32,
}

impl Tick {
    /// Whether both name the same control step of the same episode (protocol and flags aside).
    pub fn same_step(&self, other: &Tick) -> bool {
        self.family == other.family
            && self.seed == other.seed
            && self.episode == other.episode
            && self.step == other.step
    }
}

/// One UAV's state at the start of a control step, as the simulator publishes it
/// (all UAVs of a tick travel together as one `[UavState]` slice).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("flock.UavState.v1")]
pub struct UavState {
    /// The control step this state starts.
    pub tick: Tick,
    /// 0 = leader, 1..N followers.
    pub uav: u32,
    /// Padding, written as zero.
    pub _pad: u32,
    /// Position x in the world frame, m.
    pub x: f64,
    /// Position y in the world frame, m.
    pub y: f64,
    /// Heading psi, rad from +x.
    pub psi: f64,
    /// Roll phi, rad.
    pub phi: f64,
    /// Airspeed drawn for the period that just ended (0 at the start of an episode).
    pub airspeed: f64,
}

/// What the paper's leader broadcasts: its state and its roll setpoint for this step.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("flock.LeaderBroadcast.v1")]
pub struct LeaderBroadcast {
    /// The control step the broadcast is for.
    pub tick: Tick,
    /// Leader's position x, m.
    pub x: f64,
    /// Leader's position y, m.
    pub y: f64,
    /// Leader's heading psi, rad from +x.
    pub psi: f64,
    /// Leader's roll phi, rad.
    pub phi: f64,
    /// The leader's roll setpoint r_l for this step, rad (z6 of Eq. 2).
    pub setpoint: f64,
}

/// A roll setpoint for one UAV for one control step.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("flock.RollCommand.v1")]
pub struct RollCommand {
    /// The step (of the broadcast) the command answers.
    pub tick: Tick,
    /// The follower it sets, 1..N.
    pub uav: u32,
    /// Padding, written as zero.
    pub _pad: u32,
    /// Roll setpoint r (rad).
    pub setpoint: f64,
    /// The roll command a_r it came from (rad).
    pub action: f64,
    /// Version of the actor weights that chose it (0: not a learned policy).
    pub weights_version: u64,
}

/// The widest observation a transition carries: SPEC.md's 6 values, then SPEC-FLOCK.md's
/// neighbour slots (5 values each, at most 8 slots: `simulator::config::MAX_NEIGHBOURS`).
pub const MAX_OBSERVATION: usize = 6 + 5 * 8;

/// One transition (z, a, g, z') of one follower, for the learner's buffers.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("flock.Transition.v3")]
pub struct TransitionMsg {
    /// The tick of z (the step the action was taken in).
    pub tick: Tick,
    /// Follower id, 1..N.
    pub follower: u32,
    /// How many values of `z` and `z_next` are the observation (6; 6 + 5 k in one plane);
    /// the rest are zero.
    pub inputs: u32,
    /// Raw observation z (metres, radians; the neighbour slots at network scale), as the
    /// replay buffers store it.
    pub z: [f32; MAX_OBSERVATION],
    /// Action in actor units, [-1, 1].
    pub action: f32,
    /// Reward g of the step (Eq. 5, less SPEC-FLOCK.md's separation term in one plane).
    pub reward: f32,
    /// The next observation z' (same layout as `z`), reached at the end of the control period.
    pub z_next: [f32; MAX_OBSERVATION],
    /// Version of the weights that chose the action.
    pub weights_version: u64,
    /// The follower process that numbered it: a random number, new at every start (0: not
    /// numbered, taken as it comes, never acknowledged).
    pub sender: u64,
    /// Its number: 0, 1, 2, ... per sender (see `reliable`).
    pub seq: u64,
    /// The oldest number the sender still holds (it gave up anything older).
    pub floor: u64,
}

impl Default for TransitionMsg {
    /// SPEC.md's 6-value observation, every value zero.
    fn default() -> Self {
        TransitionMsg {
            tick: Tick::default(),
            follower: 0,
            inputs: 6,
            z: [0.0; MAX_OBSERVATION],
            action: 0.0,
            reward: 0.0,
            z_next: [0.0; MAX_OBSERVATION],
            weights_version: 0,
            sender: 0,
            seq: 0,
            floor: 0,
        }
    }
}

impl TransitionMsg {
    /// Puts the observations `z` and `z_next` (as long as each other, at most
    /// [`MAX_OBSERVATION`]) into the message as f32, the rest zero.
    pub fn set_observations(&mut self, z: &[f64], z_next: &[f64]) {
        assert!(
            z.len() == z_next.len() && z.len() <= MAX_OBSERVATION,
            "observations of {} and {} values",
            z.len(),
            z_next.len()
        );
        self.inputs = z.len() as u32;
        self.z = [0.0; MAX_OBSERVATION];
        self.z_next = [0.0; MAX_OBSERVATION];
        for (d, v) in self.z.iter_mut().zip(z) {
            *d = *v as f32;
        }
        for (d, v) in self.z_next.iter_mut().zip(z_next) {
            *d = *v as f32;
        }
    }

    /// The observation z (its `inputs` values; None if `inputs` is out of range).
    pub fn observation(&self) -> Option<&[f32]> {
        self.z.get(..self.inputs as usize)
    }

    /// The next observation z'.
    pub fn next_observation(&self) -> Option<&[f32]> {
        self.z_next.get(..self.inputs as usize)
    }

    /// The numbers it travels with, if it has any.
    pub fn seq_header(&self) -> Option<crate::reliable::SeqHeader> {
        (self.sender != 0).then_some(crate::reliable::SeqHeader {
            sender: self.sender,
            seq: self.seq,
            floor: self.floor,
        })
    }
}

/// Learner -> followers: where it stands with each follower's numbered transitions
/// (`reliable::Ack`). The learner publishes all of them as one `[DurableAck]` slice after
/// every checkpoint, at once when it misses a transition, and a few times a second.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("flock.DurableAck.v1")]
pub struct DurableAck {
    /// [`PROTOCOL_VERSION`] of the learner.
    pub protocol: u32,
    /// Follower id, 1..N.
    pub follower: u32,
    /// The follower process (its `TransitionMsg::sender`) this answers.
    pub sender: u64,
    /// Every number below this is in a checkpoint the learner wrote: the sender may forget it.
    pub durable: u64,
    /// Transitions of this sender the learner took.
    pub taken: u64,
    /// The next number it takes.
    pub expected: u64,
    /// 1: a later one arrived, send again from `expected`.
    pub gap: u64,
}

impl DurableAck {
    /// The learner's [`Ack`](crate::reliable::Ack) of follower `follower`'s sender, as a message.
    pub fn of(follower: u32, a: &crate::reliable::Ack) -> DurableAck {
        DurableAck {
            protocol: PROTOCOL_VERSION,
            follower,
            sender: a.sender,
            durable: a.processed,
            taken: a.taken,
            expected: a.expected,
            gap: a.gap as u64,
        }
    }

    /// Back to a [`reliable::Ack`](crate::reliable::Ack): `durable` is its `processed`.
    pub fn ack(&self) -> crate::reliable::Ack {
        crate::reliable::Ack {
            sender: self.sender,
            processed: self.durable,
            taken: self.taken,
            expected: self.expected,
            gap: self.gap != 0,
        }
    }
}

/// Learner -> recorders: where training stands, sent at the end of every follower-episode.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("flock.LearnerMetrics.v1")]
pub struct LearnerMetricsMsg {
    /// [`PROTOCOL_VERSION`] of the learner.
    pub protocol: u32,
    /// Padding, written as zero.
    pub _pad: u32,
    /// The world episode and step of the transition that ended the follower-episode.
    pub episode: u64,
    /// Control step of that transition, from 0.
    pub step: u32,
    /// Follower id (1..N) whose follower-episode ended.
    pub follower: u32,
    /// Learner updates run so far.
    pub updates: u64,
    /// Transitions inserted into the buffers so far.
    pub transitions: u64,
    /// Follower-episodes done.
    pub episodes: u64,
    /// Version of the newest weights the learner published.
    pub weights_version: u64,
    /// Versions between the newest weights and the ones that chose the latest transition.
    pub policy_lag: u64,
    /// Transitions refused so far (every reason).
    pub rejected: u64,
    /// Transitions held in the actor's buffer (D1 of CACER-DP; the one buffer otherwise).
    pub actor_buffer: u64,
    /// Transitions held in the critic's buffer (D2 of CACER-DP; the one buffer otherwise).
    pub critic_buffer: u64,
    /// Running TD variance of Eq. 14 (CACER-DP; 0 otherwise).
    pub td_variance: f64,
    /// Actor loss of the latest update (Eq. 8's weighted squared error; DDPG: -mean Q).
    pub actor_loss: f32,
    /// Critic loss of the latest update: mean squared TD error (Eq. 7), importance-weighted
    /// for the prioritised methods.
    pub critic_loss: f32,
    /// Mean |delta| (Eq. 7) of the latest critic batch.
    pub td_abs_mean: f32,
    /// Mean reward per step of the follower-episode that just ended.
    pub episode_g: f32,
}

/// Most layer widths a weights header can describe (inputs, hidden layers, outputs).
pub const MAX_LAYER_WIDTHS: usize = 8;

/// Header of a weights blob (the payload is the actor's flat `[f32]` parameter buffer). It
/// carries the actor's shape, so a follower flies whatever network the learner trains.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("flock.WeightsHeader.v2")]
pub struct WeightsHeader {
    /// [`PROTOCOL_VERSION`] of the learner.
    pub protocol: u32,
    /// How many entries of `sizes` are used.
    pub layers: u32,
    /// Increases by one with every blob the learner publishes; 0 is the initial actor.
    pub version: u64,
    /// `nn::MlpSpec::layout_hash` of the network the blob belongs to.
    pub layout_hash: u64,
    /// Exploration sigma the learner's schedule sets now (actor-output units).
    pub sigma: f64,
    /// The actor's layer widths: inputs, hidden layers, outputs; then zeros.
    pub sizes: [u32; MAX_LAYER_WIDTHS],
    /// Activation of the hidden layers and of the output layer: 0 relu, 1 tanh, 2 identity.
    pub hidden: u32,
    /// Activation of the output layer (same codes).
    pub output: u32,
}

/// A refused message: another protocol version.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "message of protocol version {found}, this build speaks version {expected}: run processes of one build together"
)]
pub struct ProtocolMismatch {
    /// The version the message carries.
    pub found: u32,
    /// The version this build speaks ([`PROTOCOL_VERSION`]).
    pub expected: u32,
}

/// Checks a received tick's protocol version.
pub fn check_protocol(t: &Tick) -> Result<(), ProtocolMismatch> {
    if t.protocol == PROTOCOL_VERSION {
        Ok(())
    } else {
        Err(ProtocolMismatch { found: t.protocol, expected: PROTOCOL_VERSION })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_are_fixed() {
        // These sizes are part of the contract (PROTOCOL.md will list the byte layouts).
        assert_eq!(std::mem::size_of::<Tick>(), 32);
        assert_eq!(std::mem::size_of::<UavState>(), 32 + 8 + 5 * 8);
        assert_eq!(std::mem::size_of::<LeaderBroadcast>(), 32 + 5 * 8);
        assert_eq!(std::mem::size_of::<RollCommand>(), 32 + 8 + 3 * 8);
        assert_eq!(std::mem::align_of::<UavState>(), 8);
        assert_eq!(std::mem::size_of::<TransitionMsg>(), 448);
        assert_eq!(std::mem::size_of::<DurableAck>(), 48);
        assert_eq!(std::mem::size_of::<WeightsHeader>(), 72);
    }

    #[test]
    fn other_protocol_versions_are_refused() {
        let t = Tick { protocol: PROTOCOL_VERSION + 1, ..Default::default() };
        let e = check_protocol(&t).unwrap_err().to_string();
        let (theirs, ours) = (format!("version {}", PROTOCOL_VERSION + 1), format!("version {PROTOCOL_VERSION}"));
        assert!(e.contains(&theirs) && e.contains(&ours), "{e}");
        assert!(check_protocol(&Tick { protocol: PROTOCOL_VERSION, ..Default::default() }).is_ok());
    }
}
