//! `flock act --policy FILE`: the actor's answer for observations given on standard input,
//! one per line (`z1_m,z2_m,z3_deg,z4_deg,z5_deg,z6_deg`, the units of `flock rollout`),
//! written as `u,a_r_deg,setpoint_deg`: the network output in [-1, 1], the roll command
//! a_r = u x action_bound, and the setpoint of Eq. 4. For checking a policy file against
//! another implementation of its documented layout.

use anyhow::{Context, Result, ensure};
use follower::PolicyKind;
use std::io::{BufRead, Write};

/// The flags of `flock act`.
#[derive(Debug, clap::Args)]
pub struct ActArgs {
    /// A policy file of `flock train`.
    #[arg(long, value_name = "FILE")]
    pub policy: std::path::PathBuf,
    /// TOML file overriding parameters (the action and roll bounds must be the training's).
    #[arg(long, value_name = "FILE")]
    pub config: Option<std::path::PathBuf>,
}

/// Reads observations until end of input and prints the actor's answer to each.
pub fn run(a: ActArgs) -> Result<()> {
    let cfg = crate::config::load_config(a.config.as_ref())?.sim();
    ensure!(a.policy.exists(), "{} does not exist", a.policy.display());
    let kind = PolicyKind::parse_or_load(&a.policy.display().to_string(), &cfg)?;
    ensure!(matches!(kind, PolicyKind::Actor(_)), "{} is not a policy file", a.policy.display());
    let mut actor = kind.build(&cfg, simulator::EpisodeId::test(0), 1);
    let bound = cfg.mdp.action_bound_deg;
    let out = std::io::stdout();
    let mut out = std::io::BufWriter::new(out.lock());
    writeln!(out, "u,a_r_deg,setpoint_deg")?;
    for (i, line) in std::io::stdin().lock().lines().enumerate() {
        let line = line?;
        if line.trim().is_empty() || line.starts_with("z1") {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|f| f.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("line {}: not six numbers: {line:?}", i + 1))?;
        ensure!(v.len() == 6 && v.iter().all(|x| x.is_finite()), "line {}: need six finite numbers: {line:?}", i + 1);
        let z = [v[0], v[1], v[2].to_radians(), v[3].to_radians(), v[4].to_radians(), v[5].to_radians()];
        let c = actor.command(&z);
        let a_deg = c.action.to_degrees();
        writeln!(out, "{},{},{}", a_deg / bound, a_deg, c.setpoint.to_degrees())?;
    }
    out.flush()?;
    Ok(())
}
