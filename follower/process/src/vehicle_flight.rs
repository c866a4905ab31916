//! A follower flying a MAVLink vehicle (the JSBSim plant, or a PX4 in offboard mode) with
//! the same policy code as in the kinematic simulator. It wakes on each leader broadcast
//! (from a leader process on this host, or from another host through the gateway), reads
//! its own vehicle's newest state, builds z (Eq. 2), and flies the phase's roll: MISSION,
//! straight on at its start heading; OFFBOARD, its policy; RETURN, home. Between broadcasts
//! it keeps the setpoint flowing; a lost vehicle link gives wings level within the link
//! timeout (2 s), a silent leader wings level after three periods. At start it takes its
//! vehicle into PX4's OFFBOARD mode the PX4 way (setpoints streaming, then the mode command,
//! confirmed from HEARTBEAT: `Pilot::engage_offboard`), and after a lost link it takes it back.
//!
//! Every decision goes to a CSV flight log (`LOG_HEADER`), from which `flock formation`
//! makes the recording and the figures.

use anyhow::{Context, Result, bail};
use follower::PolicyKind;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use messages::bus::{Bus, Ipc, Topic, send, wait};
use messages::{LeaderBroadcast, RollCommand, check_protocol, flags};
use simulator::phases::{Phase, scripted_roll};
use simulator::{SimConfig, UavState, mdp};
use simulator_process::{PhaseFlags, episode_of};
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use vehicle::{GeoPoint, Handshake, LinkConfig, Pilot};

#[derive(Debug, Clone)]
pub struct VehicleFollowerOptions {
    pub run_id: String,
    /// UAV id, 1..=N.
    pub id: u32,
    pub policy: PolicyKind,
    pub link: LinkConfig,
    /// A shared geodetic origin (several real vehicles), or None for the vehicle's local frame.
    pub origin: Option<GeoPoint>,
    /// How many times faster than real time the vehicles fly (1 for real aircraft).
    pub speedup: f64,
    /// Lockstep (a plant that advances one control period per setpoint): every broadcast
    /// is answered, in order, from the state the previous setpoint led to, with exactly one
    /// setpoint (no stream, no failsafe: time stands still between steps).
    pub lockstep: bool,
    /// The flight log (CSV, `LOG_HEADER`).
    pub log: Option<PathBuf>,
    /// How long to wait for the run's services and the vehicle at start, and how long a
    /// silent leader is waited for before the follower gives up (wings level meanwhile).
    pub timeout: Duration,
    /// In one plane (SPEC-FLOCK.md): the flock's followers, who share their vehicles'
    /// states for each other's neighbour slots (None: SPEC.md's 6-value observation).
    pub flock_followers: Option<u32>,
    /// Set (by Ctrl-C or SIGTERM) to stop: the vehicle is commanded wings level (in real
    /// time), the flight log flushed, and the follower reports.
    pub stop: Arc<AtomicBool>,
}

/// In one plane on vehicles: every follower shares its vehicle's state of each step on the
/// run's state service (a slice of one) and builds its neighbour slots from the others'
/// (the leader's from its broadcast). In lockstep it waits for every other follower's state
/// of the step; in real time for up to half a period, then flies with the newest it has.
struct Peers {
    publisher: Publisher<Ipc, [messages::UavState], ()>,
    subscriber: Subscriber<Ipc, [messages::UavState], ()>,
    listener: Listener<Ipc>,
    notifier: Notifier<Ipc>,
    /// The newest state heard of each UAV id (0, the leader, unused).
    latest: Vec<Option<messages::UavState>>,
    params: simulator::flock::FlockParams,
}

impl Peers {
    fn open(bus: &Bus, cfg: &SimConfig, followers: u32) -> Result<Peers> {
        Ok(Peers {
            publisher: bus.peer_state_publisher()?,
            subscriber: bus.state_subscriber()?,
            listener: bus.listener(Topic::State)?,
            notifier: bus.notifier(Topic::State)?,
            latest: vec![None; followers as usize + 1],
            params: simulator::flock::FlockParams::new(&cfg.flock),
        })
    }

    fn share(&self, tick: messages::Tick, id: u32, me: &UavState) -> Result<()> {
        let s = messages::UavState { tick, uav: id, x: me.x, y: me.y, psi: me.psi, phi: me.phi, ..Default::default() };
        let sample = self.publisher.loan_slice_uninit(1).map_err(|e| anyhow::anyhow!("loan a state: {e}"))?;
        sample.write_from_fn(|_| s).send().map_err(|e| anyhow::anyhow!("send the state: {e}"))?;
        self.notifier.notify().map_err(|e| anyhow::anyhow!("notify the state: {e}"))?;
        Ok(())
    }

