//! `flock eval`: the Table 2 protocol for one policy.

use anyhow::Result;
use follower::PolicyKind;
use learner::eval::{TEST_EPISODES, evaluate};
use std::path::PathBuf;

/// The flags of `flock eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// A policy file (from `flock train`), or `imitation` (copies the leader's setpoint and
    /// starts at the leader's state, as in the paper), `random` or `hold`.
    #[arg(long)]
    pub policy: String,
    /// Test episodes (test seeds 0..N-1); the paper's protocol is 100.
    #[arg(long, default_value_t = TEST_EPISODES, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// TOML file overriding any parameter (see README: Configuration).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Evaluates the policy on test seeds 0..episodes and prints G_Ave, Var and the fraction of
/// steps in the band.
pub fn run(a: EvalArgs) -> Result<()> {
    let sim = crate::cli::load_config(a.config.as_ref())?.sim();
    let policy = PolicyKind::parse_or_load(&a.policy, &sim)?;
    let start = policy.start(&sim);
    let mut make = |ep| policy.build(&sim, ep, 1);
    let r = evaluate(&sim, a.episodes, 0, start, &mut make);
    println!("policy      {policy}");
    println!("episodes    {} test episodes of {} control steps, exploration off", a.episodes, sim.episode.test_steps);
    println!("G_Ave       {:.3}", r.g_ave);
    println!("Var         {:.3}", r.var);
    println!("in band     {:.1} % of steps with {} m <= rho <= {} m", 100.0 * r.in_band, sim.mdp.d1_m, sim.mdp.d2_m);
    Ok(())
}
