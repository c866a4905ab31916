//! CACER-P: CACER with standard proportional prioritised replay (Schaul et al.) on one
//! buffer, Eqs. 10-12. One mini-batch per update serves the actor (its delta > 0 part) and
//! the critic, both weighted by Eq. 12; every sampled tuple gets priority |delta| + eps
//! (Eq. 11).

use super::{ACTOR_REPLAY_RNG, Rngs};
use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::method::{Method, MethodKind, MethodMetrics, UpdateStats};
use crate::nets::{OneBatchUpdate, Trained};
use crate::schedule::Schedule;
use nn::{Activation, Mlp, MlpSpec};
use rand_chacha::ChaCha8Rng;
use replay::{PrioritizedBuffer, Sampled, Transition};

/// CACER-P: CACER with proportional prioritised replay on one buffer (Eqs. 10-12).
pub struct CacerP {
    gamma: f32,
    batch_size: usize,
    reward_scale: f32,
    eps: f64,
    lambda: f64,
    actor: Trained,
    critic: Trained,
    buffer: PrioritizedBuffer,
    rng: ChaCha8Rng,
    sampled: Vec<Sampled>,
    step: OneBatchUpdate,
    metrics: MethodMetrics,
}

impl CacerP {
    /// CACER-P with the settings of `cfg`, discount `gamma` (Eq. 7), the run's streams and
    /// observations of `inputs` values.
    pub fn new(cfg: &LearnerConfig, gamma: f64, mut rngs: Rngs, inputs: usize) -> Result<Self, replay::ReplayError> {
        let team = crate::nets::team(cfg.threads);
        Ok(CacerP {
            gamma: gamma as f32,
            batch_size: cfg.batch,
            reward_scale: cfg.reward_scale as f32,
            eps: cfg.priority_eps,
            lambda: cfg.lambda,
            actor: Trained::new(MlpSpec::deep(inputs, Activation::Tanh), &mut rngs.init).with_team(&team),
            critic: Trained::new(MlpSpec::deep(inputs, Activation::Identity), &mut rngs.init).with_team(&team),
            buffer: PrioritizedBuffer::new(cfg.capacity, inputs, cfg.lambda)?,
            rng: rngs.actor,
            sampled: Vec::new(),
            step: OneBatchUpdate::with_team(&team),
            metrics: MethodMetrics::default(),
        })
    }
}

impl Method for CacerP {
    fn kind(&self) -> MethodKind {
        MethodKind::CacerP
    }

    fn actor(&self) -> &Mlp {
        &self.actor.net
    }

    fn critic(&self) -> &Mlp {
        &self.critic.net
    }

    fn insert(&mut self, t: Transition<'_>, _s: &Schedule) {
        // New tuples enter with the largest priority seen so far.
        self.buffer.push(t);
    }

    fn update(&mut self, s: &Schedule) -> Option<UpdateStats> {
        if self.buffer.len() < self.batch_size {
            return None;
        }
        // Eq. 10 sampling with the Eq. 12 weights.
        self.buffer.sample(self.batch_size, s.eta, &mut self.rng, &mut self.sampled);
        let buffer = &self.buffer;
        self.step.batch.gather(self.sampled.iter().map(|x| (buffer.get(x.slot), x.weight)), self.reward_scale);
        let stats = self.step.run(&mut self.actor, &mut self.critic, self.gamma, s);
        // Eq. 11: p = |delta| + eps, from the TD errors of the critic before this update.
        for (x, d) in self.sampled.iter().zip(&self.step.delta) {
            self.buffer.update_priority(x.slot, d.abs() as f64 + self.eps);
        }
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
        ck.put_prioritized("buffer", &self.buffer.state());
        ck.put_rng(ACTOR_REPLAY_RNG, &self.rng);
        ck.put_u64("method.updates", &[self.metrics.updates]);
    }

    fn load(&mut self, ck: &Checkpoint) -> Result<(), CheckpointError> {
        // The buffer first: one of another width says so, rather than the networks' sizes.
        let buffer = ck.prioritized("buffer", self.buffer.width())?;
        ck.load_trained("actor", &mut self.actor)?;
        ck.load_trained("critic", &mut self.critic)?;
        self.buffer = PrioritizedBuffer::from_state(self.buffer.capacity(), self.lambda, buffer)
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
