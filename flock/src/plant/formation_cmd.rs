//! `flock plant formation`: the paper's Section 4.3 experiment on the JSBSim plant. The
//! real `leader` and `follower` binaries fly one c172x plant each over MAVLink, paced in
//! real time (or `--speedup` times faster, the plants running that much faster too): the
//! leader creates the run's services and broadcasts its state once per control period;
//! MISSION (everyone straight on, apart), OFFBOARD (the leader's random roll commands, the
//! followers their policy) for 120 s, RETURN (home). On one host they talk over shared
//! memory; with `--role leader` on one host and `--role followers` on another, a gateway on
//! each carries the leader's broadcast over Zenoh.
//!
//! Each process takes its plant into OFFBOARD the PX4 way before it flies (setpoints
//! streaming, then the mode command, confirmed from HEARTBEAT), and `plants.json` says where
//! each plant listens, for a ground station to watch it beside the flock.
//!
//! The followers' flight logs become the run's files: `flight.csv` (the OFFBOARD phase in
//! the `flock rollout` format) with Figures 8 and 9 (the trajectories; g, rho and z3 over
//! time), `recording.mcap` (every phase) and `summary.json` (the share of OFFBOARD time in
//! the band, the mean cost per step, and the same policy on the kinematic model from the
//! same start).

use crate::launcher::{Flock, process};
use crate::plant::plant_fly::{PlantFlight, StationScore, kinematic_twin};
use crate::run_id::new_run_id;
use anyhow::{Context, Result, bail, ensure};
use messages::cli::{RunArgs, ToArgs};
use plant::{PlantOptions, PlantProcess};
use recording::{Frame, Station, UavFrame};
use simulator::phases::Phase;
use simulator::{SimConfig, UavState};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// What flies on this host (`--role`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FliesHere {
    /// Leader and followers on this host (shared memory between them).
    Both,
    /// The leader and its plant here; its broadcast goes over Zenoh (a gateway).
    Leader,
    /// The followers and their plants here; the leader's broadcast comes over Zenoh.
    Followers,
}

/// The flags of `flock plant formation`.
#[derive(Debug, clap::Args)]
pub struct FormationArgs {
    /// What flies on this host.
    #[arg(long, value_enum, default_value_t = FliesHere::Both)]
    pub role: FliesHere,
    /// Follower processes, one plant each (UAV ids 1..=N).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=8))]
    pub followers: u32,
    /// Follower policy: a policy file, or imitation, random, hold:<deg>.
    #[arg(long, default_value = "imitation")]
    pub policy: String,
    /// The leader's OFFBOARD mission: random (the paper's) or racetrack.
    #[arg(long, value_enum, default_value_t = leader::MissionKind::Random)]
    pub mission: leader::MissionKind,
    /// Test seed of the leader's random roll commands.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The kinematic profile the policy was trained on (kinematic-profile.toml of `flock
    /// plant measure`): its band and roll bound are the flight's.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// MISSION phase, seconds.
    #[arg(long, default_value_t = 10)]
    pub mission_s: u32,
    /// OFFBOARD phase, seconds (the paper: 120).
    #[arg(long, default_value_t = 120)]
    pub offboard_s: u32,
    /// RETURN phase, seconds.
    #[arg(long, default_value_t = 20)]
    pub return_s: u32,
    /// Fly this many times faster than real time (plants and processes alike).
    #[arg(long, default_value_t = 1.0)]
    pub speedup: f64,
    /// Lockstep instead of real time: each plant advances one control period per setpoint
    /// and the leader waits for every follower's command before the next step (as fast as
    /// JSBSim goes; across hosts the followers' commands come back over Zenoh).
    #[arg(long, conflicts_with = "speedup")]
    pub lockstep: bool,
    /// Where the followers start: this many outer band radii (d2) ahead of the leader (the
    /// paper's follower started in front, beyond 125 m); negative: behind.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    pub start_ahead: f64,
    /// Run id, the same on every host [default: a new one; needed with --role leader|followers].
    #[arg(long)]
    pub run_id: Option<String>,
    /// Zenoh endpoint to listen on [default with --role leader: tcp/0.0.0.0:7447]; plain TCP
    /// off loopback needs TLS flags or --gateway-arg=--insecure.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh endpoint to connect to [default with --role followers: tcp/127.0.0.1:7447].
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// More arguments for this host's gateway, verbatim (e.g. --gateway-arg=--tls-ca=ca.pem).
    #[arg(long = "gateway-arg", value_name = "ARG", allow_hyphen_values = true)]
    pub gateway_args: Vec<String>,
    /// Run folder [default: runs/formation-<...>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Watch the formation live (Foxglove: Open connection, Foxglove WebSocket) on this
    /// address, on the host that writes the recording (both, or the followers'): the
    /// leader's broadcast and each follower's plant, as they fly. It never changes what is
    /// flown; a slow client loses messages (counted in summary.json), the flight does not wait.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<std::net::SocketAddr>,
}

