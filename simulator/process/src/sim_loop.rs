//! The simulator process: owns the plant, steps every UAV in lockstep with the commands
//! that the leader and follower processes send over iceoryx2.
//!
//! A tick is one control step: publish every UAV's state (one `[UavState]` slice), then
//! block on the command event until the leader and every follower have sent their roll
//! setpoint for this step, or until the command timeout: a UAV whose command is missing
//! holds its last setpoint and the miss is counted. Then fly the period. The order is the
//! in-process `World::step`'s, so a lockstep run flies the same trajectories.

use crate::bridge::tick_of;
use iceoryx2::port::subscriber::Subscriber;
use messages::bus::{Bus, BusError, Ipc, SimulatorPorts, refresh, wait};
use messages::{LearnerMetricsMsg, RollCommand, Tick, UavState, check_protocol, flags};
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
    let mut run = Run::set_up(cfg, o)?;
    run.hand_shake()?;
    run.wait_for_live_viewers();
    run.fly()?;
    run.finish()
}

/// A run of the simulator process: its ports and recording, and what it has flown so far.
struct Run<'a> {
    cfg: &'a SimConfig,
    o: &'a SimProcessOptions,
    /// UAVs, the leader included.
    n: usize,
    recorder: Option<recording::Recorder>,
    /// A recording also holds the learner's metrics (a fly run has no learner: none come).
    learner_metrics: Option<Subscriber<Ipc, LearnerMetricsMsg, ()>>,
    ports: SimulatorPorts,
    _bus: Bus,
    report: SimReport,
    one_plane: OnePlaneTally,
    /// This step's setpoints (index 0: the leader), and who answered the last step.
    setpoints: Vec<f64>,
    present: Vec<bool>,
    last_tick: Tick,
}

/// SPEC-FLOCK.md's counts over the run, from which [`OnePlaneReport`]'s fractions come.
#[derive(Default)]
struct OnePlaneTally {
    inside: u64,
    follower_steps: u64,
    los: u64,
    substeps: u64,
    report: OnePlaneReport,
}

/// Real time: step k of the run starts at start + k * period / speed-up.
struct Pace {
    start: Instant,
    period: Duration,
    ticks: u32,
}

impl Pace {
    /// Sleeps until the next step is due.
    fn wait_turn(&mut self) {
        let due = self.start + self.period * self.ticks;
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        self.ticks += 1;
    }
}

