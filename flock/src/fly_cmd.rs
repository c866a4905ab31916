//! `flock fly`: a flock of separate processes (simulator, leader, N followers) talking over
//! iceoryx2 shared memory in lockstep, flying a policy without learning.

use crate::interrupt::defer_to_interrupt;
use crate::launcher::{Flock, process};
use crate::live::{LiveArgs, check_live_addr};
use crate::run_id::new_run_id;
use anyhow::{Context, Result, bail};
use follower::PolicyKind;
use messages::cli::{RunArgs, ToArgs};
use simulator_process::SimReport;
use simulator_process::cli::FamilyArg;
use std::path::PathBuf;
use std::process::Stdio;
use std::time::Duration;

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
    /// TOML file overriding any parameter (see docs/configuration.md).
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
    #[arg(long, conflicts_with_all = ["out", "live"])]
    pub no_record: bool,
    /// The live view (--live, --live-wait).
    #[command(flatten)]
    pub live: LiveArgs,
    /// With --live-wait: the number of clients to wait for.
    #[arg(long, value_name = "N", default_value_t = 1, requires = "live_wait",
          value_parser = clap::value_parser!(u32).range(1..=64))]
    pub live_clients: u32,
}

/// Starts the flock's processes, waits for the simulator's report, and prints it (or its
/// summary); a recording and a run folder unless `--no-record`.
pub fn run(a: FlyArgs) -> Result<()> {
    let cfg = crate::config::load_config(a.config.as_ref())?.sim();
    // Check everything before starting anything.
    let policy = PolicyKind::parse_or_load(&a.policy, &cfg)?;
    if let Some(k) = a.realtime {
        anyhow::ensure!(k.is_finite() && k > 0.0, "--realtime {k}: the speed-up must be a positive number");
    }
    let start = a.start.unwrap_or_else(|| policy.start(&cfg));
    check_live_addr(a.live.addr)?;
    // The run folder and its recording (on unless --no-record).
    let dir = if a.no_record {
        None
    } else {
        let name = std::path::Path::new(&a.policy).file_stem().map_or("policy".into(), |s| s.to_string_lossy());
        let dir = crate::run_dir::create(a.out.as_deref(), &format!("fly-{name}-{}f", a.followers))?;
        std::fs::write(dir.join("config.toml"), crate::config::load_config(a.config.as_ref())?.to_toml())?;
        Some(dir)
    };
    let mut flock = start_flock(&a, start, dir.as_deref())?;
    let out = wait_for_report(&mut flock)?;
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
    print_report(&cfg, &a, &policy, &report)
}

/// Starts the simulator (its report on a pipe), the leader and the followers of a new run.
fn start_flock(a: &FlyArgs, start: simulator::Start, dir: Option<&std::path::Path>) -> Result<Flock> {
    let run = RunArgs { run_id: new_run_id("fly"), config: a.config.clone() };
    let sim_args = simulator_process::cli::Args {
        episodes: a.episodes,
        family: a.family,
        seed: a.seed,
        start,
        command_timeout_ms: a.command_timeout_ms,
        realtime: a.realtime,
        record: dir.map(|d| d.join("recording.mcap")),
        live: a.live.addr,
        live_wait_ms: a.live.wait_s * 1000,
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
    Ok(flock)
}

/// The simulator's report (its standard output) once it has flown every episode and the
/// others have left.
fn wait_for_report(flock: &mut Flock) -> Result<String> {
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
    Ok(out)
}

/// The flight's summary as the terminal shows it.
fn print_report(cfg: &simulator::SimConfig, a: &FlyArgs, policy: &PolicyKind, report: &SimReport) -> Result<()> {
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
