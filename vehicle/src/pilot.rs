//! A control loop's hold on one aircraft: it decides a roll once per control period, but
//! the setpoint must keep flowing between decisions (PX4 leaves OFFBOARD when setpoints stop
//! for `COM_OF_LOSS_T`, 1 s by default, and wants more than 2 Hz), and a lost link must
//! turn into wings level within the link timeout, not at the next decision.
//!
//! OFFBOARD the PX4 way ([`Pilot::engage_offboard`]): the setpoints stream first (for
//! [`Handshake::warmup`] of the vehicle's own time), then the mode command goes, and only a
//! HEARTBEAT in OFFBOARD counts as the switch; a command that is not confirmed is sent again,
//! at most [`Handshake::attempts`] times, and a vehicle that refuses (COMMAND_ACK DENIED,
//! UNSUPPORTED, FAILED) is a clear error. After a link loss the vehicle has likely gone to its
//! failsafe mode: once it is heard again and not in OFFBOARD, the pilot takes it back with the
//! same handshake. A mode change while the link was up (a pilot or ground station switched)
//! is respected: counted, never undone.

use crate::dialect::MavCmd;
use crate::geo::GeoPoint;
use crate::{LinkConfig, Planar, RollCommander, VehicleError, VehicleLink, VehicleState};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How often the held setpoint is sent again between decisions (wall time, before any
/// speed-up): 10 Hz, well above PX4's 2 Hz.
pub const STREAM_INTERVAL: Duration = Duration::from_millis(100);

/// MAV_RESULT values the handshake tells apart.
const ACCEPTED: u8 = 0;
const TEMPORARILY_REJECTED: u8 = 1;
const IN_PROGRESS: u8 = 5;

/// How [`Pilot::engage_offboard`] takes the vehicle into OFFBOARD.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Handshake {
    /// How long (the vehicle's time, `time_boot_ms`) setpoints stream before the mode command:
    /// PX4 wants the stream there for about a second.
    pub warmup: Duration,
    /// How long each mode command waits for a HEARTBEAT in OFFBOARD (wall time) before it is
    /// sent again.
    pub confirm: Duration,
    /// Mode commands sent at most, before giving up.
    pub attempts: u32,
    /// How long the vehicle's clock may take to advance by `warmup` (wall time; a plant far
    /// slower than real time, or a vehicle that stopped talking).
    pub patience: Duration,
}

impl Default for Handshake {
    fn default() -> Self {
        Handshake {
            warmup: Duration::from_secs(1),
            confirm: Duration::from_secs(1),
            attempts: 5,
            patience: Duration::from_secs(30),
        }
    }
}

/// What an engagement took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Engaged {
    /// Mode commands sent (1 when the first was confirmed).
    pub attempts: u32,
    /// From the first setpoint of the stream to the confirming HEARTBEAT (wall time).
    pub took: Duration,
    /// From the last mode command to the confirming HEARTBEAT (wall time).
    pub confirmed_after: Duration,
}

/// The pilot's view of who flies the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Control {
    /// Not engaged (yet).
    Off,
    /// In OFFBOARD, as far as the last HEARTBEAT says.
    Engaged,
    /// Our link was lost after engaging; `back` is when it came back (None while lost).
    LinkLost { back: Option<Instant>, back_ms: Option<u32> },
    /// Taking it back after a link loss: mode commands sent so far and when the last went.
    Retaking { attempts: u32, last: Instant, first: Instant },
    /// Someone else switched the mode while our link was up: left alone.
    Yielded,
}

pub struct Pilot {
    link: Arc<VehicleLink>,
    commander: RollCommander<Arc<VehicleLink>>,
    origin: Option<GeoPoint>,
    /// The roll the control loop chose last, before the link-loss failsafe.
    wanted: f64,
    /// The roll last sent (the failsafe's choice).
    flown: f64,
    last_sent: Option<Instant>,
    stream_every: Duration,
    /// Lockstep: the vehicle's time when a setpoint went that `wait_next` has not waited for
    /// the answer to (the state newer than this is that setpoint's step).
    pending: Option<u32>,
    control: Control,
    handshake: Handshake,
    /// Times the vehicle was taken back into OFFBOARD after a link loss.
    retakes: u64,
    /// Times the vehicle left OFFBOARD while the link was up (someone else's switch).
    yielded: u64,
}

impl Pilot {
    /// Opens the link; positions come from GLOBAL_POSITION_INT about `origin` when given (a
    /// frame several vehicles share), else from the vehicle's own LOCAL_POSITION_NED. The
    /// held setpoint is streamed every `stream_every`.
    pub fn connect(cfg: LinkConfig, origin: Option<GeoPoint>, stream_every: Duration) -> Result<Pilot, VehicleError> {
        let link = Arc::new(VehicleLink::connect(cfg)?);
        Ok(Pilot {
            commander: RollCommander::new(link.clone()),
            link,
            origin,
            wanted: 0.0,
            flown: 0.0,
            last_sent: None,
            stream_every,
            pending: None,
            control: Control::Off,
            handshake: Handshake::default(),
            retakes: 0,
            yielded: 0,
        })
    }

