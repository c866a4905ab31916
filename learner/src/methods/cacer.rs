//! CACER: Algorithm 1 with Algorithm 2, uniform experience replay over one buffer D.

use super::{ACTOR_REPLAY_RNG, Rngs};
use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::method::{Method, MethodKind, MethodMetrics, UpdateStats};
use crate::nets::{OneBatchUpdate, Trained};
use crate::schedule::Schedule;
use nn::{Activation, Mlp, MlpSpec};
use rand_chacha::ChaCha8Rng;
use replay::{Transition, UniformBuffer};

/// CACER: Algorithm 1 with Algorithm 2, one uniform replay buffer D.
pub struct Cacer {
    gamma: f32,
    batch_size: usize,
    reward_scale: f32,
    actor: Trained,
    critic: Trained,
    buffer: UniformBuffer,
    rng: ChaCha8Rng,
    slots: Vec<usize>,
    step: OneBatchUpdate,
    metrics: MethodMetrics,
}

impl Cacer {
    /// CACER with the settings of `cfg`, discount `gamma` (Eq. 7), the run's streams and
    /// observations of `inputs` values.
    pub fn new(cfg: &LearnerConfig, gamma: f64, mut rngs: Rngs, inputs: usize) -> Result<Self, replay::ReplayError> {
        let team = crate::nets::team(cfg.threads);
        Ok(Cacer {
            gamma: gamma as f32,
            batch_size: cfg.batch,
            reward_scale: cfg.reward_scale as f32,
            actor: Trained::new(MlpSpec::deep(inputs, Activation::Tanh), &mut rngs.init).with_team(&team),
            critic: Trained::new(MlpSpec::deep(inputs, Activation::Identity), &mut rngs.init).with_team(&team),
            // Algorithm 1, line 1: an empty buffer D of capacity N.
            buffer: UniformBuffer::new(cfg.capacity, inputs)?,
            rng: rngs.actor,
            slots: Vec::new(),
            step: OneBatchUpdate::with_team(&team),
            metrics: MethodMetrics::default(),
        })
    }
}

impl Method for Cacer {
    fn kind(&self) -> MethodKind {
        MethodKind::Cacer
    }

    fn actor(&self) -> &Mlp {
        &self.actor.net
    }

    fn critic(&self) -> &Mlp {
        &self.critic.net
    }

    fn insert(&mut self, t: Transition<'_>, _s: &Schedule) {
        // Algorithm 2, lines 1-2: the ring drops the oldest tuple when full.
        self.buffer.push(t);
    }

    fn update(&mut self, s: &Schedule) -> Option<UpdateStats> {
        if self.buffer.len() < self.batch_size {
            return None;
        }
        // Line 4: a uniform mini-batch of N_b tuples.
        self.buffer.sample(self.batch_size, &mut self.rng, &mut self.slots);
        let buffer = &self.buffer;
        self.step.batch.gather(self.slots.iter().map(|&i| (buffer.get(i), 1.0)), self.reward_scale);
        // Lines 5-10: delta (Eq. 7), D', the actor (Eq. 8) and the critic (Eq. 6).
        let stats = self.step.run(&mut self.actor, &mut self.critic, self.gamma, s);
        self.metrics.updates += 1;
        self.metrics.last = stats;
        Some(stats)
    }

    fn metrics(&self) -> MethodMetrics {
        MethodMetrics { actor_buffer: self.buffer.len(), critic_buffer: self.buffer.len(), ..self.metrics }
    }

    fn save(&self, ck: &mut Checkpoint) {
        ck.put_trained("actor", &self.actor);
        ck.put_trained("critic", &self.critic);
        ck.put_ring("buffer", &self.buffer.state());
        ck.put_rng(ACTOR_REPLAY_RNG, &self.rng);
        ck.put_u64("method.updates", &[self.metrics.updates]);
    }

    fn load(&mut self, ck: &Checkpoint) -> Result<(), CheckpointError> {
        // The buffer first: one of another width says so, rather than the networks' sizes.
        let buffer = ck.ring("buffer", self.buffer.width())?;
        ck.load_trained("actor", &mut self.actor)?;
        ck.load_trained("critic", &mut self.critic)?;
        self.buffer = UniformBuffer::from_state(self.buffer.capacity(), buffer)
            .map_err(|e| CheckpointError::Invalid { name: "buffer".into(), message: e.to_string() })?;
        self.rng = ck.rng(ACTOR_REPLAY_RNG)?;
        self.metrics.updates = ck.scalar_u64("method.updates")?;
        Ok(())
    }

    fn record_actor_batches(&mut self, on: bool) -> bool {
        self.step.recorder.set(on);
        true
    }

    fn take_actor_batches(&mut self) -> Option<crate::diagnostics::ActorBatchStats> {
        self.step.recorder.take()
    }
}
