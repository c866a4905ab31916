//! Does the sign of one TD error say whether an explored action was better? (issue 23)
//!
//! CACLA's rule (Eq. 8 over D' = {delta > 0}) moves Act(z) toward an explored action a
//! when its TD error delta = g + gamma V(z') - V(z) (Eq. 7) is positive. That is right when
//! delta > 0 means a beat the actor's own action Act(z). Under the heading disturbance the
//! sign may instead say which disturbance was drawn. This module measures it.
//!
//! The true advantage of a over Act(z) from state z, A = Q(z, a) - Q(z, Act(z)) under the
//! actor's own policy, is estimated by paired rollouts with common random numbers: both
//! rollouts of a pair start from the same state (every UAV, the leader's setpoint), draw
//! the same disturbances and leader commands, take a or Act(z) first and then fly the
//! deterministic actor for the rest of the horizon; A is the mean over `pairs` pairs of the
//! difference of their discounted returns. The pairs draw other disturbances than the
//! transition itself did, so A does not share delta's own noise; one more pair on the
//! transition's own draws gives what the action did under that draw ("own draw").
//!
//! The explored actions come as in training: episodes of the train family (a seed family
//! no training run uses: [`SAMPLE_SEED_BASE`] + seed) flown by the actor with the
//! schedule's exploration sigma (Eq. 9), every step of each episode one sample.
//! For DDPG, whose actor follows its critic Q(z, a) instead of a TD error's sign, the
//! signal compared with A is Q(z, a) - Q(z, Act(z)).

use crate::nets::INPUT_SCALE;
use nn::{Mlp, Workspace};
use simulator::mdp::{self, Observation};
use simulator::{EpisodeId, Family, Purpose, RandomLeader, SimConfig, Start, World};

/// The run seeds the sampled episodes use (a training run uses its own seed, 0..).
pub const SAMPLE_SEED_BASE: u64 = 1_000_000;
/// The run seeds the pairs' disturbance draws use.
pub const PAIR_SEED_BASE: u64 = 2_000_000;

/// How much to measure.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SignOptions {
    /// Explored actions (transitions) measured: at p = 0.5, 2,401 give a 95 % interval of
    /// +-2 points; the default leaves room for the conditional fractions.
    pub samples: usize,
    /// Paired rollouts per sample for its advantage (an even number: halves are compared).
    pub pairs: usize,
    /// Control steps of each rollout (gamma^80 = 1.7 % of the tail left out).
    pub horizon: u32,
    /// Seed of the sampled episodes and of the pairs' draws.
    pub seed: u64,
}

impl Default for SignOptions {
    fn default() -> Self {
        SignOptions { samples: 5000, pairs: 32, horizon: 80, seed: 0 }
    }
}

/// A fraction with its count, and its 95 % interval (Wilson's).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Proportion {
    /// Cases where it held.
    pub hits: u64,
    /// Cases counted.
    pub n: u64,
}

impl Proportion {
    fn add(&mut self, hit: bool) {
        self.hits += hit as u64;
        self.n += 1;
    }

    /// hits / n (0 when nothing was counted).
    pub fn fraction(&self) -> f64 {
        if self.n == 0 { 0.0 } else { self.hits as f64 / self.n as f64 }
    }

    /// Wilson's 95 % score interval.
    pub fn interval95(&self) -> (f64, f64) {
        if self.n == 0 {
            return (0.0, 1.0);
        }
        let (n, p, z) = (self.n as f64, self.fraction(), 1.959_964f64);
        let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
        let half = z / (1.0 + z * z / n) * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
        (centre - half, centre + half)
    }
}

/// What the critic of the measured method is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CriticKind {
    /// V(z): the actor's signal is the sign of the TD error (CACLA, the CACER family).
    StateValue,
    /// Q(z, a): the actor's signal is Q(z, a) - Q(z, Act(z)) (DDPG).
    ActionValue,
}

