//! CACER-DP: Algorithm 1 with Algorithm 3, double prioritised experience replay.
//!
//! D1 (capacity N/2) feeds the actor and holds only tuples whose TD error was positive at
//! insertion; its priorities follow Eq. 13 with the running variance of Eq. 14. D2
//! (capacity N) feeds the critic with priorities |delta| + eps (Eq. 11). Both sample by
//! Eq. 10 and weight by Eq. 12.
//!
//! The actor's half (Algorithm 3, lines 6-14) reads the critic but does not change it, and
//! the critic's half (lines 15-21) changes it only in its final Adam step, so the two halves
//! run in parallel on two threads (`threads = 2`) with the Adam step after both: the
//! results are the same bits as on one thread.

use super::{ACTOR_REPLAY_RNG, CRITIC_REPLAY_RNG, Rngs};
use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::method::{Method, MethodKind, MethodMetrics, UpdateStats};
use crate::nets::{Batch, Trained, actor_step, critic_gradient, critic_step, mean_abs, td_errors};
use crate::pair_worker::PairWorker;
use crate::schedule::Schedule;
use nn::{Activation, Mlp, MlpSpec, Workspace};
use rand_chacha::ChaCha8Rng;
use replay::{PrioritizedBuffer, RunningVariance, Sampled, Transition};

/// Scratch for one half of an update.
#[derive(Default)]
struct Scratch {
    sampled: Vec<Sampled>,
    batch: Batch,
    delta: Vec<f32>,
    d_out: Vec<f32>,
    ws: Workspace,
    ws_next: Workspace,
}

/// Everything the actor's half owns.
struct ActorSide {
    actor: Trained,
    d1: PrioritizedBuffer,
    variance: RunningVariance,
    rng: ChaCha8Rng,
    scratch: Scratch,
    positive: Batch,
    keep: Vec<bool>,
    /// a - Act(z) against delta over D1's batches, when switched on (issue 23).
    recorder: crate::diagnostics::ActorBatchRecorder,
}

/// Everything the critic's half owns besides the critic network itself.
struct CriticSide {
    d2: PrioritizedBuffer,
    rng: ChaCha8Rng,
    scratch: Scratch,
}

/// Settings both halves read.
#[derive(Clone, Copy)]
struct Settings {
    gamma: f32,
    batch_size: usize,
    reward_scale: f32,
    eps: f64,
    /// Eq. 13 over the bias-corrected variance (SPEC.md) or the raw one.
    variance_bias_correction: bool,
    /// D' takes the tuples with delta > this many running TD standard deviations (0: SPEC.md).
    actor_delta_threshold: f64,
}

/// CACER-DP: Algorithm 1 with Algorithm 3; D1 (positive-TD tuples) feeds the actor, D2 the critic.
pub struct CacerDp {
    settings: Settings,
    lambda: f64,
    /// The helper thread of the actor's half when `threads = 2`.
    worker: Option<PairWorker>,
    critic: Trained,
    actor_side: ActorSide,
    critic_side: CriticSide,
    insert_scratch: Scratch,
    metrics: MethodMetrics,
}

impl CacerDp {
    /// CACER-DP with the settings of `cfg`, discount `gamma` (Eq. 7), the run's streams and
    /// observations of `inputs` values.
    pub fn new(cfg: &LearnerConfig, gamma: f64, mut rngs: Rngs, inputs: usize) -> Result<Self, replay::ReplayError> {
        // Two threads run the two halves side by side (measured a little faster, 1.58-1.68x
        // one thread, than splitting every pass as the other methods do, 1.57x: BENCHMARKS.md).
        let actor = Trained::new(MlpSpec::deep(inputs, Activation::Tanh), &mut rngs.init);
        let critic = Trained::new(MlpSpec::deep(inputs, Activation::Identity), &mut rngs.init);
        Ok(CacerDp {
            settings: Settings {
                gamma: gamma as f32,
                batch_size: cfg.batch,
                reward_scale: cfg.reward_scale as f32,
                eps: cfg.priority_eps,
                variance_bias_correction: cfg.variance_bias_correction,
                actor_delta_threshold: cfg.actor_delta_threshold,
            },
            lambda: cfg.lambda,
            worker: (cfg.threads >= 2).then(PairWorker::new),
            critic,
            // Algorithm 1, line 1: D1 of capacity N/2 and D2 of capacity N.
            actor_side: ActorSide {
                actor,
                d1: PrioritizedBuffer::new(cfg.capacity / 2, inputs, cfg.lambda)?,
                variance: RunningVariance::new(cfg.variance_tau),
                rng: rngs.actor,
                scratch: Scratch::default(),
                positive: Batch::default(),
                keep: Vec::new(),
                recorder: Default::default(),
            },
            critic_side: CriticSide {
                d2: PrioritizedBuffer::new(cfg.capacity, inputs, cfg.lambda)?,
                rng: rngs.critic,
                scratch: Scratch::default(),
            },
            insert_scratch: Scratch::default(),
            metrics: MethodMetrics::default(),
        })
    }
}

