//! The simulator process: owns the plant, steps every UAV in lockstep with the commands
//! that the leader and follower processes send over iceoryx2.
//!
//! A tick is one control step: publish every UAV's state (one `[UavState]` slice), then
//! block on the command event until the leader and every follower have sent their roll
//! setpoint for this step, or until the command timeout: a UAV whose command is missing
//! holds its last setpoint and the miss is counted. Then fly the period. The order is the
//! in-process `World::step`'s, so a lockstep run flies the same trajectories.

use crate::bridge::tick_of;
use messages::bus::{Bus, BusError, SimulatorPorts, refresh, wait};
use messages::{RollCommand, Tick, UavState, check_protocol, flags};
use simulator::{EpisodeId, Family, SimConfig, Start, World};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct SimProcessOptions {
    pub run_id: String,
    pub followers: usize,
    pub episodes: u64,
    /// Index of the first episode (a resumed training run goes on from its checkpoint's).
    pub first_episode: u64,
    pub family: Family,
    pub seed: u64,
    pub start: Start,
    /// How long one tick waits for missing commands.
    pub command_timeout: Duration,
    /// How long the start-up handshake waits for every process to say hello.
    pub start_timeout: Duration,
    /// Clock mode: None flies lockstep as fast as the processes answer; Some(k) paces the
    /// control steps at real time sped up k times (k = 1: one step per control period).
    pub realtime: Option<f64>,
    /// Record every control step (MCAP) to this file.
    pub record: Option<std::path::PathBuf>,
    /// Serve the recording live (needs `record`): Foxglove's WebSocket server on it.
    pub live: Option<recording::LiveOptions>,
    /// With `live`: how long the first step waits for `live_clients` clients to subscribe to
    /// every channel.
    pub live_wait: Duration,
    pub live_clients: u32,
    /// Set (by Ctrl-C or SIGTERM) to end the run early: no step after the current one, the
    /// shutdown goes out (the leader, followers and learner end as after the last episode:
    /// followers flush, the learner writes its training) and the recording is finished.
    pub stop: Arc<AtomicBool>,
}

/// What a run flew.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimReport {
    /// Mean reward per step of each episode, per follower: `[episode][follower]`.
    pub episode_means: Vec<Vec<f64>>,
    /// G_Ave over every follower step (Eq. 15).
    pub g_ave: f64,
    /// Commands that did not arrive within the timeout, per UAV (index 0 = leader).
    pub missed: Vec<u64>,
    /// Control steps flown.
    pub steps: u64,
    /// In one plane (SPEC-FLOCK.md): the measures of a flock.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub one_plane: Option<OnePlaneReport>,
    /// Commands of another protocol version, refused (a gateway may bridge a peer's).
    #[serde(default)]
    pub rejected_protocol: u64,
    /// The run was ended early by a stop request (Ctrl-C, SIGTERM): the episode in flight
    /// is in `steps` but not in `episode_means` or G_Ave.
    #[serde(default)]
    pub interrupted: bool,
    /// With a live view: what it saw of its clients.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub live: Option<recording::LiveSummary>,
}

/// SPEC-FLOCK.md's measures of a flight in one plane, over every episode flown.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OnePlaneReport {
    /// Fraction of follower-steps that end with 40 m <= rho <= 65 m.
    pub in_band: f64,
    /// (pair, substep) closer than d_col.
    pub collisions: u64,
    /// Episodes with a collision.
    pub episodes_with_collision: u64,
    /// Fraction of follower-substeps whose nearest other UAV is closer than d_safe.
    pub los: f64,
    /// The smallest pair distance of each episode (m).
    pub episode_min_separation: Vec<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("start-up: {0}")]
    Handshake(String),
    #[error(transparent)]
    Record(#[from] recording::RecordError),
}

impl SimProcessOptions {
    /// The run's e-th episode (from 0), after `first_episode`.
    pub fn episode(&self, e: u64) -> EpisodeId {
        let e = self.first_episode + e;
        match self.family {
            Family::Train => EpisodeId::train(self.seed, e),
            Family::Test => EpisodeId::test(self.seed + e),
        }
    }
}