/// The measurement of one actor and critic.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SignReport {
    /// What was measured.
    pub options: Option<SignOptions>,
    /// Exploration sigma the samples were flown with (actor-output units).
    pub sigma: f64,
    /// The actor's signal was positive (delta > 0: the tuple enters D' and pulls the actor).
    pub signal_positive: Proportion,
    /// A > 0: the explored action beat Act(z) (the base rate).
    pub better: Proportion,
    /// sign(signal) = sign(A).
    pub agreement: Proportion,
    /// A > 0 among the samples with a positive signal: of the actions the actor is pulled
    /// toward, the share that really are better than its own.
    pub precision: Proportion,
    /// A > 0 among the samples with a negative signal.
    pub better_when_negative: Proportion,
    /// sign(signal) = sign(A), only where |A| exceeds twice its standard error.
    pub decisive_agreement: Proportion,
    /// sign(signal) = sign of what the action did on the transition's own draws.
    pub own_draw_agreement: Proportion,
    /// sign(g_a - g_mu + gamma (V(z'_a) - V(z'_mu))) = sign(A), on the transition's own
    /// draws: the critic's one-step advantage once the draw is the same for both actions.
    pub critic_paired_agreement: Proportion,
    /// sign(A over one half of the pairs) = sign(A over the other half): how far the
    /// estimate of A agrees with itself (a ceiling for any signal).
    pub ceiling: Proportion,
    /// The way the actor's update moves Act(z) (CACLA's rule: toward a, for the samples with
    /// delta > 0; DDPG: along the critic's slope in the action) agrees with the way the
    /// true return rises, sign(Q(z, Act(z) + h) - Q(z, Act(z) - h)) by paired rollouts
    /// (h = [`GRADIENT_STEP`]).
    #[serde(default)]
    pub direction_agreement: Proportion,
    /// The true slope's sign over one half of the pairs agrees with the other half's.
    #[serde(default)]
    pub slope_ceiling: Proportion,
    /// Var(delta_a - delta_mu) / Var(delta_a) on the transitions' own draws: the share of
    /// the TD error's variance the action explains (V critics only).
    pub action_share_of_td_variance: f64,
    /// Mean |A| and mean |delta| (or |Q(z,a) - Q(z,mu)|).
    pub mean_abs_advantage: f64,
    /// Mean |signal|.
    pub mean_abs_signal: f64,
    /// A > 0 among the samples whose signal exceeds the q-quantile of the positive signals,
    /// for q = 0, 0.5, 0.75, 0.9: does a larger TD error point more often to a better
    /// action? (q = 0 is [`SignReport::precision`].)
    #[serde(default)]
    pub precision_above_quantile: Vec<(f64, Proportion)>,
}

/// One measured sample, for a table of every sample (`samples-<episodes>.csv`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleRecord {
    /// The explored action minus Act(z), actor-output units.
    pub deviation: f32,
    /// The actor's signal (delta, or Q(z, a) - Q(z, Act(z))).
    pub signal: f64,
    /// The advantage estimate A (mean over the pairs) and its standard error.
    pub advantage: f64,
    /// Standard error of `advantage`.
    pub advantage_se: f64,
    /// What the action did on the transition's own draws.
    pub own_draw: f64,
    /// The critic's one-step advantage on the own draws.
    pub critic_paired: f64,
}

/// Rollouts per pair: a, Act(z), Act(z) + h, Act(z) - h.
const BRANCHES: usize = 4;

/// h of the true slope's finite difference, in actor-output units (1.5 deg of roll command).
pub const GRADIENT_STEP: f32 = 0.1;

/// The quantiles of [`SignReport::precision_above_quantile`].
pub const PRECISION_QUANTILES: [f64; 4] = [0.0, 0.5, 0.75, 0.9];

/// One UAV world and leader, flown as one branch of a pair.
#[derive(Clone)]
struct Branch {
    world: World,
    leader: RandomLeader,
    ret: f64,
}

/// Normalised network input of z.
fn input_of(z: &Observation, out: &mut [f32]) {
    for i in 0..6 {
        out[i] = z[i] as f32 * INPUT_SCALE[i];
    }
}

/// The critic's value(s): V(z) rows, or Q(z, a) with the action as 7th input.
struct CriticEval<'a> {
    net: &'a Mlp,
    kind: CriticKind,
    ws: Workspace,
    input: Vec<f32>,
    out: Vec<f32>,
}

impl CriticEval<'_> {
    fn values(&mut self, rows: &[(Observation, f32)]) -> &[f32] {
        let width = if self.kind == CriticKind::ActionValue { 7 } else { 6 };
        self.input.resize(width * rows.len(), 0.0);
        self.out.resize(rows.len(), 0.0);
        for (r, (z, a)) in rows.iter().enumerate() {
            input_of(z, &mut self.input[width * r..width * r + 6]);
            if width == 7 {
                self.input[width * r + 6] = *a;
            }
        }
        self.net.predict(&self.input, rows.len(), &mut self.ws, &mut self.out);
        &self.out
    }
}

