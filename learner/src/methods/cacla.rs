//! CACLA (Van Hasselt and Wiering 2007): one hidden layer of 32 tanh units for the actor and
//! the critic, no replay, one online update per transition. The critic moves by Eq. 6 on
//! every transition; the actor moves toward the action taken (Eq. 8) only when delta > 0.
//! Adam with the schedules of SPEC.md, like the deep methods (the original used plain SGD).

use super::Rngs;
use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::method::{Method, MethodKind, MethodMetrics, UpdateStats};
use crate::nets::{Batch, Trained, actor_step, critic_step, td_errors};
use crate::schedule::Schedule;
use nn::{Activation, Mlp, MlpSpec, Workspace};
use replay::Transition;

/// CACLA: 32-unit actor and critic, one online update per transition, no replay.
pub struct Cacla {
    gamma: f32,
    reward_scale: f32,
    actor: Trained,
    critic: Trained,
    ws_next: Workspace,
    batch: Batch,
    delta: Vec<f32>,
    d_out: Vec<f32>,
    metrics: MethodMetrics,
}

impl Cacla {
    /// CACLA with the settings of `cfg`, discount `gamma` (Eq. 7), the run's streams and
    /// observations of `inputs` values.
    pub fn new(cfg: &LearnerConfig, gamma: f64, mut rngs: Rngs, inputs: usize) -> Self {
        Cacla {
            gamma: gamma as f32,
            reward_scale: cfg.reward_scale as f32,
            actor: Trained::new(MlpSpec::cacla(inputs, Activation::Tanh), &mut rngs.init),
            critic: Trained::new(MlpSpec::cacla(inputs, Activation::Identity), &mut rngs.init),
            ws_next: Workspace::new(),
            batch: Batch::default(),
            delta: Vec::new(),
            d_out: Vec::new(),
            metrics: MethodMetrics::default(),
        }
    }
}

impl Method for Cacla {
    fn kind(&self) -> MethodKind {
        MethodKind::Cacla
    }

    fn actor(&self) -> &Mlp {
        &self.actor.net
    }

    fn critic(&self) -> &Mlp {
        &self.critic.net
    }

    fn insert(&mut self, t: Transition<'_>, s: &Schedule) {
        self.batch.gather(std::iter::once((t, 1.0)), self.reward_scale);
        // Eq. 7 for this one transition.
        td_errors(&self.critic.net, &mut self.critic.ws, &mut self.ws_next, &self.batch, self.gamma, &mut self.delta);
        let delta = self.delta[0];
        // Eq. 8: toward a_k only when delta_k > 0.
        let actor_loss =
            if delta > 0.0 { actor_step(&mut self.actor, &self.batch, s.alpha, &mut self.d_out) } else { 0.0 };
        // Eq. 6.
        let critic_loss = critic_step(&mut self.critic, &self.batch, &self.delta, s.beta, &mut self.d_out);
        self.metrics.updates += 1;
        self.metrics.last = UpdateStats { actor_loss, critic_loss, td_abs_mean: delta.abs() };
    }

    fn update(&mut self, _s: &Schedule) -> Option<UpdateStats> {
        // No replay: CACLA learned from the transition when it was inserted.
        None
    }

    fn metrics(&self) -> MethodMetrics {
        self.metrics
    }

    fn save(&self, ck: &mut Checkpoint) {
        ck.put_trained("actor", &self.actor);
        ck.put_trained("critic", &self.critic);
        ck.put_u64("method.updates", &[self.metrics.updates]);
    }

    fn load(&mut self, ck: &Checkpoint) -> Result<(), CheckpointError> {
        ck.load_trained("actor", &mut self.actor)?;
        ck.load_trained("critic", &mut self.critic)?;
        self.metrics.updates = ck.scalar_u64("method.updates")?;
        Ok(())
    }
}
