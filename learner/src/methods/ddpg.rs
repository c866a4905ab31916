//! DDPG (Lillicrap et al.) as SPEC.md sets it up: a deterministic actor mu(z), a critic
//! Q(z, a) whose input layer takes the action beside z, target networks mu' and Q' with
//! soft updates (tau = 0.001), uniform replay of capacity N, and the same Gaussian
//! exploration and hidden sizes as the CACER family.

use super::{ACTOR_REPLAY_RNG, Rngs};
use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::LearnerConfig;
use crate::method::{Method, MethodKind, MethodMetrics, UpdateStats};
use crate::nets::{Batch, Trained, critic_step, mean_abs};
use crate::schedule::Schedule;
use nn::{Activation, Mlp, MlpSpec, Workspace};
use rand_chacha::ChaCha8Rng;
use replay::{Transition, UniformBuffer};

/// DDPG: deterministic actor, critic Q(z, a), soft-updated target networks, uniform replay.
pub struct Ddpg {
    gamma: f32,
    batch_size: usize,
    reward_scale: f32,
    tau: f32,
    /// Values in an observation; the critic takes one more, the action.
    inputs: usize,
    actor: Trained,
    critic: Trained,
    target_actor: Mlp,
    target_critic: Mlp,
    buffer: UniformBuffer,
    rng: ChaCha8Rng,
    slots: Vec<usize>,
    batch: Batch,
    za: Vec<f32>,
    target: Vec<f32>,
    delta: Vec<f32>,
    d_out: Vec<f32>,
    d_input: Vec<f32>,
    d_action: Vec<f32>,
    ws: Workspace,
    ws2: Workspace,
    metrics: MethodMetrics,
}

/// Rows of [z (`inputs`), a (1)]: the critic's input.
fn join_action(z: &[f32], inputs: usize, a: &[f32], out: &mut Vec<f32>) {
    out.clear();
    for (row, act) in z.chunks_exact(inputs).zip(a) {
        out.extend_from_slice(row);
        out.push(*act);
    }
}