/// Where UAV `id` (0 = leader) starts: north, east, altitude (m) about the shared origin;
/// all head east. Followers side by side `start_ahead` d2 ahead, 30 m above one another
/// (the paper's different heights), or in one plane (`flock.same_altitude`) all at the
/// leader's altitude, d1 apart.
fn placement(cfg: &SimConfig, followers: u32, id: u32, start_ahead: f64) -> (f64, f64, f64) {
    if id == 0 {
        return (0.0, 0.0, 100.0);
    }
    let north = (id as f64 - (followers as f64 + 1.0) / 2.0) * cfg.mdp.d1_m;
    let altitude = if cfg.flock.same_altitude { 100.0 } else { 100.0 + 30.0 * id as f64 };
    (north, start_ahead * cfg.mdp.d2_m, altitude)
}

/// Flies the formation (this host's part of it) and writes the run folder.
pub fn run(a: FormationArgs) -> Result<()> {
    let cfg = crate::config::load_config(a.config.as_ref())?.sim();
    ensure!(a.speedup.is_finite() && (0.1..=50.0).contains(&a.speedup), "--speedup must be 0.1-50");
    ensure!(a.start_ahead.is_finite() && a.start_ahead.abs() <= 20.0, "--start-ahead must be within +-20");
    ensure!(a.offboard_s >= 1, "--offboard-s must be at least 1");
    ensure!(
        (25.0..=70.0).contains(&cfg.disturbance.airspeed_mean_m_s),
        "the profile's airspeed {} m/s is not one the c172x flies (25-70 m/s): give the \
         kinematic-profile.toml of flock plant measure with --config",
        cfg.disturbance.airspeed_mean_m_s
    );
    let split = a.role != FliesHere::Both;
    ensure!(!split || a.run_id.is_some(), "--role leader|followers needs --run-id, the same on both hosts");
    ensure!(
        split || (a.listen.is_empty() && a.connect.is_empty() && a.gateway_args.is_empty()),
        "--listen, --connect and --gateway-arg are for --role leader|followers (one host needs no gateway)"
    );
    // Fail before anything starts on a policy or mission that cannot load.
    follower::PolicyKind::parse_or_load(&a.policy, &cfg)?;
    plant::launch::check_python("python3")?;
    let run_id = a.run_id.clone().unwrap_or_else(|| new_run_id("formation"));
    match a.role {
        FliesHere::Leader => check_gateway(&a, &run_id, gateway::Side::Flock)?,
        FliesHere::Followers => check_gateway(&a, &run_id, gateway::Side::Followers)?,
        FliesHere::Both => {}
    }
    messages::bus::check_run_id(&run_id)?;
    ensure!(
        a.live.is_none() || a.role != FliesHere::Leader,
        "--live: the live view runs on the host that writes the recording (--role followers or both), not the leader's"
    );
    // The live view binds before anything starts: an address that is taken fails here.
    let live = a.live.map(|addr| crate::plant::formation_live::bind(&cfg, addr)).transpose()?;
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(new_run_id("formation")));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let config_file = out.join("config.toml");
    std::fs::write(&config_file, cfg.to_toml())?;
    if a.lockstep {
        let ms = cfg.uav.control_period_s * 1000.0;
        ensure!(ms >= 10.0 && (ms.round() as u32).is_multiple_of(10), "the plant steps in multiples of 10 ms");
    }
    let (flights, live) = fly(&cfg, &a, &run_id, &out, &config_file, live)?;
    if a.role == FliesHere::Leader {
        eprintln!("-> the leader flew its {} steps; the followers' host writes the results", flights);
        return Ok(());
    }
    if let Some(l) = &live {
        eprintln!("live view {l}");
    }
    let summary = report(&cfg, &a, &out, live.as_ref())?;
    println!("{summary}");
    eprintln!("-> {}", out.display());
    Ok(())
}
/// This host's gateway's flags (before `--gateway-arg`'s).
fn gateway_args(a: &FormationArgs, run_id: &str, side: gateway::Side) -> gateway::cli::Args {
    let mut g = gateway::cli::Args::new(run_id, side);
    g.followers = Some(a.followers);
    (g.idle_exit_ms, g.timeout_ms) = (1000, 120_000);
    (g.zenoh.listen, g.zenoh.connect) = match (a.role, a.listen.is_empty() && a.connect.is_empty()) {
        (FliesHere::Leader, true) => (vec!["tcp/0.0.0.0:7447".to_string()], vec![]),
        (FliesHere::Followers, true) => (vec![], vec!["tcp/127.0.0.1:7447".to_string()]),
        _ => (a.listen.clone(), a.connect.clone()),
    };
    g
}

