//! The follower process: on every tick it builds z (Eq. 2) from its own state, which the
//! simulator publishes, and the leader's broadcast, runs its policy, and sends its roll
//! setpoint to the simulator. In training mode it flies the learner's actor with
//! exploration and sends its transitions to the learner.

use follower::PolicyKind;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use messages::bus::{Bus, BusError, Hello, Ipc, Topic, deliver, send, wait};
use messages::outbox_file::{OutboxFile, OutboxOwner};
use messages::reliable::{Outbox, new_sender_id};
use messages::{DurableAck, RollCommand, Tick, TransitionMsg, check_protocol, flags};
use nn::Workspace;
use rand_chacha::ChaCha8Rng;
use simulator::{Observation, Purpose, SimConfig, mdp};
use simulator_process::episode_of;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Transitions a follower holds until the learner has them in a checkpoint, by default
/// (at most about 29 MB of 448-byte records; at 30 transitions per episode, 2,184 episodes
/// without a learner).
pub const DEFAULT_OUTBOX: usize = 65_536;

/// How long a follower waits for its state of a step whose broadcast came first (across
/// hosts); one that (re)joins mid-run misses one state and skips that step after this.
pub const STATE_GRACE: Duration = Duration::from_millis(250);

/// How long a follower, at the end of the run, waits for the learner to take what it holds.
pub const FLUSH_LIMIT: Duration = Duration::from_secs(10);

/// What the follower flies with.
#[derive(Debug, Clone)]
pub enum Mode {
    /// A fixed policy, no learning.
    Fly(PolicyKind),
    /// The learner's actor with Gaussian exploration (Eq. 9), sending its transitions to
    /// the learner and swapping in every newer weights blob the learner publishes. With
    /// `deterministic`, every step waits for the blob the learner publishes after the
    /// previous step (the learner's deterministic mode), instead of flying the newest one.
    Train { deterministic: bool },
}

#[derive(Debug, Clone)]
pub struct FollowerProcessOptions {
    pub run_id: String,
    /// UAV id, 1..=N.
    pub id: u32,
    pub mode: Mode,
    pub timeout: Duration,
    /// Train mode: transitions held until durable ([`DEFAULT_OUTBOX`]); when full, the
    /// oldest is dropped and counted.
    pub outbox: usize,
    /// Train mode: the sender number of its transitions (None: a random one). A restored
    /// outbox file's own number wins; where a file was there but could not be restored, a
    /// new random one is drawn (the learner may know this one already, further on).
    pub sender: Option<u64>,
    /// Train mode: the outbox's file ([`messages::outbox_file`]), if any.
    pub outbox_file: Option<std::path::PathBuf>,
    /// Set (by Ctrl-C or SIGTERM) to stop flying: a learning follower first gives the
    /// learner what its outbox holds (within [`FLUSH_LIMIT`]), then it reports.
    pub stop: Arc<AtomicBool>,
}

