//! `flock bench transport`: latency of the runtime's two learning channels over iceoryx2,
//! between real processes on this machine (issue 4's figures):
//!
//! - transition push, follower -> learner: from the follower's `deliver` call until the
//!   learner, asleep on the transition event as it is when idle, holds the sample; one
//!   follower alone, then N pushing at once;
//! - weights, learner -> every follower: from the learner's `publish_weights` (loan, one
//!   copy of the actor into shared memory, send, notify) until the last of N followers has
//!   taken the blob (`follower_process::weights::LiveWeights`, the follower's code) and run one
//!   forward pass of its actor over it, in place.
//!
//! - throughput: N followers push as fast as they can; transitions per second the learner
//!   takes, from the first to the last.
//!
//! The driver plays the simulator (it owns the services) and the learner; it starts itself
//! again as hidden `flock bench peer` processes that play the followers. Times are
//! CLOCK_REALTIME nanoseconds, one clock for every process of the machine; a sender stamps
//! its send time into the transition's `tick.seed` (the benchmark's own convention: these
//! transitions never reach a learner's buffers).
//!
//! `--across veth` measures every figure again with the learner on another "host": two
//! network namespaces joined by a veth pair (made by the benchmark; needs root), a gateway
//! on each, Zenoh over TCP between them, each host its own shared-memory domain. The driver
//! plays the simulator in the flock host's domain and the learner in the learner host's
//! (`Bus::in_domain`); the followers run in the flock host's domain.

use crate::netns::Hosts;
use crate::run_id::new_run_id;
use anyhow::{Context, Result, bail, ensure};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use messages::bus::{Bus, Ipc, Topic, deliver, publish_weights, refresh, wait};
use messages::cli::ToArgs;
use messages::{FAMILY_TRAIN, PROTOCOL_VERSION, Tick, TransitionMsg};
use nn::{Activation, MlpSpec};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU16, Ordering};
use std::time::{Duration, Instant};

/// The flags of `flock bench transport`.
#[derive(Debug, clap::Args)]
pub struct TransportArgs {
    /// Follower processes for the many-follower figures.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub followers: u32,
    /// Transitions each follower pushes per figure.
    #[arg(long, default_value_t = 20_000, value_parser = clap::value_parser!(u64).range(100..))]
    pub transitions: u64,
    /// Weights blobs published.
    #[arg(long, default_value_t = 2_000, value_parser = clap::value_parser!(u64).range(100..))]
    pub weights: u64,
    /// Pause between two pushes of one follower (microseconds): the learner is idle and
    /// asleep when a transition comes, as between a flock's control steps.
    #[arg(long, default_value_t = 50)]
    pub gap_us: u64,
    /// Transitions each follower pushes, without pause, for the throughput figure.
    #[arg(long, default_value_t = 20_000, value_parser = clap::value_parser!(u64).range(100..))]
    pub burst: u64,
    /// Measure every figure again with the learner on another host across this link.
    #[arg(long, value_enum)]
    pub across: Option<Across>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Where the learner's other host is (`--across`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Across {
    /// Two network namespaces on this machine joined by a veth pair (needs root).
    Veth,
}

/// What a `flock bench peer` follower does (its `--role`).
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum PeerTask {
    /// Pushes transitions.
    Push,
    /// Takes every weights blob and acknowledges it.
    Weights,
}

/// The flags of the hidden `flock bench peer` (the driver spells them).
#[derive(Debug, clap::Args)]
pub struct PeerArgs {
    #[arg(long)]
    run_id: String,
    #[arg(long)]
    id: u32,
    #[arg(long, value_enum)]
    role: PeerTask,
    /// Push: transitions to send. Weights: the last version to take.
    #[arg(long)]
    count: u64,
    #[arg(long, default_value_t = 50)]
    gap_us: u64,
}

/// Marks of the benchmark's transitions (in `tick.step`).
const READY: u32 = u32::MAX;
const DATA: u32 = 0;
const ACK: u32 = 1;
/// How long any side waits for the other before giving up.
const PATIENCE: Duration = Duration::from_secs(20);

fn now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// The actor the followers fly (the spec of `follower_process`).
fn actor_spec() -> MlpSpec {
    MlpSpec::deep(6, Activation::Tanh)
}

fn marked(id: u32, step: u32, stamp: u64, version: u64, episode: u64) -> TransitionMsg {
    TransitionMsg {
        tick: Tick { protocol: PROTOCOL_VERSION, family: FAMILY_TRAIN, seed: stamp, episode, step, flags: 0 },
        follower: id,
        weights_version: version,
        ..Default::default()
    }
}

