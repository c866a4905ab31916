//! `flock fly`: a flock of separate processes (simulator, leader, N followers) talking over
//! iceoryx2 shared memory in lockstep, flying a policy without learning.

use crate::interrupt::defer_to_interrupt;
use anyhow::{Context, Result, bail};
use follower::PolicyKind;
use messages::cli::{RunArgs, ToArgs};
use simulator_process::SimReport;
use simulator_process::cli::FamilyArg;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The flags of `flock fly`.
#[derive(Debug, clap::Args)]
pub struct FlyArgs {
    /// Follower policy: a policy file from `flock train`, or imitation, random, hold.
    #[arg(long)]
    pub policy: String,
    /// Number of follower processes.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub followers: u32,
    /// Episodes to fly.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Seed family: test (episode e uses test seed S + e; 120 steps) or train (30 steps).
    #[arg(long, value_enum, default_value_t = FamilyArg::Test)]
    pub family: FamilyArg,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Leader mission: random or racetrack (`--leader` is the old name of this flag).
    #[arg(long, alias = "leader", value_enum, default_value_t = leader::MissionKind::Random)]
    pub mission: leader::MissionKind,
    /// Follower start: auto (at the leader for imitation, random otherwise), random, at-leader.
    #[arg(long, default_value = simulator::start::AUTO, value_parser = simulator::start::start_or_auto())]
    pub start: std::option::Option<simulator::Start>,
    /// How long a control step waits for a missing command (milliseconds); the UAV holds
    /// its last setpoint meanwhile.
    #[arg(long, default_value_t = 2000)]
    pub command_timeout_ms: u64,
    /// Real-time clock: one control step per control period (1 s), sped up this many times
    /// (e.g. 10); without it the flock flies lockstep as fast as its processes answer.
    #[arg(long, value_name = "SPEEDUP")]
    pub realtime: Option<f64>,
    /// TOML file overriding any parameter (see README: Configuration).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the simulator's JSON report instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Run folder: the recording, the simulator's report (summary.json) and the config used
    /// [default: runs/fly-<policy>-<UTC time>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write no run folder and no recording.
    #[arg(long, conflicts_with = "out")]
    pub no_record: bool,
    /// Watch the flight live: the simulator serves its recording over Foxglove's WebSocket
    /// protocol on this address (Foxglove: Open connection, Foxglove WebSocket). It never
    /// changes what is flown; a slow client loses messages, the run does not wait for it.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765",
          conflicts_with = "no_record")]
    pub live: Option<std::net::SocketAddr>,
    /// With --live: wait up to this many seconds for a client to subscribe to every channel
    /// before the first step (to watch from the start).
    #[arg(long, value_name = "SECONDS", default_value_t = 0, requires = "live",
          value_parser = clap::value_parser!(u64).range(0..=20))]
    pub live_wait: u64,
    /// With --live-wait: the number of clients to wait for.
    #[arg(long, value_name = "N", default_value_t = 1, requires = "live_wait",
          value_parser = clap::value_parser!(u32).range(1..=64))]
    pub live_clients: u32,
}

/// An address for the live view that is taken fails here, before any process starts (the
/// live view binds it again at once).
pub fn check_live_addr(addr: Option<std::net::SocketAddr>) -> Result<()> {
    if let Some(addr) = addr {
        std::net::TcpListener::bind(addr)
            .with_context(|| format!("--live {addr}: cannot listen there (another flock or bridge on it?)"))?;
    }
    Ok(())
}

/// A run id no other run on this machine has: the prefix, this process id, and the time.
pub fn new_run_id(prefix: &str) -> String {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    format!("{prefix}-{}-{nanos}", std::process::id())
}

/// A command that starts process `kind` (simulator, leader, follower, learner or gateway)
/// as this same binary: `flock <kind> ...`, so the processes are always the build of the
/// `flock` that launches them.
pub fn process(kind: &str) -> Result<Command> {
    let me = std::env::current_exe().context("cannot locate the flock binary")?;
    let mut c = Command::new(me);
    c.arg(kind);
    Ok(c)
}

/// Kills the children that are still running when dropped (an error path must not leave
/// processes behind).
pub struct Flock(pub Vec<(String, Child)>);

impl Flock {
    /// Starts a child and remembers it for the Ctrl-C handler.
    pub fn spawn(&mut self, name: &str, cmd: &mut Command) -> Result<()> {
        crate::interrupt::install(false);
        let child = cmd.spawn().with_context(|| format!("cannot start the {name}"))?;
        crate::interrupt::register_child(child.id());
        self.0.push((name.to_string(), child));
        Ok(())
    }

    /// Starts child `i` again (the old one has exited) under the same name.
    pub fn replace(&mut self, i: usize, cmd: &mut Command) -> Result<()> {
        let name = self.0[i].0.clone();
        let child = cmd.spawn().with_context(|| format!("cannot start the {name} again"))?;
        crate::interrupt::register_child(child.id());
        self.0[i].1 = child;
        Ok(())
    }

