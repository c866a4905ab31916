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

use crate::episodes::{Flight, Pilot, fly, fly_steps};
use crate::nets::INPUT_SCALE;
use nn::{Mlp, Workspace};
use rand_chacha::ChaCha8Rng;
use simulator::mdp::{self, Observation};
use simulator::{EpisodeId, Family, Purpose, RandomLeader, SimConfig, Start, World};
use std::ops::ControlFlow;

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

/// Normalised network input of z.
fn input_of(z: &Observation, out: &mut [f32]) {
    for i in 0..6 {
        out[i] = z[i] as f32 * INPUT_SCALE[i];
    }
}

/// Eq. 4's roll setpoint of action `act` for a follower at roll `phi` in `world`.
fn setpoint(act: f32, phi: f64, action_bound: f64, world: &World) -> f64 {
    mdp::Explored { action: act }.setpoint(phi, action_bound, world.roll_bound())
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

/// The actor's forward passes: one row for the sampled world, every branch in one batch.
struct ActorEval<'a> {
    net: &'a Mlp,
    ws: Workspace,
    input: Vec<f32>,
    mu: Vec<f32>,
}

impl ActorEval<'_> {
    /// Act(z) of one observation.
    fn one(&mut self, z: &Observation) -> f32 {
        self.input.resize(6, 0.0);
        self.mu.resize(1, 0.0);
        input_of(z, &mut self.input);
        self.net.predict(&self.input, 1, &mut self.ws, &mut self.mu);
        self.mu[0]
    }

    /// Act(z) of every flight's follower.
    fn batch(&mut self, flights: &[Flight]) -> &[f32] {
        let rows = flights.len();
        self.input.resize(6 * rows, 0.0);
        self.mu.resize(rows, 0.0);
        for (r, b) in flights.iter().enumerate() {
            input_of(&b.world().observe(0), &mut self.input[6 * r..6 * r + 6]);
        }
        self.net.predict(&self.input, rows, &mut self.ws, &mut self.mu);
        &self.mu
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
    let mut sampler = Sampler::new(sim, actor, critic, kind, sigma, opts);
    // Sample episodes, every step of each one sample, until there are enough.
    let mut episode = 0u64;
    while sampler.records.len() < opts.samples {
        let ep = EpisodeId { family: Family::Train, seed: SAMPLE_SEED_BASE + opts.seed, episode };
        episode += 1;
        sampler.explore = ep.stream(1, Purpose::Exploration);
        fly(&mut [Flight::random(sim, 1, ep, Start::Random)], u32::MAX, &mut sampler);
    }
    sampler.finish()
}

/// Running sums of the TD errors delta_a and of delta_a - delta_mu (V critics), for
/// [`SignReport::action_share_of_td_variance`].
#[derive(Default)]
struct TdVariance {
    n: f64,
    d: f64,
    dd: f64,
    x: f64,
    xx: f64,
}

impl TdVariance {
    fn add(&mut self, delta_a: f64, x: f64) {
        self.n += 1.0;
        (self.d, self.dd, self.x, self.xx) =
            (self.d + delta_a, self.dd + delta_a * delta_a, self.x + x, self.xx + x * x);
    }

    /// Var(x) / Var(delta_a); None with fewer than two samples.
    fn share(&self) -> Option<f64> {
        (self.n > 1.0).then(|| {
            let var_d = self.dd / self.n - (self.d / self.n).powi(2);
            let var_x = self.xx / self.n - (self.x / self.n).powi(2);
            if var_d > 0.0 { var_x / var_d } else { 0.0 }
        })
    }
}

/// The sampled episodes' pilot: at every step it explores as training does, measures the
/// explored action by its paired rollouts, then flies it.
struct Sampler<'a> {
    sim: &'a SimConfig,
    opts: SignOptions,
    kind: CriticKind,
    sigma: f64,
    action_bound: f64,
    actor: ActorEval<'a>,
    critic: CriticEval<'a>,
    /// The sampled episode's exploration stream.
    explore: ChaCha8Rng,
    report: SignReport,
    records: Vec<SampleRecord>,
    td_variance: TdVariance,
    sum_abs_advantage: f64,
    sum_abs_signal: f64,
}

