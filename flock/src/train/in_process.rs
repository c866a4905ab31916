//! `flock train --in-process`: the in-process trainer (simulator and learner in this one
//! process), with checkpoints, Ctrl-C handling, an optional recording of the learner's
//! metrics, the evaluation and the run folder.

use crate::progress::Reporter;
use crate::train::args::{DEFAULT_EPISODES, TrainArgs};
use anyhow::{Context, Result};
use learner::{RunConfig, TrainOptions, Trainer};
use recording::Recorder;
use simulator::SimConfig;
use std::path::{Path, PathBuf};

/// Trains in this process as the flags say, evaluates the policy, and leaves everything in
/// the run folder.
pub fn run(a: &TrainArgs) -> Result<()> {
    let (mut trainer, dir, cfg) = open(a)?;
    let opts = trainer.options().clone();
    let sim = cfg.sim();
    let mut recorder = open_recorder(a, &sim)?;
    let seconds = train(a, &mut trainer, &dir, &sim, &mut recorder)?;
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
    crate::train::summary::evaluate_into_summary(&cfg.sim(), &policy_path, &dir, opts.followers, summary)
}

/// The trainer, its run folder and configuration: resumed from `--resume`'s checkpoint (in
/// its own folder), or new.
fn open(a: &TrainArgs) -> Result<(Trainer, PathBuf, RunConfig)> {
    if let Some(ck) = &a.resume {
        let trainer =
            Trainer::resume(ck, a.episodes).with_context(|| format!("cannot resume from {}", ck.display()))?;
        let dir = ck.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
        let cfg = RunConfig::load(Some(&dir.join("config.toml"))).unwrap_or_default();
        eprintln!("resuming {} at episode {} of {}", ck.display(), trainer.episodes_done(), trainer.options().episodes);
        return Ok((trainer, dir, cfg));
    }
    let method = a.method;
    let mut cfg = crate::config::load_config(a.config.as_ref())?;
    if let Some(t) = a.threads {
        cfg.learner.threads = t as usize;
    }
    cfg.validate()?;
    let followers = a.followers.unwrap_or(1) as u64;
    let episodes = a.episodes.unwrap_or(DEFAULT_EPISODES).div_ceil(followers) * followers;
    let opts =
        TrainOptions { followers: followers as usize, ..TrainOptions::new(method, episodes, a.envs as usize, a.seed) };
    let trainer = Trainer::new(cfg.sim(), cfg.learner.clone(), opts)?;
    let dir = crate::run_dir::create(a.out.as_deref(), &format!("train-{method}-seed{}-in-process", a.seed))?;
    std::fs::write(dir.join("config.toml"), cfg.to_toml())?;
    Ok((trainer, dir, cfg))
}

/// `--record`'s recording of the learner's metrics, served live with `--live` (waiting up to
/// `--live-wait` for a client).
fn open_recorder(a: &TrainArgs, sim: &SimConfig) -> Result<Option<Recorder>> {
    let mut recorder =
        a.record.as_deref().map(|p| Recorder::create(p, simulator_process::record::record_config(sim))).transpose()?;
    if let (Some(r), Some(addr)) = (recorder.as_mut(), a.live.addr) {
        let addr = r.serve(&recording::LiveOptions { addr, backlog: recording::live::DEFAULT_BACKLOG })?;
        eprintln!("live view on ws://{addr} (Foxglove: Open connection, Foxglove WebSocket)");
        let channels = r.declare(0, &["/learner/metrics"]);
        let wait = a.live.wait_s;
        if wait > 0 && !r.wait_for_viewers(channels, std::time::Duration::from_secs(wait)) {
            eprintln!("no live client subscribed within {wait} s; training on");
        }
    }
    Ok(recorder)
}

/// Trains round by round to the budget, a checkpoint every `--checkpoint-every`
/// follower-episodes and at the end. Ctrl-C or SIGTERM: the trainer finishes its round,
/// writes checkpoint, policy and curve, and the run stops. Returns the training's wall time.
fn train(
    a: &TrainArgs,
    trainer: &mut Trainer,
    dir: &Path,
    sim: &SimConfig,
    recorder: &mut Option<Recorder>,
) -> Result<f64> {
    let opts = trainer.options().clone();
    let checkpoint = dir.join("checkpoint.safetensors");
    let mut record_error = None;
    // Simulated time of the round's end: world episodes flown (per environment) x their length.
    let episode_s = sim.episode.train_steps as f64 * sim.uav.control_period_s;
    let mut bar = Reporter::new(&format!("train {}", opts.method), opts.episodes, "episodes");
    crate::interrupt::install(true);
    let round = (opts.followers * opts.envs) as u64;
    let started = std::time::Instant::now();
    while !trainer.is_done() {
        let next_checkpoint = (trainer.episodes_done() / a.checkpoint_every + 1) * a.checkpoint_every;
        // One round at a time (cut at the checkpoints as before: the same rounds, the same bits).
        let next = next_checkpoint.min(trainer.episodes_done() + round);
        trainer.run_until(next, &mut |p| {
            if let Some(r) = recorder.as_mut()
                && let Err(e) = record_metrics(r, p, &opts, episode_s)
            {
                record_error.get_or_insert(e);
            }
            let m = p.metrics;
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
    Ok(started.elapsed().as_secs_f64())
}

/// The learner's metrics at the end of a round, stamped with the simulated time flown.
fn record_metrics(
    r: &mut Recorder,
    p: &learner::trainer::Progress,
    opts: &TrainOptions,
    episode_s: f64,
) -> Result<(), recording::RecordError> {
    let m = p.metrics;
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
    r.metrics("/learner/metrics", ns, &values)
}