    /// Takes the states that came; waits until every other follower's of `tick`'s step is
    /// in, or `patience` passed.
    fn gather(&mut self, tick: &messages::Tick, id: u32, patience: Duration) -> Result<()> {
        let deadline = Instant::now() + patience;
        loop {
            while let Some(sample) = self.subscriber.receive().map_err(|e| anyhow::anyhow!("receive states: {e}"))? {
                for s in sample.payload() {
                    let i = s.uav as usize;
                    // Followers only (the leader's comes with its broadcast), not this one.
                    if i > 0 && i < self.latest.len() && s.uav != id {
                        self.latest[i] = Some(*s);
                    }
                }
            }
            let all = (1..self.latest.len())
                .filter(|&i| i != id as usize)
                .all(|i| self.latest[i].is_some_and(|s| s.tick.same_step(tick)));
            let left = deadline.saturating_duration_since(Instant::now());
            if all || left.is_zero() {
                return Ok(());
            }
            wait(&self.listener, left)?;
        }
    }

    /// z, then the neighbour slots from the newest states (a follower never heard of is
    /// out of sensing range).
    fn observation(&self, z: &simulator::Observation, leader: &UavState, id: u32, me: &UavState) -> Vec<f64> {
        let n = self.latest.len();
        let (mut x, mut y, mut psi, mut phi) = (vec![1e12; n], vec![1e12; n], vec![0.0; n], vec![0.0; n]);
        (x[0], y[0], psi[0], phi[0]) = (leader.x, leader.y, leader.psi, leader.phi);
        for (i, s) in self.latest.iter().enumerate().skip(1) {
            if let Some(s) = s {
                (x[i], y[i], psi[i], phi[i]) = (s.x, s.y, s.psi, s.phi);
            }
        }
        let me_i = id as usize;
        (x[me_i], y[me_i], psi[me_i], phi[me_i]) = (me.x, me.y, me.psi, me.phi);
        let u = simulator::flock::Uavs { x: &x, y: &y, psi: &psi, phi: &phi };
        simulator::flock::observation(z, u, me_i, &self.params)
    }
}

#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct VehicleFollowerReport {
    pub steps: u64,
    /// Steps decided while the vehicle's link was lost (flown wings level).
    pub failsafe_steps: u64,
    pub link_losses: u64,
    /// Times the leader fell silent for three periods (wings level until it spoke again).
    pub leader_silences: u64,
    /// Broadcasts skipped because a newer one had arrived with them.
    pub stale_broadcasts: u64,
    /// Wall seconds from the first setpoint to the HEARTBEAT that confirmed OFFBOARD, and
    /// the mode commands it took.
    pub offboard_engaged_s: f64,
    pub offboard_attempts: u32,
    /// Times the vehicle was taken back into OFFBOARD after a lost link, and times it was
    /// switched out of it by someone else (left alone).
    pub offboard_retakes: u64,
    pub offboard_yielded: u64,
    /// Broadcasts of another protocol version, refused (a peer of another build).
    pub rejected_protocol: u64,
    /// Stopped by a stop request (Ctrl-C, SIGTERM) before the leader's shutdown.
    pub interrupted: bool,
}

/// The flight log's columns: one row per decision. Angles in degrees, lengths in metres;
/// `g` is Eq. 5 of the state the decision was taken in; `link_alive` whether the vehicle
/// was heard, `failsafe` whether the roll flown was the wings-level failsafe.
pub const LOG_HEADER: &str = "t_s,step,phase,leader_x_m,leader_y_m,leader_psi_deg,leader_phi_deg,\
leader_setpoint_deg,x_m,y_m,psi_deg,phi_deg,roll_setpoint_deg,ground_speed_m_s,z1_m,z2_m,z3_deg,z4_deg,z5_deg,\
z6_deg,rho_m,g,link_alive,failsafe";

/// Flies the follower's vehicle until the leader's shutdown (or a stop request).
pub fn run(cfg: &SimConfig, o: &VehicleFollowerOptions) -> Result<VehicleFollowerReport> {
    anyhow::ensure!(o.speedup.is_finite() && o.speedup > 0.0, "the speed-up must be positive, not {}", o.speedup);
    let mut f = Flight::set_up(cfg, o)?;
    loop {
        wait(&f.broadcast_ev, f.stream_every)?;
        if o.stop.load(Ordering::SeqCst) {
            return f.stop();
        }
        f.watch_the_leader()?;
        for b in f.due_broadcasts()? {
            (f.last_heard, f.silent) = (Instant::now(), false);
            // A step is answered once (a lockstep leader sends a step again until it is).
            if f.answered.is_some_and(|s| s >= b.tick.step) && b.tick.flags & flags::SHUTDOWN == 0 {
                continue;
            }
            f.answered = Some(b.tick.step);
            if b.tick.flags & flags::SHUTDOWN != 0 {
                return f.land();
            }
            f.answer(&b)?;
        }
    }
}

