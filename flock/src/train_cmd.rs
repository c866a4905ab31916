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
    /// Train with separate processes over iceoryx2: a simulator, a leader, the learner and
    /// --followers follower processes that push transitions to the learner and fly its newest
    /// weights. --episodes counts follower-episodes. (Checkpoints and --resume are for the
    /// in-process trainer only, for now.)
    #[arg(long)]
    pub processes: bool,
    /// Follower processes (with --processes).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=256), requires = "processes")]
    pub followers: u32,
    /// Write a checkpoint every this many episodes (and always at the end).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
}

pub fn run(a: TrainArgs) -> Result<()> {
    if a.processes {
        anyhow::ensure!(a.resume.is_none(), "--resume works with the in-process trainer only");
        return run_processes(a);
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

/// `flock train --processes`: the runtime's shape, one process each.
fn run_processes(a: TrainArgs) -> Result<()> {
    use crate::fly_cmd::{Flock, new_run_id, sibling};
    use std::process::{Command, Stdio};
    let method: MethodKind = a.method.parse()?;
    let mut cfg = crate::cli::load_config(a.config.as_ref())?;
    if let Some(t) = a.threads {
        cfg.learner.threads = t as usize;
    }
    cfg.validate()?;
    // Builds the method once here so that bad input fails before anything starts.
    learner::build(method, &cfg.learner, cfg.mdp.gamma, a.seed)?;
    let n = a.followers as u64;
    let episodes = a.episodes.unwrap_or(DEFAULT_EPISODES);
    let world_episodes = episodes.div_ceil(n);
    let dir = crate::run_dir::create(a.out.as_deref(), &format!("train-{}-seed{}-processes", method, a.seed))?;
    let config = dir.join("config.toml");
    std::fs::write(&config, cfg.to_toml())?;
    let policy_path = dir.join("policy.safetensors");
    let run_id = new_run_id("train");
    let with = |name: &str| -> Result<Command> {
        let mut c = Command::new(sibling(name)?);
        c.arg("--run-id").arg(&run_id).arg("--config").arg(&config).stdout(Stdio::piped());
        Ok(c)
    };
    let started = std::time::Instant::now();
    let mut flock = Flock(Vec::new());
    let mut sim = with("simulator")?;
    sim.args(["--followers", &n.to_string(), "--episodes", &world_episodes.to_string()]).args([
        "--family",
        "train",
        "--seed",
        &a.seed.to_string(),
        "--start",
        "random",
    ]);
    flock.spawn("simulator", &mut sim)?;
    let mut learner_cmd = with("learner")?;
    learner_cmd.args(["--method", method.name(), "--seed", &a.seed.to_string()]).arg("--policy-out").arg(&policy_path);
    flock.spawn("learner", &mut learner_cmd)?;
    flock.spawn("leader", &mut with("leader")?)?;
    for k in 1..=n {
        let mut f = with("follower")?;
        f.args(["--id", &k.to_string(), "--train"]);
        flock.spawn(&format!("follower {k}"), &mut f)?;
    }
    eprintln!("train {method}: {n} follower process(es), {world_episodes} episode(s) each, run id {run_id}");
    let (_, sim) = &mut flock.0[0];
    let mut sim_out = String::new();
    std::io::Read::read_to_string(&mut sim.stdout.take().expect("piped"), &mut sim_out)?;
    let status = sim.wait()?;
    if !status.success() {
        crate::fly_cmd::defer_to_interrupt();
        anyhow::bail!("the simulator failed ({status})");
    }
    let outs = flock.wait_rest(std::time::Duration::from_secs(120))?;
    let learner_report: serde_json::Value =
        serde_json::from_str(outs[0].trim()).context("cannot read the learner's report")?;
    let followers: Vec<serde_json::Value> = outs[2..]
        .iter()
        .map(|o| serde_json::from_str(o.trim()))
        .collect::<Result<_, _>>()
        .context("follower reports")?;
    let sent: u64 = followers.iter().map(|f| f["transitions_sent"].as_u64().unwrap_or(0)).sum();
    let dropped: u64 = followers.iter().map(|f| f["transitions_dropped"].as_u64().unwrap_or(0)).sum();
    let received = learner_report["transitions"].as_u64().unwrap_or(0);
    let seconds = started.elapsed().as_secs_f64();

    let sim_cfg = cfg.sim();
    let kind = PolicyKind::parse_or_load(&policy_path.display().to_string(), &sim_cfg)?;
    let mut make = |ep| kind.build(&sim_cfg, ep, 1);
    let eval = evaluate(&sim_cfg, TEST_EPISODES, 0, Start::Random, &mut make);
    let summary = serde_json::json!({
        "method": method.name(),
        "seed": a.seed,
        "mode": "processes",
        "follower_processes": n,
        "episodes": world_episodes * n,
        "seconds": seconds,
        "learner": learner_report,
        "followers": followers,
        "simulator": serde_json::from_str::<serde_json::Value>(sim_out.trim()).unwrap_or_default(),
        "transitions_sent": sent,
        "transitions_dropped": dropped,
        "transitions_received": received,
        "eval": { "protocol": "Table 2: 100 test episodes x 120 steps, exploration off",
                  "g_ave": eval.g_ave, "var": eval.var, "in_band_fraction": eval.in_band },
    });
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
    println!("run folder  {}", dir.display());
    println!("policy      {}", policy_path.display());
    println!("processes   simulator, leader, learner, {n} follower(s); {seconds:.1} s");
    println!("transitions {sent} sent, {received} received by the learner, {dropped} dropped (no learner)");
    println!("weights     version {} reached the followers", learner_report["newest_version_in_transitions"]);
    println!("G_Ave       {:.3}  (Table 2 protocol)", eval.g_ave);
    println!("Var         {:.3}", eval.var);
    anyhow::ensure!(sent == received, "{} transition(s) sent were not received", sent.abs_diff(received));
    Ok(())
}