fn publish(ports: &SimulatorPorts, world: &World, tick: Tick) -> Result<(), BusError> {
    let n = world.followers() + 1;
    let sample = ports
        .state
        .loan_slice_uninit(n)
        .map_err(|e| BusError::Iceoryx { context: "loan a state slice".into(), message: e.to_string() })?;
    let sample = sample.write_from_fn(|i| {
        let s = world.uav(i);
        let airspeed = if tick.step == 0 { 0.0 } else { world.held(i).airspeed };
        UavState { tick, uav: i as u32, _pad: 0, x: s.x, y: s.y, psi: s.psi, phi: s.phi, airspeed }
    });
    sample.send().map_err(|e| BusError::Iceoryx { context: "send states".into(), message: e.to_string() })?;
    ports
        .state_ev
        .notify()
        .map_err(|e| BusError::Iceoryx { context: "notify states".into(), message: e.to_string() })?;
    Ok(())
}

/// Waits until every UAV 0..n has said hello; false if `stop` was set first.
fn handshake(
    ports: &SimulatorPorts,
    n: usize,
    timeout: Duration,
    rejected: &mut u64,
    stop: &AtomicBool,
) -> Result<bool, ProcessError> {
    let mut seen = vec![false; n];
    let start = Instant::now();
    while seen.iter().any(|s| !s) {
        if stop.load(Ordering::SeqCst) {
            return Ok(false);
        }
        while let Some(c) = ports
            .commands
            .receive()
            .map_err(|e| BusError::Iceoryx { context: "receive".into(), message: e.to_string() })?
        {
            if check_protocol(&c.tick).is_err() {
                *rejected += 1;
                continue;
            }
            if c.tick.flags & flags::HELLO != 0 && (c.uav as usize) < n {
                seen[c.uav as usize] = true;
            }
        }
        let left = timeout.saturating_sub(start.elapsed());
        if left.is_zero() {
            let missing: Vec<usize> = (0..n).filter(|&i| !seen[i]).collect();
            return Err(ProcessError::Handshake(format!(
                "no hello from UAV(s) {missing:?} within {timeout:?} (0 is the leader; start a leader and one follower per id)"
            )));
        }
        if seen.iter().any(|s| !s) {
            wait(&ports.command_ev, left.min(Duration::from_millis(200)))?;
        }
    }
    // Every subscriber exists now: make sure the first states reach them.
    refresh(&ports.state)?;
    Ok(true)
}

/// Collects this tick's commands into `setpoints`; returns which UAVs were heard from.
///
/// A UAV that missed a tick is marked absent, and later ticks do not wait for it (a dead
/// follower must not slow the flock down by a timeout per step); anything it sends marks
/// it present again, so a restarted process rejoins.
fn collect(
    ports: &SimulatorPorts,
    tick: &Tick,
    setpoints: &mut [f64],
    present: &mut [bool],
    timeout: Duration,
    rejected: &mut u64,
) -> Result<Vec<bool>, BusError> {
    let mut got = vec![false; setpoints.len()];
    let deadline = Instant::now() + timeout;
    loop {
        while let Some(c) = ports
            .commands
            .receive()
            .map_err(|e| BusError::Iceoryx { context: "receive".into(), message: e.to_string() })?
        {
            let c: &RollCommand = c.payload();
            // Another protocol's command is refused and counted; the run goes on.
            if check_protocol(&c.tick).is_err() {
                *rejected += 1;
                continue;
            }
            let i = c.uav as usize;
            if i >= setpoints.len() {
                continue;
            }
            if !present[i] {
                // A (re)joining process: let the next states reach its new subscriber.
                present[i] = true;
                refresh(&ports.state)?;
            }
            // Late commands of earlier ticks and hellos carry no setpoint for this tick.
            if c.tick.same_step(tick) && c.setpoint.is_finite() {
                setpoints[i] = c.setpoint;
                got[i] = true;
            }
        }
        let now = Instant::now();
        let waiting = got.iter().zip(present.iter()).any(|(g, p)| *p && !*g);
        if !waiting || now >= deadline {
            for (p, g) in present.iter_mut().zip(&got) {
                *p &= *g;
            }
            return Ok(got);
        }
        wait(&ports.command_ev, deadline - now)?;
    }
}

