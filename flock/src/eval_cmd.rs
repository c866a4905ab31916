//! `flock eval`: the Table 2 protocol for one policy.

use anyhow::Result;
use follower::PolicyKind;
use learner::eval::{FlockEval, TEST_EPISODES, evaluate, evaluate_flock};
use std::path::PathBuf;

/// The flags of `flock eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// A policy file (from `flock train`), or `imitation` (copies the leader's setpoint and
    /// starts at the leader's state, as in the paper), `random` or `hold`; in one plane
    /// (`[flock] same_altitude = true`) also `blind:<file>` or `blind+rule:<file>`, a
    /// 6-input policy flown seeing nothing of the other followers (SPEC-FLOCK.md's baselines),
    /// or `rule:<file>`, a one-plane policy with the separation rule on its roll command.
    #[arg(long)]
    pub policy: String,
    /// Followers per episode, all flying the policy. With more than one, or in one plane,
    /// the separation measures of SPEC-FLOCK.md are reported too (checked at every RK4
    /// substep).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1024))]
    pub followers: u64,
    /// Writes the figures as JSON to this file (summary.json).
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
    /// Test episodes (test seeds 0..N-1); the paper's protocol is 100.
    #[arg(long, default_value_t = TEST_EPISODES, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// TOML file overriding any parameter (see docs/configuration.md).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Evaluates the policy on test seeds 0..episodes and prints G_Ave, Var and the fraction of
/// steps in the band.
pub fn run(a: EvalArgs) -> Result<()> {
    let sim = crate::config::load_config(a.config.as_ref())?.sim();
    let policy = PolicyKind::parse_or_load(&a.policy, &sim)?;
    if a.followers > 1 || sim.flock.same_altitude {
        let r = evaluate_flock(&sim, a.episodes, 0, a.followers as usize, &policy);
        print_flock(&policy, &sim, &r);
        if let Some(path) = &a.summary {
            write_summary(path, &serde_json::json!({ "policy": policy.to_string(), "flock": r }))?;
        }
        return Ok(());
    }
    let start = policy.start(&sim);
    let mut make = |ep| policy.build(&sim, ep, 1);
    let r = evaluate(&sim, a.episodes, 0, start, &mut make);
    println!("policy      {policy}");
    println!("episodes    {} test episodes of {} control steps, exploration off", a.episodes, sim.episode.test_steps);
    println!("G_Ave       {:.3}", r.g_ave);
    println!("Var         {:.3}", r.var);
    println!("in band     {:.1} % of steps with {} m <= rho <= {} m", 100.0 * r.in_band, sim.mdp.d1_m, sim.mdp.d2_m);
    if let Some(path) = &a.summary {
        let json = serde_json::json!({
            "policy": policy.to_string(),
            "episodes": a.episodes,
            "g_ave": r.g_ave,
            "var": r.var,
            "in_band": r.in_band,
            "episode_means": r.episode_means,
        });
        write_summary(path, &json)?;
    }
    Ok(())
}

fn write_summary(path: &std::path::Path, json: &serde_json::Value) -> Result<()> {
    use anyhow::Context;
    std::fs::write(path, serde_json::to_string_pretty(json)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))
}

/// SPEC-FLOCK.md's measures of a flock, one per line.
pub fn print_flock(policy: &PolicyKind, sim: &simulator::SimConfig, r: &FlockEval) {
    let f = &sim.flock;
    let plane =
        if f.same_altitude { "one plane (flock.same_altitude)" } else { "SPEC.md's model, measured as one plane" };
    println!("policy          {policy}");
    println!("flock           {} followers, {plane}", r.followers);
    println!(
        "episodes        {} test episodes of {} control steps, exploration off",
        r.episodes, sim.episode.test_steps
    );
    println!("G_Ave           {:.3} (Eq. 5 without the separation term)", r.g_ave);
    println!(
        "in band         {:.1} % of follower-steps with {} m <= rho <= {} m",
        100.0 * r.in_band,
        sim.mdp.d1_m,
        sim.mdp.d2_m
    );
    println!(
        "collisions      {} (pair, substep) closer than {} m, in {} of {} episodes",
        r.collisions, f.d_col_m, r.episodes_with_collision, r.episodes
    );
    println!(
        "LoS             {:.2} % of follower-substeps with another UAV closer than {} m",
        100.0 * r.los,
        f.d_safe_m
    );
    println!(
        "min separation  {:.2} m in the worst episode, {:.2} m mean over episodes",
        r.min_separation_worst, r.min_separation_mean
    );
}