/// p50 and p99 of nanosecond samples, in microseconds.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct Latency {
    /// Samples measured.
    pub samples: usize,
    /// Median, microseconds.
    pub p50_us: f64,
    /// 99th percentile, microseconds.
    pub p99_us: f64,
    /// Largest sample, microseconds.
    pub max_us: f64,
}

impl Latency {
    fn of(mut ns: Vec<u64>) -> Result<Latency> {
        ensure!(!ns.is_empty(), "no samples");
        ns.sort_unstable();
        let at = |q: f64| ns[((ns.len() - 1) as f64 * q).round() as usize] as f64 / 1000.0;
        Ok(Latency { samples: ns.len(), p50_us: at(0.5), p99_us: at(0.99), max_us: at(1.0) })
    }
}

/// Where a figure's processes run.
enum Topology {
    /// All on this machine's shared memory.
    Local,
    /// The learner on host 0, the followers on host 1, a gateway (`flock gateway`) on each.
    Veth { hosts: Hosts },
}

impl Topology {
    fn veth() -> Result<Topology> {
        let hosts = Hosts::create("bn").context("--across veth")?;
        Ok(Topology::Veth { hosts })
    }
}

/// A fresh port for each figure's learner host (a closed listener's port can linger).
static NEXT_PORT: AtomicU16 = AtomicU16::new(7447);

/// The driver's side of one figure: a fresh run (services sized for `n` followers), `n`
/// peers of `role`, ready once every peer said so.
struct Stage {
    /// Where the driver plays the learner (the same bus as the simulator's when local).
    learner: Bus,
    /// The simulator's bus on the flock host, when that is another domain.
    _flock: Option<Bus>,
    _ports: messages::bus::SimulatorPorts,
    peers: Vec<Child>,
    gateways: Vec<Child>,
}

impl Stage {
    fn start(n: u32, role: &str, count: u64, gap_us: u64, topology: &Topology) -> Result<Stage> {
        let run = new_run_id("bench");
        let me = std::env::current_exe().context("cannot locate the flock binary")?;
        let mut peer = Command::new(&me);
        let (learner, flock, ports, gateways) = match topology {
            Topology::Local => {
                let bus = Bus::new(&run)?;
                let ports = bus.create_services(n as usize + 1)?;
                (bus, None, ports, Vec::new())
            }
            Topology::Veth { hosts } => {
                let flock = Bus::in_domain(&run, &hosts.ns[1])?;
                let ports = flock.create_services(n as usize + 1)?;
                let endpoint = format!("tcp/{}:{}", hosts.addr[0], NEXT_PORT.fetch_add(1, Ordering::Relaxed));
                let spawn = |c: &mut Command| c.stdout(Stdio::null()).stderr(Stdio::null()).spawn();
                let mut learner_gateway = gateway::cli::Args::new(&run, gateway::Side::Learner);
                learner_gateway.followers = Some(n as u32);
                learner_gateway.zenoh.listen.push(endpoint.clone());
                let mut flock_gateway = gateway::cli::Args::new(&run, gateway::Side::Flock);
                flock_gateway.zenoh.connect.push(endpoint.clone());
                // Plain TCP between the benchmark's own namespaces (what it measures).
                (learner_gateway.zenoh.insecure, flock_gateway.zenoh.insecure) = (true, true);
                // An outbox big enough for the throughput figure's burst: nothing is dropped.
                flock_gateway.outbox = 16_000_000;
                let mut gateways = vec![
                    spawn(hosts.cmd(0, &me).arg("gateway").args(learner_gateway.to_args()))
                        .context("cannot start the learner host's gateway")?,
                ];
                let learner = Bus::in_domain(&run, &hosts.ns[0])?;
                learner.wait_for_services(PATIENCE).context("the learner host's gateway did not come up")?;
                gateways.push(
                    spawn(hosts.cmd(1, &me).arg("gateway").args(flock_gateway.to_args()))
                        .context("cannot start the flock host's gateway")?,
                );
                peer.env(messages::bus::SHM_DOMAIN_ENV, &hosts.ns[1]);
                (learner, Some(flock), ports, gateways)
            }
        };
        let mut stage = Stage { learner, _flock: flock, _ports: ports, peers: Vec::new(), gateways };
        for id in 1..=n {
            let child = peer
                .args(["bench", "peer", "--run-id", &run, "--role", role])
                .args(["--id", &id.to_string(), "--count", &count.to_string(), "--gap-us", &gap_us.to_string()])
                .stdout(Stdio::piped())
                .spawn()
                .context("cannot start a benchmark peer")?;
            stage.peers.push(child);
            peer = Command::new(&me);
            if let Topology::Veth { hosts, .. } = topology {
                peer.env(messages::bus::SHM_DOMAIN_ENV, &hosts.ns[1]);
            }
        }
        Ok(stage)
    }

