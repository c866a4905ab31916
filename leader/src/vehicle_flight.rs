//! The leader flying a MAVLink vehicle (the JSBSim plant, or a PX4 in offboard mode)
//! instead of the kinematic simulator. With no simulator, the leader is the run's clock: it
//! creates the run's services, and once per control period (real time, or `speedup` times
//! faster for a plant that runs that much faster) it reads its vehicle, chooses its roll for
//! the flight's phase, broadcasts its state and setpoint (the followers of this host read it
//! from shared memory, those of other hosts through their gateway) and commands its vehicle.
//! Phases (the paper's Section 4.3): MISSION, straight on at the start heading; OFFBOARD,
//! the mission (the paper's random roll commands by default); RETURN, home. Before the first
//! step it takes its vehicle into PX4's OFFBOARD mode the way a PX4 needs it (setpoints
//! streaming, then the mode command, confirmed from HEARTBEAT: `Pilot::engage_offboard`), so
//! every phase is flown by its setpoints.

use crate::MissionKind;
use anyhow::{Context, Result};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use messages::bus::{Bus, Ipc, refresh, send};
use messages::{LeaderBroadcast, flags};
use simulator::phases::{Phase, PhasePlan, scripted_roll};
use simulator::{EpisodeId, LeaderPolicy, SimConfig, UavState};
use simulator_process::{PhaseFlags, tick_of};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use vehicle::{GeoPoint, Handshake, LinkConfig, Pilot};

#[derive(Debug, Clone)]
pub struct VehicleLeaderOptions {
    pub run_id: String,
    /// Followers of the run (the services are sized for them).
    pub followers: usize,
    pub mission: MissionKind,
    /// The test seed of the OFFBOARD mission (its random roll commands).
    pub seed: u64,
    pub link: LinkConfig,
    /// A shared geodetic origin (several real vehicles), or None for the vehicle's local frame.
    pub origin: Option<GeoPoint>,
    pub plan: PhasePlan,
    /// How many times faster than real time the vehicle flies (1 for a real aircraft).
    pub speedup: f64,
    /// Lockstep (a plant that advances one control period per setpoint): no pacing; each
    /// step waits for the vehicle's next state and for every follower's command of the step
    /// before it (as fast as the plants go).
    pub lockstep: bool,
    /// How long to wait for the vehicle to be heard at start.
    pub timeout: Duration,
    /// Set (by Ctrl-C or SIGTERM) to end the flight early: no step after the current one,
    /// then the end as after the plan (wings level, the shutdown broadcast to the followers).
    pub stop: Arc<AtomicBool>,
}

/// What the leader's flight did.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct VehicleLeaderReport {
    pub steps: u64,
    /// Steps flown wings level because the vehicle's link was lost.
    pub failsafe_steps: u64,
    pub link_losses: u64,
    /// Decisions that came later than a tenth of a period after their time (a slow host).
    pub late_steps: u64,
    /// Wall seconds from the first setpoint to the HEARTBEAT that confirmed OFFBOARD, and
    /// the mode commands it took.
    pub offboard_engaged_s: f64,
    pub offboard_attempts: u32,
    /// Times the vehicle was taken back into OFFBOARD after a lost link, and times it was
    /// switched out of it by someone else (left alone).
    pub offboard_retakes: u64,
    pub offboard_yielded: u64,
    /// Ended early by a stop request (Ctrl-C, SIGTERM).
    pub interrupted: bool,
}

/// Flies the phase plan, then tells the followers the flight ends.
pub fn run(cfg: &SimConfig, o: &VehicleLeaderOptions) -> Result<VehicleLeaderReport> {
    anyhow::ensure!(o.speedup.is_finite() && o.speedup > 0.0, "the speed-up must be positive, not {}", o.speedup);
    let mut f = Flight::set_up(cfg, o)?;
    for step in 0..o.plan.steps() {
        if o.stop.load(Ordering::SeqCst) {
            eprintln!("leader: stopping: wings level, the followers are told the flight ends");
            f.report.interrupted = true;
            break;
        }
        f.fly_step(step)?;
    }
    f.land()
}

