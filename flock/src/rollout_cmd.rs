//! `flock rollout`: fly episodes with a chosen follower policy in this process and write one
//! CSV row per UAV per control step (and, with --record, the flight as MCAP).

use crate::rollout::{self, RolloutOptions};
use anyhow::{Context, Result};
use follower::PolicyKind;
use leader::MissionKind;
use simulator::Family;
use simulator_process::cli::FamilyArg;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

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
    /// TOML file overriding any parameter (see docs/configuration.md).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Output CSV file [default: standard output].
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Also record the flight as MCAP (Foxglove: 3D scene, states, rewards).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
}

/// Flies the episodes and writes the table (and the recording) as the flags say.
pub fn run(a: RolloutArgs) -> Result<()> {
    let mut cfg = crate::config::load_config(a.config.as_ref())?.sim();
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