/// The gateway's own checks, before anything starts: e.g. plain TCP off loopback needs TLS
/// or `--gateway-arg=--insecure`.
fn check_gateway(a: &FormationArgs, run_id: &str, side: gateway::Side) -> Result<()> {
    use clap::Parser;
    let mut line = vec![std::ffi::OsString::from("gateway")];
    line.extend(gateway_args(a, run_id, side).to_args());
    line.extend(a.gateway_args.iter().map(Into::into));
    let g = gateway::cli::Args::try_parse_from(line)
        .map_err(|e| anyhow::anyhow!("this host's gateway: {}", e.to_string().lines().next().unwrap_or("")))?;
    g.check()
        .map_err(|e| anyhow::anyhow!("this host's gateway: {e} (through --gateway-arg, e.g. --gateway-arg=--insecure)"))
}

/// Starts this host's plants, processes and gateway (and the live view's watch); waits for
/// the flight to end. Returns the control steps of the flight and what the live view saw.
fn fly(
    cfg: &SimConfig,
    a: &FormationArgs,
    run_id: &str,
    out: &Path,
    config_file: &Path,
    live: Option<crate::plant::formation_live::Bound>,
) -> Result<(u32, Option<recording::LiveSummary>)> {
    let period = cfg.uav.control_period_s;
    let steps = |s: u32| (s as f64 / period).round() as u32;
    let total = steps(a.mission_s) + steps(a.offboard_s) + steps(a.return_s);
    let (mut plants, links) = start_plants(cfg, a, out)?;
    write_plant_addresses(out, &links)?;
    // The live view hears from the followers' plants before the first step.
    let plant_links: Vec<_> = links
        .iter()
        .filter(|l| l.id > 0)
        .map(|l| crate::plant::formation_live::PlantLink { id: l.id, addr: l.bind, sysid: l.sysid })
        .collect();
    let watch = live.map(|l| l.watch(cfg, run_id, a.followers + 1, &plant_links)).transpose()?;
    let mut kids = start_processes(cfg, a, run_id, out, config_file, &links)?;
    announce(a);
    // The flight's length, the start-up, and the other host (up to two minutes late).
    let deadline = Instant::now() + Duration::from_secs_f64(total as f64 * period / a.speedup + 240.0);
    wait_for_landing(&mut kids, &mut plants, deadline)?;
    Ok((total, watch.map(|w| w.finish()).transpose()?))
}