/// What one follower process did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FollowerReport {
    /// Its follower id.
    pub follower: u32,
    pub steps: u64,
    /// Transitions made (each counted once, however often it was sent again).
    pub transitions_sent: u64,
    /// Transitions dropped because the outbox was full (no learner took them for long):
    /// counted, never silently lost.
    pub transitions_dropped: u64,
    /// Sends made again (a learner that started again from its checkpoint, a gap).
    pub transitions_resent: u64,
    /// Transitions no learner had taken when this follower exited (lost with it).
    pub transitions_untaken: u64,
    /// This process's sender number (the learner counts what it took per sender).
    pub sender: u64,
    /// Newest weights version the follower flew with (Train mode).
    pub weights_version: u64,
    /// Broadcasts and states of another protocol version, refused.
    #[serde(default)]
    pub rejected_protocol: u64,
    /// Broadcasts and state slices the follower cannot use (a seed family this build does
    /// not know, a slice that misses a UAV in one plane), and weights blobs refused.
    #[serde(default)]
    pub rejected_malformed: u64,
    /// Stopped by a stop request (Ctrl-C, SIGTERM) before the run's shutdown.
    #[serde(default)]
    pub interrupted: bool,
    /// Acknowledgements of its sender number that claimed transitions it never numbered
    /// (a forgery, or a broken learner): refused, nothing forgotten for them.
    #[serde(default)]
    pub acks_refused: u64,
    /// Numbers its sender gave, over every process that went on from the outbox file (this
    /// one's `transitions_sent` and what the earlier ones made).
    #[serde(default)]
    pub transitions_numbered: u64,
    /// Transitions a killed process of this follower held, taken from the outbox file.
    #[serde(default)]
    pub transitions_restored: u64,
    /// Transitions of the outbox file not replayed (a refused file's, those before a corrupt
    /// record): counted, never sent.
    #[serde(default)]
    pub outbox_file_dropped: u64,
    /// Records of the outbox file that failed their checksum or were cut short.
    #[serde(default)]
    pub outbox_file_corrupt: u64,
}

/// Runs until the leader passes on the simulator's shutdown (or a stop request): set up,
/// then for every broadcast of the leader one step (hand-shake until the first), then the
/// report.
pub fn run(cfg: &SimConfig, o: &FollowerProcessOptions) -> Result<FollowerReport, BusError> {
    let mut report = FollowerReport { follower: o.id, ..Default::default() };
    let Some(mut f) = Follower::set_up(cfg, o)? else {
        return Ok(FollowerReport { interrupted: true, ..report });
    };
    loop {
        if let Some(h) = &mut f.hello {
            h.poke(&f.command, &f.command_ev)?;
        }
        wait(&f.broadcast_ev, o.timeout)?;
        if o.stop.load(Ordering::SeqCst) {
            eprintln!("follower {}: stopping: giving the learner what the outbox holds", o.id);
            report.interrupted = true;
            f.brain.finish(&mut report)?;
            return Ok(report);
        }
        if f.last_heard.elapsed() > o.timeout {
            return Err(BusError::Timeout {
                what: "no broadcast from the leader".into(),
                waited: o.timeout,
                hint: "is it still running?".into(),
            });
        }
        while let Some(b) = f.next_broadcast(&mut report)? {
            if b.tick.flags & flags::SHUTDOWN != 0 {
                f.brain.finish(&mut report)?;
                return Ok(report);
            }
            f.step(&b, &mut report)?;
        }
    }
}

fn rx(e: iceoryx2::port::ReceiveError) -> BusError {
    BusError::Iceoryx { context: "receive".into(), message: e.to_string() }
}

/// One follower process: its ports, what flies it, and what it knows of the step.
struct Follower<'a> {
    cfg: &'a SimConfig,
    o: &'a FollowerProcessOptions,
    states: Subscriber<Ipc, [messages::UavState], ()>,
    broadcasts: Subscriber<Ipc, messages::LeaderBroadcast, ()>,
    broadcast_ev: Listener<Ipc>,
    state_ev: Listener<Ipc>,
    command: Publisher<Ipc, RollCommand, ()>,
    command_ev: Notifier<Ipc>,
    /// Until the first broadcast: the simulator has not heard of this follower yet.
    hello: Option<Hello>,
    brain: Brain,
    /// Its own newest state.
    own: Option<messages::UavState>,
    /// In one plane (SPEC-FLOCK.md) the policy sees its neighbours: every UAV's state of
    /// the step, from the same slice as its own.
    plane: Option<OnePlane>,
    everyone: Vec<messages::UavState>,
    last_heard: Instant,
    /// The process's node (last: its ports go before it).
    _bus: Bus,
}

