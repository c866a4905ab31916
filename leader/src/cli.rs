//! `leader`: the leader as a process (iceoryx2). `flock fly` starts it; it runs by hand too.

use crate::MissionKind;
use crate::process::{self, LeaderProcessOptions};
use clap::Parser;
use messages::cli::{ArgList, RunArgs, ToArgs};
use simulator::SimConfig;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Debug, Clone, PartialEq, Parser)]
#[command(name = "leader", version, about = "The flock leader process: flies its mission, broadcasts its state")]
pub struct Args {
    #[command(flatten)]
    pub run: RunArgs,
    /// Mission: random (the paper's U(-15, 15) deg roll commands) or racetrack.
    #[arg(long, value_enum, default_value_t = MissionKind::Random)]
    pub mission: MissionKind,
    /// How long to wait for the simulator, and for each next step (milliseconds).
    #[arg(long, default_value_t = 30_000)]
    pub timeout_ms: u64,
    /// With --vehicle: fly a MAVLink vehicle (the JSBSim plant, or a PX4 in offboard mode)
    /// instead of the kinematic simulator; the leader is then the run's clock.
    #[command(flatten)]
    pub vehicle: vehicle::cli::VehicleArgs,
    #[command(flatten)]
    pub flight: FlightArgs,
}

/// The flight of a leader on a vehicle.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct FlightArgs {
    /// Followers of the run (the run's services are sized for them).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=4096), requires = "vehicle")]
    pub followers: u32,
    /// MISSION phase: seconds straight on at the start heading (UAVs apart).
    #[arg(long, default_value_t = 10, requires = "vehicle")]
    pub mission_s: u32,
    /// OFFBOARD phase: seconds of the leader's mission, the followers flying their policy.
    #[arg(long, default_value_t = 120, requires = "vehicle")]
    pub offboard_s: u32,
    /// RETURN phase: seconds flying home.
    #[arg(long, default_value_t = 20, requires = "vehicle")]
    pub return_s: u32,
    /// Test seed of the OFFBOARD mission's random roll commands.
    #[arg(long, default_value_t = 0, requires = "vehicle")]
    pub seed: u64,
}

impl Default for FlightArgs {
    /// As the command line leaves them.
    fn default() -> FlightArgs {
        FlightArgs { followers: 1, mission_s: 10, offboard_s: 120, return_s: 20, seed: 0 }
    }
}

impl ToArgs for Args {
    fn write_args(&self, a: &mut ArgList) {
        a.group(&self.run);
        a.value("--mission", self.mission);
        a.value("--timeout-ms", self.timeout_ms);
        if self.vehicle.vehicle.is_some() {
            a.0.extend(self.vehicle.to_args());
            let f = &self.flight;
            a.value("--followers", f.followers);
            a.value("--mission-s", f.mission_s);
            a.value("--offboard-s", f.offboard_s);
            a.value("--return-s", f.return_s);
            a.value("--seed", f.seed);
        }
    }
}

impl Args {
    /// The leader of run `run` flying `mission`, every other option at its default.
    pub fn new(run: RunArgs, mission: MissionKind) -> Args {
        Args {
            run,
            mission,
            timeout_ms: 30_000,
            vehicle: vehicle::cli::VehicleArgs::default(),
            flight: FlightArgs::default(),
        }
    }
}

/// Runs the process with its parsed arguments: the binary's `main` and `flock leader` both call this.
pub fn main(a: Args) -> ExitCode {
    // Returns whether a stop request (Ctrl-C, SIGTERM) ended the flight.
    let run = || -> anyhow::Result<bool> {
        let cfg = match &a.run.config {
            Some(p) => SimConfig::from_run_file(p)?,
            None => SimConfig::default(),
        };
        let mission = a.mission;
        if let Some(link) = a.vehicle.link()? {
            let (v, f) = (&a.vehicle, &a.flight);
            let period = cfg.uav.control_period_s;
            let steps = |s: u32| (s as f64 / period).round() as u32;
            let o = crate::vehicle_flight::VehicleLeaderOptions {
                run_id: a.run.run_id.clone(),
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
                stop: messages::signals::install()?,
            };
            let r = crate::vehicle_flight::run(&cfg, &o)?;
            println!("{}", serde_json::to_string(&r)?);
            if r.interrupted {
                eprintln!("leader: interrupted after {} step(s)", r.steps);
            }
            return Ok(r.interrupted);
        }
        let o = LeaderProcessOptions {
            run_id: a.run.run_id.clone(),
            mission,
            timeout: Duration::from_millis(a.timeout_ms),
            stop: messages::signals::install()?,
        };
        let r = process::run(&cfg, &o)?;
        println!("{}", serde_json::to_string(&r)?);
        if r.interrupted {
            eprintln!("leader: interrupted after {} step(s)", r.steps);
        }
        Ok(r.interrupted)
    };
    match run() {
        Ok(true) => ExitCode::from(messages::signals::exit_code()),
        Ok(false) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("leader: error: {e:#}");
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
        let plain = Args { timeout_ms: 5, ..Args::new(run.clone(), MissionKind::Racetrack) };
        assert_eq!(parse(&plain), plain);
        let vehicle = Args {
            vehicle: vehicle::cli::VehicleArgs {
                lockstep: true,
                ..vehicle::cli::VehicleArgs::at("udp:1.2.3.4:5", "udp:0.0.0.0:6")
            },
            flight: FlightArgs { followers: 3, mission_s: 1, offboard_s: 2, return_s: 3, seed: 4 },
            ..Args::new(run, MissionKind::Random)
        };
        assert_eq!(parse(&vehicle), vehicle);
    }
}
