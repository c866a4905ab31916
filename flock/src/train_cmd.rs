//! `flock train`: over processes (see `train_processes`), or with `--in-process` the
//! in-process trainer, with checkpoints, evaluation and a run folder.

use crate::plot_cmd::PlotConfig;
use crate::progress::Reporter;
use crate::rollout::RolloutOptions;
use anyhow::{Context, Result};
use follower::PolicyKind;
use learner::eval::{TEST_EPISODES, evaluate};
use learner::{MethodKind, RunConfig, TrainOptions, Trainer};
use simulator::Start;
use std::path::{Path, PathBuf};

/// Training budget when --episodes is not given.
pub const DEFAULT_EPISODES: u64 = 3000;

/// The flags of `flock train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Learning method: cacla, cacer, cacer-p, cacer-dp (the paper's), ddpg (the default:
    /// it ranks first in the project's own Table 2, README "Reproducing the paper").
    #[arg(long, value_enum, default_value_t = learner::DEFAULT_METHOD)]
    pub method: MethodKind,
    /// Training follower-episodes of 30 control steps (1 s each); N followers fly one
    /// episode together behind one leader, so this is rounded up to a multiple of N
    /// [default: 3000; with --resume, the checkpoint's budget (in-process) or 3000].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// Followers behind the leader: follower processes, or (--in-process) followers per
    /// environment [default: 2 processes; 1 per environment in-process, the paper's].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub followers: Option<u32>,
    /// Run seed: fixes every random draw of the run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Threads for one learner update (2 splits the networks' products between two
    /// threads, CACER-DP's halves side by side; same result bit for bit) [default:
    /// learner.threads of the config, 1].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=2))]
    pub threads: Option<u64>,
    /// TOML file overriding any parameter (see README: Configuration).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Run folder [default: runs/train-<method>-seed<seed>-...-<UTC time>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Resume from the checkpoint of an earlier run (its folder is reused; --episodes may
    /// extend the budget; the other options come from the checkpoint).
    #[arg(long, value_name = "CHECKPOINT")]
    pub resume: Option<PathBuf>,
    /// Write a checkpoint every this many follower-episodes (and always at the end).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
    /// The learner publishes new weights every this many updates (processes).
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..), conflicts_with = "in_process")]
    pub publish_every: u64,
    /// The learner applies updates and publishes weights after every control step and
    /// inserts transitions in follower order; followers wait for those weights. The policy
    /// file is then bit for bit the one of `--in-process --followers N` with the same seed.
    #[arg(long, conflicts_with = "in_process")]
    pub deterministic: bool,
    /// Train in this one process (simulator and learner together, no processes, no shared
    /// memory): the fast path for experiments.
    #[arg(long)]
    pub in_process: bool,
    /// Record the training as MCAP: over processes every UAV's state and setpoint per step,
    /// every follower's reward, rho and z3, and the learner's metrics at each
    /// follower-episode's end; in-process the learner's metrics per round.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Environments flown in lockstep (--in-process), each one leader and --followers followers.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=4096), requires = "in_process")]
    pub envs: u64,
    /// Watch the training live: the recording (--record) is served over Foxglove's WebSocket
    /// protocol on this address, as `flock fly --live` does (over processes by the simulator).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765",
          requires = "record")]
    pub live: Option<std::net::SocketAddr>,
    /// With --live: wait up to this many seconds for a client to subscribe before training.
    #[arg(long, value_name = "SECONDS", default_value_t = 0, requires = "live",
          value_parser = clap::value_parser!(u64).range(0..=20))]
    pub live_wait: u64,
}

