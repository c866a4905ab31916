//! `learner`: the learner as a process (iceoryx2). Receives the followers' transitions,
//! trains, publishes weights; writes the policy file when the simulator finishes.

use crate::learner_loop::{self as process, LearnerProcessOptions};
use clap::Parser;
use learner::{MethodKind, RunConfig};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(name = "learner", version, about = "The flock learner process: transitions in, weights out")]
pub struct Args {
    /// Run id of the simulator to join.
    #[arg(long)]
    run_id: String,
    /// Learning method: cacla, cacer, cacer-p, cacer-dp, ddpg.
    #[arg(long, default_value = "cacer-dp")]
    method: String,
    /// Seed of the network initialisation and the replay sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Followers of the run (ids 1..=N; transitions from other ids are refused).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    followers: u32,
    /// Publish new weights every this many updates.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..))]
    publish_every: u64,
    /// Hold each control step's transitions until every follower's is in, insert them in
    /// follower order, publish weights after every step (followers started with
    /// --deterministic wait for them): the in-process trainer's order, bit for bit.
    #[arg(long)]
    deterministic: bool,
    /// Where to write the trained policy (safetensors).
    #[arg(long, value_name = "FILE")]
    policy_out: PathBuf,
    /// Where to write the training curve (CSV) at the end.
    #[arg(long, value_name = "FILE")]
    curve_out: Option<PathBuf>,
    /// Checkpoint file, written every --checkpoint-every follower-episodes and at the end.
    #[arg(long, value_name = "FILE")]
    checkpoint: Option<PathBuf>,
    /// Follower-episodes between checkpoints.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    checkpoint_every: u64,
    /// Start from --checkpoint instead of fresh networks (a restarted learner).
    #[arg(long, requires = "checkpoint")]
    resume: bool,
    /// How long to wait for the simulator, and then for each next transition (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    timeout_ms: u64,
    /// TOML run file (simulator sections and [learner]).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

/// Runs the process with its parsed arguments: the binary's `main` and `flock learner` both call this.
pub fn main(a: Args) -> ExitCode {
    let run = || -> anyhow::Result<process::LearnerReport> {
        let cfg = RunConfig::load(a.config.as_deref())?;
        let method: MethodKind = a.method.parse()?;
        // Ctrl-C or SIGTERM: stop, keeping the training (checkpoint and policy written).
        let stop = Arc::new(AtomicBool::new(false));
        {
            let stop = stop.clone();
            let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
        }
        let o = LearnerProcessOptions {
            run_id: a.run_id.clone(),
            method,
            seed: a.seed,
            followers: a.followers as usize,
            publish_every: a.publish_every,
            deterministic: a.deterministic,
            timeout: Duration::from_millis(a.timeout_ms),
            policy_out: a.policy_out.clone(),
            curve_out: a.curve_out.clone(),
            checkpoint: a.checkpoint.clone(),
            checkpoint_every: a.checkpoint_every,
            resume: a.resume,
            stop,
        };
        Ok(process::run(&cfg.sim(), &cfg.learner, &o)?)
    };
    match run() {
        Ok(r) => {
            println!("{}", serde_json::to_string(&r).expect("a report always serialises"));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("learner: error: {e:#}");
            ExitCode::from(1)
        }
    }
}