    /// Waits until the vehicle has sent a position and an attitude.
    pub fn wait_heard(&self, timeout: Duration) -> Result<Planar, VehicleError> {
        let since = Instant::now();
        loop {
            if let Some(p) = self.planar() {
                return Ok(p);
            }
            if since.elapsed() > timeout {
                return Err(VehicleError::NotHeard { addr: self.link.config().vehicle, waited: timeout });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Takes the vehicle into OFFBOARD the way a PX4 needs it (see the module's words): holds
    /// the roll last commanded (wings level before any) while the stream warms up, then sends
    /// the mode command until a HEARTBEAT says OFFBOARD. `lockstep`: the vehicle advances one
    /// step per setpoint (the plant's lockstep), so the warm-up is flown step by step, each
    /// step waited for (up to `handshake.patience`). Errors: the vehicle never heard, a
    /// refusal, or no confirmation after `handshake.attempts` commands.
    pub fn engage_offboard(&mut self, handshake: Handshake, lockstep: bool) -> Result<Engaged, VehicleError> {
        self.handshake = handshake;
        let addr = self.link.config().vehicle;
        self.wait_heard(handshake.patience)?;
        let start = Instant::now();
        let warm_ms = handshake.warmup.as_millis().min(u32::MAX as u128) as u32;
        // 1. The stream, for `warmup` of the vehicle's clock.
        let t0 = self.vehicle_ms();
        loop {
            if lockstep {
                self.send()?;
                self.wait_next(handshake.patience)?;
            } else {
                self.keep_streaming()?;
                std::thread::sleep(self.stream_every / 4);
            }
            if self.vehicle_ms().wrapping_sub(t0) >= warm_ms {
                break;
            }
            if start.elapsed() > handshake.patience {
                return Err(VehicleError::NotHeard { addr, waited: handshake.patience });
            }
        }
        // 2. The mode command, until the HEARTBEAT confirms it.
        let mut last = String::new();
        for attempt in 1..=handshake.attempts.max(1) {
            let sent_at = Instant::now();
            self.link.set_offboard()?;
            loop {
                let s = self.link.state();
                if s.heartbeat.is_some_and(|h| h.received_at > sent_at && h.value.is_offboard()) {
                    self.control = Control::Engaged;
                    return Ok(Engaged {
                        attempts: attempt,
                        took: start.elapsed(),
                        confirmed_after: sent_at.elapsed(),
                    });
                }
                if let Some(a) = s.command_ack.filter(|a| a.received_at > sent_at && is_set_mode(a.value.command)) {
                    match a.value.result {
                        ACCEPTED | IN_PROGRESS => {}
                        TEMPORARILY_REJECTED => last = ", last answer TEMPORARILY_REJECTED".into(),
                        _ => return Err(VehicleError::OffboardRefused { addr, result: a.value.result_name() }),
                    }
                }
                if sent_at.elapsed() >= handshake.confirm {
                    break;
                }
                if !lockstep {
                    self.keep_streaming()?;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            if lockstep {
                // One more step keeps the stream fresh for the next command.
                self.send()?;
                self.wait_next(handshake.patience)?;
            }
        }
        Err(VehicleError::OffboardNotConfirmed {
            addr,
            attempts: handshake.attempts.max(1),
            waited: start.elapsed(),
            last,
        })
    }

    /// The vehicle's clock: the newest time_boot_ms it sent (0 before any).
    fn vehicle_ms(&self) -> u32 {
        self.link.state().time_boot_ms.unwrap_or(0)
    }

    /// Lockstep (a plant that advances one step per setpoint): the state the last setpoint
    /// led to, i.e. newer than the vehicle's time when it went; with no setpoint since the last
    /// call (or ever), the current state.
    pub fn wait_next(&mut self, timeout: Duration) -> Result<Planar, VehicleError> {
        let not_heard = VehicleError::NotHeard { addr: self.link.config().vehicle, waited: timeout };
        let state = match self.pending.take() {
            None => {
                self.wait_heard(timeout)?;
                self.link.state()
            }
            Some(t) => self.link.wait_newer_than(t, timeout).ok_or(not_heard)?,
        };
        state
            .planar(self.origin.as_ref())
            .ok_or(VehicleError::NotHeard { addr: self.link.config().vehicle, waited: timeout })
    }

    /// The newest planar state (never waits on the network); None until one arrived.
    pub fn planar(&self) -> Option<Planar> {
        self.link.state().planar(self.origin.as_ref())
    }

    /// Ground speed over the last report, m/s.
    pub fn ground_speed(&self) -> Option<f64> {
        self.link.state().ground_speed()
    }

    /// This step's decision: flies `roll` (rad) while the link is alive, wings level while it
    /// is lost (see [`RollCommander`]); returns what was sent.
    pub fn command(&mut self, roll: f64) -> Result<f64, VehicleError> {
        self.wanted = roll;
        self.send()
    }

    /// Between decisions: sends the held setpoint again once `stream_every` has passed since
    /// the last one, through the failsafe (so a link lost since the decision levels the wings
    /// now). Cheap to call often.
    pub fn keep_streaming(&mut self) -> Result<(), VehicleError> {
        if self.last_sent.is_none_or(|t| t.elapsed() >= self.stream_every) {
            self.send()?;
        }
        Ok(())
    }

    fn send(&mut self) -> Result<f64, VehicleError> {
        self.flown = self.commander.command(Some(self.wanted));
        self.last_sent = Some(Instant::now());
        if self.pending.is_none() {
            self.pending = Some(self.link.state().attitude.map_or(0, |a| a.value.time_boot_ms));
        }
        self.link.send_roll_setpoint(self.flown)?;
        self.supervise()?;
        Ok(self.flown)
    }

    /// After engaging: notices a lost link, takes the vehicle back into OFFBOARD once it is
    /// heard again out of it, and respects a mode change made while the link was up.
    fn supervise(&mut self) -> Result<(), VehicleError> {
        let lost = self.commander.failsafe_active();
        let s: VehicleState = self.link.state();
        let hb = s.heartbeat;
        self.control = match self.control {
            Control::Off | Control::Yielded => return Ok(()),
            _ if lost => Control::LinkLost { back: None, back_ms: None },
            Control::Engaged => match hb {
                Some(h) if !h.value.is_offboard() => {
                    self.yielded += 1;
                    Control::Yielded
                }
                _ => Control::Engaged,
            },
            Control::LinkLost { back: None, .. } => {
                Control::LinkLost { back: Some(Instant::now()), back_ms: s.time_boot_ms }
            }
            Control::LinkLost { back: Some(back), back_ms } => match hb.filter(|h| h.received_at > back) {
                // Heard again in OFFBOARD: the vehicle never left it.
                Some(h) if h.value.is_offboard() => Control::Engaged,
                // Out of it (its failsafe): the stream has run for the warm-up since the link
                // came back, so the mode command goes.
                Some(_) if self.warmed_up_since(back_ms, &s) => {
                    self.link.set_offboard()?;
                    Control::Retaking { attempts: 1, last: Instant::now(), first: Instant::now() }
                }
                _ => Control::LinkLost { back: Some(back), back_ms },
            },
            Control::Retaking { attempts, last, first } => match hb.filter(|h| h.received_at > last) {
                Some(h) if h.value.is_offboard() => {
                    self.retakes += 1;
                    Control::Engaged
                }
                _ => {
                    if let Some(a) = s.command_ack.filter(|a| a.received_at > last && is_set_mode(a.value.command))
                        && !matches!(a.value.result, ACCEPTED | TEMPORARILY_REJECTED | IN_PROGRESS)
                    {
                        let addr = self.link.config().vehicle;
                        return Err(VehicleError::OffboardRefused { addr, result: a.value.result_name() });
                    }
                    if last.elapsed() < self.handshake.confirm {
                        Control::Retaking { attempts, last, first }
                    } else if attempts >= self.handshake.attempts.max(1) {
                        return Err(VehicleError::OffboardNotConfirmed {
                            addr: self.link.config().vehicle,
                            attempts,
                            waited: first.elapsed(),
                            last: " (taking it back after a lost link)".into(),
                        });
                    } else {
                        self.link.set_offboard()?;
                        Control::Retaking { attempts: attempts + 1, last: Instant::now(), first }
                    }
                }
            },
        };
        Ok(())
    }

    fn warmed_up_since(&self, back_ms: Option<u32>, s: &VehicleState) -> bool {
        let warm_ms = self.handshake.warmup.as_millis().min(u32::MAX as u128) as u32;
        match (back_ms, s.time_boot_ms) {
            (Some(b), Some(now)) => now.wrapping_sub(b) >= warm_ms,
            _ => false,
        }
    }

    /// The roll last sent.
    pub fn flown(&self) -> f64 {
        self.flown
    }

    pub fn link_alive(&self) -> bool {
        self.link.link_alive()
    }

    /// True while the failsafe holds the wings level (the link is lost).
    pub fn failsafe_active(&self) -> bool {
        self.commander.failsafe_active()
    }

    pub fn link_losses(&self) -> u64 {
        self.commander.link_losses()
    }

    /// True while, as far as the pilot knows, the vehicle flies its setpoints in OFFBOARD.
    pub fn in_offboard(&self) -> bool {
        self.control == Control::Engaged
    }

    /// Times the vehicle was taken back into OFFBOARD after a lost link.
    pub fn offboard_retakes(&self) -> u64 {
        self.retakes
    }

    /// Times the vehicle left OFFBOARD while the link was up (a pilot's or ground station's
    /// switch, left alone).
    pub fn offboard_yielded(&self) -> u64 {
        self.yielded
    }

    pub fn link(&self) -> &VehicleLink {
        &self.link
    }
}

fn is_set_mode(command: u32) -> bool {
    command == MavCmd::MAV_CMD_DO_SET_MODE as u32
}