impl<'a> Follower<'a> {
    /// The run's ports and the brain (a learning follower waits for the learner's first
    /// weights); None if stopped while waiting.
    fn set_up(cfg: &'a SimConfig, o: &'a FollowerProcessOptions) -> Result<Option<Follower<'a>>, BusError> {
        let bus = Bus::new(&o.run_id)?;
        if !bus.wait_for_services_unless(o.timeout, || o.stop.load(Ordering::SeqCst))? {
            return Ok(None);
        }
        // (The ports first: what comes while a learning follower waits for weights waits
        // for it in their buffers.)
        let (states, broadcasts) = (bus.state_subscriber()?, bus.broadcast_subscriber()?);
        let (broadcast_ev, state_ev) = (bus.listener(Topic::Broadcast)?, bus.listener(Topic::State)?);
        let (command, command_ev) = (bus.command_publisher()?, bus.notifier(Topic::Command)?);
        let brain = match &o.mode {
            Mode::Fly(kind) => Brain::Fly { kind: kind.clone(), policy: None },
            Mode::Train { deterministic } => match Learning::connect(&bus, cfg, o, *deterministic)? {
                Some(l) => Brain::Learn(Box::new(l)),
                None => return Ok(None),
            },
        };
        Ok(Some(Follower {
            states,
            broadcasts,
            broadcast_ev,
            state_ev,
            command,
            command_ev,
            hello: Some(Hello::new(o.id)),
            brain,
            own: None,
            plane: cfg.flock.same_altitude.then(|| OnePlane::new(cfg)),
            everyone: Vec::new(),
            last_heard: Instant::now(),
            _bus: bus,
            cfg,
            o,
        }))
    }

    /// The next broadcast of this protocol waiting (another protocol's, bridged by a
    /// gateway from a peer of another version, is refused and counted).
    fn next_broadcast(&mut self, report: &mut FollowerReport) -> Result<Option<messages::LeaderBroadcast>, BusError> {
        while let Some(b) = self.broadcasts.receive().map_err(rx)? {
            let b = *b.payload();
            if check_protocol(&b.tick).is_err() {
                report.rejected_protocol += 1;
                continue;
            }
            self.last_heard = Instant::now();
            self.hello = None;
            return Ok(Some(b));
        }
        Ok(None)
    }

    /// Waits a moment for its own state of broadcast `b`'s step: the simulator published the
    /// step's states before the leader read them, so it is in the buffer or (across hosts,
    /// where the broadcast can overtake it) on its way.
    fn own_state_of(&mut self, b: &messages::LeaderBroadcast, report: &mut FollowerReport) -> Result<(), BusError> {
        let grace = Instant::now() + STATE_GRACE;
        while self.own.is_none_or(|s| !s.tick.same_step(&b.tick)) {
            let Some(sample) = self.states.receive().map_err(rx)? else {
                let left = grace.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                wait(&self.state_ev, left)?;
                continue;
            };
            if let Some(s) = sample.payload().iter().find(|s| s.uav == self.o.id) {
                if check_protocol(&s.tick).is_err() {
                    report.rejected_protocol += 1;
                    continue;
                }
                self.own = Some(*s);
                if self.plane.is_some() {
                    self.everyone.clear();
                    self.everyone.extend_from_slice(sample.payload());
                }
            }
        }
        Ok(())
    }

    /// One step: z (Eq. 2; in one plane with the neighbour slots), the policy's command,
    /// sent to the simulator.
    fn step(&mut self, b: &messages::LeaderBroadcast, report: &mut FollowerReport) -> Result<(), BusError> {
        let id = self.o.id;
        self.own_state_of(b, report)?;
        // A follower that (re)joins mid-run can see a broadcast whose state went out before
        // it subscribed: it skips that step (the simulator holds its setpoint).
        let Some(me) = self.own.filter(|s| s.tick.same_step(&b.tick)) else { return Ok(()) };
        // A broadcast of no seed family this build knows: refused and counted.
        let Some(ep) = episode_of(&b.tick) else {
            report.rejected_malformed += 1;
            return Ok(());
        };
        let leader = simulator_process::leader_kinematic(b);
        let mine = simulator_process::kinematic(&me);
        let z = mdp::observe(&leader, b.setpoint, &mine);
        // In one plane: the whole observation, or (a slice that does not hold every UAV
        // once) the step is refused and counted, and the simulator holds the setpoint.
        let wide = match self.plane.as_ref().map(|p| p.observation(&z, &self.everyone, id)).transpose() {
            Ok(w) => w,
            Err(why) => {
                if report.rejected_malformed == 0 {
                    eprintln!("follower {id}: refused the states of a step: {why} (counted, flying on)");
                }
                report.rejected_malformed += 1;
                return Ok(());
            }
        };
        let c = match &mut self.brain {
            Brain::Fly { kind, policy } => {
                if b.tick.flags & flags::EPISODE_START != 0 || policy.is_none() {
                    *policy = Some(kind.build(self.cfg, ep, id));
                }
                let policy = policy.as_mut().expect("built above");
                match &wide {
                    None => policy.command(&z),
                    Some((w, _)) => policy.command(w),
                }
            }
            Brain::Learn(l) => {
                let sent = match &wide {
                    None => l.step(&b.tick, ep, &z, None)?,
                    Some((w, penalty)) => l.step(&b.tick, ep, w, Some(*penalty))?,
                };
                if sent {
                    report.transitions_sent += 1;
                }
                l.command
            }
        };
        let msg = RollCommand {
            tick: b.tick,
            uav: id,
            _pad: 0,
            setpoint: c.setpoint,
            action: c.action,
            weights_version: self.brain.version(),
        };
        send(&self.command, &self.command_ev, msg)?;
        report.steps += 1;
        Ok(())
    }
}

