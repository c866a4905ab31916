//! Command-line interface: every flag says its unit.

use crate::rollout::{self, RolloutOptions};
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use follower::PolicyKind;
use leader::MissionKind;
use learner::RunConfig;
use simulator::Family;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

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
    Rollout(RolloutArgs),
    /// Train a follower policy: simulator, leader, learner and N follower processes over
    /// iceoryx2 (or all in this process with --in-process); evaluate it, and leave policy,
    /// checkpoint, curve and summary in a run folder.
    Train(crate::train_cmd::TrainArgs),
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
        which: crate::experiment_cmd::Experiment,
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
        which: crate::plant_cmd::PlantCommand,
    },
    /// Benchmarks that need real processes (the others are `cargo bench` targets).
    Bench {
        /// Which benchmark.
        #[command(subcommand)]
        which: crate::bench_cmd::Bench,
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

/// The flags of `flock rollout`.
#[derive(Debug, clap::Args)]
pub struct RolloutArgs {
    /// Number of followers (UAV ids 1..=N; the leader is UAV 0).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(0..=100_000))]
    pub followers: u32,
    /// Number of episodes to fly.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Control periods (of 1 s by default) per episode [default: episode.train_steps (30) for
    /// --family train, episode.test_steps (120) for --family test].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub steps: Option<u32>,
    /// Run seed: fixes every random draw (start states, disturbances, leader commands, exploration).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Which seed family the episodes come from.
    #[arg(long, value_enum, default_value_t = FamilyArg::Train)]
    pub family: FamilyArg,
    /// Follower policy: imitation (copy the leader's roll setpoint), random (uniform roll
    /// command in +-15 deg), hold (constant setpoint, see --hold-roll-deg), or the path of a
    /// policy file written by `flock train`.
    #[arg(long, default_value = "imitation")]
    pub policy: String,
    /// Roll setpoint of the hold policy (degrees; clamped to +-mdp.roll_bound_deg).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub hold_roll_deg: f64,
    /// Leader mission: random (the paper's U(-15, 15) deg roll commands) or racetrack
    /// (`--leader` is the old name of this flag).
    #[arg(long, alias = "leader", value_enum, default_value_t = MissionKind::Random)]
    pub mission: MissionKind,
    /// Follower start: auto (at the leader's state for imitation, as the paper's test
    /// protocol; random otherwise), random (offset in +-100 m, heading within +-45 deg) or
    /// at-leader.
    #[arg(long, default_value = simulator::start::AUTO, value_parser = simulator::start::start_or_auto())]
    pub start: std::option::Option<simulator::Start>,
    /// TOML file overriding any parameter (see README: Configuration).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Output CSV file [default: standard output].
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Also record the flight as MCAP (Foxglove: 3D scene, states, rewards).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
}

/// Loads `--config FILE` over the defaults, or the defaults alone.
pub fn load_config(path: Option<&PathBuf>) -> Result<RunConfig> {
    Ok(RunConfig::load(path.map(PathBuf::as_path))?)
}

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
        Command::Rollout(a) => done(run_rollout(a)),
        Command::Train(a) => done(crate::train_cmd::run(a)),
        Command::Eval(a) => done(crate::eval_cmd::run(a)),
        Command::Fly(a) => done(crate::fly_cmd::run(a)),
        Command::Experiment { which } => done(crate::experiment_cmd::run(which)),
        Command::Bench { which } => done(crate::bench_cmd::run(which)),
        Command::Plant { which } => done(crate::plant_cmd::run(which)),
        Command::Plot(a) => done(crate::plot_cmd::run(a)),
        Command::Act(a) => done(crate::act_cmd::run(a)),
        Command::Simulator(a) => Ok(simulator_process::cli::main(a)),
        Command::Leader(a) => Ok(leader::cli::main(a)),
        Command::Follower(a) => Ok(follower_process::cli::main(a)),
        Command::Learner(a) => Ok(learner_process::cli::main(a)),
        Command::Gateway(a) => Ok(gateway::cli::dispatch(a)),
    }
}

fn run_rollout(a: RolloutArgs) -> Result<()> {
    let mut cfg = load_config(a.config.as_ref())?.sim();
    let family: Family = a.family.into();
    if let Some(steps) = a.steps {
        match family {
            Family::Train => cfg.episode.train_steps = steps,
            Family::Test => cfg.episode.test_steps = steps,
        }
    }
    let mut policy = PolicyKind::parse_or_load(&a.policy, &cfg)?;
    if let PolicyKind::Hold { roll_deg } = &mut policy {
        anyhow::ensure!(a.hold_roll_deg.is_finite(), "--hold-roll-deg must be a finite number of degrees");
        *roll_deg = a.hold_roll_deg;
    }
    let mission = a.mission;
    let opts = RolloutOptions {
        followers: a.followers as usize,
        episodes: a.episodes,
        seed: a.seed,
        family,
        policy,
        mission,
        start: a.start,
    };
    // Everything is validated before the output files are created.
    let mut recorder = a
        .record
        .as_deref()
        .map(|p| recording::Recorder::create(p, simulator_process::record::record_config(&cfg)))
        .transpose()?;
    match &a.out {
        Some(path) => {
            let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
            let mut w = BufWriter::new(file);
            rollout::write_csv(&cfg, &opts, &mut w, recorder.as_mut())?;
            w.flush().with_context(|| format!("cannot write {}", path.display()))?;
        }
        None => {
            let stdout = std::io::stdout();
            let mut w = BufWriter::new(stdout.lock());
            rollout::write_csv(&cfg, &opts, &mut w, recorder.as_mut())?;
            w.flush()?;
        }
    }
    if let Some(r) = recorder {
        let s = r.finish()?;
        eprintln!("recording {}: {} steps", s.path.display(), s.frames);
    }
    Ok(())
}