/// What the branches of one sample flew: every branch's discounted return, and what the
/// first step of pair 0's a and Act(z) branches did (the transition itself and its twin).
struct BranchReturns {
    ret: Vec<f64>,
    /// The rewards of that first step.
    g_a: f64,
    g_mu: f64,
    /// The observations after it.
    z_a: Observation,
    z_mu: Observation,
}

/// What the returns of the pairs say about the explored action (the advantage A and its
/// spread) and about the true slope in the action.
struct Estimates {
    /// On the transition's own draws.
    own: f64,
    /// A, the mean over the pairs, and its standard error.
    advantage: f64,
    se: f64,
    /// A over one half of the pairs has the other half's sign.
    halves_agree: bool,
    /// Q(z, Act(z) + h) - Q(z, Act(z) - h) summed over the pairs.
    slope: f64,
    /// The slope over one half of the pairs has the other half's sign.
    slope_halves_agree: bool,
}

impl Estimates {
    fn of(r: &BranchReturns, pairs: usize) -> Self {
        let ret = |m: usize, k: usize| r.ret[BRANCHES * m + k];
        let est: Vec<f64> = (1..=pairs).map(|m| ret(m, 0) - ret(m, 1)).collect();
        let adv = est.iter().sum::<f64>() / est.len() as f64;
        let var = est.iter().map(|d| (d - adv).powi(2)).sum::<f64>() / (est.len() - 1) as f64;
        let half = pairs / 2;
        let (first_half, second_half) = (est[..half].iter().sum::<f64>(), est[half..].iter().sum::<f64>());
        // The true local slope's sign: Q(z, Act(z) + h) - Q(z, Act(z) - h) over the pairs.
        let slopes: Vec<f64> = (1..=pairs).map(|m| ret(m, 2) - ret(m, 3)).collect();
        let (slope_1, slope_2) = (slopes[..half].iter().sum::<f64>(), slopes[half..].iter().sum::<f64>());
        Estimates {
            own: ret(0, 0) - ret(0, 1),
            advantage: adv,
            se: (var / est.len() as f64).sqrt(),
            halves_agree: (first_half > 0.0) == (second_half > 0.0),
            slope: slopes.iter().sum::<f64>(),
            slope_halves_agree: (slope_1 > 0.0) == (slope_2 > 0.0),
        }
    }
}

impl<'a> Sampler<'a> {
    fn new(
        sim: &'a SimConfig,
        actor: &'a Mlp,
        critic: &'a Mlp,
        kind: CriticKind,
        sigma: f64,
        opts: &SignOptions,
    ) -> Self {
        Sampler {
            sim,
            opts: *opts,
            kind,
            sigma,
            action_bound: sim.mdp.action_bound(),
            actor: ActorEval { net: actor, ws: Workspace::new(), input: Vec::new(), mu: Vec::new() },
            critic: CriticEval { net: critic, kind, ws: Workspace::new(), input: Vec::new(), out: Vec::new() },
            explore: EpisodeId::test(0).stream(1, Purpose::Exploration),
            report: SignReport { options: Some(*opts), sigma, ..Default::default() },
            records: Vec::with_capacity(opts.samples),
            td_variance: TdVariance::default(),
            sum_abs_advantage: 0.0,
            sum_abs_signal: 0.0,
        }
    }

    /// The branches of sample `sample` from `flight`'s state: 4 per pair (a, Act(z),
    /// Act(z) + h, Act(z) - h), pair 0 on the transition's own draws, pairs 1.. on draws of
    /// their own.
    fn branches(&self, flight: &Flight, sample: usize) -> Vec<Flight> {
        let mut branches = Vec::with_capacity(BRANCHES * (self.opts.pairs + 1));
        for m in 0..=self.opts.pairs {
            let b = if m == 0 {
                flight.clone()
            } else {
                let draws = EpisodeId {
                    family: Family::Train,
                    seed: PAIR_SEED_BASE + self.opts.seed,
                    episode: (sample * self.opts.pairs + m - 1) as u64,
                };
                Flight::new(flight.world().with_draws_of(draws), RandomLeader::new(self.sim, draws))
            };
            branches.extend(std::iter::repeat_n(b, BRANCHES));
        }
        branches
    }