/// SPEC-FLOCK.md's observation over processes: z, then the neighbour slots built from
/// every UAV's state in the simulator's slice, as `World::observe_into` builds them; and
/// the reward's separation term at that state, as `World::reward` computes it.
struct OnePlane {
    params: simulator::flock::FlockParams,
}

impl OnePlane {
    fn new(cfg: &SimConfig) -> Self {
        OnePlane { params: simulator::flock::FlockParams::new(&cfg.flock) }
    }

    /// Refused (a word why) when the slice does not hold every UAV of the run once.
    fn observation(&self, z: &Observation, slice: &[messages::UavState], me: u32) -> Result<(Vec<f64>, f64), String> {
        // The slots index UAVs by id (0 = the leader): the slice must hold every one.
        let n = slice.len();
        let (mut x, mut y, mut psi, mut phi) = (vec![f64::NAN; n], vec![f64::NAN; n], vec![0.0; n], vec![0.0; n]);
        for s in slice {
            let i = s.uav as usize;
            if i >= n {
                return Err(format!("UAV id {i} in a slice of {n} states"));
            }
            (x[i], y[i], psi[i], phi[i]) = (s.x, s.y, s.psi, s.phi);
        }
        if x.iter().any(|v| v.is_nan()) || me as usize >= n {
            return Err(format!("the slice of {n} states misses a UAV (follower {me} needs all of them in one plane)"));
        }
        let u = simulator::flock::Uavs { x: &x, y: &y, psi: &psi, phi: &phi };
        let out = simulator::flock::observation(z, u, me as usize, &self.params);
        Ok((out, simulator::flock::separation_penalty(&x, &y, me as usize, &self.params)))
    }
}

enum Brain {
    Fly { kind: PolicyKind, policy: Option<Box<dyn follower::FollowerPolicy>> },
    Learn(Box<Learning>),
}

impl Brain {
    fn version(&self) -> u64 {
        match self {
            Brain::Fly { .. } => 0,
            Brain::Learn(l) => l.version,
        }
    }