impl ActorSide {
    /// Algorithm 3, lines 6-14. Returns the actor loss, or None while D1 holds less than a
    /// batch (the actor is not updated then).
    fn update(&mut self, critic: &Mlp, st: Settings, s: &Schedule) -> Option<f32> {
        if self.d1.len() < st.batch_size {
            return None;
        }
        let sc = &mut self.scratch;
        // Line 6: sample from D1 by Eq. 10; line 8: the weights of Eq. 12.
        self.d1.sample(st.batch_size, s.eta, &mut self.rng, &mut sc.sampled);
        let d1 = &self.d1;
        sc.batch.gather(sc.sampled.iter().map(|x| (d1.get(x.slot), x.weight)), st.reward_scale);
        // Line 9: TD errors (Eq. 7) from the critic as it stands before this update.
        td_errors(critic, &mut sc.ws, &mut sc.ws_next, &sc.batch, st.gamma, &mut sc.delta);
        for (x, &d) in sc.sampled.iter().zip(&sc.delta) {
            // Line 10: the running variance (Eq. 14), in batch order; line 11: Eq. 13.
            self.variance.update(d as f64);
            let p = if st.variance_bias_correction {
                self.variance.priority(d as f64, st.eps)
            } else {
                self.variance.raw_priority(d as f64, st.eps)
            };
            self.d1.update_priority(x.slot, p);
        }
        self.recorder.add(&self.actor.net, &sc.batch.z, &sc.batch.action, &sc.delta);
        // Line 12: D' holds the tuples with delta > 0 (or, with actor_delta_threshold k > 0,
        // delta > k running standard deviations); line 14: the actor step.
        let threshold = if st.actor_delta_threshold > 0.0 {
            (st.actor_delta_threshold * self.variance.corrected().sqrt()) as f32
        } else {
            0.0
        };
        self.keep.clear();
        self.keep.extend(sc.delta.iter().map(|d| *d > threshold));
        sc.batch.select_into(&self.keep, &mut self.positive);
        Some(actor_step(&mut self.actor, &self.positive, s.alpha, &mut sc.d_out))
    }
}

impl CriticSide {
    /// Algorithm 3, lines 15-20: a batch from D2, its TD errors (V(z)'s forward pass left
    /// in `ws`), its new priorities (Eq. 11). False while D2 holds less than a batch.
    fn sample(&mut self, critic: &Mlp, ws: &mut Workspace, st: Settings, s: &Schedule) -> bool {
        if self.d2.len() < st.batch_size {
            return false;
        }
        let sc = &mut self.scratch;
        self.d2.sample(st.batch_size, s.eta, &mut self.rng, &mut sc.sampled);
        let d2 = &self.d2;
        sc.batch.gather(sc.sampled.iter().map(|x| (d2.get(x.slot), x.weight)), st.reward_scale);
        td_errors(critic, ws, &mut sc.ws_next, &sc.batch, st.gamma, &mut sc.delta);
        // Line 19: Eq. 11.
        for (x, d) in sc.sampled.iter().zip(&sc.delta) {
            self.d2.update_priority(x.slot, d.abs() as f64 + st.eps);
        }
        true
    }

    /// Lines 15-20 and the gradient of line 21, written into `grads` for the caller to
    /// apply (while the actor's half still reads the critic on the other thread).
    /// Returns (loss, mean |delta|), or None while D2 holds less than a batch.
    fn gradient(
        &mut self,
        critic: &Mlp,
        ws: &mut Workspace,
        grads: &mut [f32],
        st: Settings,
        s: &Schedule,
    ) -> Option<(f32, f32)> {
        if !self.sample(critic, ws, st, s) {
            return None;
        }
        let sc = &mut self.scratch;
        let loss = critic_gradient(critic, ws, grads, &sc.batch, &sc.delta, &mut sc.d_out);
        Some((loss, mean_abs(&sc.delta)))
    }

    /// Lines 15-21 on one thread, once nothing reads the critic any more: the gradient
    /// goes straight into the Adam step (the same bits as `gradient` then the step).
    fn step(&mut self, critic: &mut Trained, st: Settings, s: &Schedule) -> Option<(f32, f32)> {
        if !self.sample(&critic.net, &mut critic.ws, st, s) {
            return None;
        }
        let sc = &mut self.scratch;
        let loss = critic_step(critic, &sc.batch, &sc.delta, s.beta, &mut sc.d_out);
        Some((loss, mean_abs(&sc.delta)))
    }
}

impl Method for CacerDp {
    fn kind(&self) -> MethodKind {
        MethodKind::CacerDp
    }

