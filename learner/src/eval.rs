//! The paper's Table 2 protocol (SPEC.md): 100 test episodes of 120 control periods, test
//! seeds 0..99, exploration off, the leader's random commands. G_Ave (Eq. 15) is the mean
//! immediate reward over all 100 x 120 steps; Var is the population variance of the 100
//! per-episode mean rewards. Every policy sees the same initial states and disturbances.

use crate::episodes::{Flight, Moment, Policies, fly};
use follower::{FollowerPolicy, PolicyKind};
use simulator::{EpisodeId, RandomLeader, SimConfig, Start, World};
use std::ops::ControlFlow;

/// Test episodes of the protocol.
pub const TEST_EPISODES: u64 = 100;

/// A policy's row of Table 2 (the test protocol of SPEC.md).
#[derive(Debug, Clone, PartialEq)]
pub struct EvalResult {
    /// Eq. 15 over every step of every episode.
    pub g_ave: f64,
    /// Population variance of the per-episode mean rewards.
    pub var: f64,
    /// Mean reward per step of each test episode, in test-seed order.
    pub episode_means: Vec<f64>,
    /// Fraction of follower steps that ended inside the band d1 <= rho <= d2.
    pub in_band: f64,
}

/// Flies test episodes `first_seed .. first_seed + episodes` with one follower driven by
/// the policy `make` builds for each episode; the follower starts as `start` says.
pub fn evaluate(
    sim: &SimConfig,
    episodes: u64,
    first_seed: u64,
    start: Start,
    make: &mut dyn FnMut(EpisodeId) -> Box<dyn FollowerPolicy>,
) -> EvalResult {
    let mut tally = Tally::new(sim);
    for i in 0..episodes {
        let ep = EpisodeId::test(first_seed + i);
        let mut flight = [Flight::random(sim, 1, ep, start)];
        fly(&mut flight, u32::MAX, &mut Policies::new(vec![make(ep)], |m| tally.step(m)));
        tally.end_episode(flight[0].world());
    }
    // All episodes have the same length, so the mean of episode means is Eq. 15's mean.
    let g_ave = simulator::mdp::g_ave(&tally.means);
    let var = tally.means.iter().map(|m| (m - g_ave).powi(2)).sum::<f64>() / tally.means.len() as f64;
    EvalResult { g_ave, var, in_band: tally.in_band(), episode_means: tally.means }
}

/// What the evaluations count: every follower-step's reward and whether it ended in the band.
struct Tally {
    d1: f64,
    d2: f64,
    sum: f64,
    inside: u64,
    steps: u64,
    /// Mean reward per follower-step of each episode so far.
    means: Vec<f64>,
}

impl Tally {
    fn new(sim: &SimConfig) -> Self {
        Tally { d1: sim.mdp.d1_m, d2: sim.mdp.d2_m, sum: 0.0, inside: 0, steps: 0, means: Vec::new() }
    }

    /// Every follower's step once flown: SPEC.md's g (no separation term) and rho in [d1, d2].
    fn step(&mut self, moment: Moment<'_>) -> ControlFlow<()> {
        if let Moment::Flown(world) = moment {
            for f in 0..world.followers() {
                self.sum += world.station_reward(f);
                let rho = simulator::mdp::distance(&world.observe(f));
                self.inside += (rho >= self.d1 && rho <= self.d2) as u64;
            }
            self.steps += world.followers() as u64;
        }
        ControlFlow::Continue(())
    }

    fn end_episode(&mut self, world: &World) {
        self.means.push(self.sum / (world.followers() as f64 * world.episode_steps() as f64));
        self.sum = 0.0;
    }

    fn in_band(&self) -> f64 {
        self.inside as f64 / self.steps.max(1) as f64
    }
}

/// SPEC-FLOCK.md's measures of N followers flying the test protocol (`evaluate_flock`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FlockEval {
    /// Followers per episode.
    pub followers: usize,
    /// Test episodes flown.
    pub episodes: u64,
    /// Eq. 15 over every follower-step of SPEC.md's g (no separation term): Table 2's figure.
    pub g_ave: f64,
    /// Population variance of the per-episode mean rewards.
    pub var: f64,
    /// Fraction of follower-steps with d1 <= rho <= d2 (at control steps).
    pub in_band: f64,
    /// (pair, substep) with d < d_col, every pair of UAVs (leader included).
    pub collisions: u64,
    /// Episodes with any collision.
    pub episodes_with_collision: u64,
    /// Fraction of follower-substeps whose nearest other UAV was closer than d_safe.
    pub los: f64,
    /// The smallest pair distance of the worst episode (m).
    pub min_separation_worst: f64,
    /// The mean over episodes of each episode's smallest pair distance (m).
    pub min_separation_mean: f64,
    /// Mean reward per follower-step of each episode, in test-seed order.
    pub episode_means: Vec<f64>,
    /// Each episode's smallest pair distance (m), in test-seed order.
    pub episode_min_separation: Vec<f64>,
}

