//! CACER and CACER-P: Algorithm 1 over one replay buffer, one method generic in that buffer.
//!
//! CACER (Algorithm 2) samples its one buffer D uniformly. CACER-P replaces D by standard
//! proportional prioritised replay (Schaul et al.), Eqs. 10-12: one mini-batch per update
//! serves the actor (its delta > 0 part) and the critic, both weighted by Eq. 12, and every
//! sampled tuple gets priority |delta| + eps (Eq. 11). Everything else is the same update.

use super::{ACTOR_REPLAY_RNG, Rngs};
use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::method::{Method, MethodKind, MethodMetrics, UpdateStats};
use crate::nets::{Batch, OneBatchUpdate, Trained};
use crate::schedule::Schedule;
use nn::{Activation, Mlp, MlpSpec};
use rand_chacha::ChaCha8Rng;
use replay::{PrioritizedBuffer, PrioritizedState, ReplayError, RingState, Sampled, Transition, UniformBuffer};

/// The buffer of a CACER method: where transitions go, how a mini-batch is drawn, what the
/// TD errors of an update do to it, and its checkpoint section.
pub trait CacerReplay: Send + Sized {
    /// The method this buffer makes.
    const KIND: MethodKind;
    /// What a checkpoint holds of the buffer, read before the networks (so that a buffer of
    /// another width says so, rather than the networks' sizes).
    type State;
    /// An empty buffer of the settings of `cfg` for observations of `inputs` values.
    fn new(cfg: &LearnerConfig, inputs: usize) -> Result<Self, ReplayError>;
    /// Stores one transition.
    fn push(&mut self, t: Transition<'_>);
    /// Transitions held.
    fn len(&self) -> usize;
    /// Draws a mini-batch of `n` tuples into `batch`.
    fn sample_into(&mut self, n: usize, s: &Schedule, rng: &mut ChaCha8Rng, batch: &mut Batch, reward_scale: f32);
    /// What the TD errors of the update (of the critic before it) do to the sampled tuples.
    fn after_update(&mut self, delta: &[f32]);
    /// Writes the buffer under `key`.
    fn save(&self, ck: &mut Checkpoint, key: &str);
    /// Reads the buffer under `key`.
    fn read(&self, ck: &Checkpoint, key: &str) -> Result<Self::State, CheckpointError>;
    /// Replaces the contents by a state [`CacerReplay::read`] gave.
    fn restore(&mut self, state: Self::State) -> Result<(), ReplayError>;
}

/// CACER's buffer D: uniform replay (Algorithm 2).
pub struct UniformReplay {
    buffer: UniformBuffer,
    slots: Vec<usize>,
}

impl CacerReplay for UniformReplay {
    const KIND: MethodKind = MethodKind::Cacer;
    type State = RingState;

    fn new(cfg: &LearnerConfig, inputs: usize) -> Result<Self, ReplayError> {
        // Algorithm 1, line 1: an empty buffer D of capacity N.
        Ok(UniformReplay { buffer: UniformBuffer::new(cfg.capacity, inputs)?, slots: Vec::new() })
    }

    fn push(&mut self, t: Transition<'_>) {
        // Algorithm 2, lines 1-2: the ring drops the oldest tuple when full.
        self.buffer.push(t);
    }

    fn len(&self) -> usize {
        self.buffer.len()
    }

    fn sample_into(&mut self, n: usize, _s: &Schedule, rng: &mut ChaCha8Rng, batch: &mut Batch, reward_scale: f32) {
        // Line 4: a uniform mini-batch of N_b tuples.
        self.buffer.sample(n, rng, &mut self.slots);
        let buffer = &self.buffer;
        batch.gather(self.slots.iter().map(|&i| (buffer.get(i), 1.0)), reward_scale);
    }

    fn after_update(&mut self, _delta: &[f32]) {}

    fn save(&self, ck: &mut Checkpoint, key: &str) {
        ck.put_ring(key, &self.buffer.state());
    }

    fn read(&self, ck: &Checkpoint, key: &str) -> Result<RingState, CheckpointError> {
        ck.ring(key, self.buffer.width())
    }

    fn restore(&mut self, state: RingState) -> Result<(), ReplayError> {
        self.buffer = UniformBuffer::from_state(self.buffer.capacity(), state)?;
        Ok(())
    }
}

/// CACER-P's buffer: proportional prioritised replay (Eqs. 10-12).
pub struct PrioritizedReplay {
    buffer: PrioritizedBuffer,
    sampled: Vec<Sampled>,
    eps: f64,
    lambda: f64,
}

impl CacerReplay for PrioritizedReplay {
    const KIND: MethodKind = MethodKind::CacerP;
    type State = PrioritizedState;