    /// The end of the run (or a stop): a learning follower gives the learner what it holds
    /// and reports its outbox.
    fn finish(&mut self, report: &mut FollowerReport) -> Result<(), BusError> {
        if let Brain::Learn(l) = self {
            l.flush()?;
            report.weights_version = l.version;
            report.transitions_dropped = l.outbox.dropped_full;
            report.transitions_resent = l.outbox.resent;
            report.transitions_untaken = l.outbox.untaken();
            report.sender = l.outbox.sender();
            report.acks_refused = l.outbox.acks_refused;
            report.transitions_numbered = l.outbox.numbered();
            (report.transitions_restored, report.outbox_file_dropped, report.outbox_file_corrupt) = l.restored;
            // Everything durable at the learner: the file has nothing left to give.
            if l.outbox.is_empty()
                && let Some(f) = l.file.take()
            {
                f.remove()?;
            }
            report.rejected_malformed += l.weights.rejected;
        }
        Ok(())
    }
}

/// The learning follower: the actor as the learner last published it, exploration, and
/// the transition of the previous step waiting for its reward and next state.
struct Learning {
    id: u32,
    /// The newest weights blob, in shared memory, and the actor's shape to run it with.
    weights: crate::weights::LiveWeights,
    weights_ev: Listener<Ipc>,
    /// Deterministic mode: the version flown last (each step needs the next one).
    lockstep: Option<Option<u64>>,
    timeout: Duration,
    stop: Arc<AtomicBool>,
    transitions: Publisher<Ipc, TransitionMsg, ()>,
    transition_ev: Notifier<Ipc>,
    /// Every transition until the learner has it in a checkpoint.
    outbox: Outbox<TransitionMsg>,
    /// The outbox's copy in a file, if asked for (`--outbox-file`).
    file: Option<OutboxFile>,
    /// From the file at the start: transitions restored, dropped, corrupt records.
    restored: (u64, u64, u64),
    acks: Subscriber<Ipc, [DurableAck], ()>,
    ws: Workspace,
    scale: Vec<f32>,
    version: u64,
    sigma: f64,
    explore: Option<(u64, ChaCha8Rng)>,
    /// False once the learner stopped taking transitions (until it takes one again).
    learner_patient: bool,
    pending: Option<(Tick, Vec<f64>, f32, u64)>,
    reward: mdp::RewardParams,
    action_bound: f64,
    roll_bound: f64,
    command: follower::RollDecision,
}

/// The outbox a learning follower starts with: what a killed process of it held, from the
/// outbox file (with its sender number), or an empty one.
fn open_outbox(
    o: &FollowerProcessOptions,
) -> Result<(Outbox<TransitionMsg>, Option<OutboxFile>, (u64, u64, u64)), BusError> {
    let cap = o.outbox.max(1);
    let Some(path) = &o.outbox_file else {
        return Ok((Outbox::new(o.sender.unwrap_or_else(new_sender_id), cap), None, (0, 0, 0)));
    };
    let existed = path.exists();
    let owner = OutboxOwner { run_id: o.run_id.clone(), follower: o.id, protocol: messages::PROTOCOL_VERSION };
    let (mut file, r) = OutboxFile::open(path, &owner, cap)?;
    if let Some(why) = &r.refused {
        eprintln!(
            "follower {}: the outbox file {} is {why}: refused, starting empty ({} transition(s) dropped)",
            o.id,
            path.display(),
            r.dropped
        );
    }
    if r.corrupt > 0 {
        eprintln!(
            "follower {}: the outbox file {} had {} corrupt record(s): {} transition(s) not replayed",
            o.id,
            path.display(),
            r.corrupt,
            r.dropped
        );
    }
    let counts = (r.held.len() as u64, r.dropped, r.corrupt);
    let outbox = match r.sender {
        Some(sender) => Outbox::restore(sender, cap, r.front, r.held),
        // A file that was there but gave nothing to go on with: the given number may be
        // known to the learner already (numbered further than 0), so a new one.
        None if existed => Outbox::new(new_sender_id(), cap),
        None => Outbox::new(o.sender.unwrap_or_else(new_sender_id), cap),
    };
    if r.sender.is_none() {
        file.set_sender(outbox.sender())?;
    }
    if counts.0 > 0 {
        eprintln!("follower {}: going on with {} transition(s) of the outbox file", o.id, counts.0);
    }
    Ok((outbox, Some(file), counts))
}