/// Trains as the flags say (over processes unless `--in-process`), evaluates the policy,
/// and leaves everything in the run folder.
pub fn run(a: TrainArgs) -> Result<()> {
    crate::fly_cmd::check_live_addr(a.live)?;
    if !a.in_process {
        return crate::train_processes::run(a);
    }
    let (mut trainer, dir, cfg) = match &a.resume {
        Some(ck) => {
            let trainer =
                Trainer::resume(ck, a.episodes).with_context(|| format!("cannot resume from {}", ck.display()))?;
            let dir = ck.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
            let cfg = RunConfig::load(Some(&dir.join("config.toml"))).unwrap_or_default();
            eprintln!(
                "resuming {} at episode {} of {}",
                ck.display(),
                trainer.episodes_done(),
                trainer.options().episodes
            );
            (trainer, dir, cfg)
        }
        None => {
            let method = a.method;
            let mut cfg = crate::cli::load_config(a.config.as_ref())?;
            if let Some(t) = a.threads {
                cfg.learner.threads = t as usize;
            }
            cfg.validate()?;
            let followers = a.followers.unwrap_or(1) as u64;
            let episodes = a.episodes.unwrap_or(DEFAULT_EPISODES).div_ceil(followers) * followers;
            let opts = TrainOptions {
                followers: followers as usize,
                ..TrainOptions::new(method, episodes, a.envs as usize, a.seed)
            };
            let trainer = Trainer::new(cfg.sim(), cfg.learner.clone(), opts)?;
            let dir = crate::run_dir::create(a.out.as_deref(), &format!("train-{method}-seed{}-in-process", a.seed))?;
            std::fs::write(dir.join("config.toml"), cfg.to_toml())?;
            (trainer, dir, cfg)
        }
    };
    let opts = trainer.options().clone();
    let checkpoint = dir.join("checkpoint.safetensors");
    let sim = cfg.sim();
    let mut recorder = a
        .record
        .as_deref()
        .map(|p| recording::Recorder::create(p, simulator_process::record::record_config(&sim)))
        .transpose()?;
    if let (Some(r), Some(addr)) = (recorder.as_mut(), a.live) {
        let addr = r.serve(&recording::LiveOptions { addr, backlog: recording::live::DEFAULT_BACKLOG })?;
        eprintln!("live view on ws://{addr} (Foxglove: Open connection, Foxglove WebSocket)");
        let channels = r.declare(0, &["/learner/metrics"]);
        if a.live_wait > 0 && !r.wait_for_viewers(channels, std::time::Duration::from_secs(a.live_wait)) {
            eprintln!("no live client subscribed within {} s; training on", a.live_wait);
        }
    }
    let mut record_error = None;
    // Simulated time of the round's end: world episodes flown (per environment) x their length.
    let episode_s = sim.episode.train_steps as f64 * sim.uav.control_period_s;
    let mut bar = Reporter::new(&format!("train {}", opts.method), opts.episodes, "episodes");
    // Ctrl-C or SIGTERM: the trainer finishes its round, then writes checkpoint and policy.
    crate::interrupt::install(true);
    let round = (opts.followers * opts.envs) as u64;
    let started = std::time::Instant::now();
    while !trainer.is_done() {
        let next_checkpoint = (trainer.episodes_done() / a.checkpoint_every + 1) * a.checkpoint_every;
        // One round at a time (cut at the checkpoints as before: the same rounds, the same bits).
        let next = next_checkpoint.min(trainer.episodes_done() + round);
        trainer.run_until(next, &mut |p| {
            let m = p.metrics;
            if let Some(r) = recorder.as_mut() {
                let rounds = p.episodes_done as f64 / (opts.followers * opts.envs) as f64;
                let ns = (rounds * episode_s * 1e9) as u64;
                let values = [
                    ("updates", m.updates as f64),
                    ("transitions", p.transitions as f64),
                    ("follower_episodes", p.episodes_done as f64),
                    ("round_g", p.last_round_g),
                    ("sigma", p.schedule.sigma),
                    ("actor_buffer", m.actor_buffer as f64),
                    ("critic_buffer", m.critic_buffer as f64),
                    ("td_variance", m.td_variance),
                    ("actor_loss", m.last.actor_loss as f64),
                    ("critic_loss", m.last.critic_loss as f64),
                    ("td_abs_mean", m.last.td_abs_mean as f64),
                ];
                if let Err(e) = r.metrics("/learner/metrics", ns, &values) {
                    record_error.get_or_insert(e);
                }
            }
            bar.update(
                p.episodes_done,
                &format!(
                    "G {:.1} updates {} buffers {}/{}",
                    p.last_round_g, m.updates, m.actor_buffer, m.critic_buffer
                ),
            );
        });
        let interrupted = crate::interrupt::requested();
        if trainer.episodes_done() >= next_checkpoint || trainer.is_done() || interrupted {
            trainer.save_checkpoint(&checkpoint)?;
        }
        if let Some(e) = record_error.take() {
            return Err(e.into());
        }
        if interrupted && !trainer.is_done() {
            bar.finish("");
            if let Some(r) = recorder.take() {
                r.finish()?;
            }
            trainer.policy()?.save(&dir.join("policy.safetensors"))?;
            trainer.curve().write_csv(&dir.join("curve.csv"), opts.method, opts.seed)?;
            eprintln!(
                "flock: interrupted: wrote {} and the policy at follower-episode {} of {}; go on with \
                 `flock train --in-process --resume {} --episodes {}`",
                checkpoint.display(),
                trainer.episodes_done(),
                opts.episodes,
                checkpoint.display(),
                opts.episodes
            );
            return Err(crate::interrupt::interrupted());
        }
    }
    bar.finish("");
    // Training wall time (as the process mode's summary has it), the evaluation excluded.
    let seconds = started.elapsed().as_secs_f64();
    if let Some(r) = recorder {
        let s = r.finish()?;
        eprintln!(
            "recording {}: the learner's metrics of {} rounds",
            s.path.display(),
            s.messages.values().sum::<u64>()
        );
        if let Some(l) = &s.live {
            eprintln!("live view {l}");
        }
    }

    let policy_path = dir.join("policy.safetensors");
    trainer.policy()?.save(&policy_path)?;
    trainer.curve().write_csv(&dir.join("curve.csv"), opts.method, opts.seed)?;
    // Everything is written: Ctrl-C during the evaluation stops at once.
    crate::interrupt::stop_at_once_from_now();
    let m = trainer.method().metrics();
    let summary = serde_json::json!({
        "method": opts.method.name(),
        "seed": opts.seed,
        "mode": "in-process",
        "episodes": trainer.episodes_done(),
        "envs": opts.envs,
        "followers_per_env": opts.followers,
        "updates": m.updates,
        "seconds": seconds,
    });
    evaluate_into_summary(&cfg.sim(), &policy_path, &dir, opts.followers, summary)
}

