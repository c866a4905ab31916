//! `follower`: one follower as a process (iceoryx2). `flock fly` starts N of them; they run
//! by hand too.

use crate::follower_loop::{self as process, FollowerProcessOptions, Mode};
use clap::Parser;
use follower::PolicyKind;
use messages::cli::{ArgList, RunArgs, ToArgs};
use simulator::SimConfig;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Debug, Clone, PartialEq, Parser)]
#[command(
    name = "follower",
    version,
    about = "A flock follower process: z from its state and the leader's broadcast, a roll setpoint out"
)]
pub struct Args {
    #[command(flatten)]
    pub run: RunArgs,
    /// This follower's UAV id (1..=N).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub id: u32,
    /// Policy: imitation, random, hold, or a policy file from `flock train`.
    #[arg(long, default_value = "imitation", conflicts_with = "train")]
    pub policy: String,
    /// Learn instead: fly the learner's actor with exploration, send transitions to the
    /// learner process of this run, take every newer weights blob it publishes.
    #[arg(long)]
    pub train: bool,
    /// With --train: fly each step with the weights the learner (run with --deterministic)
    /// publishes after the previous step, waiting for them.
    #[arg(long, requires = "train")]
    pub deterministic: bool,
    /// With --train: transitions held until the learner has them in a checkpoint (a
    /// restarted learner gets them again); when full, the oldest is dropped and counted.
    #[arg(long, default_value_t = process::DEFAULT_OUTBOX as u64, requires = "train",
          value_parser = clap::value_parser!(u64).range(1..=16_777_216))]
    pub outbox: u64,
    /// With --train: the number this process gives its transitions (a launcher that starts
    /// followers again tells their processes apart by it) [default: a random one].
    #[arg(long, requires = "train", value_parser = clap::value_parser!(u64).range(1..))]
    pub sender: Option<u64>,
    /// With --train: keep the outbox in this file as well, written before each transition
    /// is sent, so that a process started again after a SIGKILL goes on with what the killed
    /// one held (same sender number, nothing lost). A file of another run, follower or
    /// protocol is refused with a message and the follower starts empty; a corrupt record
    /// is counted and never replayed. Removed at the end once the learner holds everything.
    #[arg(long, value_name = "FILE", requires = "train")]
    pub outbox_file: Option<PathBuf>,
    /// How long to wait for the simulator, and for each next step (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    pub timeout_ms: u64,
    /// With --vehicle: fly a MAVLink vehicle (the JSBSim plant, or a PX4 in offboard mode)
    /// instead of the kinematic simulator, with the same policy (not with --train).
    #[command(flatten)]
    pub vehicle: vehicle::cli::VehicleArgs,
    #[command(flatten)]
    pub log: LogArgs,
}

/// Where the follower writes its decisions when it flies a vehicle, and who else flies.

#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct LogArgs {
    /// With --vehicle: a flight log, one CSV row per decision.
    #[arg(long, value_name = "FILE", requires = "vehicle")]
    pub log: Option<PathBuf>,
    /// With --vehicle in one plane (`flock.same_altitude`): the flock's followers (ids
    /// 1..=N), each sharing its vehicle's state with the others for their neighbour slots.
    #[arg(long, value_name = "N", requires = "vehicle", value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub flock_followers: Option<u32>,
}

impl ToArgs for Args {
    fn write_args(&self, a: &mut ArgList) {
        a.group(&self.run);
        a.value("--id", self.id);
        if self.train {
            a.switch("--train", true);
            a.switch("--deterministic", self.deterministic);
            a.value("--outbox", self.outbox);
            a.value_opt("--sender", self.sender);
            a.path_opt("--outbox-file", self.outbox_file.as_deref());
        } else {
            a.value("--policy", &self.policy);
        }
        a.value("--timeout-ms", self.timeout_ms);
        a.0.extend(self.vehicle.to_args());
        a.path_opt("--log", self.log.log.as_deref());
        a.value_opt("--flock-followers", self.log.flock_followers);
    }
}

impl Args {
    /// Follower `id` of run `run` flying `policy`, every other option at its default.
    pub fn flying(run: RunArgs, id: u32, policy: &str) -> Args {
        Args {
            run,
            id,
            policy: policy.to_string(),
            train: false,
            deterministic: false,
            outbox: process::DEFAULT_OUTBOX as u64,
            sender: None,
            outbox_file: None,
            timeout_ms: 30_000,
            vehicle: vehicle::cli::VehicleArgs::default(),
            log: LogArgs::default(),
        }
    }