impl<'a> Run<'a> {
    /// Everything that can fail before a process is waited for: the recording's file, the
    /// live view's address, the run's services.
    fn set_up(cfg: &'a SimConfig, o: &'a SimProcessOptions) -> Result<Run<'a>, ProcessError> {
        let bus = Bus::new(&o.run_id)?;
        let n = o.followers + 1;
        // Before anything starts: a path that cannot be written fails at once.
        let mut recorder = o
            .record
            .as_deref()
            .map(|p| recording::Recorder::create(p, crate::record::record_config(cfg)))
            .transpose()?;
        // The live view binds before anything starts too: an address that is taken fails here.
        if let (Some(r), Some(l)) = (recorder.as_mut(), &o.live) {
            let addr = r.serve(l)?;
            eprintln!("simulator: live view on ws://{addr} (Foxglove: Open connection, Foxglove WebSocket)");
        }
        let ports = bus.create_services(n)?;
        let learner_metrics = if recorder.is_some() { Some(bus.metrics_subscriber()?) } else { None };
        Ok(Run {
            cfg,
            o,
            n,
            recorder,
            learner_metrics,
            ports,
            _bus: bus,
            report: SimReport { missed: vec![0; n], ..SimReport::default() },
            one_plane: OnePlaneTally::default(),
            setpoints: vec![0.0; n],
            present: vec![true; n],
            last_tick: tick_of(o.episode(0), 0, 0),
        })
    }

    /// Waits for the leader's and every follower's hello (a stop request ends the run).
    fn hand_shake(&mut self) -> Result<(), ProcessError> {
        let o = self.o;
        let started = handshake(&self.ports, self.n, o.start_timeout, &mut self.report.rejected_protocol, &o.stop)?;
        if started {
            eprintln!("simulator: run {}: the leader and {} follower(s) connected", o.run_id, o.followers);
        }
        self.report.interrupted = !started;
        Ok(())
    }

    /// A live client can subscribe to every channel before the first step, and may be waited for.
    fn wait_for_live_viewers(&mut self) {
        let o = self.o;
        let Some(r) = self.recorder.as_mut().filter(|_| o.live.is_some()) else { return };
        // The learner's metrics too (a fly run has none: its clients see the topic empty).
        let channels = r.declare(self.n as u32, &["/simulator/metrics", "/learner/metrics"]);
        if !o.live_wait.is_zero() {
            if r.wait_for_viewers(channels * o.live_clients as usize, o.live_wait) {
                eprintln!("simulator: {} live client(s) subscribed to the {channels} channels; flying", o.live_clients);
            } else {
                eprintln!("simulator: not every live client subscribed within {:?}; flying on", o.live_wait);
            }
        }
    }

    /// Every episode, until a stop request.
    fn fly(&mut self) -> Result<(), ProcessError> {
        let speedup = self.o.realtime;
        let mut pace = speedup.map(|k| Pace {
            start: Instant::now(),
            period: Duration::from_secs_f64(self.cfg.uav.control_period_s / k),
            ticks: 0,
        });
        for e in 0..self.o.episodes {
            if self.report.interrupted {
                break;
            }
            self.fly_episode(e, &mut pace)?;
        }
        Ok(())
    }

    /// Episode `e` of the run, step by step, then its end (unless a stop request came).
    fn fly_episode(&mut self, e: u64, pace: &mut Option<Pace>) -> Result<(), ProcessError> {
        let ep = self.o.episode(e);
        let mut world = World::new(self.cfg, self.o.followers, ep, self.o.start);
        let mut sums = vec![0.0; self.o.followers];
        self.setpoints.iter_mut().for_each(|s| *s = 0.0);
        while !world.is_done() {
            if self.o.stop.load(Ordering::SeqCst) {
                eprintln!(
                    "simulator: stopping: the run ends after {} step(s), the shutdown goes out",
                    self.report.steps
                );
                self.report.interrupted = true;
                return Ok(());
            }
            if let Some(p) = pace {
                p.wait_turn();
            }
            self.step(&mut world, e, &mut sums)?;
        }
        self.end_episode(&world, &sums)
    }

    /// One control step: states out, commands in, the period flown, recorded, counted.
    fn step(&mut self, world: &mut World, e: u64, sums: &mut [f64]) -> Result<(), ProcessError> {
        let step = world.step_index();
        let tick = tick_of(world.episode(), step, if step == 0 { flags::EPISODE_START } else { 0 });
        publish(&self.ports, world, tick)?;
        self.collect_commands(&tick)?;
        world.set_leader_setpoint(self.setpoints[0]);
        let frame =
            self.recorder.is_some().then(|| crate::record::capture(world, self.o.first_episode + e, &self.setpoints));
        world.advance(&self.setpoints[1..]);
        if let Some(f) = frame {
            self.record_step(f, world)?;
        }
        // G_Ave is of SPEC.md's g in every model (in one plane, without the separation term).
        let (cfg, t) = (self.cfg, &mut self.one_plane);
        for (f, s) in sums.iter_mut().enumerate() {
            *s += world.station_reward(f);
            if cfg.flock.same_altitude {
                let rho = simulator::mdp::distance(&world.observe(f));
                t.inside += (rho >= cfg.mdp.d1_m && rho <= cfg.mdp.d2_m) as u64;
            }
        }
        t.follower_steps += self.o.followers as u64;
        self.report.steps += 1;
        Ok(())
    }

    /// Takes the commands of `tick` into the setpoints and counts the missing ones.
    fn collect_commands(&mut self, tick: &Tick) -> Result<(), ProcessError> {
        let r = &mut self.report;
        let got = collect(
            &self.ports,
            tick,
            &mut self.setpoints,
            &mut self.present,
            self.o.command_timeout,
            &mut r.rejected_protocol,
        )?;
        for (i, g) in got.iter().enumerate() {
            r.missed[i] += (!g) as u64;
        }
        Ok(())
    }

    /// The step's frame, the simulator's counts and the learner's metrics that came.
    fn record_step(&mut self, mut f: recording::Frame, world: &World) -> Result<(), ProcessError> {
        let Some(r) = self.recorder.as_mut() else { return Ok(()) };
        crate::record::complete(&mut f, world);
        let ns = r.now_ns();
        r.frame(&f)?;
        let missed: u64 = self.report.missed.iter().sum();
        r.metrics(
            "/simulator/metrics",
            ns,
            &[("missed_commands", missed as f64), ("steps", self.report.steps as f64)],
        )?;
        if let Some(sub) = &self.learner_metrics {
            take_learner_metrics(r, sub, ns)?;
        }
        Ok(())
    }

    /// The state after the last step: nothing to fly, but followers that learn send the
    /// episode's last transition before they acknowledge, so none is in flight later.
    fn end_episode(&mut self, world: &World, sums: &[f64]) -> Result<(), ProcessError> {
        let end = tick_of(world.episode(), world.step_index(), flags::EPISODE_END);
        publish(&self.ports, world, end)?;
        self.collect_commands(&end)?;
        self.last_tick = end;
        self.report.episode_means.push(sums.iter().map(|s| s / world.episode_steps() as f64).collect());
        if let Some(s) = world.separation_stats().filter(|_| self.cfg.flock.same_altitude) {
            let t = &mut self.one_plane;
            t.report.collisions += s.collisions;
            t.report.episodes_with_collision += (s.collisions > 0) as u64;
            (t.los, t.substeps) = (t.los + s.los_follower_substeps, t.substeps + s.follower_substeps);
            t.report.episode_min_separation.push(s.min_separation);
        }
        Ok(())
    }

    /// The shutdown to every process, the learner's last metrics, the recording finished,
    /// the report.
    fn finish(mut self) -> Result<SimReport, ProcessError> {
        if self.cfg.flock.same_altitude {
            let t = self.one_plane;
            let in_band = t.inside as f64 / t.follower_steps.max(1) as f64;
            let los = t.los as f64 / t.substeps.max(1) as f64;
            self.report.one_plane = Some(OnePlaneReport { in_band, los, ..t.report });
        }
        publish_shutdown(&self.ports, self.last_tick, self.n)?;
        if let Some(r) = self.recorder.as_mut()
            && let Some(sub) = &self.learner_metrics
        {
            // A learner still works through its queue when the flight ends: its last metrics
            // come after the last frame. Take them until none came for a moment.
            let ns = r.now_ns();
            let (start, mut last) = (Instant::now(), Instant::now());
            while last.elapsed() < Duration::from_millis(300) && start.elapsed() < Duration::from_secs(10) {
                if take_learner_metrics(r, sub, ns)? > 0 {
                    last = Instant::now();
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        if let Some(r) = self.recorder.take() {
            let s = r.finish()?;
            eprintln!("simulator: recorded {} steps to {}", s.frames, s.path.display());
            self.report.live = s.live;
        }
        // The learner waits on transitions: wake it so that it sees the shutdown.
        self.ports
            .transition_ev
            .notify()
            .map_err(|e| BusError::Iceoryx { context: "notify".into(), message: e.to_string() })?;
        let mut report = std::mem::take(&mut self.report);
        let all: Vec<f64> = report.episode_means.iter().flatten().copied().collect();
        report.g_ave = simulator::mdp::g_ave(&all);
        Ok(report)
    }
}

/// Records the learner's metrics that came (at simulated time `ns`); returns how many.
fn take_learner_metrics(
    r: &mut recording::Recorder,
    sub: &Subscriber<Ipc, LearnerMetricsMsg, ()>,
    ns: u64,
) -> Result<usize, ProcessError> {
    let mut taken = 0;
    while let Some(m) =
        sub.receive().map_err(|e| BusError::Iceoryx { context: "receive metrics".into(), message: e.to_string() })?
    {
        crate::record::learner_metrics(r, ns, m.payload())?;
        taken += 1;
    }
    Ok(taken)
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