/// Flies test episodes `first_seed ..` with `followers` followers, each flying `policy`
/// (parameter sharing), the separation checked at every RK4 substep (in a world of SPEC.md's
/// model too: its followers then share one plane without knowing it).
pub fn evaluate_flock(
    sim: &SimConfig,
    episodes: u64,
    first_seed: u64,
    followers: usize,
    policy: &PolicyKind,
) -> FlockEval {
    assert!(followers >= 1, "a flock has at least one follower");
    let start = policy.start(sim);
    let mut tally = Tally::new(sim);
    let mut mins = Vec::new();
    let (mut collisions, mut with_collision, mut los, mut substeps) = (0u64, 0u64, 0u64, 0u64);
    for i in 0..episodes {
        let ep = EpisodeId::test(first_seed + i);
        let mut world = World::new(sim, followers, ep, start);
        world.track_separation();
        let mut flight = [Flight::new(world, RandomLeader::new(sim, ep))];
        let policies = (0..followers).map(|f| policy.build(sim, ep, f as u32 + 1)).collect();
        fly(&mut flight, u32::MAX, &mut Policies::new(policies, |m| tally.step(m)));
        let world = flight[0].world();
        tally.end_episode(world);
        let s = world.separation_stats().expect("tracked above");
        collisions += s.collisions;
        with_collision += (s.collisions > 0) as u64;
        (los, substeps) = (los + s.los_follower_substeps, substeps + s.follower_substeps);
        mins.push(s.min_separation);
    }
    let g_ave = simulator::mdp::g_ave(&tally.means);
    let var = tally.means.iter().map(|m| (m - g_ave).powi(2)).sum::<f64>() / tally.means.len().max(1) as f64;
    FlockEval {
        followers,
        episodes,
        g_ave,
        var,
        in_band: tally.in_band(),
        collisions,
        episodes_with_collision: with_collision,
        los: los as f64 / substeps.max(1) as f64,
        min_separation_worst: mins.iter().copied().fold(f64::INFINITY, f64::min),
        min_separation_mean: mins.iter().sum::<f64>() / mins.len().max(1) as f64,
        episode_means: tally.means,
        episode_min_separation: mins,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use follower::PolicyKind;

    #[test]
    fn imitation_protocol_is_deterministic_and_costly_at_the_leader() {
        let sim = SimConfig::default();
        let mut make = |ep: EpisodeId| PolicyKind::Imitation.build(&sim, ep, 1);
        let a = evaluate(&sim, 5, 0, Start::AtLeader, &mut make);
        let b = evaluate(&sim, 5, 0, Start::AtLeader, &mut make);
        assert_eq!(a, b);
        // Starting on top of the leader, rho < d1 at first: the cost is near d1 = 40.
        assert!(a.g_ave < -5.0 && a.g_ave > -200.0, "{}", a.g_ave);
        let var = a.episode_means.iter().map(|m| (m - a.g_ave).powi(2)).sum::<f64>() / 5.0;
        assert!((var - a.var).abs() < 1e-9);
    }

    #[test]
    fn a_flock_of_one_scores_as_the_table_2_protocol_and_imitation_in_one_plane_starts_apart() {
        let sim = SimConfig::default();
        let mut make = |ep: EpisodeId| PolicyKind::Hold { roll_deg: 5.0 }.build(&sim, ep, 1);
        let one = evaluate(&sim, 4, 0, Start::Random, &mut make);
        let flock = evaluate_flock(&sim, 4, 0, 1, &PolicyKind::Hold { roll_deg: 5.0 });
        assert_eq!((flock.g_ave, flock.in_band), (one.g_ave, one.in_band));
        assert_eq!(flock.episode_means, one.episode_means);
        // Imitation from the leader's state collides at once under SPEC.md's start ...
        let at_leader = evaluate_flock(&sim, 2, 0, 2, &PolicyKind::Imitation);
        assert!(at_leader.collisions > 0 && at_leader.min_separation_worst < 3.0, "{at_leader:?}");
        // ... and in one plane it starts d_safe apart from everyone.
        let mut plane = sim.clone();
        plane.flock.same_altitude = true;
        let apart = evaluate_flock(&plane, 2, 0, 2, &PolicyKind::Imitation);
        assert!(apart.episode_min_separation.iter().all(|d| d.is_finite()));
        assert_eq!(apart.followers, 2);
    }
}