impl Learning {
    fn connect(
        bus: &Bus,
        cfg: &SimConfig,
        o: &FollowerProcessOptions,
        deterministic: bool,
    ) -> Result<Option<Learning>, BusError> {
        let mut l = Learning {
            id: o.id,
            // Whatever actor the learner trains: its shape comes with every blob.
            weights: crate::weights::LiveWeights::subscribe(bus, o.id)?.expecting_inputs(cfg.inputs()),
            weights_ev: bus.listener(Topic::Weights)?,
            lockstep: deterministic.then_some(None),
            timeout: o.timeout,
            stop: o.stop.clone(),
            transitions: bus.transition_publisher()?,
            transition_ev: bus.notifier(Topic::Transition)?,
            outbox: Outbox::new(1, 1),
            file: None,
            restored: (0, 0, 0),
            acks: bus.ack_subscriber()?,
            ws: Workspace::new(),
            // SPEC.md's scale for z, then the neighbour slots as they come (at network scale).
            scale: {
                let mut scale = nn::spec_input_scale();
                scale.resize(cfg.inputs(), 1.0);
                scale
            },
            version: 0,
            sigma: 0.0,
            explore: None,
            learner_patient: true,
            pending: None,
            reward: cfg.mdp.reward_params(),
            action_bound: cfg.mdp.action_bound(),
            roll_bound: cfg.mdp.roll_bound(),
            command: follower::RollDecision { action: 0.0, setpoint: 0.0 },
        };
        (l.outbox, l.file, l.restored) = open_outbox(o)?;
        // The learner publishes its initial actor before anything flies: wait for it.
        let start = std::time::Instant::now();
        while !l.refresh_weights()? {
            if o.stop.load(Ordering::SeqCst) {
                return Ok(None);
            }
            if start.elapsed() > o.timeout {
                return Err(BusError::Timeout {
                    what: format!("follower {}: no weights from a learner", o.id),
                    waited: o.timeout,
                    hint: "start the learner process".into(),
                });
            }
            wait(&l.weights_ev, o.timeout)?;
        }
        Ok(Some(l))
    }

    /// Takes the newest blob the learner has published, if any is new; true if one was.
    fn refresh_weights(&mut self) -> Result<bool, BusError> {
        let Some(h) = self.weights.take_newest()? else { return Ok(false) };
        self.version = h.version;
        self.sigma = h.sigma;
        Ok(true)
    }

    /// Reads the learner's acknowledgements (forgets what is durable, goes back to what it
    /// misses), then sends what the outbox holds unsent, as far as the learner takes it.
    fn pump(&mut self) -> Result<(), BusError> {
        let now = Instant::now();
        let rx = |e: iceoryx2::port::ReceiveError| BusError::Iceoryx {
            context: "receive acks".into(),
            message: e.to_string(),
        };
        let front = self.outbox.front();
        while let Some(s) = self.acks.receive().map_err(rx)? {
            if let Some(a) = s.payload().iter().find(|a| a.sender == self.outbox.sender()) {
                self.outbox.ack(&a.ack(), now);
            }
        }
        if self.outbox.front() > front
            && let Some(f) = &mut self.file
        {
            f.forget_below(self.outbox.front(), self.outbox.held())?;
        }
        self.outbox.resend_if_stalled(now);
        // At most a learner's buffer's worth at a time (a rewind may hold many more).
        for (h, mut t) in self.outbox.to_put(512, now) {
            (t.sender, t.seq, t.floor) = (h.sender, h.seq, h.floor);
            if !deliver(&self.transitions, &self.transition_ev, t, &mut self.learner_patient)? {
                // No learner takes it now: it stays in the outbox for the next one.
                self.outbox.unput(h.seq);
                break;
            }
        }
        Ok(())
    }

