//! `leader`: the leader as a process (iceoryx2). `flock fly` starts it; it runs by hand too.

use crate::MissionKind;
use crate::process::{self, LeaderProcessOptions};
use clap::Parser;
use simulator::SimConfig;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(name = "leader", version, about = "The flock leader process: flies its mission, broadcasts its state")]
pub struct Args {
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
    /// With --vehicle: fly a MAVLink vehicle (the JSBSim plant, or a PX4 in offboard mode)
    /// instead of the kinematic simulator; the leader is then the run's clock.
    #[command(flatten)]
    vehicle: vehicle::cli::VehicleArgs,
    #[command(flatten)]
    flight: FlightArgs,
}

/// The flight of a leader on a vehicle.
#[derive(Debug, clap::Args)]
struct FlightArgs {
    /// Followers of the run (the run's services are sized for them).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=4096), requires = "vehicle")]
    followers: u32,
    /// MISSION phase: seconds straight on at the start heading (UAVs apart).
    #[arg(long, default_value_t = 10, requires = "vehicle")]
    mission_s: u32,
    /// OFFBOARD phase: seconds of the leader's mission, the followers flying their policy.
    #[arg(long, default_value_t = 120, requires = "vehicle")]
    offboard_s: u32,
    /// RETURN phase: seconds flying home.
    #[arg(long, default_value_t = 20, requires = "vehicle")]
    return_s: u32,
    /// Test seed of the OFFBOARD mission's random roll commands.
    #[arg(long, default_value_t = 0, requires = "vehicle")]
    seed: u64,
}

/// Runs the process with its parsed arguments: the binary's `main` and `flock leader` both call this.
pub fn main(a: Args) -> ExitCode {
    let run = || -> anyhow::Result<u64> {
        let cfg = match &a.config {
            Some(p) => SimConfig::from_run_file(p)?,
            None => SimConfig::default(),
        };
        let mission: MissionKind = a.mission.parse()?;
        if let Some(link) = a.vehicle.link()? {
            let (v, f) = (&a.vehicle, &a.flight);
            let period = cfg.uav.control_period_s;
            let steps = |s: u32| (s as f64 / period).round() as u32;
            let o = crate::vehicle_flight::VehicleLeaderOptions {
                run_id: a.run_id.clone(),
                followers: f.followers as usize,
                mission,
                seed: f.seed,
                link,
                origin: v.origin,
                plan: simulator::phases::PhasePlan {
                    mission: steps(f.mission_s),
                    offboard: steps(f.offboard_s),
                    ret: steps(f.return_s),
                },
                speedup: v.speedup,
                lockstep: v.lockstep,
                timeout: Duration::from_millis(a.timeout_ms),
            };
            let r = crate::vehicle_flight::run(&cfg, &o)?;
            println!("{}", serde_json::to_string(&r)?);
            return Ok(r.steps);
        }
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