    fn new(cfg: &LearnerConfig, inputs: usize) -> Result<Self, ReplayError> {
        Ok(PrioritizedReplay {
            buffer: PrioritizedBuffer::new(cfg.capacity, inputs, cfg.lambda)?,
            sampled: Vec::new(),
            eps: cfg.priority_eps,
            lambda: cfg.lambda,
        })
    }

    fn push(&mut self, t: Transition<'_>) {
        // New tuples enter with the largest priority seen so far.
        self.buffer.push(t);
    }

    fn len(&self) -> usize {
        self.buffer.len()
    }

    fn sample_into(&mut self, n: usize, s: &Schedule, rng: &mut ChaCha8Rng, batch: &mut Batch, reward_scale: f32) {
        // Eq. 10 sampling with the Eq. 12 weights.
        self.buffer.sample(n, s.eta, rng, &mut self.sampled);
        let buffer = &self.buffer;
        batch.gather(self.sampled.iter().map(|x| (buffer.get(x.slot), x.weight)), reward_scale);
    }

    fn after_update(&mut self, delta: &[f32]) {
        // Eq. 11: p = |delta| + eps, from the TD errors of the critic before this update.
        for (x, d) in self.sampled.iter().zip(delta) {
            self.buffer.update_priority(x.slot, d.abs() as f64 + self.eps);
        }
    }

    fn save(&self, ck: &mut Checkpoint, key: &str) {
        ck.put_prioritized(key, &self.buffer.state());
    }

    fn read(&self, ck: &Checkpoint, key: &str) -> Result<PrioritizedState, CheckpointError> {
        ck.prioritized(key, self.buffer.width())
    }

    fn restore(&mut self, state: PrioritizedState) -> Result<(), ReplayError> {
        self.buffer = PrioritizedBuffer::from_state(self.buffer.capacity(), self.lambda, state)?;
        Ok(())
    }
}

/// CACER (with [`UniformReplay`]) or CACER-P (with [`PrioritizedReplay`]).
pub struct Cacer<R: CacerReplay> {
    gamma: f32,
    batch_size: usize,
    reward_scale: f32,
    actor: Trained,
    critic: Trained,
    buffer: R,
    rng: ChaCha8Rng,
    step: OneBatchUpdate,
    metrics: MethodMetrics,
}

/// The checkpoint name of the one buffer.
const BUFFER_KEY: &str = "buffer";

impl<R: CacerReplay> Cacer<R> {
    /// The method with the settings of `cfg`, discount `gamma` (Eq. 7), the run's streams and
    /// observations of `inputs` values.
    pub fn new(cfg: &LearnerConfig, gamma: f64, mut rngs: Rngs, inputs: usize) -> Result<Self, ReplayError> {
        let team = crate::nets::team(cfg.threads);
        Ok(Cacer {
            gamma: gamma as f32,
            batch_size: cfg.batch,
            reward_scale: cfg.reward_scale as f32,
            actor: Trained::new(MlpSpec::deep(inputs, Activation::Tanh), &mut rngs.init).with_team(&team),
            critic: Trained::new(MlpSpec::deep(inputs, Activation::Identity), &mut rngs.init).with_team(&team),
            buffer: R::new(cfg, inputs)?,
            rng: rngs.actor,
            step: OneBatchUpdate::with_team(&team),
            metrics: MethodMetrics::default(),
        })
    }
}

impl<R: CacerReplay> Method for Cacer<R> {
    fn kind(&self) -> MethodKind {
        R::KIND
    }

    fn actor(&self) -> &Mlp {
        &self.actor.net
    }

    fn critic(&self) -> &Mlp {
        &self.critic.net
    }

    fn insert(&mut self, t: Transition<'_>, _s: &Schedule) {
        self.buffer.push(t);
    }

    fn update(&mut self, s: &Schedule) -> Option<UpdateStats> {
        if self.buffer.len() < self.batch_size {
            return None;
        }
        self.buffer.sample_into(self.batch_size, s, &mut self.rng, &mut self.step.batch, self.reward_scale);
        // Lines 5-10: delta (Eq. 7), D', the actor (Eq. 8) and the critic (Eq. 6).
        let stats = self.step.run(&mut self.actor, &mut self.critic, self.gamma, s);
        self.buffer.after_update(&self.step.delta);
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
        self.buffer.save(ck, BUFFER_KEY);
        ck.put_rng(ACTOR_REPLAY_RNG, &self.rng);
        ck.put_u64("method.updates", &[self.metrics.updates]);
    }

    fn load(&mut self, ck: &Checkpoint) -> Result<(), CheckpointError> {
        // The buffer first: one of another width says so, rather than the networks' sizes.
        let buffer = self.buffer.read(ck, BUFFER_KEY)?;
        ck.load_trained("actor", &mut self.actor)?;
        ck.load_trained("critic", &mut self.critic)?;
        self.buffer
            .restore(buffer)
            .map_err(|e| CheckpointError::Invalid { name: BUFFER_KEY.into(), message: e.to_string() })?;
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
