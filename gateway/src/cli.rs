//! `gateway`: one per host; mirrors the run's iceoryx2 services to Zenoh and back (see the
//! library's documentation and PROTOCOL.md). Prints what went through it as JSON at the end.

use crate::{GatewayOptions, Side, ZenohOptions};
use clap::Parser;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(name = "gateway", version, about = "Mirrors a flock run between hosts over Zenoh (one gateway per host)")]
pub struct Args {
    /// Run id (the same on every host).
    #[arg(long)]
    run_id: String,
    /// What runs on this host: flock (simulator, leader, followers; or a leader flying a
    /// vehicle), learner, or followers (flying vehicles, their leader on another host).
    #[arg(long, value_enum)]
    side: Side,
    /// Followers of the run (the learner side creates services sized for them).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096), required_if_eq_any([("side", "learner"), ("side", "followers")]))]
    followers: Option<u32>,
    #[command(flatten)]
    zenoh: ZenohOptions,
    /// Once the simulator's final state has passed, exit after this long without traffic.
    #[arg(long, default_value_t = 3000)]
    idle_exit_ms: u64,
    /// Flock side: transitions held until the learner host acknowledges them; when full
    /// (the learner host unreachable for long), the oldest is dropped and counted.
    #[arg(long, default_value_t = crate::DEFAULT_OUTBOX as u64, value_parser = clap::value_parser!(u64).range(1..=16_777_216))]
    outbox: u64,
    /// How long to wait for the run's services to come up (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    timeout_ms: u64,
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
