//! `flock plant`: the JSBSim 6-DoF plant over MAVLink: measure it and fit the kinematic
//! model to it (`measure_cmd`), fly the formation on it in lockstep (`fly_cmd` over
//! `plant_fly`), and the paper's Section 4.3 experiment with real processes
//! (`formation_cmd`, watched live by `formation_live`).

pub mod fly_cmd;
pub mod formation_cmd;
pub mod formation_live;
pub mod measure_cmd;
pub mod plant_fly;

use anyhow::Result;

/// The subcommands of `flock plant`.
#[derive(Debug, clap::Subcommand)]
pub enum PlantCommand {
    /// Measure the plant's straight-flight airspeed and roll step response; fit the model.
    Measure(measure_cmd::MeasureArgs),
    /// Fly the formation on the plant: a leader and N followers, each a JSBSim c172x over
    /// MAVLink, in lockstep, with a mission and a follower policy; leaves flight.csv,
    /// recording.mcap, the figures and summary.json in a run folder.
    Fly(fly_cmd::FlyArgs),
    /// The paper's Section 4.3 experiment: the leader and follower processes fly a plant
    /// each over MAVLink, real-time paced (or --speedup); MISSION, OFFBOARD 120 s, RETURN;
    /// the leader on another host with --role leader|followers (its broadcast over Zenoh).
    Formation(formation_cmd::FormationArgs),
}

/// Runs one plant subcommand.
pub fn run(c: PlantCommand) -> Result<()> {
    // Ctrl-C or SIGTERM stops the plants with flock (they end with their parent).
    crate::interrupt::install(false);
    match c {
        PlantCommand::Measure(a) => measure_cmd::run(a),
        PlantCommand::Fly(a) => fly_cmd::run(a),
        PlantCommand::Formation(a) => formation_cmd::run(a),
    }
}
