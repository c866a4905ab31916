//! `follower`: one follower as a process (iceoryx2). `flock fly` starts N of them; they run
//! by hand too.

use clap::Parser;
use follower::PolicyKind;
use follower::process::{self, FollowerProcessOptions, Mode};
use simulator::SimConfig;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(
    name = "follower",
    version,
    about = "A flock follower process: z from its state and the leader's broadcast, a roll setpoint out"
)]
struct Args {
    /// Run id of the simulator to join.
    #[arg(long)]
    run_id: String,
    /// This follower's UAV id (1..=N).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    id: u32,
    /// Policy: imitation, random, hold, or a policy file from `flock train`.
    #[arg(long, default_value = "imitation", conflicts_with = "train")]
    policy: String,
    /// Learn instead: fly the learner's actor with exploration, send transitions to the
    /// learner process of this run, take every newer weights blob it publishes.
    #[arg(long)]
    train: bool,
    /// With --train: fly each step with the weights the learner (run with --deterministic)
    /// publishes after the previous step, waiting for them.
    #[arg(long, requires = "train")]
    deterministic: bool,
    /// How long to wait for the simulator, and for each next step (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    timeout_ms: u64,
    /// TOML run file overriding simulator parameters (its [learner] section is ignored).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

fn main() -> ExitCode {
    let a = Args::parse();
    let run = || -> anyhow::Result<follower::process::FollowerReport> {
        let cfg = match &a.config {
            Some(p) => SimConfig::from_run_file(p)?,
            None => SimConfig::default(),
        };
        let mode = if a.train {
            Mode::Train { deterministic: a.deterministic }
        } else {
            Mode::Fly(PolicyKind::parse_or_load(&a.policy, &cfg)?)
        };
        let o = FollowerProcessOptions {
            run_id: a.run_id.clone(),
            id: a.id,
            mode,
            timeout: Duration::from_millis(a.timeout_ms),
        };
        Ok(process::run(&cfg, &o)?)
    };
    match run() {
        Ok(r) => {
            println!(
                "{{\"follower\":{},\"steps\":{},\"transitions_sent\":{},\"transitions_dropped\":{},\"weights_version\":{}}}",
                a.id, r.steps, r.transitions_sent, r.transitions_dropped, r.weights_version
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("follower {}: error: {e:#}", a.id);
            ExitCode::from(1)
        }
    }
}
