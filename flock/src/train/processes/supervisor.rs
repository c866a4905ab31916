//! Starts the processes of one `flock train` run and supervises them: starts again what
//! dies, stops everything on Ctrl-C or SIGTERM (keeping the training), shows the progress.

use super::Plan;
use super::accounting::{FollowerAccount, FollowerProcess, account};
use crate::interrupt::{self};
use crate::launcher::{Flock, process};
use crate::progress::Reporter;
use crate::run_id::new_run_id;
use crate::train::args::TrainArgs;
use crate::train::summary::evaluate_into_summary;
use anyhow::{Context, Result, bail, ensure};
use follower_process::FollowerReport;
use learner_process::LearnerReport;
use messages::cli::{RunArgs, ToArgs};
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Restarts allowed per process before the run gives up.
pub const MAX_RESTARTS: u32 = 3;

/// What the learner's progress lines said last.
#[derive(Debug, Default, Clone)]
pub(super) struct LearnerProgress {
    episodes: u64,
    message: String,
}

/// Forwards a learner's standard error, turning its progress lines (`learner_process::
/// Progress`) into the bar.
fn forward_learner_stderr(child: &mut Child, progress: Arc<Mutex<LearnerProgress>>) {
    let Some(err) = child.stderr.take() else { return };
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            let Some(pr) = learner_process::Progress::parse(&line) else {
                eprintln!("{line}");
                continue;
            };
            if let Ok(mut p) = progress.lock() {
                p.episodes = pr.episodes;
                let g = pr.g.map_or("-".to_string(), |g| format!("{g:.2}"));
                p.message = format!("G {g} updates {} weights v{}", pr.updates, pr.version);
            }
        }
    });
}

/// Reads a child's standard output to the end on a thread (a report longer than a pipe's
/// buffer must not block the child).
fn collect_stdout(child: &mut Child) -> std::thread::JoinHandle<String> {
    let out = child.stdout.take();
    std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(mut o) = out {
            let _ = o.read_to_string(&mut s);
        }
        s
    })
}

/// How long a stopping learner may take to write its checkpoint and the policy.
const LEARNER_STOP_GRACE: Duration = Duration::from_secs(20);

/// Ctrl-C or SIGTERM: the run stops keeping its training ([`stop_keeping_the_training`]),
/// and the error returned makes `flock` exit with 128 + the signal.
pub(super) fn stop_on_interrupt(flock: &mut Flock, p: &Plan, checkpoint: &Path) -> anyhow::Error {
    stop_keeping_the_training(flock, p, checkpoint, "interrupted");
    interrupt::interrupted()
}

/// The simulator died (it is not started again: a new one would fly the run's episodes
/// anew): the run stops keeping its training, and says how to go on.
pub(super) fn stop_after_the_simulator_died(
    flock: &mut Flock,
    p: &Plan,
    checkpoint: &Path,
    status: std::process::ExitStatus,
) -> anyhow::Error {
    stop_keeping_the_training(flock, p, checkpoint, &format!("the simulator died ({status})"));
    anyhow::anyhow!("the simulator failed ({status})")
}

/// The simulator stops at once (no step after this one), the learner gets SIGTERM (a
/// terminal's Ctrl-C has sent it SIGINT already), inserts what is queued for it and writes
/// checkpoint, policy and curve; then every other process is stopped, their shared memory
/// cleaned up, and `flock` says (`why` first) how to go on.
fn stop_keeping_the_training(flock: &mut Flock, p: &Plan, checkpoint: &Path, why: &str) {
    let _ = flock.0[0].1.kill();
    let learner = &mut flock.0[1].1;
    let _ = Command::new("kill").args(["-TERM", &learner.id().to_string()]).status();
    let deadline = Instant::now() + LEARNER_STOP_GRACE;
    let stopped = loop {
        match learner.try_wait() {
            Ok(Some(s)) => break Some(s),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
            _ => break None,
        }
    };
    let mut report = String::new();
    // The learner writes its report, then exits 130 or 143 (interrupted) or 0 (it had finished).
    let reported = |s: std::process::ExitStatus| {
        let by_signal = [messages::signals::EXIT_SIGINT, messages::signals::EXIT_SIGTERM].map(i32::from);
        s.success() || s.code().is_some_and(|c| by_signal.contains(&c))
    };
    if stopped.is_some_and(reported)
        && let Some(mut out) = learner.stdout.take()
    {
        let _ = out.read_to_string(&mut report);
    }
    for (_, c) in &mut flock.0 {
        let _ = c.kill();
        let _ = c.wait();
    }
    messages::Bus::clean_dead_nodes();
    match serde_json::from_str::<LearnerReport>(report.trim()).ok().filter(|r| r.interrupted).map(|r| r.episodes) {
        Some(done) => eprintln!(
            "flock: {why}: the learner wrote {} and the policy at follower-episode {done} of {}; go on with \
             `flock train --resume {} --episodes {}`",
            checkpoint.display(),
            p.episodes,
            checkpoint.display(),
            p.episodes
        ),
        _ if checkpoint.exists() => eprintln!(
            "flock: {why}: the learner did not write a checkpoint now; {} is the last one (go on with \
             `flock train --resume {} --episodes {}`)",
            checkpoint.display(),
            checkpoint.display(),
            p.episodes
        ),
        _ => eprintln!("flock: {why} before the learner wrote a checkpoint"),
    }
}