    /// The end of the run: sends what is left until the learner has taken everything (or
    /// [`FLUSH_LIMIT`] passed).
    fn flush(&mut self) -> Result<(), BusError> {
        let start = Instant::now();
        loop {
            self.pump()?;
            if self.outbox.all_taken() || start.elapsed() > FLUSH_LIMIT {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// One step: send the previous step's transition now that its reward and next state
    /// are known (true if there was one), and choose this step's command (none is due at
    /// the end of an episode; the ack carries the last one).
    /// `z` is the whole observation (6 values, or 6 + 5 k in one plane); `penalty` the
    /// separation term of the reward at this state in one plane.
    fn step(
        &mut self,
        tick: &Tick,
        ep: simulator::EpisodeId,
        z: &[f64],
        penalty: Option<f64>,
    ) -> Result<bool, BusError> {
        let mut sent = false;
        // The previous step's transition, now that its reward and next state are known.
        if let Some((prev, z_prev, a_prev, v_prev)) = self.pending.take()
            && prev.family == tick.family
            && prev.seed == tick.seed
            && prev.episode == tick.episode
            && prev.step + 1 == tick.step
        {
            // Eq. 5 from the state reached (less the separation term in one plane).
            let z6: &Observation = z[..6].try_into().expect("an observation starts with z1..z6");
            let g = mdp::reward(z6, &self.reward);
            let mut t = TransitionMsg {
                tick: prev,
                follower: self.id,
                action: a_prev,
                reward: penalty.map_or(g, |p| g - p) as f32,
                weights_version: v_prev,
                ..Default::default()
            };
            t.set_observations(&z_prev, z);
            self.outbox.push(t);
            // In the file before it goes: a SIGKILL from here on loses nothing.
            if let Some(f) = &mut self.file {
                f.append(self.outbox.numbered() - 1, &t)?;
            }
            sent = true;
        }
        self.pump()?;
        if tick.flags & flags::EPISODE_END != 0 {
            return Ok(sent);
        }
        self.refresh_weights()?;
        if let Some(last) = self.lockstep {
            // The learner publishes one blob per step, after every follower's transition of
            // the previous step: fly exactly that one.
            let start = std::time::Instant::now();
            while last.is_some_and(|v| self.version <= v) {
                // A stop request: the step flies the blob it has, the loop then stops.
                if self.stop.load(Ordering::SeqCst) {
                    break;
                }
                if start.elapsed() > self.timeout {
                    return Err(BusError::Timeout {
                        what: format!(
                            "follower {} (deterministic): no weights after version {}",
                            self.id, self.version
                        ),
                        waited: self.timeout,
                        hint: "is the learner running with --deterministic?".into(),
                    });
                }
                wait(&self.weights_ev, self.timeout)?;
                self.refresh_weights()?;
            }
            self.lockstep = Some(Some(self.version));
        }
        if self.explore.as_ref().is_none_or(|(e, _)| *e != tick.episode) || tick.flags & flags::EPISODE_START != 0 {
            self.explore = Some((tick.episode, ep.stream(self.id, Purpose::Exploration)));
        }
        let input: Vec<f32> = z.iter().zip(&self.scale).map(|(v, s)| (*v as f32) * s).collect();
        // `connect` waited for the first blob, so one is always held.
        let (actor, params) = self.weights.actor().expect("connect() waited for a blob it could take");
        let mu = actor.forward_with(params, &input, 1, &mut self.ws)[0];
        let explored = mdp::explore(mu, self.sigma, &mut self.explore.as_mut().expect("set above").1);
        self.command = follower::RollDecision {
            action: explored.roll_command(self.action_bound),
            setpoint: explored.setpoint(z[3], self.action_bound, self.roll_bound),
        };
        self.pending = Some((*tick, z.to_vec(), explored.action, self.version));
        Ok(sent)
    }
}
