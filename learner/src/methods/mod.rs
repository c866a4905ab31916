//! One file per method of the paper.

pub mod cacer;
pub mod cacer_dp;
pub mod cacer_p;
pub mod cacla;
pub mod ddpg;

use crate::checkpoint::{Checkpoint, CheckpointError};
use rand_chacha::ChaCha8Rng;
use simulator::{EpisodeId, Purpose};

/// The learner's random streams: network initialisation, and mini-batch sampling for the
/// actor's and the critic's buffers (separate, so that the two updates can run in parallel
/// without changing what either draws).
pub struct Rngs {
    pub init: ChaCha8Rng,
    pub actor: ChaCha8Rng,
    pub critic: ChaCha8Rng,
}

impl Rngs {
    pub fn new(seed: u64) -> Self {
        let run = EpisodeId::train(seed, 0);
        Rngs {
            init: run.stream(0, Purpose::NetworkInit),
            actor: run.stream(0, Purpose::ActorReplay),
            critic: run.stream(0, Purpose::CriticReplay),
        }
    }
}

pub(crate) fn save_rngs(ck: &mut Checkpoint, actor: &ChaCha8Rng, critic: &ChaCha8Rng) {
    ck.put_rng("rng.actor_replay", actor);
    ck.put_rng("rng.critic_replay", critic);
}

pub(crate) fn load_rngs(ck: &Checkpoint) -> Result<(ChaCha8Rng, ChaCha8Rng), CheckpointError> {
    Ok((ck.rng("rng.actor_replay")?, ck.rng("rng.critic_replay")?))
}
