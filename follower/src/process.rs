//! The follower process: on every tick it builds z (Eq. 2) from its own state, which the
//! simulator publishes, and the leader's broadcast, runs its policy, and sends its roll
//! setpoint to the simulator.

use crate::PolicyKind;
use messages::bus::{Bus, BusError, Topic, send, wait};
use messages::{PROTOCOL_VERSION, RollCommand, Tick, check_protocol, flags};
use simulator::process::episode_of;
use simulator::{SimConfig, UavState, mdp};
use std::time::Duration;

#[derive(Debug, Clone)]
pub struct FollowerProcessOptions {
    pub run_id: String,
    /// UAV id, 1..=N.
    pub id: u32,
    pub policy: PolicyKind,
    pub timeout: Duration,
}

/// Runs until the leader passes on the simulator's shutdown; returns the steps flown.
pub fn run(cfg: &SimConfig, o: &FollowerProcessOptions) -> Result<u64, BusError> {
    let bus = Bus::new(&o.run_id)?;
    bus.wait_for_services(o.timeout)?;
    let states = bus.state_subscriber()?;
    let broadcasts = bus.broadcast_subscriber()?;
    let broadcast_ev = bus.listener(Topic::Broadcast)?;
    let command = bus.command_publisher()?;
    let command_ev = bus.notifier(Topic::Command)?;
    let hello = Tick { protocol: PROTOCOL_VERSION, flags: flags::HELLO, ..Default::default() };
    send(&command, &command_ev, RollCommand { tick: hello, uav: o.id, ..Default::default() })?;

    let rx = |e: iceoryx2::port::ReceiveError| BusError::Iceoryx { context: "receive".into(), message: e.to_string() };
    let mut policy = None;
    let mut own: Option<messages::UavState> = None;
    let mut steps = 0;
    loop {
        if !wait(&broadcast_ev, o.timeout)? {
            return Err(BusError::Iceoryx {
                context: format!("no broadcast from the leader for {:?}", o.timeout),
                message: "is it still running?".into(),
            });
        }
        while let Some(b) = broadcasts.receive().map_err(rx)? {
            let b = *b.payload();
            check_protocol(&b.tick)?;
            if b.tick.flags & flags::SHUTDOWN != 0 {
                return Ok(steps);
            }
            // The simulator published this step's states before the leader read them, so
            // our own state for the step is already in the buffer.
            while own.is_none_or(|s| !s.tick.same_step(&b.tick)) {
                let Some(sample) = states.receive().map_err(rx)? else { break };
                if let Some(s) = sample.payload().iter().find(|s| s.uav == o.id) {
                    check_protocol(&s.tick)?;
                    own = Some(*s);
                }
            }
            let Some(me) = own.filter(|s| s.tick.same_step(&b.tick)) else {
                return Err(BusError::Iceoryx {
                    context: format!("follower {}", o.id),
                    message: format!("no state of UAV {} for step {} of episode {}", o.id, b.tick.step, b.tick.episode),
                });
            };
            if b.tick.flags & flags::EPISODE_START != 0 || policy.is_none() {
                let ep = episode_of(&b.tick).ok_or_else(|| BusError::Iceoryx {
                    context: "broadcast".into(),
                    message: format!("unknown seed family {}", b.tick.family),
                })?;
                policy = Some(o.policy.build(cfg, ep, o.id));
            }
            let leader = UavState { x: b.x, y: b.y, psi: b.psi, phi: b.phi, phi_dot: 0.0 };
            let mine = UavState { x: me.x, y: me.y, psi: me.psi, phi: me.phi, phi_dot: 0.0 };
            let z = mdp::observe(&leader, b.setpoint, &mine);
            let c = policy.as_mut().expect("built above").command(&z);
            send(
                &command,
                &command_ev,
                RollCommand {
                    tick: b.tick,
                    uav: o.id,
                    _pad: 0,
                    setpoint: c.setpoint,
                    action: c.action,
                    weights_version: 0,
                },
            )?;
            steps += 1;
        }
    }
}