    /// Follower `id` of run `run` learning (`--train`), numbering its transitions as `sender`.
    pub fn training(run: RunArgs, id: u32, sender: u64, deterministic: bool) -> Args {
        Args { train: true, deterministic, sender: Some(sender), ..Args::flying(run, id, "imitation") }
    }
}

/// Runs the process with its parsed arguments: the binary's `main` and `flock follower` both call this.
pub fn main(a: Args) -> ExitCode {
    let run = || -> anyhow::Result<crate::follower_loop::FollowerReport> {
        let cfg = match &a.run.config {
            Some(p) => SimConfig::from_run_file(p)?,
            None => SimConfig::default(),
        };
        if let Some(link) = a.vehicle.link()? {
            anyhow::ensure!(!a.train, "--train learns in the kinematic simulator, not with --vehicle");
            let v = &a.vehicle;
            let o = crate::vehicle_flight::VehicleFollowerOptions {
                run_id: a.run.run_id.clone(),
                id: a.id,
                policy: PolicyKind::parse_or_load(&a.policy, &cfg)?,
                link,
                origin: v.origin,
                speedup: v.speedup,
                lockstep: v.lockstep,
                log: a.log.log.clone(),
                timeout: Duration::from_millis(a.timeout_ms),
                flock_followers: match (cfg.flock.same_altitude, a.log.flock_followers) {
                    (true, Some(n)) => {
                        anyhow::ensure!(a.id <= n, "--id {} is not one of the --flock-followers {n}", a.id);
                        Some(n)
                    }
                    (true, None) => anyhow::bail!(
                        "flock.same_altitude = true with --vehicle needs --flock-followers N: the followers share their states"
                    ),
                    (false, _) => None,
                },
                stop: messages::signals::install()?,
            };
            let r = crate::vehicle_flight::run(&cfg, &o)?;
            eprintln!("follower {}: {}", a.id, serde_json::to_string(&r)?);
            return Ok(crate::follower_loop::FollowerReport {
                follower: a.id,
                steps: r.steps,
                rejected_protocol: r.rejected_protocol,
                interrupted: r.interrupted,
                ..Default::default()
            });
        }
        let mode = if a.train {
            cfg.check_learning_over_processes()?;
            Mode::Train { deterministic: a.deterministic }
        } else {
            Mode::Fly(PolicyKind::parse_or_load(&a.policy, &cfg)?)
        };
        let o = FollowerProcessOptions {
            run_id: a.run.run_id.clone(),
            id: a.id,
            mode,
            timeout: Duration::from_millis(a.timeout_ms),
            outbox: a.outbox as usize,
            sender: a.sender,
            outbox_file: a.outbox_file.clone(),
            stop: messages::signals::install()?,
        };
        Ok(process::run(&cfg, &o)?)
    };
    match run() {
        Ok(r) if r.interrupted => {
            println!("{}", serde_json::to_string(&r).expect("a report serialises"));
            eprintln!(
                "follower {}: interrupted after {} step(s); {} transition(s) no learner had taken",
                a.id, r.steps, r.transitions_untaken
            );
            ExitCode::from(messages::signals::exit_code())
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn parse(a: &Args) -> Args {
        messages::cli::reparsed(a).unwrap()
    }

    #[test]
    fn a_command_line_built_from_args_parses_back_to_them() {
        let run = RunArgs::with_config("r7", Path::new("/tmp/c.toml"));
        let fly = Args { timeout_ms: 77, ..Args::flying(run.clone(), 3, "hold:5") };
        assert_eq!(parse(&fly), fly);
        let train = Args { outbox: 99, ..Args::training(run.clone(), 2, 12345, true) };
        assert_eq!(parse(&train), train);
        let vehicle = Args {
            vehicle: vehicle::cli::VehicleArgs::at("udp:127.0.0.1:14580", "udp:0.0.0.0:14590"),
            log: LogArgs { log: Some(PathBuf::from("/tmp/f.csv")), flock_followers: Some(4) },
            ..Args::flying(run, 1, "random")
        };
        assert_eq!(parse(&vehicle), vehicle);
    }
}
