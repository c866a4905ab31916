//! `gateway`: one per host; mirrors the run's iceoryx2 services to Zenoh and back (see the
//! library's documentation and PROTOCOL.md). Prints what went through it as JSON at the end.

use crate::{GatewayOptions, Side, ZenohOptions};
use clap::Parser;
use messages::cli::{ArgList, ToArgs};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(Debug, Clone, PartialEq, Parser)]
#[command(name = "gateway", version, about = "Mirrors a flock run between hosts over Zenoh (one gateway per host)")]
pub struct Args {
    /// Run id (the same on every host).
    #[arg(long)]
    pub run_id: String,
    /// What runs on this host: flock (simulator, leader, followers; or a leader flying a
    /// vehicle), learner, or followers (flying vehicles, their leader on another host).
    #[arg(long, value_enum)]
    pub side: Side,
    /// Followers of the run (the learner side creates services sized for them).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096), required_if_eq_any([("side", "learner"), ("side", "followers")]))]
    pub followers: Option<u32>,
    #[command(flatten)]
    pub zenoh: ZenohOptions,
    /// Once the simulator's final state has passed, exit after this long without traffic.
    #[arg(long, default_value_t = 3000)]
    pub idle_exit_ms: u64,
    /// Flock side: transitions held until the learner host acknowledges them; when full
    /// (the learner host unreachable for long), the oldest is dropped and counted.
    #[arg(long, default_value_t = crate::DEFAULT_OUTBOX as u64, value_parser = clap::value_parser!(u64).range(1..=16_777_216))]
    pub outbox: u64,
    /// How long to wait for the run's services to come up (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    pub timeout_ms: u64,
}

impl ToArgs for Args {
    fn write_args(&self, a: &mut ArgList) {
        a.value("--run-id", &self.run_id);
        a.choice("--side", self.side);
        a.value_opt("--followers", self.followers);
        a.group(&self.zenoh);
        a.value("--idle-exit-ms", self.idle_exit_ms);
        a.value("--outbox", self.outbox);
        a.value("--timeout-ms", self.timeout_ms);
    }
}

impl Args {
    /// A gateway of run `run_id` on `side`, every other option at its default.
    pub fn new(run_id: &str, side: Side) -> Args {
        Args {
            run_id: run_id.to_string(),
            side,
            followers: None,
            zenoh: ZenohOptions::default(),
            idle_exit_ms: 3000,
            outbox: crate::DEFAULT_OUTBOX as u64,
            timeout_ms: 30_000,
        }
    }
}

/// Runs the process with its parsed arguments: the binary's `main` and `flock gateway` both call this.
pub fn main(a: Args) -> ExitCode {
    // Zenoh's own warnings and errors (links closed, handshakes refused); RUST_LOG overrides.
    zenoh::init_log_from_env_or("warn");
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed));
    }
    let o = GatewayOptions {
        run_id: a.run_id,
        side: a.side,
        followers: a.followers.unwrap_or(1) as usize,
        zenoh: a.zenoh.with_defaults(a.side == Side::Learner),
        idle_exit: Duration::from_millis(a.idle_exit_ms),
        timeout: Duration::from_millis(a.timeout_ms),
        outbox: a.outbox as usize,
    };
    match crate::run(&o, stop) {
        Ok(r) => {
            println!("{}", serde_json::to_string(&r).expect("a report serialises"));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("gateway: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[test]
    fn a_command_line_built_from_args_parses_back_to_them() {
        let zenoh = ZenohOptions {
            listen: vec!["tcp/10.0.0.1:7447".into()],
            connect: vec!["tls/10.0.0.2:7448".into(), "tcp/10.0.0.3:7447".into()],
            mode: "client".into(),
            multicast: true,
            tls_ca: Some(PathBuf::from("/tmp/ca.pem")),
            tls_cert: Some(PathBuf::from("/tmp/cert.pem")),
            tls_key: Some(PathBuf::from("/tmp/key.pem")),
            allow: vec!["flock-host".into()],
        };
        let a = Args {
            followers: Some(4),
            zenoh,
            idle_exit_ms: 100,
            outbox: 17,
            timeout_ms: 999,
            ..Args::new("r9", Side::Learner)
        };
        assert_eq!(messages::cli::reparsed(&a).unwrap(), a);
        let plain = Args::new("r9", Side::Flock);
        assert_eq!(messages::cli::reparsed(&plain).unwrap(), plain);
    }
}
