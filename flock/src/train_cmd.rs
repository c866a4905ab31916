//! `flock train`: the in-process trainer, with checkpoints, evaluation and a run folder.

use crate::progress::Reporter;
use anyhow::{Context, Result};
use follower::PolicyKind;
use learner::eval::{TEST_EPISODES, evaluate};
use learner::{MethodKind, RunConfig, TrainOptions, Trainer};
use simulator::Start;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Training budget when --episodes is not given.
pub const DEFAULT_EPISODES: u64 = 2000;

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Learning method: cacla, cacer, cacer-p, cacer-dp, ddpg.
    #[arg(long, default_value = "cacer-dp")]
    pub method: String,
    /// Training episodes of 30 control steps (1 s each) [default: 2000; with --resume, the
    /// checkpoint's budget].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// Environments (one leader and one follower each) flown in lockstep.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub envs: u64,
    /// Run seed: fixes every random draw of the run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Threads for one learner update (2 runs CACER-DP's actor and critic halves in
    /// parallel; same result bit for bit) [default: learner.threads of the config, 1].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=2))]
    pub threads: Option<u64>,
    /// TOML file overriding any parameter (see README: Configuration).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Run folder [default: runs/train-<method>-seed<seed>-<UTC time>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Resume from a checkpoint written by an earlier run (its folder is reused; --episodes
    /// may extend the budget; the other options come from the checkpoint).
    #[arg(long, value_name = "CHECKPOINT")]
    pub resume: Option<PathBuf>,
    /// Write a checkpoint every this many episodes (and always at the end).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
}

pub fn run(a: TrainArgs) -> Result<()> {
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
            let method: MethodKind = a.method.parse()?;
            let mut cfg = crate::cli::load_config(a.config.as_ref())?;
            if let Some(t) = a.threads {
                cfg.learner.threads = t as usize;
            }
            cfg.validate()?;
            let opts = TrainOptions {
                method,
                episodes: a.episodes.unwrap_or(DEFAULT_EPISODES),
                envs: a.envs as usize,
                seed: a.seed,
            };
            let trainer = Trainer::new(cfg.sim(), cfg.learner.clone(), opts)?;
            let dir = crate::run_dir::create(a.out.as_deref(), &format!("train-{}-seed{}", method, a.seed))?;
            std::fs::write(dir.join("config.toml"), cfg.to_toml())?;
            (trainer, dir, cfg)
        }
    };
    let opts = trainer.options().clone();
    let checkpoint = dir.join("checkpoint.safetensors");
    let mut bar = Reporter::new(&format!("train {}", opts.method), opts.episodes, "episodes");
    while !trainer.is_done() {
        let next = (trainer.episodes_done() / a.checkpoint_every + 1) * a.checkpoint_every;
        trainer.run_until(next, &mut |p| {
            let m = p.metrics;
            bar.update(
                p.episodes_done,
                &format!(
                    "G {:.1} updates {} buffers {}/{}",
                    p.last_round_g, m.updates, m.actor_buffer, m.critic_buffer
                ),
            );
        });
        trainer.save_checkpoint(&checkpoint)?;
    }
    bar.finish("");

    let sim = cfg.sim();
    let policy_path = dir.join("policy.safetensors");
    let policy = trainer.policy()?;
    policy.save(&policy_path)?;
    write_curve(&dir.join("curve.csv"), opts.method, opts.seed, trainer.curve())?;
    let kind = PolicyKind::from_file(policy, &policy_path.display().to_string(), &sim)?;
    let mut make = |ep| kind.build(&sim, ep, 1);
    let eval = evaluate(&sim, TEST_EPISODES, 0, Start::Random, &mut make);
    let m = trainer.method().metrics();
    let summary = serde_json::json!({
        "method": opts.method.name(),
        "seed": opts.seed,
        "episodes": trainer.episodes_done(),
        "envs": opts.envs,
        "updates": m.updates,
        "eval": { "protocol": "Table 2: 100 test episodes x 120 steps, exploration off",
                  "g_ave": eval.g_ave, "var": eval.var, "in_band_fraction": eval.in_band },
        "files": { "policy": "policy.safetensors", "checkpoint": "checkpoint.safetensors",
                   "curve": "curve.csv", "config": "config.toml" },
    });
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
    println!("run folder  {}", dir.display());
    println!("policy      {}", policy_path.display());
    println!("G_Ave       {:.3}  (Table 2 protocol)", eval.g_ave);
    println!("Var         {:.3}", eval.var);
    println!("in band     {:.1} % of test steps", 100.0 * eval.in_band);
    Ok(())
}

/// The training curve as CSV: one row per block of 100 episodes.
pub fn write_curve(path: &Path, method: MethodKind, seed: u64, curve: &[learner::CurvePoint]) -> Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(f, "method,seed,episodes,g_ave,updates")?;
    for c in curve {
        writeln!(f, "{method},{seed},{},{},{}", c.episodes, c.g_ave, c.updates)?;
    }
    f.flush()?;
    Ok(())
}