    fn actor(&self) -> &Mlp {
        &self.actor_side.actor.net
    }

    fn critic(&self) -> &Mlp {
        &self.critic.net
    }

    fn insert(&mut self, t: Transition<'_>, _s: &Schedule) {
        let st = self.settings;
        let sc = &mut self.insert_scratch;
        sc.batch.gather(std::iter::once((t, 1.0)), st.reward_scale);
        td_errors(&self.critic.net, &mut sc.ws, &mut sc.ws_next, &sc.batch, st.gamma, &mut sc.delta);
        // Algorithm 3, lines 1-2: into D1 (oldest out when full) with the largest priority
        // so far, only if delta > 0; lines 3-4: always into D2.
        if sc.delta[0] > 0.0 {
            self.actor_side.d1.push(t);
        }
        self.critic_side.d2.push(t);
    }

    fn update(&mut self, s: &Schedule) -> Option<UpdateStats> {
        let st = self.settings;
        let (actor_side, critic_side) = (&mut self.actor_side, &mut self.critic_side);
        let (actor_loss, critic_result) = if let Some(worker) = &self.worker {
            let Trained { net, grads, ws, .. } = &mut self.critic;
            let critic: &Mlp = net;
            let (a, c) =
                worker.join(|| actor_side.update(critic, st, s), || critic_side.gradient(critic, ws, grads, st, s));
            // Line 21: the critic's Adam step, once nobody reads the critic any more.
            if c.is_some() {
                self.critic.apply(s.beta);
            }
            (a, c)
        } else {
            // The actor's half first (it reads the critic before this update), then the
            // critic's whole step.
            let a = actor_side.update(&self.critic.net, st, s);
            (a, critic_side.step(&mut self.critic, st, s))
        };
        let (critic_loss, td_abs_mean) = critic_result?;
        let stats = UpdateStats { actor_loss: actor_loss.unwrap_or(0.0), critic_loss, td_abs_mean };
        self.metrics.updates += 1;
        self.metrics.last = stats;
        Some(stats)
    }

    fn metrics(&self) -> MethodMetrics {
        MethodMetrics {
            actor_buffer: self.actor_side.d1.len(),
            critic_buffer: self.critic_side.d2.len(),
            td_variance: self.actor_side.variance.corrected(),
            ..self.metrics
        }
    }

    fn save(&self, ck: &mut Checkpoint) {
        ck.put_trained("actor", &self.actor_side.actor);
        ck.put_trained("critic", &self.critic);
        ck.put_prioritized("d1", &self.actor_side.d1.state());
        ck.put_prioritized("d2", &self.critic_side.d2.state());
        let v = &self.actor_side.variance;
        ck.put_f64("variance.var", &[v.var]);
        ck.put_u64("variance.updates", &[v.updates]);
        ck.put_rng(ACTOR_REPLAY_RNG, &self.actor_side.rng);
        ck.put_rng(CRITIC_REPLAY_RNG, &self.critic_side.rng);
        ck.put_u64("method.updates", &[self.metrics.updates]);
    }

    fn load(&mut self, ck: &Checkpoint) -> Result<(), CheckpointError> {
        let invalid =
            |name: &str, e: replay::ReplayError| CheckpointError::Invalid { name: name.into(), message: e.to_string() };
        // The buffers first: ones of another width say so, rather than the networks' sizes.
        let d1 = ck.prioritized("d1", self.actor_side.d1.width())?;
        let d2 = ck.prioritized("d2", self.critic_side.d2.width())?;
        ck.load_trained("actor", &mut self.actor_side.actor)?;
        ck.load_trained("critic", &mut self.critic)?;
        let (a, c) = (&mut self.actor_side, &mut self.critic_side);
        a.d1 = PrioritizedBuffer::from_state(a.d1.capacity(), self.lambda, d1).map_err(|e| invalid("d1", e))?;
        c.d2 = PrioritizedBuffer::from_state(c.d2.capacity(), self.lambda, d2).map_err(|e| invalid("d2", e))?;
        a.variance.var = match ck.f64("variance.var")? {
            [v] => *v,
            _ => {
                return Err(CheckpointError::Invalid {
                    name: "variance.var".into(),
                    message: "expected one value".into(),
                });
            }
        };
        a.variance.updates = ck.scalar_u64("variance.updates")?;
        a.rng = ck.rng(ACTOR_REPLAY_RNG)?;
        c.rng = ck.rng(CRITIC_REPLAY_RNG)?;
        self.metrics.updates = ck.scalar_u64("method.updates")?;
        Ok(())
    }

    fn record_actor_batches(&mut self, on: bool) -> bool {
        self.actor_side.recorder.set(on);
        true
    }

    fn take_actor_batches(&mut self) -> Option<crate::diagnostics::ActorBatchStats> {
        self.actor_side.recorder.take()
    }
}