    /// Waits (up to `grace` in all) for every child but the first to exit successfully,
    /// returning each one's name and standard output.
    pub fn wait_rest(&mut self, grace: Duration) -> Result<Vec<(String, String)>> {
        let deadline = Instant::now() + grace;
        let mut outs = Vec::new();
        for (name, c) in self.0.iter_mut().skip(1) {
            loop {
                match c.try_wait()? {
                    Some(s) if s.success() => break,
                    Some(s) => bail!("{name} failed ({s})"),
                    None if Instant::now() > deadline => bail!("{name} did not stop after the simulator finished"),
                    None => std::thread::sleep(Duration::from_millis(20)),
                }
            }
            let mut out = String::new();
            if let Some(mut o) = c.stdout.take() {
                use std::io::Read;
                o.read_to_string(&mut out)?;
            }
            outs.push((name.clone(), out));
        }
        Ok(outs)
    }
}

impl Drop for Flock {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            if let Ok(None) = c.try_wait() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

/// Starts the flock's processes, waits for the simulator's report, and prints it (or its
/// summary); a recording and a run folder unless `--no-record`.
pub fn run(a: FlyArgs) -> Result<()> {
    let cfg = crate::cli::load_config(a.config.as_ref())?.sim();
    // Check everything before starting anything.
    let policy = PolicyKind::parse_or_load(&a.policy, &cfg)?;
    if let Some(k) = a.realtime {
        anyhow::ensure!(k.is_finite() && k > 0.0, "--realtime {k}: the speed-up must be a positive number");
    }
    let start = a.start.unwrap_or_else(|| policy.start(&cfg));
    check_live_addr(a.live)?;
    // The run folder and its recording (on unless --no-record).
    let dir = if a.no_record {
        None
    } else {
        let name = std::path::Path::new(&a.policy).file_stem().map_or("policy".into(), |s| s.to_string_lossy());
        let dir = crate::run_dir::create(a.out.as_deref(), &format!("fly-{name}-{}f", a.followers))?;
        std::fs::write(dir.join("config.toml"), crate::cli::load_config(a.config.as_ref())?.to_toml())?;
        Some(dir)
    };
    let run_id = new_run_id("fly");
    let run = RunArgs { run_id: run_id.clone(), config: a.config.clone() };
    let sim_args = simulator_process::cli::Args {
        episodes: a.episodes,
        family: a.family,
        seed: a.seed,
        start,
        command_timeout_ms: a.command_timeout_ms,
        realtime: a.realtime,
        record: dir.as_ref().map(|d| d.join("recording.mcap")),
        live: a.live,
        live_wait_ms: a.live_wait * 1000,
        live_clients: a.live_clients,
        ..simulator_process::cli::Args::new(run.clone(), a.followers)
    };
    let mut sim = process("simulator")?;
    sim.args(sim_args.to_args()).stdout(Stdio::piped());
    let mut flock = Flock(Vec::new());
    flock.spawn("simulator", &mut sim)?;
    let mut lead = process("leader")?;
    lead.args(leader::cli::Args::new(run.clone(), a.mission).to_args()).stdout(Stdio::null());
    flock.spawn("leader", &mut lead)?;
    for k in 1..=a.followers {
        let mut f = process("follower")?;
        f.args(follower_process::cli::Args::flying(run.clone(), k, &a.policy).to_args()).stdout(Stdio::null());
        flock.spawn(&format!("follower {k}"), &mut f)?;
    }

    let (_, sim) = &mut flock.0[0];
    let mut out = String::new();
    use std::io::Read;
    sim.stdout.take().expect("piped").read_to_string(&mut out)?;
    let status = sim.wait()?;
    if !status.success() {
        defer_to_interrupt();
        bail!("the simulator failed ({status}); see its message above");
    }
    // The others leave on the shutdown the simulator sent; give them a moment.
    flock.wait_rest(Duration::from_secs(10))?;
    let report: SimReport = serde_json::from_str(out.trim()).context("cannot read the simulator's report")?;
    if let Some(d) = &dir {
        let summary = serde_json::json!({ "policy": a.policy, "followers": a.followers, "episodes": a.episodes,
            "family": messages::cli::choice_name(&a.family), "seed": a.seed, "leader": a.mission.name(), "simulator": report,
            "files": { "recording": "recording.mcap", "config": "config.toml" } });
        std::fs::write(d.join("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
        eprintln!("run folder  {}", d.display());
    }
    if a.json {
        println!("{}", out.trim());
        return Ok(());
    }
    println!("flew        {} episode(s), {} follower process(es), policy {policy}", a.episodes, a.followers);
    println!("G_Ave       {:.3}", report.g_ave);
    println!("steps       {}", report.steps);
    println!("missed      {} command(s) per UAV (leader first)", serde_json::to_string(&report.missed)?);
    if let Some(l) = &report.live {
        println!("live        {l}");
    }
    if let Some(p) = &report.one_plane {
        let f = &cfg.flock;
        let mins = &p.episode_min_separation;
        let worst = mins.iter().copied().fold(f64::INFINITY, f64::min);
        let mean = mins.iter().sum::<f64>() / mins.len().max(1) as f64;
        println!("one plane   (SPEC-FLOCK.md; collisions and LoS checked at every RK4 substep)");
        println!("in band     {:.1} % of follower-steps", 100.0 * p.in_band);
        println!(
            "collisions  {} (pair-substeps < {} m) in {} of {} episodes",
            p.collisions, f.d_col_m, p.episodes_with_collision, a.episodes
        );
        println!("LoS         {:.2} % of follower-substeps (nearest UAV < {} m)", 100.0 * p.los, f.d_safe_m);
        println!("min sep     {worst:.2} m worst episode, {mean:.2} m mean");
    }
    Ok(())
}
