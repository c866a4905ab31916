//! `learner`: the learner as a process (iceoryx2). Receives the followers' transitions,
//! trains, publishes weights; writes the policy file when the simulator finishes.

use clap::Parser;
use learner::process::{self, LearnerProcessOptions};
use learner::{MethodKind, RunConfig};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(name = "learner", version, about = "The flock learner process: transitions in, weights out")]
struct Args {
    /// Run id of the simulator to join.
    #[arg(long)]
    run_id: String,
    /// Learning method: cacla, cacer, cacer-p, cacer-dp, ddpg.
    #[arg(long, default_value = "cacer-dp")]
    method: String,
    /// Seed of the network initialisation and the replay sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Publish new weights every this many updates.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..))]
    publish_every: u64,
    /// Where to write the trained policy (safetensors).
    #[arg(long, value_name = "FILE")]
    policy_out: PathBuf,
    /// How long to wait for the simulator, and then for each next transition (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    timeout_ms: u64,
    /// TOML run file (simulator sections and [learner]).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

fn main() -> ExitCode {
    let a = Args::parse();
    let run = || -> anyhow::Result<process::LearnerReport> {
        let cfg = RunConfig::load(a.config.as_deref())?;
        let method: MethodKind = a.method.parse()?;
        let o = LearnerProcessOptions {
            run_id: a.run_id.clone(),
            method,
            seed: a.seed,
            publish_every: a.publish_every,
            timeout: Duration::from_millis(a.timeout_ms),
            policy_out: a.policy_out.clone(),
        };
        Ok(process::run(&cfg.sim(), &cfg.learner, &o)?)
    };
    match run() {
        Ok(r) => {
            let per: Vec<String> = r.per_follower.iter().map(|v| v.to_string()).collect();
            println!(
                "{{\"transitions\":{},\"per_follower\":[{}],\"updates\":{},\"episodes\":{},\"weights_version\":{},\"newest_version_in_transitions\":{},\"rejected\":{}}}",
                r.transitions,
                per.join(","),
                r.updates,
                r.episodes,
                r.weights_version,
                r.newest_version_in_transitions,
                r.rejected
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("learner: error: {e:#}");
            ExitCode::from(1)
        }
    }
}