/// The leader's flight: the run's services, its vehicle, its mission, what it has flown.
/// (Fields drop in this order: the mission, the vehicle link, then the ports.)
struct Flight<'a> {
    cfg: &'a SimConfig,
    o: &'a VehicleLeaderOptions,
    mission: Option<Box<dyn LeaderPolicy>>,
    pilot: Pilot,
    broadcast_ev: Notifier<Ipc>,
    broadcast: Publisher<Ipc, LeaderBroadcast, ()>,
    ports: messages::bus::SimulatorPorts,
    _bus: Bus,
    /// The control period, sped up.
    period: Duration,
    ep: EpisodeId,
    /// The vehicle's state at the first step (where RETURN flies back to), and its newest.
    home: Option<UavState>,
    me: UavState,
    report: VehicleLeaderReport,
    /// The newest broadcast (lockstep: the step the followers answer).
    last: LeaderBroadcast,
    t0: Instant,
}

impl<'a> Flight<'a> {
    /// The run's services, the vehicle taken into OFFBOARD.
    fn set_up(cfg: &'a SimConfig, o: &'a VehicleLeaderOptions) -> Result<Flight<'a>> {
        let bus = Bus::new(&o.run_id)?;
        let ports = bus.create_services(o.followers + 1).context("cannot create the run's services")?;
        let broadcast = bus.broadcast_publisher()?;
        let broadcast_ev = bus.notifier(messages::bus::Topic::Broadcast)?;
        let mut pilot = Pilot::connect(o.link.clone(), o.origin, vehicle::STREAM_INTERVAL.div_f64(o.speedup))?;
        let engaged = pilot
            .engage_offboard(Handshake { patience: o.timeout, ..Handshake::default() }, o.lockstep)
            .context("cannot take the leader's vehicle into OFFBOARD")?;
        Ok(Flight {
            cfg,
            o,
            mission: None,
            pilot,
            broadcast_ev,
            broadcast,
            ports,
            _bus: bus,
            period: Duration::from_secs_f64(cfg.uav.control_period_s / o.speedup),
            ep: EpisodeId::test(o.seed),
            home: None,
            me: UavState::default(),
            report: VehicleLeaderReport {
                offboard_engaged_s: engaged.took.as_secs_f64(),
                offboard_attempts: engaged.attempts,
                ..VehicleLeaderReport::default()
            },
            last: LeaderBroadcast::default(),
            t0: Instant::now(),
        })
    }

    /// One step of the plan: the vehicle's state, the phase's roll flown, the state and
    /// the broadcast published.
    fn fly_step(&mut self, step: u32) -> Result<()> {
        let o = self.o;
        if let Some(p) = self.next_state(step)? {
            self.me = p.into();
        }
        let home = *self.home.get_or_insert(self.me);
        let phase = o.plan.at(step).expect("step is inside the plan");
        let wanted = match scripted_roll(phase, &self.me, &home, self.cfg.mdp.roll_bound()) {
            Some(r) => r,
            None => {
                let k = step - o.plan.mission;
                let m = self.mission.get_or_insert_with(|| o.mission.build(self.cfg, self.ep));
                // As in the kinematic world: the random mission starts at r_l = 0.
                if k == 0 && o.mission == MissionKind::Random { 0.0 } else { m.setpoint(&self.me, k) }
            }
        };
        let flown = self.pilot.command(wanted)?;
        self.report.failsafe_steps += self.pilot.failsafe_active() as u64;
        let start_flag = if step == 0 { flags::EPISODE_START } else { 0 };
        let tick = tick_of(self.ep, step, phase.flag() | start_flag);
        let speed = self.pilot.ground_speed();
        self.last = publish(&self.ports, &self.broadcast, &self.broadcast_ev, tick, &self.me, flown, speed)?;
        self.report.steps += 1;
        Ok(())
    }

    /// The vehicle's state for step `step`. Lockstep: the state the last setpoint led to
    /// (once the followers answered the step before); real time: the newest at the step's
    /// time, the setpoint flowing until then.
    fn next_state(&mut self, step: u32) -> Result<Option<vehicle::Planar>> {
        if self.o.lockstep {
            if step > 0 {
                self.wait_for_followers()?;
            }
            Ok(Some(self.pilot.wait_next(self.o.timeout)?))
        } else {
            let due = self.t0 + self.period * step;
            stream_until(&mut self.pilot, due, self.period)?;
            self.report.late_steps += (Instant::now() - due > self.period / 10) as u64;
            Ok(self.pilot.planar())
        }
    }

    fn wait_for_followers(&self) -> Result<()> {
        wait_for_commands(&self.ports, &self.broadcast, &self.broadcast_ev, self.last, self.o.followers, self.o.timeout)
    }

    /// The last step is flown for its period too; then the end: wings level, the followers
    /// stop, and the gateways pass it on before they exit.
    fn land(mut self) -> Result<VehicleLeaderReport> {
        let o = self.o;
        if self.report.interrupted {
            // (No wait for the followers' last commands: they may be stopping too.)
        } else if o.lockstep && o.plan.steps() > 0 {
            self.wait_for_followers()?;
        } else if !o.lockstep {
            stream_until(&mut self.pilot, self.t0 + self.period * o.plan.steps(), self.period)?;
        }
        let tick = tick_of(self.ep, self.report.steps as u32, flags::SHUTDOWN | Phase::Return.flag());
        if !o.lockstep {
            self.pilot.command(0.0)?;
        }
        publish(&self.ports, &self.broadcast, &self.broadcast_ev, tick, &self.me, 0.0, None)?;
        self.report.link_losses = self.pilot.link_losses();
        self.report.offboard_retakes = self.pilot.offboard_retakes();
        self.report.offboard_yielded = self.pilot.offboard_yielded();
        Ok(self.report)
    }
}

