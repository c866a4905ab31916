//! One file per method of the paper (CACER and CACER-P one generic method over its buffer).

pub mod cacer;
pub mod cacer_dp;
pub mod cacla;
pub mod ddpg;

use rand_chacha::ChaCha8Rng;
use simulator::{EpisodeId, Purpose};

/// The learner's random streams: network initialisation, and mini-batch sampling for the
/// actor's (or the only) buffer and for the critic's buffer of CACER-DP (separate, so that
/// the two halves can run in parallel without changing what either draws).
pub struct Rngs {
    /// Network initialisation.
    pub init: ChaCha8Rng,
    /// Mini-batches of the actor's (or the only) buffer.
    pub actor: ChaCha8Rng,
    /// Mini-batches of CACER-DP's critic buffer.
    pub critic: ChaCha8Rng,
}

impl Rngs {
    /// The streams of run seed `seed`.
    pub fn new(seed: u64) -> Self {
        let run = EpisodeId::train(seed, 0);
        Rngs {
            init: run.stream(0, Purpose::NetworkInit),
            actor: run.stream(0, Purpose::ActorReplay),
            critic: run.stream(0, Purpose::CriticReplay),
        }
    }
}

/// The checkpoint name of the actor's (or the only) replay stream and of the critic's.
pub(crate) const ACTOR_REPLAY_RNG: &str = "rng.actor_replay";
pub(crate) const CRITIC_REPLAY_RNG: &str = "rng.critic_replay";