/// Measures `actor` and `critic` as the module says, under `sim`, with the exploration
/// `sigma` of training. `pairs` must be even and at least 2. Returns the report and every
/// sample.
pub fn measure(
    sim: &SimConfig,
    actor: &Mlp,
    critic: &Mlp,
    kind: CriticKind,
    sigma: f64,
    opts: &SignOptions,
) -> (SignReport, Vec<SampleRecord>) {
    assert!(opts.pairs >= 2 && opts.pairs % 2 == 0, "pairs must be even and >= 2");
    let gamma = sim.mdp.gamma;
    let action_bound = sim.mdp.action_bound();
    let mut critic = CriticEval { net: critic, kind, ws: Workspace::new(), input: Vec::new(), out: Vec::new() };
    let mut ws = Workspace::new();
    let mut input = vec![0.0f32; 6];
    let mut mu_one = [0.0f32; 1];
    let mut report = SignReport { options: Some(*opts), sigma, ..Default::default() };
    // Running sums for the variance share.
    let (mut n_var, mut s_d, mut s_dd, mut s_x, mut s_xx) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
    let (mut sum_abs_a, mut sum_abs_signal) = (0.0f64, 0.0f64);
    let mut sample = 0usize;
    let mut episode = 0u64;
    // Scratch for the branches of one sample: 4 per pair (a, Act(z), Act(z) +- h), pair 0
    // on the transition's own draws.
    let rows = BRANCHES * (opts.pairs + 1);
    let mut batch_in = vec![0.0f32; 6 * rows];
    let mut batch_mu = vec![0.0f32; rows];
    let mut records = Vec::with_capacity(opts.samples);
    while sample < opts.samples {
        let ep = EpisodeId { family: Family::Train, seed: SAMPLE_SEED_BASE + opts.seed, episode };
        episode += 1;
        let mut world = World::new(sim, 1, ep, Start::Random);
        let mut leader = RandomLeader::new(sim, ep);
        let mut explore = ep.stream(1, Purpose::Exploration);
        while !world.is_done() && sample < opts.samples {
            let z = world.observe(0);
            input_of(&z, &mut input);
            actor.predict(&input, 1, &mut ws, &mut mu_one);
            let mu = mu_one[0];
            let a = mdp::explore(mu, sigma, &mut explore).action;
            let setpoint = |act: f32, phi: f64, w: &World| {
                mdp::Explored { action: act }.setpoint(phi, action_bound, w.roll_bound())
            };

            // The branches: pair m flies a (4m), Act(z) (4m + 1), Act(z) + h (4m + 2) and
            // Act(z) - h (4m + 3) from the same state and draws; pair 0 on the transition's
            // own draws, pairs 1.. on draws of their own.
            let first = [a, mu, (mu + GRADIENT_STEP).min(1.0), (mu - GRADIENT_STEP).max(-1.0)];
            let mut branches: Vec<Branch> = Vec::with_capacity(rows);
            for m in 0..=opts.pairs {
                let (w, l) = if m == 0 {
                    (world.clone(), leader.clone())
                } else {
                    let draws = EpisodeId {
                        family: Family::Train,
                        seed: PAIR_SEED_BASE + opts.seed,
                        episode: (sample * opts.pairs + m - 1) as u64,
                    };
                    (world.with_draws_of(draws), RandomLeader::new(sim, draws))
                };
                let b = Branch { world: w, leader: l, ret: 0.0 };
                branches.extend(std::iter::repeat_n(b, BRANCHES));
            }
            // First step: a, Act(z) or Act(z) +- h.
            for (i, b) in branches.iter_mut().enumerate() {
                let act = first[i % BRANCHES];
                let r = setpoint(act, z[3], &b.world);
                b.world.step(&[r], &mut b.leader);
                b.ret = b.world.reward(0);
            }
            // What the first step of pair 0 did: the transition itself (a) and its twin (mu).
            let (z_a, z_mu) = (branches[0].world.observe(0), branches[1].world.observe(0));
            let (g_a, g_mu) = (branches[0].ret, branches[1].ret);
            // Then the deterministic actor, every branch in one batched forward pass.
            let mut discount = 1.0;
            for _ in 1..opts.horizon {
                discount *= gamma;
                for (r, b) in branches.iter().enumerate() {
                    input_of(&b.world.observe(0), &mut batch_in[6 * r..6 * r + 6]);
                }
                actor.predict(&batch_in, rows, &mut ws, &mut batch_mu);
                for (b, &m) in branches.iter_mut().zip(&batch_mu) {
                    let phi = b.world.follower(0).phi;
                    let r = setpoint(m, phi, &b.world);
                    b.world.step(&[r], &mut b.leader);
                    b.ret += discount * b.world.reward(0);
                }
            }
            let ret = |m: usize, k: usize| branches[BRANCHES * m + k].ret;
            let own = ret(0, 0) - ret(0, 1);
            let est: Vec<f64> = (1..=opts.pairs).map(|m| ret(m, 0) - ret(m, 1)).collect();
            let adv = est.iter().sum::<f64>() / est.len() as f64;
            let var = est.iter().map(|d| (d - adv).powi(2)).sum::<f64>() / (est.len() - 1) as f64;
            let se = (var / est.len() as f64).sqrt();
            let half = opts.pairs / 2;
            let first_half = est[..half].iter().sum::<f64>();
            let second_half = est[half..].iter().sum::<f64>();
            // The true local slope's sign: Q(z, Act(z) + h) - Q(z, Act(z) - h) over the pairs.
            let slopes: Vec<f64> = (1..=opts.pairs).map(|m| ret(m, 2) - ret(m, 3)).collect();
            let slope = slopes.iter().sum::<f64>();
            let (slope_1, slope_2) = (slopes[..half].iter().sum::<f64>(), slopes[half..].iter().sum::<f64>());

            // The actor's signal, and the critic's one-step advantage on the own draws.
            let (signal, critic_paired) = match kind {
                CriticKind::StateValue => {
                    let v = critic.values(&[(z, 0.0), (z_a, 0.0), (z_mu, 0.0)]).to_vec();
                    let delta_a = g_a + gamma * v[1] as f64 - v[0] as f64;
                    let delta_mu = g_mu + gamma * v[2] as f64 - v[0] as f64;
                    let x = delta_a - delta_mu;
                    report.critic_paired_agreement.add((x > 0.0) == (adv > 0.0));
                    n_var += 1.0;
                    (s_d, s_dd, s_x, s_xx) = (s_d + delta_a, s_dd + delta_a * delta_a, s_x + x, s_xx + x * x);
                    (delta_a, x)
                }
                CriticKind::ActionValue => {
                    let q = critic.values(&[(z, a), (z, mu)]);
                    let x = (q[0] - q[1]) as f64;
                    report.critic_paired_agreement.add((x > 0.0) == (adv > 0.0));
                    (x, x)
                }
            };
            let positive = signal > 0.0;
            // Which way the update moves Act(z): CACLA's rule toward a when delta > 0 (not at
            // all otherwise); DDPG's along dQ/da, here Q(z, Act(z) + h) - Q(z, Act(z) - h).
            let moves = match kind {
                CriticKind::StateValue => positive.then_some(a > mu),
                CriticKind::ActionValue => {
                    let q = critic.values(&[(z, first[2]), (z, first[3])]);
                    Some(q[0] > q[1])
                }
            };
            if let Some(up) = moves {
                report.direction_agreement.add(up == (slope > 0.0));
            }
            report.slope_ceiling.add((slope_1 > 0.0) == (slope_2 > 0.0));
            report.signal_positive.add(positive);
            report.better.add(adv > 0.0);
            report.agreement.add(positive == (adv > 0.0));
            if positive {
                report.precision.add(adv > 0.0);
            } else {
                report.better_when_negative.add(adv > 0.0);
            }
            if adv.abs() > 2.0 * se {
                report.decisive_agreement.add(positive == (adv > 0.0));
            }
            report.own_draw_agreement.add(positive == (own > 0.0));
            report.ceiling.add((first_half > 0.0) == (second_half > 0.0));
            sum_abs_a += adv.abs();
            sum_abs_signal += signal.abs();
            records.push(SampleRecord {
                deviation: a - mu,
                signal,
                advantage: adv,
                advantage_se: se,
                own_draw: own,
                critic_paired,
            });

            // The sample's transition is the world's own next step.
            let r = setpoint(a, z[3], &world);
            world.step(&[r], &mut leader);
            sample += 1;
        }
    }
    let n = sample.max(1) as f64;
    report.mean_abs_advantage = sum_abs_a / n;
    report.mean_abs_signal = sum_abs_signal / n;
    if n_var > 1.0 {
        let var_d = s_dd / n_var - (s_d / n_var).powi(2);
        let var_x = s_xx / n_var - (s_x / n_var).powi(2);
        report.action_share_of_td_variance = if var_d > 0.0 { var_x / var_d } else { 0.0 };
    }
    report.precision_above_quantile = precision_above_quantiles(&records);
    (report, records)
}

