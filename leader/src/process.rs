//! The leader process: on every tick it reads its own state from the simulator, chooses
//! its roll setpoint with its mission, broadcasts state and setpoint to the followers (as
//! the paper's leader does) and commands the simulator.

use crate::MissionKind;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use messages::bus::{Bus, BusError, Hello, Ipc, Topic, refresh, send, wait};
use messages::{LeaderBroadcast, RollCommand, check_protocol, flags};
use simulator::{LeaderPolicy, SimConfig};
use simulator_process::episode_of;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(Debug, Clone)]
pub struct LeaderProcessOptions {
    pub run_id: String,
    pub mission: MissionKind,
    /// How long to wait for the simulator to appear, and then for each next tick.
    pub timeout: Duration,
    /// Set (by Ctrl-C or SIGTERM) to stop flying: the leader leaves the run (the simulator
    /// holds its last setpoint and counts the misses) and reports what it flew.
    pub stop: Arc<AtomicBool>,
}

/// What the leader process did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LeaderReport {
    /// Control steps flown.
    pub steps: u64,
    /// States of another protocol version, refused.
    pub rejected_protocol: u64,
    /// States the leader cannot use (a seed family this build does not know), refused.
    #[serde(default)]
    pub rejected_malformed: u64,
    /// Stopped by a stop request (Ctrl-C, SIGTERM) before the simulator's shutdown.
    #[serde(default)]
    pub interrupted: bool,
}

/// Runs until the simulator shuts down.
pub fn run(cfg: &SimConfig, o: &LeaderProcessOptions) -> Result<LeaderReport, BusError> {
    let bus = Bus::new(&o.run_id)?;
    let stopped = || o.stop.load(Ordering::SeqCst);
    if !bus.wait_for_services_unless(o.timeout, stopped)? {
        return Ok(LeaderReport { interrupted: true, ..Default::default() });
    }
    let states = bus.state_subscriber()?;
    let state_ev = bus.listener(Topic::State)?;
    let mut leader = Leader::open(&bus, cfg, o)?;
    let mut last_heard = std::time::Instant::now();
    loop {
        if let Some(h) = &mut leader.hello {
            h.poke(&leader.command, &leader.command_ev)?;
        }
        wait(&state_ev, o.timeout)?;
        if stopped() {
            return Ok(LeaderReport { interrupted: true, ..leader.report });
        }
        if last_heard.elapsed() > o.timeout {
            return Err(BusError::Timeout {
                what: "no state from the simulator".into(),
                waited: o.timeout,
                hint: "is it still running?".into(),
            });
        }
        while let Some(sample) = states
            .receive()
            .map_err(|e| BusError::Iceoryx { context: "receive states".into(), message: e.to_string() })?
        {
            let Some(&me) = sample.payload().first() else { continue };
            // Another protocol's states are refused and counted; the leader flies on.
            if check_protocol(&me.tick).is_err() {
                leader.report.rejected_protocol += 1;
                continue;
            }
            last_heard = std::time::Instant::now();
            leader.hello = None;
            if me.tick.flags & flags::SHUTDOWN != 0 {
                return leader.pass_on_shutdown(me.tick);
            }
            leader.fly(&me)?;
        }
    }
}

/// The leader's side of a run: its ports, its mission, what it has flown.
struct Leader<'a> {
    cfg: &'a SimConfig,
    o: &'a LeaderProcessOptions,
    broadcast: Publisher<Ipc, LeaderBroadcast, ()>,
    broadcast_ev: Notifier<Ipc>,
    command: Publisher<Ipc, RollCommand, ()>,
    command_ev: Notifier<Ipc>,
    /// Until the simulator's first state shows it was heard.
    hello: Option<Hello>,
    mission: Option<Box<dyn LeaderPolicy>>,
    report: LeaderReport,
}

impl<'a> Leader<'a> {
    fn open(bus: &Bus, cfg: &'a SimConfig, o: &'a LeaderProcessOptions) -> Result<Leader<'a>, BusError> {
        Ok(Leader {
            cfg,
            o,
            broadcast: bus.broadcast_publisher()?,
            broadcast_ev: bus.notifier(Topic::Broadcast)?,
            command: bus.command_publisher()?,
            command_ev: bus.notifier(Topic::Command)?,
            hello: Some(Hello::new(0)),
            mission: None,
            report: LeaderReport::default(),
        })
    }

    /// One step: the setpoint of the mission for the leader's state `me`, broadcast to the
    /// followers and commanded to the simulator.
    fn fly(&mut self, me: &messages::UavState) -> Result<(), BusError> {
        let tick = me.tick;
        let state = simulator_process::kinematic(me);
        if tick.flags & flags::EPISODE_START != 0 || self.mission.is_none() {
            // A state of no seed family this build knows: refused and counted.
            let Some(ep) = episode_of(&tick) else {
                self.report.rejected_malformed += 1;
                return Ok(());
            };
            self.mission = Some(self.o.mission.build(self.cfg, ep));
        }
        // The random mission starts at r_l = 0 and draws its first command at the end of
        // the first period (SPEC.md); scripted missions choose from the first step on.
        let setpoint = if tick.step == 0 && self.o.mission == MissionKind::Random {
            0.0
        } else {
            self.mission.as_mut().expect("built above").setpoint(&state, tick.step)
        };
        refresh(&self.broadcast)?;
        send(
            &self.broadcast,
            &self.broadcast_ev,
            LeaderBroadcast { tick, x: me.x, y: me.y, psi: me.psi, phi: me.phi, setpoint },
        )?;
        send(&self.command, &self.command_ev, RollCommand { tick, uav: 0, setpoint, ..Default::default() })?;
        self.report.steps += 1;
        Ok(())
    }

    /// Passes the simulator's shutdown on to the followers, which listen to the broadcast.
    fn pass_on_shutdown(self, tick: messages::Tick) -> Result<LeaderReport, BusError> {
        refresh(&self.broadcast)?;
        send(&self.broadcast, &self.broadcast_ev, LeaderBroadcast { tick, ..Default::default() })?;
        Ok(self.report)
    }
}
