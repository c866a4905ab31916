//! The paper's Table 2 protocol (SPEC.md): 100 test episodes of 120 control periods, test
//! seeds 0..99, exploration off, the leader's random commands. G_Ave (Eq. 15) is the mean
//! immediate reward over all 100 x 120 steps; Var is the population variance of the 100
//! per-episode mean rewards. Every policy sees the same initial states and disturbances.

use follower::FollowerPolicy;
use simulator::{EpisodeId, RandomLeader, SimConfig, Start, World};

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
    let mut means = Vec::with_capacity(episodes as usize);
    let (mut inside, mut steps_total) = (0u64, 0u64);
    for i in 0..episodes {
        let ep = EpisodeId::test(first_seed + i);
        let mut world = World::new(sim, 1, ep, start);
        let mut leader = RandomLeader::new(sim, ep);
        let mut policy = make(ep);
        let mut sum = 0.0;
        while !world.is_done() {
            let r = policy.command(&world.observe(0)).setpoint;
            world.step(&[r], &mut leader);
            sum += world.reward(0);
            let rho = simulator::mdp::distance(&world.observe(0));
            inside += (rho >= sim.mdp.d1_m && rho <= sim.mdp.d2_m) as u64;
            steps_total += 1;
        }
        means.push(sum / world.episode_steps() as f64);
    }
    let n = means.len() as f64;
    // All episodes have the same length, so the mean of episode means is Eq. 15's mean.
    let g_ave = simulator::mdp::g_ave(&means);
    let var = means.iter().map(|m| (m - g_ave).powi(2)).sum::<f64>() / n;
    EvalResult { g_ave, var, episode_means: means, in_band: inside as f64 / steps_total.max(1) as f64 }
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
}