/// Where one UAV's plant listens (`bind`) and sends (`peer`), and its MAVLink system id.
struct PlantEnd {
    id: u32,
    bind: std::net::SocketAddr,
    peer: std::net::SocketAddr,
    sysid: u8,
}

/// Starts the plant of every UAV that flies on this host, each at its placement.
fn start_plants(cfg: &SimConfig, a: &FormationArgs, out: &Path) -> Result<(Vec<PlantProcess>, Vec<PlantEnd>)> {
    let period = cfg.uav.control_period_s;
    let ids: Vec<u32> = match a.role {
        FliesHere::Both => (0..=a.followers).collect(),
        FliesHere::Leader => vec![0],
        FliesHere::Followers => (1..=a.followers).collect(),
    };
    let work = out.join("plant");
    let mut plants = Vec::new();
    let mut links = Vec::new();
    for &id in &ids {
        let mut p = PlantOptions::local(&work)?;
        p.sysid = id as u8 + 1;
        p.speedup = a.speedup;
        p.lockstep_ms = a.lockstep.then_some((period * 1000.0).round() as u32);
        p.speed_mps = cfg.disturbance.airspeed_mean_m_s;
        p.heading_deg = 90.0;
        (p.north_m, p.east_m, p.alt_m) = placement(cfg, a.followers, id, a.start_ahead);
        links.push(PlantEnd { id, bind: p.bind, peer: p.peer, sysid: p.sysid });
        // Ctrl-C stops the plants with the processes (killed by their PIDs).
        crate::interrupt::install(false);
        let plant = PlantProcess::start(&p)?;
        crate::interrupt::register_child(plant.pid());
        plants.push(plant);
    }
    Ok((plants, links))
}

/// Where each plant listens, for a ground station (MAVSDK, QGroundControl) to watch it
/// beside the flock: the plant sends its telemetry to every client it hears from.
fn write_plant_addresses(out: &Path, links: &[PlantEnd]) -> Result<()> {
    let addresses: Vec<_> = links
        .iter()
        .map(|l| serde_json::json!({ "uav": l.id, "sysid": l.sysid, "mavlink_udp": l.bind.to_string() }))
        .collect();
    std::fs::write(out.join("plants.json"), serde_json::to_string_pretty(&addresses)?)?;
    Ok(())
}