/// Runs the simulator process until every episode is flown.
pub fn run(cfg: &SimConfig, o: &SimProcessOptions) -> Result<SimReport, ProcessError> {
    let bus = Bus::new(&o.run_id)?;
    let n = o.followers + 1;
    // Before anything starts: a path that cannot be written fails at once.
    let mut recorder =
        o.record.as_deref().map(|p| recording::Recorder::create(p, crate::record::record_config(cfg))).transpose()?;
    // The live view binds before anything starts too: an address that is taken fails here.
    if let (Some(r), Some(l)) = (recorder.as_mut(), &o.live) {
        let addr = r.serve(l)?;
        eprintln!("simulator: live view on ws://{addr} (Foxglove: Open connection, Foxglove WebSocket)");
    }
    let ports = bus.create_services(n)?;
    // A recording also holds the learner's metrics (a fly run has no learner: none come).
    let learner_metrics = if recorder.is_some() { Some(bus.metrics_subscriber()?) } else { None };
    let mut rejected_protocol = 0;
    let started = handshake(&ports, n, o.start_timeout, &mut rejected_protocol, &o.stop)?;
    if started {
        eprintln!("simulator: run {}: the leader and {} follower(s) connected", o.run_id, o.followers);
    }

    let mut report = SimReport {
        episode_means: Vec::new(),
        g_ave: 0.0,
        missed: vec![0; n],
        steps: 0,
        one_plane: None,
        rejected_protocol,
        interrupted: !started,
        live: None,
    };
    // A live client can subscribe to every channel before the first step, and may be waited for.
    if let Some(r) = recorder.as_mut().filter(|_| o.live.is_some()) {
        // The learner's metrics too (a fly run has none: its clients see the topic empty).
        let channels = r.declare(n as u32, &["/simulator/metrics", "/learner/metrics"]);
        if !o.live_wait.is_zero() {
            if r.wait_for_viewers(channels * o.live_clients as usize, o.live_wait) {
                eprintln!("simulator: {} live client(s) subscribed to the {channels} channels; flying", o.live_clients);
            } else {
                eprintln!("simulator: not every live client subscribed within {:?}; flying on", o.live_wait);
            }
        }
    }
    let plane = cfg.flock.same_altitude;
    let (mut inside, mut follower_steps, mut los, mut substeps) = (0u64, 0u64, 0u64, 0u64);
    let mut one_plane = OnePlaneReport::default();
    let mut setpoints = vec![0.0; n];
    let mut present = vec![true; n];
    let mut last_tick = tick_of(o.episode(0), 0, 0);
    // Real time: step k of the run starts at start + k * period / speed-up.
    let pace = o.realtime.map(|k| (Instant::now(), Duration::from_secs_f64(cfg.uav.control_period_s / k)));
    let mut ticks: u32 = 0;
    let stopped = || o.stop.load(Ordering::SeqCst);
    for e in 0..o.episodes {
        if report.interrupted {
            break;
        }
        let ep = o.episode(e);
        let mut world = World::new(cfg, o.followers, ep, o.start);
        let mut sums = vec![0.0; o.followers];
        setpoints.iter_mut().for_each(|s| *s = 0.0);
        while !world.is_done() {
            if stopped() {
                eprintln!("simulator: stopping: the run ends after {} step(s), the shutdown goes out", report.steps);
                report.interrupted = true;
                break;
            }
            if let Some((start, period)) = pace {
                let due = start + period * ticks;
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                }
            }
            ticks += 1;
            let step = world.step_index();
            let tick = tick_of(ep, step, if step == 0 { flags::EPISODE_START } else { 0 });
            publish(&ports, &world, tick)?;
            let got =
                collect(&ports, &tick, &mut setpoints, &mut present, o.command_timeout, &mut report.rejected_protocol)?;
            for (i, g) in got.iter().enumerate() {
                report.missed[i] += (!g) as u64;
            }
            world.set_leader_setpoint(setpoints[0]);
            let frame = recorder.is_some().then(|| crate::record::capture(&world, o.first_episode + e, &setpoints));
            world.advance(&setpoints[1..]);
            if let (Some(r), Some(mut f)) = (recorder.as_mut(), frame) {
                crate::record::complete(&mut f, &world);
                let ns = r.now_ns();
                r.frame(&f)?;
                let missed: u64 = report.missed.iter().sum();
                r.metrics(
                    "/simulator/metrics",
                    ns,
                    &[("missed_commands", missed as f64), ("steps", report.steps as f64)],
                )?;
                if let Some(sub) = &learner_metrics {
                    while let Some(m) = sub
                        .receive()
                        .map_err(|e| BusError::Iceoryx { context: "receive metrics".into(), message: e.to_string() })?
                    {
                        crate::record::learner_metrics(r, ns, m.payload())?;
                    }
                }
            }
            // G_Ave is of SPEC.md's g in every model (in one plane, without the separation term).
            for (f, s) in sums.iter_mut().enumerate() {
                *s += world.station_reward(f);
                if plane {
                    let rho = simulator::mdp::distance(&world.observe(f));
                    inside += (rho >= cfg.mdp.d1_m && rho <= cfg.mdp.d2_m) as u64;
                }
            }
            follower_steps += o.followers as u64;
            report.steps += 1;
        }
        if report.interrupted {
            break;
        }
        // The state after the last step: nothing to fly, but followers that learn send the
        // episode's last transition before they acknowledge, so none is in flight later.
        let end = tick_of(ep, world.step_index(), flags::EPISODE_END);
        publish(&ports, &world, end)?;
        let got =
            collect(&ports, &end, &mut setpoints, &mut present, o.command_timeout, &mut report.rejected_protocol)?;
        for (i, g) in got.iter().enumerate() {
            report.missed[i] += (!g) as u64;
        }
        last_tick = end;
        report.episode_means.push(sums.iter().map(|s| s / world.episode_steps() as f64).collect());
        if let Some(s) = world.separation_stats().filter(|_| plane) {
            one_plane.collisions += s.collisions;
            one_plane.episodes_with_collision += (s.collisions > 0) as u64;
            (los, substeps) = (los + s.los_follower_substeps, substeps + s.follower_substeps);
            one_plane.episode_min_separation.push(s.min_separation);
        }
    }
    if plane {
        one_plane.in_band = inside as f64 / follower_steps.max(1) as f64;
        one_plane.los = los as f64 / substeps.max(1) as f64;
        report.one_plane = Some(one_plane);
    }
    publish_shutdown(&ports, last_tick, n)?;
    if let Some(r) = recorder.as_mut()
        && let Some(sub) = &learner_metrics
    {
        // A learner still works through its queue when the flight ends: its last metrics
        // come after the last frame. Take them until none came for a moment.
        let ns = r.now_ns();
        let (start, mut last) = (Instant::now(), Instant::now());
        while last.elapsed() < Duration::from_millis(300) && start.elapsed() < Duration::from_secs(10) {
            while let Some(m) = sub
                .receive()
                .map_err(|e| BusError::Iceoryx { context: "receive metrics".into(), message: e.to_string() })?
            {
                crate::record::learner_metrics(r, ns, m.payload())?;
                last = Instant::now();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    if let Some(r) = recorder {
        let s = r.finish()?;
        eprintln!("simulator: recorded {} steps to {}", s.frames, s.path.display());
        report.live = s.live;
    }
    // The learner waits on transitions: wake it so that it sees the shutdown.
    ports.transition_ev.notify().map_err(|e| BusError::Iceoryx { context: "notify".into(), message: e.to_string() })?;
    let all: Vec<f64> = report.episode_means.iter().flatten().copied().collect();
    report.g_ave = simulator::mdp::g_ave(&all);
    Ok(report)
}

fn publish_shutdown(ports: &SimulatorPorts, last: Tick, n: usize) -> Result<(), BusError> {
    let tick = Tick { flags: flags::SHUTDOWN, step: last.step + 1, ..last };
    let sample = ports
        .state
        .loan_slice_uninit(n)
        .map_err(|e| BusError::Iceoryx { context: "loan".into(), message: e.to_string() })?;
    let sample = sample.write_from_fn(|i| UavState { tick, uav: i as u32, ..Default::default() });
    sample.send().map_err(|e| BusError::Iceoryx { context: "send shutdown".into(), message: e.to_string() })?;
    ports.state_ev.notify().map_err(|e| BusError::Iceoryx { context: "notify".into(), message: e.to_string() })?;
    Ok(())
}