    /// Waits until every peer has sent its READY mark on the transition channel.
    fn wait_ready(&self, sub: &Subscriber<Ipc, TransitionMsg, ()>, ev: &Listener<Ipc>) -> Result<()> {
        let mut ready = vec![false; self.peers.len() + 1];
        let start = Instant::now();
        while ready[1..].iter().any(|r| !r) {
            ensure!(start.elapsed() < PATIENCE, "benchmark peers did not come up");
            wait(ev, Duration::from_millis(20))?;
            while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive: {e}"))? {
                if s.payload().tick.step == READY {
                    ready[s.payload().follower as usize] = true;
                }
            }
        }
        Ok(())
    }

    /// Each peer's standard output (its report), once all have exited.
    fn finish(mut self) -> Result<Vec<String>> {
        let mut outs = Vec::new();
        for c in std::mem::take(&mut self.peers) {
            let o = c.wait_with_output()?;
            ensure!(o.status.success(), "a benchmark peer failed ({})", o.status);
            outs.push(String::from_utf8_lossy(&o.stdout).into_owned());
        }
        Ok(outs)
    }
}

impl Drop for Stage {
    fn drop(&mut self) {
        for c in &mut self.peers {
            let _ = c.kill();
            let _ = c.wait();
        }
        // Gateways stop cleanly on SIGINT (and leave their shared memory tidy).
        for c in &mut self.gateways {
            let _ = Command::new("kill").args(["-INT", &c.id().to_string()]).status();
        }
        let since = Instant::now();
        for c in &mut self.gateways {
            while c.try_wait().ok().flatten().is_none() && since.elapsed() < Duration::from_secs(5) {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Every figure over one topology.
#[derive(Debug, serde::Serialize)]
struct Figures {
    transition_push_1_follower: Latency,
    transition_send_call_1_follower: Latency,
    transition_push_n_followers: Latency,
    weights_to_every_follower: Latency,
    weights_publish_call: Latency,
    /// Transitions per second the learner took from N followers pushing without pause.
    throughput_transitions_per_s: f64,
}

fn figures(a: &TransportArgs, spec: &MlpSpec, t: &Topology) -> Result<Figures> {
    let one = push_figure(1, a.transitions, a.gap_us, t)?;
    let many = push_figure(a.followers, a.transitions, a.gap_us, t)?;
    let weights = weights_figure(a.followers, a.weights, spec, t)?;
    let burst = push_figure(a.followers, a.burst, 0, t)?;
    Ok(Figures {
        transition_push_1_follower: one.latency,
        transition_send_call_1_follower: one.send_call,
        transition_push_n_followers: many.latency,
        weights_to_every_follower: weights.0,
        weights_publish_call: weights.1,
        throughput_transitions_per_s: burst.per_second,
    })
}

/// The driver: measures every figure and prints the table (or the JSON).
pub fn run(a: TransportArgs) -> Result<()> {
    let spec = actor_spec();
    let local = figures(&a, &spec, &Topology::Local)?;
    let across = match a.across {
        Some(Across::Veth) => Some(figures(&a, &spec, &Topology::veth()?)?),
        None => None,
    };
    if a.json {
        let mut report = serde_json::to_value(&local)?;
        report["followers"] = a.followers.into();
        report["actor_parameters"] = spec.num_params().into();
        report["gap_us"] = a.gap_us.into();
        if let Some(x) = &across {
            report["across_veth"] = serde_json::to_value(x)?;
        }
        println!("{report}");
        return Ok(());
    }
    let mut head = format!("{:<50} {:>18}", "p50 / p99 in us", "iceoryx2, 1 host");
    if across.is_some() {
        head += &format!(" {:>24}", "Zenoh across veth");
    }
    println!("{head}");
    let row = |name: &str, f: fn(&Figures) -> &Latency| {
        let cell = |l: &Latency| format!("{:.1} / {:.1}", l.p50_us, l.p99_us);
        let mut line = format!("{name:<50} {:>18}", cell(f(&local)));
        if let Some(x) = &across {
            line += &format!(" {:>24}", cell(f(x)));
        }
        println!("{line}");
    };
    row("transition push, 1 follower -> sleeping learner", |f| &f.transition_push_1_follower);
    row("  of which the follower's deliver() call", |f| &f.transition_send_call_1_follower);
    row(&format!("transition push, {} followers at once", a.followers), |f| &f.transition_push_n_followers);
    row(&format!("weights ({} f32) -> all {} followers run them", spec.num_params(), a.followers), |f| {
        &f.weights_to_every_follower
    });
    row("  of which the learner's publish_weights() call", |f| &f.weights_publish_call);
    let mut line = format!(
        "{:<50} {:>18.0}",
        format!("throughput, {} followers (transitions/s)", a.followers),
        local.throughput_transitions_per_s
    );
    if let Some(x) = &across {
        line += &format!(
            " {:>24}",
            format!(
                "{:.0} ({:.2}x)",
                x.throughput_transitions_per_s,
                x.throughput_transitions_per_s / local.throughput_transitions_per_s
            )
        );
    }
    println!("{line}");
    Ok(())
}

/// What one push figure measured.
struct Pushed {
    latency: Latency,
    /// The first follower's own cost of its send calls.
    send_call: Latency,
    /// Transitions taken per second, first to last.
    per_second: f64,
}

/// Transition push latency with `n` followers pushing `count` each at once, `gap_us` apart.
fn push_figure(n: u32, count: u64, gap_us: u64, t: &Topology) -> Result<Pushed> {
    let stage = Stage::start(n, "push", count, gap_us, t)?;
    let sub = stage.learner.transition_subscriber()?;
    let ev = stage.learner.listener(Topic::Transition)?;
    // The go signal is a weights blob (version 1): the smallest actor a run could fly (6
    // inputs, one output), since gateways forward only blobs a follower could fly. Push peers
    // read it raw.
    let go_actor = MlpSpec { sizes: vec![6, 1], hidden: nn::Activation::Tanh, output: nn::Activation::Tanh };
    let weights = stage.learner.weights_publisher(go_actor.num_params())?;
    let weights_ev = stage.learner.notifier(Topic::Weights)?;
    stage.wait_ready(&sub, &ev)?;
    refresh(&weights)?;
    let go = messages::weights::header(&go_actor, 1, 0.0);
    publish_weights(&weights, &weights_ev, go, &vec![0.0; go_actor.num_params()])?;
    let want = n as u64 * count;
    let mut lat = Vec::with_capacity(want as usize);
    let mut last = Instant::now();
    let mut first = None;
    while (lat.len() as u64) < want {
        ensure!(last.elapsed() < PATIENCE, "transitions stopped coming ({} of {want})", lat.len());
        wait(&ev, Duration::from_millis(50))?;
        while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive: {e}"))? {
            let t = now_ns();
            if s.payload().tick.step == DATA {
                lat.push(t.saturating_sub(s.payload().tick.seed));
                last = Instant::now();
                first.get_or_insert(last);
            }
        }
    }
    let span = first.map_or(0.0, |f| (last - f).as_secs_f64());
    let outs = stage.finish()?;
    // A peer prints the cost of its send calls as one Latency (JSON).
    let send_call: Latency = serde_json::from_str(outs[0].trim()).context("a peer's report")?;
    let per_second = if span > 0.0 { (want - 1) as f64 / span } else { f64::NAN };
    Ok(Pushed { latency: Latency::of(lat)?, send_call, per_second })
}

/// Time from publishing a weights blob until every one of `n` followers has copied it into
/// its actor, over `count` blobs (one at a time).
fn weights_figure(n: u32, count: u64, spec: &MlpSpec, t: &Topology) -> Result<(Latency, Latency)> {
    // Versions 2..=count+1 are measured; version 1 is the go signal.
    let stage = Stage::start(n, "weights", count + 1, 0, t)?;
    let sub = stage.learner.transition_subscriber()?;
    let ev = stage.learner.listener(Topic::Transition)?;
    let weights = stage.learner.weights_publisher(spec.num_params())?;
    let weights_ev = stage.learner.notifier(Topic::Weights)?;
    let params: Vec<f32> = (0..spec.num_params()).map(|i| (i % 97) as f32 * 1e-3).collect();
    let header = |version| messages::weights::header(&spec, version, 0.1);
    stage.wait_ready(&sub, &ev)?;
    refresh(&weights)?;
    publish_weights(&weights, &weights_ev, header(1), &params)?;
    let mut lat = Vec::with_capacity(count as usize);
    let mut publish = Vec::with_capacity(count as usize);
    for version in 2..=count + 1 {
        // Each blob alone: wait until every follower acknowledged the previous one.
        let t0 = now_ns();
        publish_weights(&weights, &weights_ev, header(version), &params)?;
        publish.push(now_ns().saturating_sub(t0));
        let mut latest = 0u64;
        let mut acks = 0;
        let asked = Instant::now();
        while acks < n {
            ensure!(asked.elapsed() < PATIENCE, "followers did not take weights version {version}");
            while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive: {e}"))? {
                let t = s.payload();
                if t.tick.step == ACK && t.weights_version == version {
                    acks += 1;
                    latest = latest.max(t.tick.seed);
                }
            }
            if acks < n {
                wait(&ev, Duration::from_millis(50))?;
            }
        }
        lat.push(latest.saturating_sub(t0));
    }
    stage.finish()?;
    Ok((Latency::of(lat)?, Latency::of(publish)?))
}

/// One benchmark follower.
/// One follower the driver started: pushes transitions or takes weights, as told.
pub fn peer(p: PeerArgs) -> Result<()> {
    let bus = Bus::new(&p.run_id)?;
    bus.wait_for_services(PATIENCE)?;
    let transitions = bus.transition_publisher()?;
    let transition_ev = bus.notifier(Topic::Transition)?;
    let weights_ev = bus.listener(Topic::Weights)?;
    // Push peers take the go blob raw; weights peers hold blobs as a follower does.
    let (raw, mut live) = match p.role {
        PeerTask::Push => (Some(bus.weights_subscriber()?), None),
        PeerTask::Weights => (None, Some(follower_process::weights::LiveWeights::subscribe(&bus, p.id)?)),
    };
    // What "runs the new version" means: one forward pass over the blob, where it lies.
    let mut ws = nn::Workspace::new();
    let z = [50.0f32, 0.1, 0.2, 0.0, 0.0, 0.0];
    let mut patient = true;
    // A new publisher's first samples can be lost: say READY until the go blob comes. (A
    // weights peer may find a measured blob beside it: `taken` is the version it holds.)
    let start = Instant::now();
    let mut taken = 0;
    while taken == 0 {
        ensure!(start.elapsed() < PATIENCE, "follower {}: no go signal", p.id);
        deliver(&transitions, &transition_ev, marked(p.id, READY, 0, 0, 0), &mut patient)?;
        wait(&weights_ev, Duration::from_millis(20))?;
        taken = match (&raw, &mut live) {
            // The push figure's go blob: only its version matters.
            (Some(raw), _) => {
                raw.receive().map_err(|e| anyhow::anyhow!("receive: {e}"))?.map_or(0, |s| s.user_header().version)
            }
            (_, Some(live)) => live.take_newest()?.map_or(0, |h| h.version),
            _ => unreachable!("one of the two by role"),
        };
    }
    let stamp_of_handshake = now_ns();
    match p.role {
        PeerTask::Push => {
            let mut cost = Vec::with_capacity(p.count as usize);
            for i in 0..p.count {
                let t0 = now_ns();
                if !deliver(&transitions, &transition_ev, marked(p.id, DATA, t0, 0, i), &mut patient)? {
                    bail!("follower {}: the driver stopped taking transitions", p.id);
                }
                cost.push(now_ns().saturating_sub(t0));
                std::thread::sleep(Duration::from_micros(p.gap_us));
            }
            println!("{}", serde_json::to_string(&Latency::of(cost)?)?);
        }
        PeerTask::Weights => {
            let Some(live) = live.as_mut() else { unreachable!("a weights peer subscribed above") };
            let ack = |version, stamp, patient: &mut bool| {
                deliver(&transitions, &transition_ev, marked(p.id, ACK, stamp, version, 0), patient)
            };
            let mut version = taken;
            if version > 1 {
                ack(version, stamp_of_handshake, &mut patient)?;
            }
            let mut last = Instant::now();
            while version < p.count {
                ensure!(last.elapsed() < PATIENCE, "follower {}: weights stopped at version {version}", p.id);
                if let Some(h) = live.take_newest()?
                    && h.version > version
                    && let Some((actor, params)) = live.actor()
                {
                    std::hint::black_box(actor.forward_with(params, &z, 1, &mut ws)[0]);
                    let stamp = now_ns();
                    version = h.version;
                    last = Instant::now();
                    ack(version, stamp, &mut patient)?;
                    continue;
                }
                wait(&weights_ev, Duration::from_millis(50))?;
            }
        }
    }
    Ok(())
}
