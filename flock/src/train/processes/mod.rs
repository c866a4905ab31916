//! `flock train` over processes: starts a simulator, a leader, the learner and N follower
//! processes on this machine, supervises them, and leaves the run folder.
//!
//! Supervision: a follower, the leader or the learner that dies while the simulator still
//! flies is started again (up to [`MAX_RESTARTS`] times each): a follower rejoins with the
//! newest weights, a learner resumes from the run's last checkpoint. In deterministic mode
//! any death fails the run instead (a restart would break the bit-for-bit order).

mod accounting;
mod supervisor;

pub use supervisor::MAX_RESTARTS;

use crate::interrupt::{self, defer_to_interrupt};
use crate::train::args::TrainArgs;
use anyhow::{Context, Result, bail, ensure};
use learner::learner_core::Feed;
use learner::{MethodKind, RunConfig};
use learner_process::CheckpointInfo;
use std::path::{Path, PathBuf};
use std::time::Duration;
use supervisor::{Supervisor, stop_after_the_simulator_died, stop_on_interrupt};

struct Plan {
    method: MethodKind,
    seed: u64,
    followers: u64,
    /// Total follower-episodes of the run (a multiple of followers).
    episodes: u64,
    /// World episodes already flown (resume) and to fly now.
    first_world_episode: u64,
    world_episodes: u64,
    /// Transitions the checkpoint resumed from had inserted (0 for a fresh run).
    transitions_before: u64,
    dir: PathBuf,
    config: PathBuf,
    cfg: RunConfig,
    resume: bool,
}

fn plan(a: &TrainArgs) -> Result<Plan> {
    let n = a.followers.unwrap_or(2) as u64;
    if let Some(ck) = &a.resume {
        ensure!(a.config.is_none(), "--resume takes the run's own config.toml; --config cannot change it");
        let info = CheckpointInfo::read(ck).with_context(|| format!("cannot resume from {}", ck.display()))?;
        if info.feed != Feed::Processes {
            bail!("{} is {}", ck.display(), info.feed.describe());
        }
        let dir = ck.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
        let config = dir.join("config.toml");
        let cfg = RunConfig::load(Some(&config)).with_context(|| format!("the run's {}", config.display()))?;
        let followers = info.followers as u64;
        ensure!(
            a.followers.is_none_or(|f| f as u64 == followers),
            "the checkpoint was trained with {followers} followers"
        );
        let total_world = a.episodes.unwrap_or(crate::train::args::DEFAULT_EPISODES).div_ceil(followers);
        ensure!(
            total_world > info.world_episodes,
            "the checkpoint has {} follower-episodes done; give a larger --episodes to go on",
            info.episodes
        );
        eprintln!(
            "resuming {} at follower-episode {} (world episode {})",
            ck.display(),
            info.episodes,
            info.world_episodes
        );
        return Ok(Plan {
            method: info.method,
            seed: info.seed,
            followers,
            episodes: total_world * followers,
            first_world_episode: info.world_episodes,
            world_episodes: total_world - info.world_episodes,
            transitions_before: info.transitions,
            dir,
            config,
            cfg,
            resume: true,
        });
    }
    let method = a.method;
    let mut cfg = crate::config::load_config(a.config.as_ref())?;
    if let Some(t) = a.threads {
        cfg.learner.threads = t as usize;
    }
    cfg.validate()?;
    cfg.sim().check_learning_over_processes()?;
    // Builds the method once here so that bad input fails before anything starts.
    learner::build(method, &cfg.learner, cfg.mdp.gamma, a.seed, cfg.sim().inputs())?;
    let world_episodes = a.episodes.unwrap_or(crate::train::args::DEFAULT_EPISODES).div_ceil(n);
    let suffix = if a.deterministic { "-deterministic" } else { "" };
    let dir = crate::run_dir::create(a.out.as_deref(), &format!("train-{method}-seed{}-{n}f{suffix}", a.seed))?;
    let config = dir.join("config.toml");
    std::fs::write(&config, cfg.to_toml())?;
    Ok(Plan {
        method,
        seed: a.seed,
        followers: n,
        episodes: world_episodes * n,
        first_world_episode: 0,
        world_episodes,
        transitions_before: 0,
        dir,
        config,
        cfg,
        resume: false,
    })
}

/// Plans the run, starts every process, supervises them until the simulator has flown
/// every episode, then evaluates the policy and writes the summary.
pub fn run(a: TrainArgs) -> Result<()> {
    let p = plan(&a)?;
    let mut s = Supervisor::new(&a, &p);
    // Ctrl-C or SIGTERM: the learner writes checkpoint and policy before the run stops.
    interrupt::install(true);
    let mut flock = s.start()?;
    let sim_status = s.supervise(&mut flock)?;
    let sim_out = s.sim_out.take().map(|h| h.join().unwrap_or_default()).unwrap_or_default();
    if !sim_status.success() {
        // Killed by the Ctrl-C of a terminal (it goes to every process)? The handler's flag
        // may be a moment behind the simulator's death.
        std::thread::sleep(Duration::from_millis(200));
        if interrupt::requested() {
            return Err(stop_on_interrupt(&mut flock, &p, &s.checkpoint));
        }
        defer_to_interrupt();
        return Err(stop_after_the_simulator_died(&mut flock, &p, &s.checkpoint, sim_status));
    }
    let outs = flock.wait_rest(Duration::from_secs(120))?;
    s.bar.finish("");
    // Policy, curve and checkpoint are written: Ctrl-C during the evaluation stops at once.
    interrupt::stop_at_once_from_now();
    s.summarize(&flock, &outs, &sim_out)
}
