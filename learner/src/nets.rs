//! What every method shares: input normalisation, a network trained with Adam, mini-batch
//! gathering, the TD error (Eq. 7), and the weighted actor and critic steps.

use nn::{Adam, Mlp, MlpSpec, PairWorker, Workspace};
use replay::Transition;
use std::sync::Arc;

/// The helper thread that every pass of a method splits its products with when the
/// learner runs on two threads (`threads = 2`), else None.
pub fn team(threads: usize) -> Option<Arc<PairWorker>> {
    (threads >= 2).then(|| Arc::new(PairWorker::new()))
}

/// A workspace whose passes split their products with `team`.
pub fn workspace(team: &Option<Arc<PairWorker>>) -> Workspace {
    let mut ws = Workspace::new();
    ws.set_team(team.clone());
    ws
}

/// SPEC.md's network input: z1, z2 divided by 100 m, angles divided by pi.
pub const INPUT_SCALE: [f32; 6] = nn::SPEC_INPUT_SCALE;

/// The first [`INPUT_SCALE`]`.len()` values of an observation are SPEC.md's raw z; any after
/// them (the neighbour slots of a wide observation) come at network scale already.
pub const RAW_INPUTS: usize = INPUT_SCALE.len();

/// The scale of each of `width` inputs (`width >= 6`): [`INPUT_SCALE`], then 1.
pub fn input_scale(width: usize) -> Vec<f32> {
    assert!(width >= RAW_INPUTS, "an observation holds at least SPEC.md's {RAW_INPUTS} values, got {width}");
    let mut scale = INPUT_SCALE.to_vec();
    scale.resize(width, 1.0);
    scale
}

/// Normalises one observation `z` into `out` (as long): the first 6 values times
/// [`INPUT_SCALE`], the rest copied.
#[inline]
pub fn normalise(z: &[f32], out: &mut [f32]) {
    let (raw, scaled) = z.split_at(RAW_INPUTS);
    let (out_raw, out_scaled) = out.split_at_mut(RAW_INPUTS);
    for i in 0..RAW_INPUTS {
        out_raw[i] = raw[i] * INPUT_SCALE[i];
    }
    out_scaled.copy_from_slice(scaled);
}

/// Appends the normalised `z` to `out`.
#[inline]
fn push_normalised(z: &[f32], out: &mut Vec<f32>) {
    let start = out.len();
    out.resize(start + z.len(), 0.0);
    normalise(z, &mut out[start..]);
}

/// A network with its optimiser, gradient buffer and scratch space.
#[derive(Clone)]
pub struct Trained {
    /// The network (its parameters in one flat buffer).
    pub net: Mlp,
    /// Adam's moments and step count for `net`'s parameters.
    pub adam: Adam,
    /// The gradient of the last backward pass, one per parameter.
    pub grads: Vec<f32>,
    /// Scratch space of forward and backward passes.
    pub ws: Workspace,
}

impl Trained {
    /// A network of shape `spec` with fresh weights from `rng` and a fresh optimiser.
    pub fn new(spec: MlpSpec, rng: &mut impl rand::Rng) -> Self {
        let net = Mlp::new(spec, rng);
        let n = net.params().len();
        Trained { net, adam: Adam::new(n), grads: vec![0.0; n], ws: Workspace::new() }
    }

    /// The same network whose passes split their products with `team`.
    pub fn with_team(mut self, team: &Option<Arc<PairWorker>>) -> Self {
        self.ws.set_team(team.clone());
        self
    }

    /// One Adam step with the gradients in `grads`.
    pub fn apply(&mut self, lr: f64) {
        self.adam.step(self.net.params_mut(), &self.grads, lr);
    }
}