/// theta' <- tau theta + (1 - tau) theta', through AVX2 where the CPU has it (the same
/// multiply and add per parameter at any width: the same bits).
fn soft_update(target: &mut Mlp, online: &Mlp, tau: f32) {
    #[inline(always)]
    fn body(target: &mut [f32], online: &[f32], tau: f32) {
        for (t, o) in target.iter_mut().zip(online) {
            *t += tau * (o - *t);
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn avx2(target: &mut [f32], online: &[f32], tau: f32) {
        body(target, online, tau)
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU was just checked to support AVX2.
        return unsafe { avx2(target.params_mut(), online.params(), tau) };
    }
    body(target.params_mut(), online.params(), tau)
}

impl Ddpg {
    /// DDPG with the settings of `cfg`, discount `gamma`, the run's streams and observations
    /// of `inputs` values.
    pub fn new(cfg: &LearnerConfig, gamma: f64, mut rngs: Rngs, inputs: usize) -> Result<Self, replay::ReplayError> {
        let team = crate::nets::team(cfg.threads);
        let actor = Trained::new(MlpSpec::deep(inputs, Activation::Tanh), &mut rngs.init).with_team(&team);
        let critic = Trained::new(MlpSpec::deep(inputs + 1, Activation::Identity), &mut rngs.init).with_team(&team);
        Ok(Ddpg {
            gamma: gamma as f32,
            batch_size: cfg.batch,
            reward_scale: cfg.reward_scale as f32,
            tau: cfg.target_tau as f32,
            inputs,
            target_actor: actor.net.clone(),
            target_critic: critic.net.clone(),
            actor,
            critic,
            buffer: UniformBuffer::new(cfg.capacity, inputs)?,
            rng: rngs.actor,
            slots: Vec::new(),
            batch: Batch::default(),
            za: Vec::new(),
            target: Vec::new(),
            delta: Vec::new(),
            d_out: Vec::new(),
            d_input: Vec::new(),
            d_action: Vec::new(),
            ws: crate::nets::workspace(&team),
            ws2: crate::nets::workspace(&team),
            metrics: MethodMetrics::default(),
        })
    }
}

impl Method for Ddpg {
    fn kind(&self) -> MethodKind {
        MethodKind::Ddpg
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
        let n = self.batch_size;
        if self.buffer.len() < n {
            return None;
        }
        self.buffer.sample(n, &mut self.rng, &mut self.slots);
        let buffer = &self.buffer;
        self.batch.gather(self.slots.iter().map(|&i| (buffer.get(i), 1.0)), self.reward_scale);
        let b = &self.batch;

        // Critic target y = g + gamma Q'(z', mu'(z')) (time limits bootstrap too).
        let a_next = self.target_actor.forward(&b.z_next, n, &mut self.ws).to_vec();
        join_action(&b.z_next, self.inputs, &a_next, &mut self.za);
        let q_next = self.target_critic.forward(&self.za, n, &mut self.ws2);
        self.target.clear();
        self.target.extend(b.reward.iter().zip(q_next).map(|(g, q)| g + self.gamma * q));
        // Critic step on (y - Q(z, a))^2.
        join_action(&b.z, self.inputs, &b.action, &mut self.za);
        let q = self.critic.net.forward(&self.za, n, &mut self.critic.ws);
        self.delta.clear();
        self.delta.extend(self.target.iter().zip(q).map(|(y, q)| y - q));
        let critic_loss = critic_step(&mut self.critic, b, &self.delta, s.beta, &mut self.d_out);

        // Actor step: ascend Q(z, mu(z)); dQ/da from the critic's input gradient.
        let a_pi = self.actor.net.forward(&b.z, n, &mut self.actor.ws).to_vec();
        join_action(&b.z, self.inputs, &a_pi, &mut self.za);
        let q_pi = self.critic.net.forward(&self.za, n, &mut self.ws);
        let actor_loss = -q_pi.iter().sum::<f32>() / n as f32;
        self.d_out.clear();
        self.d_out.resize(n, -1.0 / n as f32);
        let critic_inputs = self.inputs + 1;
        self.d_input.resize(n * critic_inputs, 0.0);
        // Only dQ/d(input): the critic's parameter gradient of this loss is never used.
        self.critic.net.backward_input(&mut self.ws, &self.d_out, &mut self.d_input);
        self.d_action.clear();
        self.d_action.extend(self.d_input.chunks_exact(critic_inputs).map(|r| r[critic_inputs - 1]));
        let a = &mut self.actor;
        a.net.backward_adam(&mut a.ws, &self.d_action, &mut a.adam, s.alpha, None);

        let (ta, tc, tau) = (&mut self.target_actor, &mut self.target_critic, self.tau);
        let (actor, critic) = (&self.actor.net, &self.critic.net);
        // The team of `threads = 2`, as every workspace of this method has it.
        match self.ws.team() {
            Some(t) => {
                t.join(|| soft_update(ta, actor, tau), || soft_update(tc, critic, tau));
            }
            None => {
                soft_update(ta, actor, tau);
                soft_update(tc, critic, tau);
            }
        }
        let stats = UpdateStats { actor_loss, critic_loss, td_abs_mean: mean_abs(&self.delta) };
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
        ck.put_f32("target_actor.params", self.target_actor.params());
        ck.put_f32("target_critic.params", self.target_critic.params());
        ck.put_ring("buffer", &self.buffer.state());
        ck.put_rng(ACTOR_REPLAY_RNG, &self.rng);
        ck.put_u64("method.updates", &[self.metrics.updates]);
    }

    fn load(&mut self, ck: &Checkpoint) -> Result<(), CheckpointError> {
        // The buffer first: one of another width says so, rather than the networks' sizes.
        let buffer = ck.ring("buffer", self.buffer.width())?;
        ck.load_trained("actor", &mut self.actor)?;
        ck.load_trained("critic", &mut self.critic)?;
        for (name, net) in
            [("target_actor.params", &mut self.target_actor), ("target_critic.params", &mut self.target_critic)]
        {
            let v = ck.f32(name)?;
            if v.len() != net.params().len() {
                return Err(CheckpointError::Invalid { name: name.into(), message: "wrong length".into() });
            }
            net.params_mut().copy_from_slice(v);
        }
        self.buffer = UniformBuffer::from_state(self.buffer.capacity(), buffer)
            .map_err(|e| CheckpointError::Invalid { name: "buffer".into(), message: e.to_string() })?;
        self.rng = ck.rng(ACTOR_REPLAY_RNG)?;
        self.metrics.updates = ck.scalar_u64("method.updates")?;
        Ok(())
    }
}
