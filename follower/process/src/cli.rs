//! `follower`: one follower as a process (iceoryx2). `flock fly` starts N of them; they run
//! by hand too.

use crate::follower_loop::{self as process, FollowerProcessOptions, Mode};
use clap::Parser;
use follower::PolicyKind;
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
pub struct Args {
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
    /// With --train: transitions held until the learner has them in a checkpoint (a
    /// restarted learner gets them again); when full, the oldest is dropped and counted.
    #[arg(long, default_value_t = process::DEFAULT_OUTBOX as u64, requires = "train",
          value_parser = clap::value_parser!(u64).range(1..=16_777_216))]
    outbox: u64,
    /// With --train: the number this process gives its transitions (a launcher that starts
    /// followers again tells their processes apart by it) [default: a random one].
    #[arg(long, requires = "train", value_parser = clap::value_parser!(u64).range(1..))]
    sender: Option<u64>,
    /// How long to wait for the simulator, and for each next step (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    timeout_ms: u64,
    /// TOML run file overriding simulator parameters (its [learner] section is ignored).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// With --vehicle: fly a MAVLink vehicle (the JSBSim plant, or a PX4 in offboard mode)
    /// instead of the kinematic simulator, with the same policy (not with --train).
    #[command(flatten)]
    vehicle: vehicle::cli::VehicleArgs,
    #[command(flatten)]
    log: LogArgs,
}

/// Where the follower writes its decisions when it flies a vehicle.
#[derive(Debug, clap::Args)]
struct LogArgs {
    /// With --vehicle: a flight log, one CSV row per decision.
    #[arg(long, value_name = "FILE", requires = "vehicle")]
    log: Option<PathBuf>,
}

/// Runs the process with its parsed arguments: the binary's `main` and `flock follower` both call this.
pub fn main(a: Args) -> ExitCode {
    let run = || -> anyhow::Result<crate::follower_loop::FollowerReport> {
        let cfg = match &a.config {
            Some(p) => SimConfig::from_run_file(p)?,
            None => SimConfig::default(),
        };
        if let Some(link) = a.vehicle.link()? {
            anyhow::ensure!(!a.train, "--train learns in the kinematic simulator, not with --vehicle");
            let v = &a.vehicle;
            let o = crate::vehicle_flight::VehicleFollowerOptions {
                run_id: a.run_id.clone(),
                id: a.id,
                policy: PolicyKind::parse_or_load(&a.policy, &cfg)?,
                link,
                origin: v.origin,
                speedup: v.speedup,
                lockstep: v.lockstep,
                log: a.log.log.clone(),
                timeout: Duration::from_millis(a.timeout_ms),
            };
            let r = crate::vehicle_flight::run(&cfg, &o)?;
            eprintln!("follower {}: {}", a.id, serde_json::to_string(&r)?);
            return Ok(crate::follower_loop::FollowerReport { follower: a.id, steps: r.steps, ..Default::default() });
        }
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
            outbox: a.outbox as usize,
            sender: a.sender,
        };
        Ok(process::run(&cfg, &o)?)
    };
    match run() {
        Ok(r) => {
            println!("{}", serde_json::to_string(&r).expect("a report serialises"));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("follower {}: error: {e:#}", a.id);
            ExitCode::from(1)
        }
    }
}