/// One mini-batch, gathered and normalised, row-major.
#[derive(Default, Clone)]
pub struct Batch {
    /// Rows in the batch.
    pub len: usize,
    /// Inputs per row of `z` and `z_next` (the transitions' width; set by `gather`).
    pub width: usize,
    /// z of each row, normalised (`width` per row).
    pub z: Vec<f32>,
    /// z' of each row, normalised (`width` per row).
    pub z_next: Vec<f32>,
    /// The action taken, in the actor's range [-1, 1].
    pub action: Vec<f32>,
    /// The reward g (Eq. 5).
    pub reward: Vec<f32>,
    /// The importance weight of each row (Eq. 12; 1 for uniform sampling).
    pub weight: Vec<f32>,
}

impl Batch {
    /// Gathers transitions with their importance weights (1 for uniform replay); the batch
    /// takes their width (the first's; an empty batch keeps its own).
    ///
    /// # Panics
    /// If the transitions are not all of one width, or narrower than SPEC.md's 6.
    pub fn gather<'a>(&mut self, items: impl Iterator<Item = (Transition<'a>, f32)>, reward_scale: f32) {
        self.len = 0;
        self.z.clear();
        self.z_next.clear();
        self.action.clear();
        self.reward.clear();
        self.weight.clear();
        for (t, w) in items {
            if self.len == 0 {
                self.width = t.width();
            }
            t.check_width(self.width);
            push_normalised(t.z, &mut self.z);
            push_normalised(t.z_next, &mut self.z_next);
            self.action.push(t.action);
            self.reward.push(t.reward * reward_scale);
            self.weight.push(w);
            self.len += 1;
        }
    }

    /// The rows where `keep[i]` holds, into `out` (the temporal buffer D' of Algorithms 2-3).
    pub fn select_into(&self, keep: &[bool], out: &mut Batch) {
        out.len = 0;
        out.width = self.width;
        out.z.clear();
        out.z_next.clear();
        out.action.clear();
        out.reward.clear();
        out.weight.clear();
        let w = self.width;
        for (i, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
            out.z.extend_from_slice(&self.z[w * i..w * i + w]);
            out.z_next.extend_from_slice(&self.z_next[w * i..w * i + w]);
            out.action.push(self.action[i]);
            out.reward.push(self.reward[i]);
            out.weight.push(self.weight[i]);
            out.len += 1;
        }
    }
}

/// Eq. 7 for every row: delta = g + gamma V(z') - V(z). Leaves V(z)'s forward pass cached in
/// `ws` so that a critic step can follow; `ws_next` is scratch for V(z'). The last transition
/// of an episode is a time limit, not a terminal state, so every target bootstraps.
pub fn td_errors(
    critic: &Mlp,
    ws: &mut Workspace,
    ws_next: &mut Workspace,
    b: &Batch,
    gamma: f32,
    delta: &mut Vec<f32>,
) {
    delta.clear();
    // With a team, the two passes side by side, one whole pass per thread (their own
    // products then run unsplit: the team is busy); the same bits either way.
    let (v_next, v) = match ws.team().cloned() {
        Some(t) if b.len > 1 => {
            t.join(|| critic.forward(&b.z_next, b.len, ws_next), || critic.forward(&b.z, b.len, ws))
        }
        _ => (critic.forward(&b.z_next, b.len, ws_next), critic.forward(&b.z, b.len, ws)),
    };
    delta.extend(b.reward.iter().zip(v_next).zip(v).map(|((g, vn), v)| g + gamma * vn - v));
}

/// dLoss/dV for the critic's loss (1/N_b) sum_i w_i delta_i^2 (Eqs. 6 and 12) into
/// `d_out`, the target held fixed (semi-gradient); returns the loss.
fn critic_loss(b: &Batch, delta: &[f32], d_out: &mut Vec<f32>) -> f32 {
    let n = b.len as f32;
    d_out.clear();
    d_out.extend(delta.iter().zip(&b.weight).map(|(d, w)| -2.0 * w * d / n));
    delta.iter().zip(&b.weight).map(|(d, w)| w * d * d).sum::<f32>() / n
}

