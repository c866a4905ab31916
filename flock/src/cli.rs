//! Command-line interface: every flag says its unit.

use anyhow::Result;
use clap::{Parser, Subcommand};

/// The `flock` command line.
#[derive(Debug, Parser)]
#[command(
    name = "flock",
    version,
    about = "Leader-follower flocking of fixed-wing UAVs with continuous actor-critic RL (CACER)",
    long_about = "Leader-follower flocking of fixed-wing UAVs with continuous actor-critic \
reinforcement learning (CACER, Wang et al., ACML 2019). One leader flies its own mission; \
each follower picks a roll-angle setpoint once per second to stay 40-65 m from it."
)]
pub struct Cli {
    /// The subcommand to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands of `flock`.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Fly episodes with a chosen follower policy and write one CSV row per UAV per control step.
    Rollout(crate::rollout_cmd::RolloutArgs),
    /// Train a follower policy: simulator, leader, learner and N follower processes over
    /// iceoryx2 (or all in this process with --in-process); evaluate it, and leave policy,
    /// checkpoint, curve and summary in a run folder.
    Train(crate::train::args::TrainArgs),
    /// Evaluate a policy with the paper's Table 2 protocol (100 test episodes of 120 s,
    /// exploration off) and print G_Ave and Var.
    Eval(crate::eval_cmd::EvalArgs),
    /// Fly a policy with separate processes (simulator, leader, N followers) over iceoryx2
    /// shared memory, in lockstep, without learning.
    Fly(crate::fly_cmd::FlyArgs),
    /// The paper's experiments.
    Experiment {
        /// Which experiment.
        #[command(subcommand)]
        which: crate::experiment::ExperimentCommand,
    },
    /// Draw the paper's figures (training curves, trajectories, g / rho / z3 over time) from
    /// a run folder's files, as PNG and SVG.
    Plot(crate::plot_cmd::PlotArgs),
    /// The actor of a policy file on observations from standard input (z1_m,z2_m,z3_deg,
    /// z4_deg,z5_deg,z6_deg per line): prints u, a_r_deg and setpoint_deg per line.
    Act(crate::act_cmd::ActArgs),
    /// The JSBSim 6-DoF plant over MAVLink: measure it and fit the kinematic model to it.
    Plant {
        /// What to do with the plant.
        #[command(subcommand)]
        which: crate::plant::PlantCommand,
    },
    /// Benchmarks that need real processes (the others are `cargo bench` targets).
    Bench {
        /// Which benchmark.
        #[command(subcommand)]
        which: crate::bench::BenchCommand,
    },
    /// Process: the plant (kinematic simulator) of one run. `flock train` and `flock fly`
    /// start it; across hosts, start it by hand.
    Simulator(simulator_process::cli::Args),
    /// Process: the leader of one run.
    Leader(leader::cli::Args),
    /// Process: one follower of one run.
    Follower(follower_process::cli::Args),
    /// Process: the learner of one run (transitions in, weights out).
    Learner(learner_process::cli::Args),
    /// Process: one host's Zenoh gateway (mirrors a run's services between hosts);
    /// `flock gateway certs` writes the certificates of its TLS.
    Gateway(gateway::cli::Gateway),
}

/// The one seed-family argument of every command (the simulator process's too).
pub use simulator_process::cli::FamilyArg;

/// Runs one command. The process kinds (`flock simulator|leader|follower|learner|gateway`,
/// which the launchers start by re-executing this binary) report their own errors and give
/// their own exit code; every other command returns its error for `main` to print.
pub fn run(cli: Cli) -> Result<std::process::ExitCode> {
    // A command stopped by a signal returns `Interrupted`: its exit status, no error line.
    let done = |r: Result<()>| match r {
        Ok(()) => Ok(std::process::ExitCode::SUCCESS),
        Err(e) => match e.downcast_ref::<crate::interrupt::Interrupted>() {
            Some(i) => Ok(std::process::ExitCode::from(i.code)),
            None => Err(e),
        },
    };
    match cli.command {
        Command::Rollout(a) => done(crate::rollout_cmd::run(a)),
        Command::Train(a) => done(crate::train::run(a)),
        Command::Eval(a) => done(crate::eval_cmd::run(a)),
        Command::Fly(a) => done(crate::fly_cmd::run(a)),
        Command::Experiment { which } => done(crate::experiment::run(which)),
        Command::Bench { which } => done(crate::bench::run(which)),
        Command::Plant { which } => done(crate::plant::run(which)),
        Command::Plot(a) => done(crate::plot_cmd::run(a)),
        Command::Act(a) => done(crate::act_cmd::run(a)),
        Command::Simulator(a) => Ok(simulator_process::cli::main(a)),
        Command::Leader(a) => Ok(leader::cli::main(a)),
        Command::Follower(a) => Ok(follower_process::cli::main(a)),
        Command::Learner(a) => Ok(learner_process::cli::main(a)),
        Command::Gateway(a) => Ok(gateway::cli::dispatch(a)),
    }
}