/// Starts this host's processes: the leader or the followers (or both), one per plant,
/// and the gateway when the formation spans two hosts.
fn start_processes(
    cfg: &SimConfig,
    a: &FormationArgs,
    run_id: &str,
    out: &Path,
    config_file: &Path,
    links: &[PlantEnd],
) -> Result<Flock> {
    let mut kids = Flock(Vec::new());
    let gateway = |side: gateway::Side| -> Result<Command> {
        let mut c = process("gateway")?;
        c.args(gateway_args(a, run_id, side).to_args()).args(&a.gateway_args).stdout(Stdio::null());
        Ok(c)
    };
    let run = RunArgs::with_config(run_id, config_file);
    let vehicle = |l: &PlantEnd| vehicle::cli::VehicleArgs {
        sysid: l.sysid,
        speedup: a.speedup,
        lockstep: a.lockstep,
        ..vehicle::cli::VehicleArgs::at(&format!("udp:{}", l.bind), &format!("udp:{}", l.peer))
    };
    // The followers' host: its gateway creates the run's services (no leader process here).
    if a.role == FliesHere::Followers {
        kids.spawn("gateway", &mut gateway(gateway::Side::Followers)?)?;
    }
    for l in links {
        if l.id == 0 {
            let args = leader::cli::Args {
                timeout_ms: 120_000,
                vehicle: vehicle(l),
                flight: leader::cli::FlightArgs {
                    followers: a.followers,
                    mission_s: a.mission_s,
                    offboard_s: a.offboard_s,
                    return_s: a.return_s,
                    seed: a.seed,
                },
                ..leader::cli::Args::new(run.clone(), a.mission)
            };
            let mut c = process("leader")?;
            c.args(args.to_args()).stdout(Stdio::null());
            kids.spawn("leader", &mut c)?;
            if a.role == FliesHere::Leader {
                kids.spawn("gateway", &mut gateway(gateway::Side::Flock)?)?;
            }
        } else {
            let args = follower_process::cli::Args {
                timeout_ms: 120_000,
                vehicle: vehicle(l),
                log: follower_process::cli::LogArgs {
                    log: Some(out.join(format!("follower-{}.csv", l.id))),
                    flock_followers: cfg.flock.same_altitude.then_some(a.followers),
                },
                ..follower_process::cli::Args::flying(run.clone(), l.id, &a.policy)
            };
            let mut c = process("follower")?;
            c.args(args.to_args()).stdout(Stdio::null());
            kids.spawn(&format!("follower {}", l.id), &mut c)?;
        }
    }
    Ok(kids)
}

/// Says what flies here, for how long, and how fast.
fn announce(a: &FormationArgs) {
    eprintln!(
        "flying {} on the JSBSim plant: MISSION {} s, OFFBOARD {} s, RETURN {} s {} ...",
        match a.role {
            FliesHere::Both => format!("the leader and {} follower(s)", a.followers),
            FliesHere::Leader => "the leader".into(),
            FliesHere::Followers => format!("{} follower(s)", a.followers),
        },
        a.mission_s,
        a.offboard_s,
        a.return_s,
        if a.lockstep { "in lockstep".to_string() } else { format!("at {}x real time", a.speedup) }
    );
}