/// A follower's flight: its ports, its vehicle, its log, and what it has flown so far.
/// (Fields drop in this order: the log, the vehicle link, then the ports.)
struct Flight<'a> {
    cfg: &'a SimConfig,
    o: &'a VehicleFollowerOptions,
    log: Option<std::io::BufWriter<std::fs::File>>,
    pilot: Pilot,
    peers: Option<Peers>,
    command_ev: Notifier<Ipc>,
    command: Publisher<Ipc, RollCommand, ()>,
    broadcast_ev: Listener<Ipc>,
    broadcasts: Subscriber<Ipc, LeaderBroadcast, ()>,
    _bus: Bus,
    /// How often the setpoint is sent between broadcasts, and the control period (both
    /// sped up).
    stream_every: Duration,
    period: Duration,
    policy: Option<Box<dyn follower::FollowerPolicy>>,
    /// The vehicle's state at its first decision (where RETURN flies back to).
    home: Option<UavState>,
    report: VehicleFollowerReport,
    /// The newest step answered.
    answered: Option<u32>,
    t0: Instant,
    last_heard: Instant,
    /// The leader has been silent for three periods (wings level until it speaks again).
    silent: bool,
}

impl<'a> Flight<'a> {
    /// The run's ports, the vehicle taken into OFFBOARD, the flight log created.
    fn set_up(cfg: &'a SimConfig, o: &'a VehicleFollowerOptions) -> Result<Flight<'a>> {
        let bus = Bus::new(&o.run_id)?;
        bus.wait_for_services(o.timeout)?;
        let broadcasts = bus.broadcast_subscriber()?;
        let broadcast_ev = bus.listener(Topic::Broadcast)?;
        let command = bus.command_publisher()?;
        let command_ev = bus.notifier(Topic::Command)?;
        let peers = o.flock_followers.map(|n| Peers::open(&bus, cfg, n)).transpose()?;
        let stream_every = vehicle::STREAM_INTERVAL.div_f64(o.speedup);
        let mut pilot = Pilot::connect(o.link.clone(), o.origin, stream_every)?;
        let engaged = pilot
            .engage_offboard(Handshake { patience: o.timeout, ..Handshake::default() }, o.lockstep)
            .with_context(|| format!("cannot take follower {}'s vehicle into OFFBOARD", o.id))?;
        let log = o.log.as_deref().map(create_log).transpose()?;
        let report = VehicleFollowerReport {
            offboard_engaged_s: engaged.took.as_secs_f64(),
            offboard_attempts: engaged.attempts,
            ..VehicleFollowerReport::default()
        };
        let now = Instant::now();
        Ok(Flight {
            cfg,
            o,
            log,
            pilot,
            peers,
            command_ev,
            command,
            broadcast_ev,
            broadcasts,
            _bus: bus,
            stream_every,
            period: Duration::from_secs_f64(cfg.uav.control_period_s / o.speedup),
            policy: None,
            home: None,
            report,
            answered: None,
            t0: now,
            last_heard: now,
            silent: false,
        })
    }

    /// Between broadcasts: the setpoint keeps flowing, a silent leader gives wings level,
    /// and one silent for the whole timeout ends the flight.
    fn watch_the_leader(&mut self) -> Result<()> {
        let o = self.o;
        if !o.lockstep {
            self.pilot.keep_streaming()?;
        }
        if !o.lockstep && !self.silent && self.last_heard.elapsed() > 3 * self.period {
            // The leader's state is stale: flying the policy on it would chase a ghost.
            self.silent = true;
            self.report.leader_silences += 1;
            self.pilot.command(0.0)?;
        }
        if self.last_heard.elapsed() > o.timeout {
            bail!("follower {}: no broadcast from the leader for {:?}; is it still flying?", o.id, o.timeout);
        }
        Ok(())
    }

    /// The broadcasts to answer now. In real time only the newest counts: older ones
    /// (queued while this follower started, or while it was held up) describe a leader
    /// that has moved on. In lockstep each one is a step to answer.
    fn due_broadcasts(&mut self) -> Result<Vec<LeaderBroadcast>> {
        let mut due = Vec::new();
        while let Some(sample) = self.broadcasts.receive().map_err(|e| anyhow::anyhow!("receive broadcasts: {e}"))? {
            let b = *sample.payload();
            // Another protocol's broadcast (a peer of another build): refused and counted.
            if check_protocol(&b.tick).is_err() {
                self.report.rejected_protocol += 1;
                continue;
            }
            if !self.o.lockstep && !due.is_empty() {
                self.report.stale_broadcasts += due.len() as u64;
                due.clear();
            }
            due.push(b);
            if b.tick.flags & flags::SHUTDOWN != 0 {
                break;
            }
        }
        Ok(due)
    }

    /// One decision: the vehicle's state, z (Eq. 2) and the neighbour slots, the phase's
    /// roll flown and sent to the simulator, a row of the log.
    fn answer(&mut self, b: &LeaderBroadcast) -> Result<()> {
        let (cfg, o) = (self.cfg, self.o);
        let p = if o.lockstep {
            self.pilot.wait_next(o.timeout)?
        } else {
            let Some(p) = self.pilot.planar() else { return Ok(()) };
            p
        };
        let me = UavState::from(p);
        let start = *self.home.get_or_insert(me);
        let leader = simulator_process::leader_kinematic(b);
        let z = mdp::observe(&leader, b.setpoint, &me);
        let observation = match &mut self.peers {
            None => z.to_vec(),
            Some(p) => {
                p.share(b.tick, o.id, &me)?;
                p.gather(&b.tick, o.id, if o.lockstep { o.timeout } else { self.period / 2 })?;
                p.observation(&z, &leader, o.id, &me)
            }
        };
        let phase = Phase::of_flags(b.tick.flags);
        let (wanted, action) = match scripted_roll(phase, &me, &start, cfg.mdp.roll_bound()) {
            Some(r) => (r, 0.0),
            None => {
                let ep = episode_of(&b.tick).context("a broadcast of an unknown seed family")?;
                let c = self.policy.get_or_insert_with(|| o.policy.build(cfg, ep, o.id)).command(&observation);
                (c.setpoint, c.action)
            }
        };
        let flown = self.pilot.command(wanted)?;
        self.report.failsafe_steps += self.pilot.failsafe_active() as u64;
        send(
            &self.command,
            &self.command_ev,
            RollCommand { tick: b.tick, uav: o.id, _pad: 0, setpoint: flown, action, weights_version: 0 },
        )?;
        if self.log.is_some() {
            self.log_row(b, phase, &me, flown, &z)?;
        }
        self.report.steps += 1;
        Ok(())
    }

    /// The decision's row of the flight log (`LOG_HEADER`).
    fn log_row(
        &mut self,
        b: &LeaderBroadcast,
        phase: Phase,
        me: &UavState,
        flown: f64,
        z: &simulator::Observation,
    ) -> Result<()> {
        let Some(f) = &mut self.log else { return Ok(()) };
        let (cfg, o, pilot) = (self.cfg, self.o, &self.pilot);
        let deg = f64::to_degrees;
        let t = match o.lockstep {
            true => b.tick.step as f64 * cfg.uav.control_period_s,
            false => self.t0.elapsed().as_secs_f64() * o.speedup,
        };
        write!(f, "{t:.3},{},{}", b.tick.step, phase.name())?;
        let speed = pilot.ground_speed().unwrap_or(f64::NAN);
        let numbers = [
            b.x,
            b.y,
            deg(b.psi),
            deg(b.phi),
            deg(b.setpoint),
            me.x,
            me.y,
            deg(me.psi),
            deg(me.phi),
            deg(flown),
            speed,
            z[0],
            z[1],
            deg(z[2]),
            deg(z[3]),
            deg(z[4]),
            deg(z[5]),
            mdp::distance(z),
            mdp::reward(z, &cfg.mdp.reward_params()),
        ];
        for v in numbers {
            write!(f, ",{v:.6}")?;
        }
        writeln!(f, ",{},{}", pilot.link_alive() as u8, pilot.failsafe_active() as u8)?;
        Ok(())
    }

    /// A stop request: wings level (in real time), the log flushed, the report.
    fn stop(mut self) -> Result<VehicleFollowerReport> {
        self.wings_level_and_flush()?;
        self.report.interrupted = true;
        Ok(self.report)
    }

    /// The leader's shutdown: wings level (in real time), the log flushed, the link's
    /// counts in the report.
    fn land(mut self) -> Result<VehicleFollowerReport> {
        self.wings_level_and_flush()?;
        self.report.link_losses = self.pilot.link_losses();
        self.report.offboard_retakes = self.pilot.offboard_retakes();
        self.report.offboard_yielded = self.pilot.offboard_yielded();
        Ok(self.report)
    }

    fn wings_level_and_flush(&mut self) -> Result<()> {
        if !self.o.lockstep {
            self.pilot.command(0.0)?;
        }
        if let Some(f) = &mut self.log {
            f.flush()?;
        }
        Ok(())
    }
}

/// The flight log, its header written.
fn create_log(p: &std::path::Path) -> Result<std::io::BufWriter<std::fs::File>> {
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(p).with_context(|| format!("cannot create the flight log {}", p.display()))?,
    );
    writeln!(f, "{LOG_HEADER}")?;
    Ok(f)
}
