//! `learner`: the learner as a process (iceoryx2). Receives the followers' transitions,
//! trains, publishes weights; writes the policy file when the simulator finishes.

use crate::learner_loop::{self as process, LearnerProcessOptions};
use clap::Parser;
use learner::{MethodKind, RunConfig};
use messages::cli::{ArgList, RunArgs, ToArgs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// The learner process's command line (the `learner` binary and `flock learner`).
#[derive(Debug, Clone, PartialEq, Parser)]
#[command(name = "learner", version, about = "The flock learner process: transitions in, weights out")]
pub struct Args {
    /// The run to join and its configuration file.
    #[command(flatten)]
    pub run: RunArgs,
    /// Learning method: cacla, cacer, cacer-p, cacer-dp (the paper's), ddpg (the default:
    /// first in the project's Table 2, README).
    #[arg(long, default_value_t = learner::DEFAULT_METHOD)]
    pub method: MethodKind,
    /// Seed of the network initialisation and the replay sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Followers of the run (ids 1..=N; transitions from other ids are refused).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub followers: u32,
    /// Publish new weights every this many updates.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..))]
    pub publish_every: u64,
    /// Hold each control step's transitions until every follower's is in, insert them in
    /// follower order, publish weights after every step (followers started with
    /// --deterministic wait for them): the in-process trainer's order, bit for bit.
    #[arg(long)]
    pub deterministic: bool,
    /// Where to write the trained policy (safetensors).
    #[arg(long, value_name = "FILE")]
    pub policy_out: PathBuf,
    /// Where to write the training curve (CSV) at the end.
    #[arg(long, value_name = "FILE")]
    pub curve_out: Option<PathBuf>,
    /// Checkpoint file, written every --checkpoint-every follower-episodes and at the end.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Follower-episodes between checkpoints.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
    /// Start from --checkpoint instead of fresh networks (a restarted learner).
    #[arg(long, requires = "checkpoint")]
    pub resume: bool,
    /// How long to wait for the simulator, and then for each next transition (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    pub timeout_ms: u64,
}

impl ToArgs for Args {
    fn write_args(&self, a: &mut ArgList) {
        a.group(&self.run);
        a.value("--method", self.method);
        a.value("--seed", self.seed);
        a.value("--followers", self.followers);
        a.value("--publish-every", self.publish_every);
        a.switch("--deterministic", self.deterministic);
        a.path("--policy-out", &self.policy_out);
        a.path_opt("--curve-out", self.curve_out.as_deref());
        a.path_opt("--checkpoint", self.checkpoint.as_deref());
        a.value("--checkpoint-every", self.checkpoint_every);
        a.switch("--resume", self.resume);
        a.value("--timeout-ms", self.timeout_ms);
    }
}

/// Runs the process with its parsed arguments: the binary's `main` and `flock learner` both call this.
pub fn main(a: Args) -> ExitCode {
    let run = || -> anyhow::Result<process::LearnerReport> {
        let cfg = RunConfig::load(a.run.config.as_deref())?;
        let method = a.method;
        // Ctrl-C or SIGTERM: stop, keeping the training (checkpoint and policy written).
        let stop = messages::signals::install()?;
        let o = LearnerProcessOptions {
            run_id: a.run.run_id.clone(),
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
        // Stopped by a signal: the training is written; 130 (SIGINT) or 143 (SIGTERM) says so.
        Ok(r) if r.interrupted => {
            println!("{}", serde_json::to_string(&r).expect("a report always serialises"));
            eprintln!(
                "learner: interrupted after {} follower-episodes: checkpoint, policy and curve written",
                r.episodes
            );
            ExitCode::from(messages::signals::exit_code())
        }
        Ok(r) => {
            println!("{}", serde_json::to_string(&r).expect("a report always serialises"));
            ExitCode::SUCCESS
        }
        Err(e) if matches!(e.downcast_ref(), Some(process::LearnerProcessError::StoppedBeforeStart)) => {
            eprintln!("learner: {e}");
            ExitCode::from(messages::signals::exit_code())
        }
        Err(e) => {
            eprintln!("learner: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_command_line_built_from_args_parses_back_to_them() {
        let a = Args {
            run: RunArgs::with_config("r7", Path::new("/tmp/c.toml")),
            method: MethodKind::Ddpg,
            seed: 5,
            followers: 3,
            publish_every: 7,
            deterministic: true,
            policy_out: PathBuf::from("/tmp/p.safetensors"),
            curve_out: Some(PathBuf::from("/tmp/curve.csv")),
            checkpoint: Some(PathBuf::from("/tmp/ck.safetensors")),
            checkpoint_every: 40,
            resume: true,
            timeout_ms: 1234,
        };
        assert_eq!(messages::cli::reparsed(&a).unwrap(), a);
        let e = Args::try_parse_from([
            "learner",
            "--run-id",
            "r",
            "--followers",
            "1",
            "--policy-out",
            "p",
            "--method",
            "sarsa",
        ])
        .unwrap_err()
        .to_string();
        assert!(e.contains("sarsa") && e.contains("cacer-dp"), "{e}");
    }
}
