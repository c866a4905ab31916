//! The flags of `flock train` (over processes and in-process alike).

use learner::MethodKind;
use std::path::PathBuf;

/// Training budget when --episodes is not given.
pub const DEFAULT_EPISODES: u64 = 3000;

/// The flags of `flock train`.
#[derive(Debug, clap::Args)]
#[command(group = clap::ArgGroup::new("live_needs_record").arg("live").requires("record"))]
pub struct TrainArgs {
    /// Learning method: cacla, cacer, cacer-p, cacer-dp (the paper's), ddpg (the default:
    /// it ranks first in the project's own Table 2, README "Reproducing the paper").
    #[arg(long, value_enum, default_value_t = learner::DEFAULT_METHOD)]
    pub method: MethodKind,
    /// Training follower-episodes of 30 control steps (1 s each); N followers fly one
    /// episode together behind one leader, so this is rounded up to a multiple of N
    /// [default: 3000; with --resume, the checkpoint's budget (in-process) or 3000].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// Followers behind the leader: follower processes, or (--in-process) followers per
    /// environment [default: 2 processes; 1 per environment in-process, the paper's].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub followers: Option<u32>,
    /// Run seed: fixes every random draw of the run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Threads for one learner update (2 splits the networks' products between two
    /// threads, CACER-DP's halves side by side; same result bit for bit) [default:
    /// learner.threads of the config, 1].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=2))]
    pub threads: Option<u64>,
    /// TOML file overriding any parameter (see docs/configuration.md).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Run folder [default: runs/train-<method>-seed<seed>-...-<UTC time>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Resume from the checkpoint of an earlier run (its folder is reused; --episodes may
    /// extend the budget; the other options come from the checkpoint).
    #[arg(long, value_name = "CHECKPOINT")]
    pub resume: Option<PathBuf>,
    /// Write a checkpoint every this many follower-episodes (and always at the end).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
    /// The learner publishes new weights every this many updates (processes).
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..), conflicts_with = "in_process")]
    pub publish_every: u64,
    /// The learner applies updates and publishes weights after every control step and
    /// inserts transitions in follower order; followers wait for those weights. The policy
    /// file is then bit for bit the one of `--in-process --followers N` with the same seed.
    #[arg(long, conflicts_with = "in_process")]
    pub deterministic: bool,
    /// Train in this one process (simulator and learner together, no processes, no shared
    /// memory): the fast path for experiments.
    #[arg(long)]
    pub in_process: bool,
    /// Record the training as MCAP: over processes every UAV's state and setpoint per step,
    /// every follower's reward, rho and z3, and the learner's metrics at each
    /// follower-episode's end; in-process the learner's metrics per round.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Environments flown in lockstep (--in-process), each one leader and --followers followers.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=4096), requires = "in_process")]
    pub envs: u64,
    /// The live view (--live, --live-wait; --live needs --record).
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
}
