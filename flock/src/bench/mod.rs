//! `flock bench`: benchmarks that need real processes (the others are `cargo bench` targets).

pub mod peak_cmd;
pub mod transport_cmd;

use anyhow::Result;

/// The benchmarks of `flock bench`.
#[derive(Debug, clap::Subcommand)]
pub enum BenchCommand {
    /// Transition push and weights latency between processes over iceoryx2.
    Transport(transport_cmd::TransportArgs),
    /// The fused multiply-add peak of one core (what the learner's FLOP rate is measured against).
    Peak(peak_cmd::PeakArgs),
    /// (Internal) one follower of `flock bench transport`.
    #[command(hide = true)]
    Peer(transport_cmd::PeerArgs),
}

/// Runs one benchmark (the driver, or a peer the driver started).
pub fn run(b: BenchCommand) -> Result<()> {
    match b {
        BenchCommand::Transport(a) => transport_cmd::run(a),
        BenchCommand::Peak(a) => peak_cmd::run(a),
        BenchCommand::Peer(p) => transport_cmd::peer(p),
    }
}