/// Critic gradient of Eqs. 6 and 12, using the forward pass `td_errors` cached in `ws`.
/// Writes the gradient into `grads`; the caller applies it (CACER-DP's two threads, where
/// the other half still reads the critic). Returns the loss.
pub fn critic_gradient(
    net: &Mlp,
    ws: &mut Workspace,
    grads: &mut [f32],
    b: &Batch,
    delta: &[f32],
    d_out: &mut Vec<f32>,
) -> f32 {
    let loss = critic_loss(b, delta, d_out);
    net.backward(ws, d_out, grads, None);
    loss
}

/// The critic step of Eqs. 6 and 12 with step size `lr`: its gradient, from the forward
/// pass `td_errors` cached in `c.ws`, goes straight into Adam (`Mlp::backward_adam`; the
/// same bits as `critic_gradient` then `Trained::apply`). Returns the loss.
pub fn critic_step(c: &mut Trained, b: &Batch, delta: &[f32], lr: f64, d_out: &mut Vec<f32>) -> f32 {
    let loss = critic_loss(b, delta, d_out);
    c.net.backward_adam(&mut c.ws, d_out, &mut c.adam, lr, None);
    loss
}

/// Mean |delta|.
pub fn mean_abs(delta: &[f32]) -> f32 {
    if delta.is_empty() { 0.0 } else { delta.iter().map(|d| d.abs()).sum::<f32>() / delta.len() as f32 }
}

/// Actor step of Eq. 8 on the rows of `b` (already restricted to delta > 0): moves Act(z)
/// toward the action taken with loss (1/|D'|) sum_j w_j (a_j - Act(z_j))^2. Returns the loss.
pub fn actor_step(a: &mut Trained, b: &Batch, lr: f64, d_out: &mut Vec<f32>) -> f32 {
    if b.len == 0 {
        return 0.0;
    }
    let pred = a.net.forward(&b.z, b.len, &mut a.ws);
    d_out.resize(b.len, 0.0);
    let loss = nn::weighted_mse_grad(pred, &b.action, Some(&b.weight), b.len as f32, d_out);
    a.net.backward_adam(&mut a.ws, d_out, &mut a.adam, lr, None);
    loss
}

/// The one-batch update of CACER and CACER-P (Algorithm 2, lines 5-10) and its scratch:
/// TD errors of the gathered batch (Eq. 7), D' = the tuples with delta > 0, the actor
/// toward the actions of D' (Eq. 8), the critic on the whole batch (Eq. 6), both weighted
/// by the batch's importance weights (1 for uniform replay).
#[derive(Default)]
pub struct OneBatchUpdate {
    /// Gather the mini-batch here before calling `run`.
    pub batch: Batch,
    /// The TD errors `run` computed, batch order.
    pub delta: Vec<f32>,
    /// Records a - Act(z) against delta per batch when switched on (issue 23's diagnostic).
    pub recorder: crate::diagnostics::ActorBatchRecorder,
    positive: Batch,
    keep: Vec<bool>,
    d_out: Vec<f32>,
    ws_next: Workspace,
}

impl OneBatchUpdate {
    /// Scratch whose passes split their products with `team`.
    pub fn with_team(team: &Option<Arc<PairWorker>>) -> Self {
        OneBatchUpdate { ws_next: workspace(team), ..Default::default() }
    }

    /// One actor and critic step on one mini-batch (the update CACER and CACER-P share).
    pub fn run(
        &mut self,
        actor: &mut Trained,
        critic: &mut Trained,
        gamma: f32,
        s: &crate::schedule::Schedule,
    ) -> crate::method::UpdateStats {
        td_errors(&critic.net, &mut critic.ws, &mut self.ws_next, &self.batch, gamma, &mut self.delta);
        self.recorder.add(&actor.net, &self.batch.z, &self.batch.action, &self.delta);
        self.keep.clear();
        self.keep.extend(self.delta.iter().map(|d| *d > 0.0));
        self.batch.select_into(&self.keep, &mut self.positive);
        let actor_loss = actor_step(actor, &self.positive, s.alpha, &mut self.d_out);
        let critic_loss = critic_step(critic, &self.batch, &self.delta, s.beta, &mut self.d_out);
        crate::method::UpdateStats { actor_loss, critic_loss, td_abs_mean: mean_abs(&self.delta) }
    }
}