/// A > 0 among the samples whose signal exceeds each quantile of the positive signals.
fn precision_above_quantiles(records: &[SampleRecord]) -> Vec<(f64, Proportion)> {
    let mut positive: Vec<f64> = records.iter().map(|r| r.signal).filter(|s| *s > 0.0).collect();
    positive.sort_by(f64::total_cmp);
    PRECISION_QUANTILES
        .iter()
        .map(|&q| {
            let threshold = if q == 0.0 || positive.is_empty() {
                0.0
            } else {
                positive[((positive.len() - 1) as f64 * q).floor() as usize]
            };
            let mut p = Proportion::default();
            for r in records.iter().filter(|r| r.signal > threshold) {
                p.add(r.advantage > 0.0);
            }
            (q, p)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn wilson_interval_of_hand_computed_cases() {
        let p = Proportion { hits: 50, n: 100 };
        let (lo, hi) = p.interval95();
        // Wilson at 50/100: 0.4038 .. 0.5962.
        assert!((lo - 0.4038).abs() < 1e-3 && (hi - 0.5962).abs() < 1e-3, "{lo} {hi}");
        let (lo, hi) = Proportion { hits: 0, n: 10 }.interval95();
        assert!(lo.abs() < 1e-12 && (hi - 0.2775).abs() < 1e-3, "{lo} {hi}");
    }

    /// The bookkeeping: every sample counted once, the conditional counts add up, and the
    /// same options give the same report.
    #[test]
    fn counts_add_up() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let actor = Mlp::new(nn::MlpSpec::deep(6, nn::Activation::Tanh), &mut rng);
        let critic = Mlp::new(nn::MlpSpec::deep(6, nn::Activation::Identity), &mut rng);
        let opts = SignOptions { samples: 40, pairs: 4, horizon: 10, seed: 0 };
        let (r, samples) = measure(&SimConfig::default(), &actor, &critic, CriticKind::StateValue, 0.25, &opts);
        assert_eq!(samples.len(), 40);
        assert_eq!(r.precision_above_quantile[0].1, r.precision);
        assert!(r.precision_above_quantile.windows(2).all(|w| w[0].1.n >= w[1].1.n));
        assert_eq!(r.agreement.n, 40);
        assert_eq!(r.precision.n + r.better_when_negative.n, 40);
        assert_eq!(r.precision.n, r.signal_positive.hits);
        assert_eq!(r.precision.hits + r.better_when_negative.hits, r.better.hits);
        assert!(r.decisive_agreement.n <= 40 && r.ceiling.n == 40);
        // The same options give the same report.
        let (again, _) = measure(&SimConfig::default(), &actor, &critic, CriticKind::StateValue, 0.25, &opts);
        assert_eq!(r, again);
    }

    /// With no exploration the explored action is Act(z) itself: both rollouts of every
    /// pair are the same flight, so every advantage is exactly 0, no action is better, and
    /// the action explains none of the TD error's variance.
    #[test]
    fn without_exploration_every_advantage_is_zero() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let actor = Mlp::new(nn::MlpSpec::deep(6, nn::Activation::Tanh), &mut rng);
        let critic = Mlp::new(nn::MlpSpec::deep(6, nn::Activation::Identity), &mut rng);
        let opts = SignOptions { samples: 30, pairs: 2, horizon: 20, seed: 1 };
        let (r, _) = measure(&SimConfig::default(), &actor, &critic, CriticKind::StateValue, 0.0, &opts);
        assert_eq!((r.better.hits, r.better.n), (0, 30));
        assert_eq!(r.mean_abs_advantage, 0.0);
        assert_eq!(r.action_share_of_td_variance, 0.0);
        assert_eq!(r.critic_paired_agreement.hits, 30);
    }
}
