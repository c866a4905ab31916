//! `leader`: the leader as a process (iceoryx2). `flock fly` starts it; it runs by hand too.

use clap::Parser;
use leader::MissionKind;
use leader::process::{self, LeaderProcessOptions};
use simulator::SimConfig;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(name = "leader", version, about = "The flock leader process: flies its mission, broadcasts its state")]
struct Args {
    /// Run id of the simulator to join.
    #[arg(long)]
    run_id: String,
    /// Mission: random (the paper's U(-15, 15) deg roll commands) or racetrack.
    #[arg(long, default_value = "random")]
    mission: String,
    /// How long to wait for the simulator, and for each next step (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    timeout_ms: u64,
    /// TOML run file overriding simulator parameters (its [learner] section is ignored).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

fn main() -> ExitCode {
    let a = Args::parse();
    let run = || -> anyhow::Result<u64> {
        let cfg = match &a.config {
            Some(p) => SimConfig::from_run_file(p)?,
            None => SimConfig::default(),
        };
        let mission: MissionKind = a.mission.parse()?;
        let o =
            LeaderProcessOptions { run_id: a.run_id.clone(), mission, timeout: Duration::from_millis(a.timeout_ms) };
        Ok(process::run(&cfg, &o)?)
    };
    match run() {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("leader: error: {e:#}");
            ExitCode::from(1)
        }
    }
}