/// Real time: keeps the setpoint flowing until `due` (the next step's time).
fn stream_until(pilot: &mut Pilot, due: Instant, period: Duration) -> Result<()> {
    while Instant::now() < due {
        pilot.keep_streaming()?;
        std::thread::sleep((due - Instant::now()).min(period / 20));
    }
    Ok(())
}

/// The leader's state for observers (the gateway sends it on) and its broadcast.
fn publish(
    ports: &messages::bus::SimulatorPorts,
    broadcast: &Publisher<Ipc, LeaderBroadcast, ()>,
    broadcast_ev: &Notifier<Ipc>,
    tick: messages::Tick,
    me: &UavState,
    setpoint: f64,
    speed: Option<f64>,
) -> Result<LeaderBroadcast> {
    let state = messages::UavState {
        tick,
        uav: 0,
        _pad: 0,
        x: me.x,
        y: me.y,
        psi: me.psi,
        phi: me.phi,
        airspeed: speed.unwrap_or(0.0),
    };
    let sample = ports.state.loan_slice_uninit(1).map_err(|e| anyhow::anyhow!("loan a state slice: {e}"))?;
    sample.write_from_fn(|_| state).send().map_err(|e| anyhow::anyhow!("send the state: {e}"))?;
    ports.state_ev.notify().map_err(|e| anyhow::anyhow!("notify the state: {e}"))?;
    refresh(broadcast)?;
    let b = LeaderBroadcast { tick, x: me.x, y: me.y, psi: me.psi, phi: me.phi, setpoint };
    send(broadcast, broadcast_ev, b)?;
    Ok(b)
}

/// Lockstep: waits until every follower 1..=n has answered broadcast `b` with its command.
/// The broadcast goes again every second meanwhile (a followers' host that connected late
/// missed it; followers answer a step once).
fn wait_for_commands(
    ports: &messages::bus::SimulatorPorts,
    broadcast: &Publisher<Ipc, LeaderBroadcast, ()>,
    broadcast_ev: &Notifier<Ipc>,
    b: LeaderBroadcast,
    n: usize,
    timeout: Duration,
) -> Result<()> {
    let tick = b.tick;
    let mut answered = vec![false; n];
    let (since, mut sent) = (Instant::now(), Instant::now());
    while answered.iter().any(|a| !a) {
        while let Some(c) = ports.commands.receive().map_err(|e| anyhow::anyhow!("receive commands: {e}"))? {
            let c = *c.payload();
            if c.tick.same_step(&tick) && (1..=n).contains(&(c.uav as usize)) {
                answered[c.uav as usize - 1] = true;
            }
        }
        if answered.iter().all(|a| *a) {
            break;
        }
        let missing: Vec<usize> = (1..=n).filter(|i| !answered[i - 1]).collect();
        anyhow::ensure!(
            since.elapsed() < timeout,
            "lockstep: follower(s) {missing:?} sent no command for step {} within {timeout:?}",
            tick.step
        );
        if sent.elapsed() > Duration::from_secs(1) {
            refresh(broadcast)?;
            send(broadcast, broadcast_ev, b)?;
            sent = Instant::now();
        }
        messages::bus::wait(&ports.command_ev, Duration::from_millis(50))?;
    }
    Ok(())
}