    /// Flies every branch for the horizon: its first action, then the deterministic actor.
    fn fly_branches(&mut self, branches: &mut [Flight], z: &Observation, first: [f32; BRANCHES]) -> BranchReturns {
        let mut pilot = BranchPilot {
            actor: &mut self.actor,
            first,
            phi: z[3],
            action_bound: self.action_bound,
            gamma: self.sim.mdp.gamma,
            discount: 1.0,
            out: BranchReturns { ret: vec![0.0; branches.len()], g_a: 0.0, g_mu: 0.0, z_a: [0.0; 6], z_mu: [0.0; 6] },
        };
        fly_steps(branches, self.opts.horizon, &mut pilot);
        pilot.out
    }

    /// The actor's signal for a, and the critic's one-step advantage on the own draws.
    fn signal(&mut self, z: &Observation, a: f32, mu: f32, r: &BranchReturns, adv: f64) -> (f64, f64) {
        let gamma = self.sim.mdp.gamma;
        let (g_a, g_mu) = (r.g_a, r.g_mu);
        let (signal, x) = match self.kind {
            CriticKind::StateValue => {
                let v = self.critic.values(&[(*z, 0.0), (r.z_a, 0.0), (r.z_mu, 0.0)]).to_vec();
                let delta_a = g_a + gamma * v[1] as f64 - v[0] as f64;
                let delta_mu = g_mu + gamma * v[2] as f64 - v[0] as f64;
                let x = delta_a - delta_mu;
                self.td_variance.add(delta_a, x);
                (delta_a, x)
            }
            CriticKind::ActionValue => {
                let q = self.critic.values(&[(*z, a), (*z, mu)]);
                let x = (q[0] - q[1]) as f64;
                (x, x)
            }
        };
        self.report.critic_paired_agreement.add((x > 0.0) == (adv > 0.0));
        (signal, x)
    }

    /// Which way the update moves Act(z): CACLA's rule toward a when delta > 0 (not at all
    /// otherwise); DDPG's along dQ/da, here Q(z, Act(z) + h) - Q(z, Act(z) - h).
    fn moves_up(&mut self, z: &Observation, positive: bool, first: [f32; BRANCHES]) -> Option<bool> {
        match self.kind {
            CriticKind::StateValue => positive.then_some(first[0] > first[1]),
            CriticKind::ActionValue => {
                let q = self.critic.values(&[(*z, first[2]), (*z, first[3])]);
                Some(q[0] > q[1])
            }
        }
    }

    /// Counts one sample into the report.
    fn count(&mut self, signal: f64, moves_up: Option<bool>, e: &Estimates) {
        let r = &mut self.report;
        let (positive, better) = (signal > 0.0, e.advantage > 0.0);
        if let Some(up) = moves_up {
            r.direction_agreement.add(up == (e.slope > 0.0));
        }
        r.slope_ceiling.add(e.slope_halves_agree);
        r.signal_positive.add(positive);
        r.better.add(better);
        r.agreement.add(positive == better);
        if positive {
            r.precision.add(better);
        } else {
            r.better_when_negative.add(better);
        }
        if e.advantage.abs() > 2.0 * e.se {
            r.decisive_agreement.add(positive == better);
        }
        r.own_draw_agreement.add(positive == (e.own > 0.0));
        r.ceiling.add(e.halves_agree);
        self.sum_abs_advantage += e.advantage.abs();
        self.sum_abs_signal += signal.abs();
    }

