//! `flock bench transport`: latency of the runtime's two learning channels over iceoryx2,
//! between real processes on this machine (issue 4's figures):
//!
//! - transition push, follower -> learner: from the follower's `deliver` call until the
//!   learner, asleep on the transition event as it is when idle, holds the sample; one
//!   follower alone, then N pushing at once;
//! - weights, learner -> every follower: from the learner's `publish_weights` (loan, one
//!   copy of the actor into shared memory, send, notify) until the last of N followers has
//!   taken the blob (`follower::weights::LiveWeights`, the follower's code) and run one
//!   forward pass of its actor over it, in place.
//!
//! The driver plays the simulator (it owns the services) and the learner; it starts itself
//! again as hidden `flock bench peer` processes that play the followers. Times are
//! CLOCK_REALTIME nanoseconds, one clock for every process of the machine; a sender stamps
//! its send time into the transition's `tick.seed` (the benchmark's own convention: these
//! transitions never reach a learner's buffers).

use crate::fly_cmd::new_run_id;
use anyhow::{Context, Result, bail, ensure};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use messages::bus::{Bus, Ipc, Topic, deliver, publish_weights, refresh, wait};
use messages::{FAMILY_TRAIN, PROTOCOL_VERSION, Tick, TransitionMsg, WeightsHeader};
use nn::{Activation, Mlp, MlpSpec};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Debug, clap::Subcommand)]
pub enum Bench {
    /// Transition push and weights latency between processes over iceoryx2.
    Transport(TransportArgs),
    /// (Internal) one follower of `flock bench transport`.
    #[command(hide = true)]
    Peer(PeerArgs),
}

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
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Role {
    /// Pushes transitions.
    Push,
    /// Takes every weights blob and acknowledges it.
    Weights,
}

