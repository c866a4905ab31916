//! `simulator`: the plant as a process. Flies one leader and N followers in lockstep with
//! the commands the `leader` and `follower` processes send over iceoryx2, then prints a
//! one-line JSON report on standard output. `flock fly` starts it; it runs by hand too.

use crate::sim_loop::{self as process, SimProcessOptions};
use clap::Parser;
use simulator::{Family, SimConfig, Start};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(name = "simulator", version, about = "The flock plant process (iceoryx2, lockstep)")]
pub struct Args {
    /// Run id: namespaces every service, so runs on one machine never mix.
    #[arg(long)]
    run_id: String,
    /// Number of followers (UAV ids 1..=N; the leader is UAV 0).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    followers: u32,
    /// Episodes to fly.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Index of the first episode: episodes first .. first + episodes are flown.
    #[arg(long, default_value_t = 0)]
    first_episode: u64,
    /// Seed family of the episodes.
    #[arg(long, value_enum, default_value_t = FamilyArg::Test)]
    family: FamilyArg,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Follower start.
    #[arg(long, value_enum, default_value_t = StartArg::Random)]
    start: StartArg,
    /// How long one control step waits for a missing command before the UAV holds its
    /// last setpoint (milliseconds).
    #[arg(long, default_value_t = 2000)]
    command_timeout_ms: u64,
    /// How long start-up waits for the leader and every follower to connect (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    start_timeout_ms: u64,
    /// Pace the control steps in real time, sped up this many times (1 = one step per control
    /// period of uav.control_period_s); without it the flock flies lockstep as fast as it can.
    #[arg(long, value_name = "SPEEDUP")]
    realtime: Option<f64>,
    /// Record every control step (every UAV's state and setpoint, every follower's reward,
    /// rho and z3; Foxglove's 3D scene) to this MCAP file.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// TOML run file overriding simulator parameters (its [learner] section is ignored).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

/// Which seed family episodes come from, on every command line that asks (`flock rollout`,
/// `flock simulator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FamilyArg {
    /// Training seeds: episode e of run seed S.
    Train,
    /// Test seeds: episode e uses test seed S + e (S = 0 and 100 episodes is the Table 2 protocol).
    Test,
}

impl From<FamilyArg> for Family {
    fn from(f: FamilyArg) -> Family {
        match f {
            FamilyArg::Train => Family::Train,
            FamilyArg::Test => Family::Test,
        }
    }
}

/// Where the followers start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StartArg {
    /// Offset in +-100 m, heading within +-45 deg of the leader's.
    Random,
    /// At the leader's state (the imitation protocol).
    AtLeader,
}

/// Runs the process with its parsed arguments: the binary's `main` and `flock simulator` both call this.
pub fn main(a: Args) -> ExitCode {
    let cfg = match &a.config {
        Some(p) => match SimConfig::from_run_file(p) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("simulator: error: {:#}", anyhow::Error::from(e));
                return ExitCode::from(2);
            }
        },
        None => SimConfig::default(),
    };
    let o = SimProcessOptions {
        run_id: a.run_id,
        followers: a.followers as usize,
        episodes: a.episodes,
        first_episode: a.first_episode,
        family: a.family.into(),
        seed: a.seed,
        start: match a.start {
            StartArg::Random => Start::Random,
            StartArg::AtLeader => Start::AtLeader,
        },
        command_timeout: Duration::from_millis(a.command_timeout_ms),
        start_timeout: Duration::from_millis(a.start_timeout_ms),
        realtime: a.realtime,
        record: a.record,
    };
    if let Some(k) = o.realtime
        && !(k.is_finite() && k > 0.0)
    {
        eprintln!("simulator: error: --realtime {k}: the speed-up must be a positive number");
        return ExitCode::from(2);
    }
    match process::run(&cfg, &o) {
        Ok(r) => {
            let means: Vec<String> = r
                .episode_means
                .iter()
                .map(|e| format!("[{}]", e.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")))
                .collect();
            let missed: Vec<String> = r.missed.iter().map(|m| m.to_string()).collect();
            println!(
                "{{\"g_ave\":{},\"steps\":{},\"missed\":[{}],\"episode_means\":[{}]}}",
                r.g_ave,
                r.steps,
                missed.join(","),
                means.join(",")
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("simulator: error: {:#}", anyhow::Error::from(e));
            ExitCode::from(1)
        }
    }
}
