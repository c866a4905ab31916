//! A control loop's hold on one aircraft: it decides a roll once per control period, but
//! the setpoint must keep flowing between decisions (PX4 leaves OFFBOARD when setpoints stop
//! for `COM_OF_LOSS_T`, 0.5 s by default, and wants more than 2 Hz), and a lost link must
//! turn into wings level within the link timeout, not at the next decision.

use crate::geo::GeoPoint;
use crate::{LinkConfig, Planar, RollCommander, VehicleError, VehicleLink};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How often the held setpoint is sent again between decisions (wall time, before any
/// speed-up): 10 Hz, well above PX4's 2 Hz.
pub const STREAM_INTERVAL: Duration = Duration::from_millis(100);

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
    /// Lockstep: the time stamp of the state `wait_next` returned last.
    seen_ms: Option<u32>,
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
            seen_ms: None,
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

    /// Lockstep (a plant that advances one step per setpoint): the state after the last
    /// setpoint, i.e. newer than the one this returned before (the first call: the first).
    pub fn wait_next(&mut self, timeout: Duration) -> Result<Planar, VehicleError> {
        let not_heard = VehicleError::NotHeard { addr: self.link.config().vehicle, waited: timeout };
        let state = match self.seen_ms {
            None => {
                self.wait_heard(timeout)?;
                self.link.state()
            }
            Some(t) => self.link.wait_newer_than(t, timeout).ok_or(not_heard)?,
        };
        self.seen_ms = state.attitude.map(|a| a.value.time_boot_ms);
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
        self.link.send_roll_setpoint(self.flown)?;
        Ok(self.flown)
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

    pub fn link(&self) -> &VehicleLink {
        &self.link
    }
}