/// Evaluates the run's policy with the Table 2 protocol, writes summary.json (the given
/// fields plus the evaluation and the file list) and prints the result.
pub fn evaluate_into_summary(
    sim: &simulator::SimConfig,
    policy_path: &Path,
    dir: &Path,
    followers: usize,
    mut summary: serde_json::Value,
) -> Result<()> {
    let kind = PolicyKind::parse_or_load(&policy_path.display().to_string(), sim)?;
    // One test episode of the formation, flown with the policy: the trajectories and the
    // station keeping of Figures 5 and 6.
    let flight = RolloutOptions {
        followers,
        episodes: 1,
        seed: 0,
        family: simulator::Family::Test,
        policy: kind.clone(),
        mission: leader::MissionKind::Random,
        start: Some(simulator::Start::Random),
    };
    let mut csv = std::io::BufWriter::new(std::fs::File::create(dir.join("flight.csv"))?);
    let mut rec = recording::Recorder::create(&dir.join("flight.mcap"), simulator_process::record::record_config(sim))?;
    crate::rollout::write_csv(sim, &flight, &mut csv, Some(&mut rec))?;
    std::io::Write::flush(&mut csv)?;
    drop(csv);
    rec.finish()?;
    let mut figures = Vec::new();
    for f in ["curve.csv", "flight.csv"] {
        figures.extend(crate::plot_cmd::plot_file(&dir.join(f), dir, PlotConfig::of(sim))?);
    }
    // In one plane the policy is measured as the flock it was trained as (SPEC-FLOCK.md's
    // protocol at the run's followers); otherwise with SPEC.md's Table 2 protocol.
    let flock_eval =
        sim.flock.same_altitude.then(|| learner::eval::evaluate_flock(sim, TEST_EPISODES, 0, followers, &kind));
    let eval = match &flock_eval {
        Some(f) => learner::eval::EvalResult {
            g_ave: f.g_ave,
            var: f.var,
            in_band: f.in_band,
            episode_means: f.episode_means.clone(),
        },
        None => {
            let mut make = |ep| kind.build(sim, ep, 1);
            evaluate(sim, TEST_EPISODES, 0, Start::Random, &mut make)
        }
    };
    summary["eval"] = match &flock_eval {
        Some(f) => serde_json::json!({
            "protocol": format!("SPEC-FLOCK.md: 100 test episodes x 120 steps, exploration off, {followers} followers in one plane"),
            "g_ave": f.g_ave, "var": f.var, "in_band_fraction": f.in_band, "flock": f }),
        None => serde_json::json!({
            "protocol": "Table 2: 100 test episodes x 120 steps, exploration off",
            "g_ave": eval.g_ave, "var": eval.var, "in_band_fraction": eval.in_band }),
    };
    summary["files"] = serde_json::json!({
        "policy": "policy.safetensors", "checkpoint": "checkpoint.safetensors",
        "curve": "curve.csv", "config": "config.toml", "flight": "flight.csv", "flight_recording": "flight.mcap",
        "figures": figures.iter().filter_map(|p| p.file_name()).map(|n| n.to_string_lossy()).collect::<Vec<_>>() });
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
    println!("run folder  {}", dir.display());
    println!("policy      {}", policy_path.display());
    let protocol = if flock_eval.is_some() { "one plane, SPEC-FLOCK.md's protocol" } else { "Table 2 protocol" };
    println!("G_Ave       {:.3}  ({protocol})", eval.g_ave);
    println!("Var         {:.3}", eval.var);
    println!("in band     {:.1} % of test steps", 100.0 * eval.in_band);
    if let Some(f) = &flock_eval {
        let c = &sim.flock;
        println!(
            "collisions  {} (pair-substeps < {} m) in {} of {} episodes, {} followers",
            f.collisions, c.d_col_m, f.episodes_with_collision, f.episodes, followers
        );
        println!("LoS         {:.2} % of follower-substeps (nearest UAV < {} m)", 100.0 * f.los, c.d_safe_m);
        println!("min sep     {:.2} m worst episode, {:.2} m mean", f.min_separation_worst, f.min_separation_mean);
    }
    println!(
        "figures     {}",
        figures.iter().filter_map(|p| p.file_name()).map(|n| n.to_string_lossy()).collect::<Vec<_>>().join(" ")
    );
    Ok(())
}