#[derive(Debug, clap::Args)]
pub struct PeerArgs {
    #[arg(long)]
    run_id: String,
    #[arg(long)]
    id: u32,
    #[arg(long, value_enum)]
    role: Role,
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

/// The actor the followers fly (the spec of `follower::process`).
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
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Latency {
    pub samples: usize,
    pub p50_us: f64,
    pub p99_us: f64,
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

pub fn run(b: Bench) -> Result<()> {
    match b {
        Bench::Transport(a) => transport(a),
        Bench::Peer(p) => peer(p),
    }
}

/// The driver's side of one figure: a fresh run (services sized for `n` followers), `n`
/// peers of `role`, ready once every peer said so.
struct Stage {
    bus: Bus,
    _ports: messages::bus::SimulatorPorts,
    peers: Vec<Child>,
}

impl Stage {
    fn start(n: u32, role: &str, count: u64, gap_us: u64) -> Result<Stage> {
        let bus = Bus::new(&new_run_id("bench"))?;
        let ports = bus.create_services(n as usize + 1)?;
        let me = std::env::current_exe().context("cannot locate the flock binary")?;
        let mut peers = Vec::new();
        for id in 1..=n {
            let child = Command::new(&me)
                .args(["bench", "peer", "--run-id", bus.run_id(), "--role", role])
                .args(["--id", &id.to_string(), "--count", &count.to_string(), "--gap-us", &gap_us.to_string()])
                .stdout(Stdio::piped())
                .spawn()
                .context("cannot start a benchmark peer")?;
            peers.push(child);
        }
        Ok(Stage { bus, _ports: ports, peers })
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
    }
}

fn transport(a: TransportArgs) -> Result<()> {
    let spec = actor_spec();
    let one = push_figure(1, &a)?;
    let many = push_figure(a.followers, &a)?;
    let weights = weights_figure(a.followers, a.weights, &spec)?;
    let report = serde_json::json!({
        "transition_push_1_follower": one.0,
        "transition_send_call_1_follower": one.1,
        "transition_push_n_followers": many.0,
        "followers": a.followers,
        "weights_to_every_follower": weights.0,
        "weights_publish_call": weights.1,
        "actor_parameters": spec.num_params(),
        "gap_us": a.gap_us,
    });
    if a.json {
        println!("{report}");
        return Ok(());
    }
    let row = |name: &str, l: &Latency| {
        println!("{name:<52} {:>9.2} {:>9.2} {:>9.1} {:>8}", l.p50_us, l.p99_us, l.max_us, l.samples)
    };
    println!(
        "{:<52} {:>9} {:>9} {:>9} {:>8}",
        "iceoryx2, processes on this machine", "p50 us", "p99 us", "max us", "samples"
    );
    row("transition push, 1 follower -> sleeping learner", &one.0);
    row("  of which the follower's deliver() call", &one.1);
    row(&format!("transition push, {} followers at once", a.followers), &many.0);
    row(&format!("weights ({} f32) -> all {} followers run them", spec.num_params(), a.followers), &weights.0);
    row("  of which the learner's publish_weights() call", &weights.1);
    Ok(())
}

/// Transition push latency with `n` followers pushing at once; with the first follower's
/// own cost of the send call.
fn push_figure(n: u32, a: &TransportArgs) -> Result<(Latency, Latency)> {
    let stage = Stage::start(n, "push", a.transitions, a.gap_us)?;
    let sub = stage.bus.transition_subscriber()?;
    let ev = stage.bus.listener(Topic::Transition)?;
    let weights = stage.bus.weights_publisher(1)?;
    let weights_ev = stage.bus.notifier(Topic::Weights)?;
    // The go signal is a weights blob (version 1).
    stage.wait_ready(&sub, &ev)?;
    refresh(&weights)?;
    let go = WeightsHeader { protocol: PROTOCOL_VERSION, _pad: 0, version: 1, layout_hash: 0, sigma: 0.0 };
    publish_weights(&weights, &weights_ev, go, &[0.0])?;
    let want = n as u64 * a.transitions;
    let mut lat = Vec::with_capacity(want as usize);
    let mut last = Instant::now();
    while (lat.len() as u64) < want {
        ensure!(last.elapsed() < PATIENCE, "transitions stopped coming ({} of {want})", lat.len());
        wait(&ev, Duration::from_millis(50))?;
        while let Some(s) = sub.receive().map_err(|e| anyhow::anyhow!("receive: {e}"))? {
            let t = now_ns();
            if s.payload().tick.step == DATA {
                lat.push(t.saturating_sub(s.payload().tick.seed));
                last = Instant::now();
            }
        }
    }
    let outs = stage.finish()?;
    let first: serde_json::Value = serde_json::from_str(outs[0].trim()).context("a peer's report")?;
    let send: Latency = Latency {
        samples: first["samples"].as_u64().unwrap_or(0) as usize,
        p50_us: first["p50_us"].as_f64().unwrap_or(f64::NAN),
        p99_us: first["p99_us"].as_f64().unwrap_or(f64::NAN),
        max_us: first["max_us"].as_f64().unwrap_or(f64::NAN),
    };
    Ok((Latency::of(lat)?, send))
}

/// Time from publishing a weights blob until every one of `n` followers has copied it into
/// its actor, over `count` blobs (one at a time).
fn weights_figure(n: u32, count: u64, spec: &MlpSpec) -> Result<(Latency, Latency)> {
    // Versions 2..=count+1 are measured; version 1 is the go signal.
    let stage = Stage::start(n, "weights", count + 1, 0)?;
    let sub = stage.bus.transition_subscriber()?;
    let ev = stage.bus.listener(Topic::Transition)?;
    let weights = stage.bus.weights_publisher(spec.num_params())?;
    let weights_ev = stage.bus.notifier(Topic::Weights)?;
    let params: Vec<f32> = (0..spec.num_params()).map(|i| (i % 97) as f32 * 1e-3).collect();
    let header = |version| WeightsHeader {
        protocol: PROTOCOL_VERSION,
        _pad: 0,
        version,
        layout_hash: spec.layout_hash(),
        sigma: 0.1,
    };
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
fn peer(p: PeerArgs) -> Result<()> {
    let bus = Bus::new(&p.run_id)?;
    bus.wait_for_services(PATIENCE)?;
    let transitions = bus.transition_publisher()?;
    let transition_ev = bus.notifier(Topic::Transition)?;
    let weights_ev = bus.listener(Topic::Weights)?;
    let spec = actor_spec();
    // Push peers take the one-value go blob raw; weights peers hold blobs as a follower does.
    let (raw, mut live) = match p.role {
        Role::Push => (Some(bus.weights_subscriber()?), None),
        Role::Weights => (None, Some(follower::weights::LiveWeights::subscribe(&bus, spec.clone(), p.id)?)),
    };
    // What "runs the new version" means: one forward pass over the blob, where it lies.
    let actor = Mlp::from_params(spec.clone(), vec![0.0; spec.num_params()])?;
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
            // The push figure's go blob has one value: no actor to run it.
            (Some(raw), _) => {
                raw.receive().map_err(|e| anyhow::anyhow!("receive: {e}"))?.map_or(0, |s| s.user_header().version)
            }
            (_, Some(live)) => live.take_newest()?.map_or(0, |h| h.version),
            _ => unreachable!("one of the two by role"),
        };
    }
    let stamp_of_handshake = now_ns();
    match p.role {
        Role::Push => {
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
        Role::Weights => {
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
                    && let Some(params) = live.params()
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