/// Waits until every process has ended (each successfully) with its plant alive, or fails
/// at the first that failed or at the deadline.
fn wait_for_landing(kids: &mut Flock, plants: &mut [PlantProcess], deadline: Instant) -> Result<()> {
    loop {
        let mut running = 0;
        for (name, c) in &mut kids.0 {
            match c.try_wait()? {
                Some(s) if !s.success() => bail!("the {name} failed ({s}); see its messages above"),
                Some(_) => {}
                None => running += 1,
            }
        }
        if running == 0 {
            return Ok(());
        }
        for p in plants.iter_mut() {
            p.check_alive()?;
        }
        ensure!(Instant::now() < deadline, "the flight did not end in time");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// One decision of one follower, as its flight log has it.
struct Row {
    step: u32,
    phase: Phase,
    leader: UavFrame,
    follower: UavFrame,
}

fn read_log(path: &Path, id: u32) -> Result<Vec<Row>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    ensure!(
        header.join(",") == follower_process::vehicle_flight::LOG_HEADER,
        "{} is not a follower flight log",
        path.display()
    );
    let col = |name: &str| header.iter().position(|h| *h == name).expect("the header was checked");
    let mut rows = Vec::new();
    for (n, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        ensure!(f.len() == header.len(), "{} line {}: {} fields, not {}", path.display(), n + 2, f.len(), header.len());
        let num = |name: &str| -> Result<f64> {
            f[col(name)].parse::<f64>().with_context(|| format!("{} line {}: {name}", path.display(), n + 2))
        };
        let rad = |name: &str| num(name).map(f64::to_radians);
        let phase = match f[col("phase")] {
            "MISSION" => Phase::Mission,
            "OFFBOARD" => Phase::Offboard,
            "RETURN" => Phase::Return,
            other => bail!("{} line {}: unknown phase {other}", path.display(), n + 2),
        };
        let z = [num("z1_m")?, num("z2_m")?, rad("z3_deg")?, rad("z4_deg")?, rad("z5_deg")?, rad("z6_deg")?];
        rows.push(Row {
            step: num("step")? as u32,
            phase,
            leader: UavFrame {
                id: 0,
                x_m: num("leader_x_m")?,
                y_m: num("leader_y_m")?,
                psi_rad: rad("leader_psi_deg")?,
                phi_rad: rad("leader_phi_deg")?,
                setpoint_rad: rad("leader_setpoint_deg")?,
                airspeed_m_s: f64::NAN,
                station: None,
            },
            follower: UavFrame {
                id,
                x_m: num("x_m")?,
                y_m: num("y_m")?,
                psi_rad: rad("psi_deg")?,
                phi_rad: rad("phi_deg")?,
                setpoint_rad: rad("roll_setpoint_deg")?,
                airspeed_m_s: num("ground_speed_m_s")?,
                station: Some(Station { z, rho_m: num("rho_m")?, g: num("g")?, nearest_m: None }),
            },
        });
    }
    Ok(rows)
}

/// SPEC-FLOCK.md's measures of the OFFBOARD phase from the plants' positions at each
/// decision, each follower's nearest distance written into the frames for the recording.
fn plant_separation(cfg: &SimConfig, frames: &mut BTreeMap<u32, (Phase, Frame)>) -> serde_json::Value {
    let mut tally = crate::plant::plant_fly::PlantSeparation::default();
    for (phase, frame) in frames.values_mut() {
        tally.add(cfg, frame, *phase == Phase::Offboard);
    }
    tally.to_json(cfg)
}

fn kinematic(u: &UavFrame) -> UavState {
    UavState { x: u.x_m, y: u.y_m, psi: u.psi_rad, phi: u.phi_rad, phi_dot: 0.0 }
}

/// The run's files from the followers' flight logs; returns the summary.
fn report(
    cfg: &SimConfig,
    a: &FormationArgs,
    out: &Path,
    live: Option<&recording::LiveSummary>,
) -> Result<serde_json::Value> {
    let mut frames = gather_frames(a, out)?;
    // In one plane: each follower's nearest other UAV at every decision, from the plants'
    // own positions (the recording marks losses of separation).
    let separation = cfg.flock.same_altitude.then(|| plant_separation(cfg, &mut frames));
    let offboard: Vec<&Frame> = frames.values().filter(|(p, _)| *p == Phase::Offboard).map(|(_, f)| f).collect();
    ensure!(!offboard.is_empty(), "the followers logged no OFFBOARD step: did the leader's broadcast reach them?");
    write_recording(cfg, out, &frames)?;
    let (score, first_in_band) = write_offboard_table(cfg, out, &offboard)?;
    let plot = crate::plot_cmd::PlotConfig::of(cfg);
    let figures = crate::plot_cmd::plot_file(&out.join("flight.csv"), out, plot)?;
    let start = offboard[0];
    let twin = kinematic_twin_from(cfg, a, start, offboard.len() as u32)?;
    let count = |p: Phase| frames.values().filter(|(q, _)| *q == p).count();
    let mut summary = serde_json::json!({
        "plant": format!(
            "JSBSim c172x over MAVLink, {}, separate processes",
            if a.lockstep { "lockstep".to_string() } else { format!("{}x real time", a.speedup) }
        ),
        "role": format!("{:?}", a.role).to_lowercase(),
        "policy": a.policy,
        "mission": a.mission.name(),
        "followers": a.followers,
        "steps_logged": { "MISSION": count(Phase::Mission), "OFFBOARD": count(Phase::Offboard),
            "RETURN": count(Phase::Return) },
        "band_m": [cfg.mdp.d1_m, cfg.mdp.d2_m],
        "offboard_in_band_fraction": score.in_band_fraction,
        "offboard_mean_cost_per_step": score.mean_cost_per_step,
        "offboard_start_rho_m": start.uavs.iter().filter_map(|u| u.station.as_ref().map(|s| s.rho_m)).collect::<Vec<_>>(),
        "offboard_final_rho_m": score.final_rho_m,
        "first_in_band_s": first_in_band,
        "kinematic_model_same_start": twin,
        "one_plane": separation,
        "figures": figures.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
    });
    if let Some(l) = live {
        summary["live"] = serde_json::to_value(l)?;
    }
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    Ok(summary)
}

/// Step -> (phase, frame) from the followers' logs: the leader as the followers heard it,
/// then each follower.
fn gather_frames(a: &FormationArgs, out: &Path) -> Result<BTreeMap<u32, (Phase, Frame)>> {
    let mut frames: BTreeMap<u32, (Phase, Frame)> = BTreeMap::new();
    for id in 1..=a.followers {
        for r in read_log(&out.join(format!("follower-{id}.csv")), id)? {
            let (_, f) = frames.entry(r.step).or_insert_with(|| {
                (r.phase, Frame { episode: 0, step: r.step, uavs: vec![r.leader], separation: None })
            });
            f.uavs.push(r.follower);
        }
    }
    Ok(frames)
}

/// The recording holds every phase, with the phase as a number (0, 1, 2) beside it.
fn write_recording(cfg: &SimConfig, out: &Path, frames: &BTreeMap<u32, (Phase, Frame)>) -> Result<()> {
    let mut rec =
        recording::Recorder::create(&out.join("recording.mcap"), simulator_process::record::record_config(cfg))?;
    for (phase, f) in frames.values() {
        let ns = rec.now_ns();
        rec.frame(f)?;
        rec.metrics("/flight/phase", ns, &[("phase", *phase as u8 as f64)])?;
    }
    rec.finish()?;
    Ok(())
}

/// The OFFBOARD phase as a flight table (flight.csv), from step 0; returns its station
/// keeping and when each follower first reached the band (s).
fn write_offboard_table(
    cfg: &SimConfig,
    out: &Path,
    offboard: &[&Frame],
) -> Result<(StationScore, BTreeMap<u32, f64>)> {
    let first = offboard[0].step;
    let mut csv = std::io::BufWriter::new(std::fs::File::create(out.join("flight.csv"))?);
    use std::io::Write;
    writeln!(csv, "{}", crate::rollout::CSV_HEADER)?;
    let mut score = StationScore::default();
    let mut first_in_band: BTreeMap<u32, f64> = BTreeMap::new();
    for f in offboard {
        let f = Frame { step: f.step - first, ..(*f).clone() };
        crate::rollout::write_frame(&mut csv, &f)?;
        score.add(cfg, &f);
        for u in f.uavs.iter().filter(|u| u.id > 0) {
            if let Some(s) = &u.station
                && (cfg.mdp.d1_m..=cfg.mdp.d2_m).contains(&s.rho_m)
            {
                first_in_band.entry(u.id).or_insert(f.step as f64 * cfg.uav.control_period_s);
            }
        }
    }
    csv.flush()?;
    Ok((score, first_in_band))
}

/// The same policy on the kinematic model, from where OFFBOARD began (every follower must
/// have flown that step; otherwise null).
fn kinematic_twin_from(cfg: &SimConfig, a: &FormationArgs, start: &Frame, steps: u32) -> Result<serde_json::Value> {
    if start.uavs.len() != a.followers as usize + 1 {
        return Ok(serde_json::Value::Null);
    }
    let states: Vec<UavState> = start.uavs.iter().map(kinematic).collect();
    let flight = PlantFlight {
        followers: a.followers as usize,
        steps,
        policy: follower::PolicyKind::parse_or_load(&a.policy, cfg)?,
        mission: a.mission,
        seed: a.seed,
        start_behind_d2: 0.0,
    };
    Ok(serde_json::to_value(kinematic_twin(cfg, &flight, &states))?)
}