    /// Measures the explored action `a` from `flight`'s state `z` (Act(z) = `mu`).
    fn measure_sample(&mut self, flight: &Flight, z: &Observation, mu: f32, a: f32) {
        let first = [a, mu, (mu + GRADIENT_STEP).min(1.0), (mu - GRADIENT_STEP).max(-1.0)];
        let mut branches = self.branches(flight, self.records.len());
        let returns = self.fly_branches(&mut branches, z, first);
        let e = Estimates::of(&returns, self.opts.pairs);
        let (signal, critic_paired) = self.signal(z, a, mu, &returns, e.advantage);
        let moves_up = self.moves_up(z, signal > 0.0, first);
        self.count(signal, moves_up, &e);
        self.records.push(SampleRecord {
            deviation: a - mu,
            signal,
            advantage: e.advantage,
            advantage_se: e.se,
            own_draw: e.own,
            critic_paired,
        });
    }

    /// The report over every sample, and the samples.
    fn finish(mut self) -> (SignReport, Vec<SampleRecord>) {
        let n = self.records.len().max(1) as f64;
        self.report.mean_abs_advantage = self.sum_abs_advantage / n;
        self.report.mean_abs_signal = self.sum_abs_signal / n;
        if let Some(share) = self.td_variance.share() {
            self.report.action_share_of_td_variance = share;
        }
        self.report.precision_above_quantile = precision_above_quantiles(&self.records);
        (self.report, self.records)
    }
}

impl Pilot<World, RandomLeader> for Sampler<'_> {
    fn decide(&mut self, _step: u32, flights: &mut [Flight]) {
        let z = flights[0].world().observe(0);
        let mu = self.actor.one(&z);
        let a = mdp::explore(mu, self.sigma, &mut self.explore).action;
        self.measure_sample(&flights[0], &z, mu, a);
        // The sample's transition is the world's own next step.
        let r = setpoint(a, z[3], self.action_bound, flights[0].world());
        flights[0].setpoints_mut()[0] = r;
    }

    fn flown(&mut self, _step: u32, _e: usize, _flight: &Flight) -> ControlFlow<()> {
        if self.records.len() < self.opts.samples { ControlFlow::Continue(()) } else { ControlFlow::Break(()) }
    }
}

/// The branches' pilot: each branch's first action, then the deterministic actor, every
/// branch in one batched forward pass; it sums each branch's discounted return.
struct BranchPilot<'a, 'n> {
    actor: &'a mut ActorEval<'n>,
    first: [f32; BRANCHES],
    /// The sampled state's roll, for the first step's setpoints.
    phi: f64,
    action_bound: f64,
    gamma: f64,
    discount: f64,
    out: BranchReturns,
}

impl Pilot<World, RandomLeader> for BranchPilot<'_, '_> {
    fn decide(&mut self, step: u32, flights: &mut [Flight]) {
        if step == 0 {
            // First step: a, Act(z) or Act(z) +- h.
            for (i, b) in flights.iter_mut().enumerate() {
                let r = setpoint(self.first[i % BRANCHES], self.phi, self.action_bound, b.world());
                b.setpoints_mut()[0] = r;
            }
            return;
        }
        self.discount *= self.gamma;
        let mu = self.actor.batch(flights);
        for (b, &m) in flights.iter_mut().zip(mu) {
            let r = setpoint(m, b.world().follower(0).phi, self.action_bound, b.world());
            b.setpoints_mut()[0] = r;
        }
    }

    fn flown(&mut self, step: u32, e: usize, b: &Flight) -> ControlFlow<()> {
        let g = b.world().reward(0);
        if step == 0 {
            self.out.ret[e] = g;
            // What the first step of pair 0 did: the transition itself (a) and its twin (mu).
            match e {
                0 => (self.out.g_a, self.out.z_a) = (g, b.world().observe(0)),
                1 => (self.out.g_mu, self.out.z_mu) = (g, b.world().observe(0)),
                _ => {}
            }
        } else {
            self.out.ret[e] += self.discount * g;
        }
        ControlFlow::Continue(())
    }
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
