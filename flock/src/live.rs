//! The live view's flags (`--live`, `--live-wait`): a run's recording served over Foxglove's
//! WebSocket protocol as it is written. `flock fly` and `flock train` flatten them.

use anyhow::{Context, Result};
use std::net::SocketAddr;

/// The flags of the live view.
#[derive(Debug, Clone, clap::Args)]
pub struct LiveArgs {
    /// Watch the run live: its recording is served over Foxglove's WebSocket protocol on
    /// this address (Foxglove: Open connection, Foxglove WebSocket), by the simulator
    /// (`flock fly`, `flock train` over processes) or by the trainer (`--in-process`). It
    /// never changes what is flown; a slow client loses messages, the run does not wait.
    #[arg(id = "live", long = "live", value_name = "ADDR", num_args = 0..=1,
          default_missing_value = "127.0.0.1:8765")]
    pub addr: Option<SocketAddr>,
    /// With --live: wait up to this many seconds for a client to subscribe to every channel
    /// before the first step (to watch from the start).
    #[arg(id = "live_wait", long = "live-wait", value_name = "SECONDS", default_value_t = 0, requires = "live",
          value_parser = clap::value_parser!(u64).range(0..=20))]
    pub wait_s: u64,
}

/// An address for the live view that is taken fails here, before any process starts (the
/// live view binds it again at once).
pub fn check_live_addr(addr: Option<SocketAddr>) -> Result<()> {
    if let Some(addr) = addr {
        std::net::TcpListener::bind(addr)
            .with_context(|| format!("--live {addr}: cannot listen there (another flock or bridge on it?)"))?;
    }
    Ok(())
}