/// Starts and supervises the processes of one `flock train` run.
pub(super) struct Supervisor<'a> {
    pub(super) a: &'a TrainArgs,
    pub(super) p: &'a Plan,
    pub(super) run: RunArgs,
    pub(super) policy_path: PathBuf,
    pub(super) checkpoint: PathBuf,
    /// Every follower process this run starts: (follower id, its sender number, when it
    /// died). The learner counts what it took per sender, so the transitions of a follower
    /// that died are still accounted for.
    pub(super) follower_processes: Vec<FollowerProcess>,
    pub(super) started: Instant,
    pub(super) progress: Arc<Mutex<LearnerProgress>>,
    pub(super) bar: Reporter,
    /// Restarts per process (index as in the flock).
    pub(super) restarts: Vec<u32>,
    /// The simulator's standard output, read to the end by a thread.
    pub(super) sim_out: Option<std::thread::JoinHandle<String>>,
}

impl<'a> Supervisor<'a> {
    pub(super) fn new(a: &'a TrainArgs, p: &'a Plan) -> Supervisor<'a> {
        Supervisor {
            run: RunArgs::with_config(&new_run_id("train"), &p.config),
            policy_path: p.dir.join("policy.safetensors"),
            checkpoint: p.dir.join("checkpoint.safetensors"),
            follower_processes: Vec::new(),
            started: Instant::now(),
            progress: Arc::new(Mutex::new(LearnerProgress::default())),
            bar: Reporter::new(&format!("train {}", p.method), p.episodes, "episodes"),
            restarts: Vec::new(),
            sim_out: None,
            a,
            p,
        }
    }

    pub(super) fn simulator_cmd(&self) -> Result<Command> {
        let args = simulator_process::cli::Args {
            episodes: self.p.world_episodes,
            first_episode: self.p.first_world_episode,
            family: simulator_process::cli::FamilyArg::Train,
            seed: self.p.seed,
            start: simulator::Start::Random,
            // Deterministic: every command must come, a step waits as long as the learner may take.
            command_timeout_ms: if self.a.deterministic { 30_000 } else { 2000 },
            record: self.a.record.clone(),
            live: self.a.live.addr,
            live_wait_ms: self.a.live.wait_s * 1000,
            ..simulator_process::cli::Args::new(self.run.clone(), self.p.followers as u32)
        };
        let mut c = process("simulator")?;
        c.args(args.to_args()).stdout(Stdio::piped());
        Ok(c)
    }

    pub(super) fn leader_cmd(&self) -> Result<Command> {
        let mut c = process("leader")?;
        c.args(leader::cli::Args::new(self.run.clone(), leader::MissionKind::Random).to_args()).stdout(Stdio::piped());
        Ok(c)
    }

    pub(super) fn learner_cmd(&self, resume: bool) -> Result<Command> {
        let (a, p) = (self.a, self.p);
        let args = learner_process::cli::Args {
            run: self.run.clone(),
            method: p.method,
            seed: p.seed,
            followers: p.followers as u32,
            publish_every: a.publish_every,
            deterministic: a.deterministic,
            policy_out: self.policy_path.clone(),
            curve_out: Some(p.dir.join("curve.csv")),
            checkpoint: Some(self.checkpoint.clone()),
            checkpoint_every: a.checkpoint_every,
            resume,
            timeout_ms: 30_000,
        };
        let mut c = process("learner")?;
        c.args(args.to_args()).stdout(Stdio::piped()).stderr(Stdio::piped());
        Ok(c)
    }

    /// Follower `k`'s outbox file: a process started again after its predecessor died
    /// goes on from it with the same sender number (nothing it held is lost).
    pub(super) fn outbox_file(&self, k: u32) -> PathBuf {
        self.p.dir.join("outbox").join(format!("follower-{k}.outbox"))
    }

    /// A process of follower `k`: the first with a sender number of its own, every later
    /// one going on with its predecessor's from the outbox file.
    pub(super) fn follower_cmd(&mut self, k: u32) -> Result<Command> {
        let earlier = self.follower_processes.iter().rev().find(|p| p.follower == k).map(|p| p.sender);
        let sender = earlier.unwrap_or_else(messages::reliable::new_sender_id);
        if earlier.is_none() {
            // Another run's file (an interrupted run in this folder) has nothing of this one.
            let _ = std::fs::remove_file(self.outbox_file(k));
        }
        self.follower_processes.push(FollowerProcess { follower: k, sender, died_at_s: None });
        let mut args = follower_process::cli::Args::training(self.run.clone(), k, sender, self.a.deterministic);
        args.outbox_file = Some(self.outbox_file(k));
        let mut c = process("follower")?;
        c.args(args.to_args()).stdout(Stdio::piped());
        Ok(c)
    }

    /// Simulator, learner, leader and followers, in this order (the flock's indices).
    pub(super) fn start(&mut self) -> Result<Flock> {
        let mut flock = Flock(Vec::new());
        flock.spawn("simulator", &mut self.simulator_cmd()?)?;
        self.sim_out = Some(collect_stdout(&mut flock.0[0].1));
        flock.spawn("learner", &mut self.learner_cmd(self.p.resume)?)?;
        forward_learner_stderr(&mut flock.0[1].1, self.progress.clone());
        flock.spawn("leader", &mut self.leader_cmd()?)?;
        for k in 1..=self.p.followers as u32 {
            let mut c = self.follower_cmd(k)?;
            flock.spawn(&format!("follower {k}"), &mut c)?;
        }
        self.restarts = vec![0; flock.0.len()];
        let mode = if self.a.deterministic { "deterministic" } else { "free running" };
        eprintln!(
            "train {}: simulator, leader, learner and {} follower process(es) ({mode}), {} world episode(s), run id {}",
            self.p.method, self.p.followers, self.p.world_episodes, self.run.run_id
        );
        Ok(flock)
    }

    /// Until the simulator has flown every episode: starts again what dies (not in
    /// deterministic mode), stops everything on Ctrl-C, shows the progress.
    pub(super) fn supervise(&mut self, flock: &mut Flock) -> Result<std::process::ExitStatus> {
        let done_before = self.p.first_world_episode * self.p.followers;
        let mut finished = vec![false; flock.0.len()];
        loop {
            if interrupt::requested() {
                return Err(stop_on_interrupt(flock, self.p, &self.checkpoint));
            }
            if let Some(s) = flock.0[0].1.try_wait()? {
                return Ok(s);
            }
            for i in 1..flock.0.len() {
                if finished[i] {
                    continue;
                }
                let Some(status) = flock.0[i].1.try_wait()? else { continue };
                if status.success() {
                    // It saw the simulator's final state (a process exits cleanly only then);
                    // the simulator itself may take a moment longer to exit.
                    finished[i] = true;
                    continue;
                }
                self.restart(flock, i, status)?;
            }
            if let Ok(pr) = self.progress.lock() {
                self.bar.update(pr.episodes.max(done_before), &pr.message);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Starts process `i` again after it died with `status` (a learner from the run's
    /// checkpoint, a follower from its outbox file), or gives up.
    pub(super) fn restart(&mut self, flock: &mut Flock, i: usize, status: std::process::ExitStatus) -> Result<()> {
        let name = flock.0[i].0.clone();
        if self.a.deterministic {
            bail!("the {name} died ({status}): a deterministic run cannot go on without it");
        }
        if self.restarts[i] == MAX_RESTARTS {
            bail!("the {name} died {} times; giving up", MAX_RESTARTS + 1);
        }
        self.restarts[i] += 1;
        let mut cmd = match name.as_str() {
            "learner" => self.learner_cmd(self.checkpoint.exists())?,
            "leader" => self.leader_cmd()?,
            f => {
                let k: u32 = f.trim_start_matches("follower ").parse()?;
                // The newest process of follower k is the one that died.
                if let Some(dead) = self.follower_processes.iter_mut().rev().find(|p| p.follower == k) {
                    dead.died_at_s = Some(self.started.elapsed().as_secs_f64());
                }
                self.follower_cmd(k)?
            }
        };
        eprintln!("flock: the {name} died ({status}); starting it again ({} of {MAX_RESTARTS})", self.restarts[i]);
        // Its ports would count against the services' limits until removed.
        messages::Bus::clean_dead_nodes();
        flock.replace(i, &mut cmd)?;
        if name == "learner" {
            forward_learner_stderr(&mut flock.0[i].1, self.progress.clone());
        }
        Ok(())
    }

    /// The reports read, every transition accounted for, the policy evaluated, the summary
    /// written; fails unless the counts add up.
    pub(super) fn summarize(&self, flock: &Flock, outs: &[(String, String)], sim_out: &str) -> Result<()> {
        let (a, p, n) = (self.a, self.p, self.p.followers);
        let learner_out = outs.iter().find(|(name, _)| name == "learner").map(|(_, o)| o.as_str()).unwrap_or("");
        let learner_report: LearnerReport =
            serde_json::from_str(learner_out.trim()).context("cannot read the learner's report")?;
        let followers: Vec<FollowerReport> = outs
            .iter()
            .filter(|(name, _)| name.starts_with("follower "))
            .map(|(name, o)| serde_json::from_str(o.trim()).with_context(|| format!("the {name}'s report")))
            .collect::<Result<_>>()?;
        // The learner's counter is cumulative over the run; this invocation's share:
        let received = learner_report.transitions.saturating_sub(p.transitions_before);
        let rejected = learner_report.rejected();
        let accounts = account(&self.follower_processes, &followers, &learner_report);
        let total = |f: fn(&FollowerAccount) -> u64| accounts.iter().map(f).sum::<u64>();
        let (sent, dropped) = (total(|a| a.sent), total(|a| a.dropped));
        let lost_with_followers = total(|a| a.untaken_at_exit + a.lost_with_killed_processes);
        // Whatever else is missing went with a killed learner (0 while the outboxes held it).
        let lost_with_learners = sent.saturating_sub(received + rejected + dropped + lost_with_followers);
        let seconds = self.started.elapsed().as_secs_f64();
        let simulator = match serde_json::from_str::<simulator_process::SimReport>(sim_out.trim()) {
            Ok(r) => serde_json::json!({ "g_ave": r.g_ave, "steps": r.steps, "missed": r.missed }),
            Err(_) => serde_json::Value::Null,
        };
        let names: Vec<&str> = flock.0.iter().map(|(n, _)| n.as_str()).collect();
        let restarted: serde_json::Map<String, serde_json::Value> = names
            .iter()
            .zip(&self.restarts)
            .filter(|(_, r)| **r > 0)
            .map(|(n, r)| (n.to_string(), (*r).into()))
            .collect();
        let died: Vec<serde_json::Value> = self
            .follower_processes
            .iter()
            .filter_map(|f| {
                f.died_at_s.map(|t| serde_json::json!({"follower": f.follower, "sender": f.sender, "died_at_s": t}))
            })
            .collect();
        let summary = serde_json::json!({
            "method": p.method.name(),
            "seed": p.seed,
            "mode": if a.deterministic { "processes, deterministic" } else { "processes" },
            "follower_processes": n,
            "episodes": learner_report.episodes,
            "budget_episodes": p.episodes,
            "updates": learner_report.updates,
            "seconds": seconds,
            "restarts": restarted,
            "followers_died": died,
            "learner": learner_report,
            "followers": followers,
            "simulator": simulator,
            "transitions_per_follower": accounts,
            "transitions_sent": sent,
            "transitions_dropped": dropped,
            "transitions_received": received,
            "transitions_rejected": rejected,
            "transitions_lost_with_killed_followers": lost_with_followers,
            "transitions_lost_with_killed_learners": lost_with_learners,
        });
        evaluate_into_summary(&p.cfg.sim(), &self.policy_path, &p.dir, n as usize, summary)?;
        println!("processes   simulator, leader, learner, {n} follower(s); {seconds:.1} s");
        println!(
            "transitions {sent} sent, {received} inserted by the learner, {rejected} rejected, {dropped} dropped (outbox full), \
             {lost_with_followers} lost with killed followers, {lost_with_learners} lost with killed learners"
        );
        if !restarted.is_empty() {
            println!("restarts    {}", serde_json::Value::Object(restarted));
        }
        // Every transition sent is accounted for: inserted, refused, dropped from a full outbox,
        // or gone with a follower that died holding it. A killed learner costs nothing: the
        // followers hold what it had not yet written into a checkpoint.
        ensure!(
            lost_with_learners == 0 && sent == received + rejected + dropped + lost_with_followers,
            "{} transition(s) sent are unaccounted for",
            sent.abs_diff(received + rejected + dropped + lost_with_followers)
        );
        Ok(())
    }
}
