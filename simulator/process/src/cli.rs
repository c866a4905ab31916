//! `simulator`: the plant as a process. Flies one leader and N followers in lockstep with
//! the commands the `leader` and `follower` processes send over iceoryx2, then prints a
//! one-line JSON report on standard output. `flock fly` starts it; it runs by hand too.

use crate::sim_loop::{self as process, SimProcessOptions};
use clap::Parser;
use messages::cli::{ArgList, RunArgs, ToArgs};
use simulator::{Family, SimConfig, Start};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Debug, Clone, PartialEq, Parser)]
#[command(name = "simulator", version, about = "The flock plant process (iceoryx2, lockstep)")]
pub struct Args {
    #[command(flatten)]
    pub run: RunArgs,
    /// Number of followers (UAV ids 1..=N; the leader is UAV 0).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub followers: u32,
    /// Episodes to fly.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Index of the first episode: episodes first .. first + episodes are flown.
    #[arg(long, default_value_t = 0)]
    pub first_episode: u64,
    /// Seed family of the episodes.
    #[arg(long, value_enum, default_value_t = Family::Test)]
    pub family: Family,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Follower start.
    #[arg(long, value_enum, default_value_t = Start::Random)]
    pub start: Start,
    /// How long one control step waits for a missing command before the UAV holds its
    /// last setpoint (milliseconds).
    #[arg(long, default_value_t = 2000)]
    pub command_timeout_ms: u64,
    /// How long start-up waits for the leader and every follower to connect (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    pub start_timeout_ms: u64,
    /// Pace the control steps in real time, sped up this many times (1 = one step per control
    /// period of uav.control_period_s); without it the flock flies lockstep as fast as it can.
    #[arg(long, value_name = "SPEEDUP")]
    pub realtime: Option<f64>,
    /// Record every control step (every UAV's state and setpoint, every follower's reward,
    /// rho and z3; Foxglove's 3D scene) to this MCAP file.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Serve the recording live (Foxglove's WebSocket protocol) on this address; needs --record.
    #[arg(long, value_name = "ADDR", requires = "record")]
    pub live: Option<std::net::SocketAddr>,
    /// With --live: before the first step, wait up to this long (milliseconds) for a client
    /// to subscribe to every channel (so that it sees the flight from its first step).
    #[arg(long, default_value_t = 0, requires = "live")]
    pub live_wait_ms: u64,
    /// With --live-wait-ms: how many clients to wait for (each subscribed to every channel).
    #[arg(long, default_value_t = 1, requires = "live")]
    pub live_clients: u32,
}

impl ToArgs for Args {
    fn write_args(&self, a: &mut ArgList) {
        a.group(&self.run);
        a.value("--followers", self.followers);
        a.value("--episodes", self.episodes);
        a.value("--first-episode", self.first_episode);
        a.choice("--family", self.family);
        a.value("--seed", self.seed);
        a.choice("--start", self.start);
        a.value("--command-timeout-ms", self.command_timeout_ms);
        a.value("--start-timeout-ms", self.start_timeout_ms);
        a.value_opt("--realtime", self.realtime);
        a.path_opt("--record", self.record.as_deref());
        a.value_opt("--live", self.live);
        if self.live.is_some() {
            a.value("--live-wait-ms", self.live_wait_ms);
            a.value("--live-clients", self.live_clients);
        }
    }
}

impl Args {
    /// A simulator for `followers` followers of run `run`, every other option at its default.
    pub fn new(run: RunArgs, followers: u32) -> Args {
        Args {
            run,
            followers,
            episodes: 1,
            first_episode: 0,
            family: Family::Test,
            seed: 0,
            start: Start::Random,
            command_timeout_ms: 2000,
            start_timeout_ms: 30_000,
            realtime: None,
            record: None,
            live: None,
            live_wait_ms: 0,
            live_clients: 1,
        }
    }
}

/// The seed family's old name here: `simulator::Family` is the one type (with its
/// command-line form behind the simulator crate's `cli` feature); kept so that callers that
/// name `FamilyArg` build unchanged.
pub type FamilyArg = Family;

/// Runs the process with its parsed arguments: the binary's `main` and `flock simulator` both call this.
pub fn main(a: Args) -> ExitCode {
    let cfg = match &a.run.config {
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
        run_id: a.run.run_id,
        followers: a.followers as usize,
        episodes: a.episodes,
        first_episode: a.first_episode,
        family: a.family,
        seed: a.seed,
        start: a.start,
        command_timeout: Duration::from_millis(a.command_timeout_ms),
        start_timeout: Duration::from_millis(a.start_timeout_ms),
        realtime: a.realtime,
        record: a.record,
        live: a.live.map(|addr| recording::LiveOptions { addr, backlog: recording::live::DEFAULT_BACKLOG }),
        live_wait: Duration::from_millis(a.live_wait_ms),
        live_clients: a.live_clients.max(1),
        stop: match messages::signals::install() {
            Ok(stop) => stop,
            Err(e) => {
                eprintln!("simulator: error: cannot handle SIGINT/SIGTERM: {e}");
                return ExitCode::from(1);
            }
        },
    };
    if let Some(k) = o.realtime
        && !(k.is_finite() && k > 0.0)
    {
        eprintln!("simulator: error: --realtime {k}: the speed-up must be a positive number");
        return ExitCode::from(2);
    }
    match process::run(&cfg, &o) {
        Ok(r) if r.interrupted => {
            println!("{}", serde_json::to_string(&r).expect("a report always serialises"));
            eprintln!("simulator: interrupted after {} step(s): shutdown sent, recording finished", r.steps);
            ExitCode::from(messages::signals::exit_code())
        }
        Ok(r) => {
            println!("{}", serde_json::to_string(&r).expect("a report always serialises"));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("simulator: error: {:#}", anyhow::Error::from(e));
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
            followers: 3,
            episodes: 12,
            first_episode: 4,
            family: Family::Train,
            seed: 9,
            start: Start::AtLeader,
            command_timeout_ms: 123,
            start_timeout_ms: 456,
            realtime: Some(2.5),
            record: Some(PathBuf::from("/tmp/r.mcap")),
            live: Some("127.0.0.1:8765".parse().unwrap()),
            live_wait_ms: 5000,
            live_clients: 3,
        };
        assert_eq!(messages::cli::reparsed(&a).unwrap(), a);
        let plain = Args::new(RunArgs::new("r8"), 1);
        assert_eq!(messages::cli::reparsed(&plain).unwrap(), plain);
    }
}
