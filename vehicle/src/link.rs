//! The UDP link: a receiver thread keeps the newest state, a heartbeat thread announces us, and the
//! control loop reads and sends without ever waiting on the network.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, mpsc};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use mavlink::MavHeader;

use crate::commander::LinkStatus;
use crate::decode::decode_datagram;
use crate::dialect::MavMessage;
use crate::{LinkConfig, VehicleError, VehicleState, setpoint};

/// How often the receiver wakes up to notice that the link is being dropped.
const RECV_POLL: Duration = Duration::from_millis(50);
/// Larger than any UDP datagram, so nothing is ever truncated into a false "bad packet".
const RECV_BUF: usize = 65_536;

/// Counters of what the link has seen and sent, for logs and health checks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Datagrams received, of any content.
    pub datagrams: u64,
    /// Valid messages of our dialect from the target vehicle.
    pub messages: u64,
    /// Datagrams that were not clean MAVLink (garbage, truncation, CRC or payload errors).
    pub bad_packets: u64,
    /// Well-formed frames of messages our dialect does not know; skipped.
    pub unknown_messages: u64,
    /// Valid messages from another system or component than the target; ignored.
    pub foreign_messages: u64,
    /// Socket errors while receiving.
    pub recv_errors: u64,
    /// Messages sent.
    pub sent: u64,
    /// Messages that the socket refused to send.
    pub send_errors: u64,
}

/// The receiver's output, and a condition variable rung on every state update (for lockstep waits).
#[derive(Default)]
struct Shared {
    received: Mutex<Received>,
    updated: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Received> {
        // The receiver never panics while holding the lock, but a poisoned state is still usable.
        self.received.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[derive(Default)]
struct Received {
    state: VehicleState,
    last_heard: Option<Instant>,
    stats: LinkStats,
}

/// Encodes and sends our messages; shared by the control loop and the heartbeat thread.
struct Sender {
    socket: Arc<UdpSocket>,
    to: SocketAddr,
    sysid: u8,
    compid: u8,
    sequence: AtomicU8,
    started: Instant,
    sent: AtomicU64,
    send_errors: AtomicU64,
}

impl Sender {
    fn send(&self, msg: &MavMessage) -> Result<(), VehicleError> {
        let header = MavHeader {
            system_id: self.sysid.into(),
            component_id: self.compid,
            sequence: self.sequence.fetch_add(1, Ordering::Relaxed),
        };
        let mut frame = Vec::with_capacity(mavlink::consts::MAX_FRAME_SIZE);
        mavlink::write_v2_msg(&mut frame, header, msg).map_err(|e| VehicleError::Encode(e.to_string()))?;
        match self.socket.send_to(&frame, self.to) {
            Ok(_) => {
                self.sent.fetch_add(1, Ordering::Relaxed);
                Ok(())
            }
            Err(source) => {
                self.send_errors.fetch_add(1, Ordering::Relaxed);
                Err(VehicleError::Send { addr: self.to, source })
            }
        }
    }

    /// Our own boot clock for time_boot_ms fields (wraps after 49 days, as MAVLink's does).
    fn time_boot_ms(&self) -> u32 {
        self.started.elapsed().as_millis() as u32
    }
}

/// A MAVLink link to one vehicle. Dropping it stops its threads.
///
/// Our HEARTBEAT (see [`setpoint::heartbeat`]) goes out once at connect and then every
/// `heartbeat_interval` from a background thread, so it keeps flowing however irregular the control loop
/// is. Telemetry is accepted only from `target_sysid`/`target_compid`, from whatever address it comes
/// (a vehicle may send from another port than the one it listens on); everything we send goes to
/// `cfg.vehicle`.
pub struct VehicleLink {
    cfg: LinkConfig,
    local_addr: SocketAddr,
    shared: Arc<Shared>,
    sender: Arc<Sender>,
    stop: Arc<AtomicBool>,
    // Dropping this wakes the heartbeat thread at once.
    heartbeat_stop: Option<mpsc::Sender<()>>,
    threads: Vec<JoinHandle<()>>,
}

impl VehicleLink {
    /// Binds the UDP socket and starts the receiver and heartbeat threads.
    pub fn connect(cfg: LinkConfig) -> Result<VehicleLink, VehicleError> {
        cfg.validate()?;
        let socket = UdpSocket::bind(cfg.bind).map_err(|source| VehicleError::Bind { addr: cfg.bind, source })?;
        socket.set_read_timeout(Some(RECV_POLL)).map_err(|source| VehicleError::Bind { addr: cfg.bind, source })?;
        let local_addr = socket.local_addr().map_err(|source| VehicleError::Bind { addr: cfg.bind, source })?;
        let socket = Arc::new(socket);

        let sender = Arc::new(Sender {
            socket: socket.clone(),
            to: cfg.vehicle,
            sysid: cfg.our_sysid,
            compid: cfg.our_compid,
            sequence: AtomicU8::new(0),
            started: Instant::now(),
            sent: AtomicU64::new(0),
            send_errors: AtomicU64::new(0),
        });
        let mut link = VehicleLink {
            cfg,
            local_addr,
            shared: Arc::default(),
            sender,
            stop: Arc::default(),
            heartbeat_stop: None,
            threads: Vec::new(),
        };

        let (shared, stop, target) =
            (link.shared.clone(), link.stop.clone(), (link.cfg.target_sysid, link.cfg.target_compid));
        link.spawn("vehicle-rx", move || receive_loop(&socket, &shared, &stop, target))?;

        let (tx, rx) = mpsc::channel::<()>();
        link.heartbeat_stop = Some(tx);
        let (sender, interval) = (link.sender.clone(), link.cfg.heartbeat_interval);
        link.spawn("vehicle-heartbeat", move || {
            loop {
                // A failed send is counted in the stats; the next beat simply tries again.
                let _ = sender.send(&setpoint::heartbeat());
                if !matches!(rx.recv_timeout(interval), Err(mpsc::RecvTimeoutError::Timeout)) {
                    break;
                }
            }
        })?;
        Ok(link)
    }

    fn spawn(&mut self, name: &'static str, f: impl FnOnce() + Send + 'static) -> Result<(), VehicleError> {
        let handle = thread::Builder::new()
            .name(name.into())
            .spawn(f)
            .map_err(|source| VehicleError::Thread { what: name, source })?;
        self.threads.push(handle);
        Ok(())
    }

    pub fn config(&self) -> &LinkConfig {
        &self.cfg
    }

    /// The address we actually bound (useful when `bind` asked for port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// A copy of the newest state; cheap, and never waits on the network.
    pub fn state(&self) -> VehicleState {
        self.lock().state
    }

    pub fn stats(&self) -> LinkStats {
        let mut stats = self.lock().stats;
        stats.sent = self.sender.sent.load(Ordering::Relaxed);
        stats.send_errors = self.sender.send_errors.load(Ordering::Relaxed);
        stats
    }

    /// Time since the last valid message from the vehicle; None if it has never been heard.
    pub fn time_since_heard(&self) -> Option<Duration> {
        self.lock().last_heard.map(|t| t.elapsed())
    }

    /// False when nothing valid has come from the vehicle for `link_timeout` (or ever).
    pub fn link_alive(&self) -> bool {
        self.time_since_heard().is_some_and(|age| age < self.cfg.link_timeout)
    }

    /// Commands a roll angle (rad, right wing down positive) with pitch 0 as SET_ATTITUDE_TARGET.
    ///
    /// The yaw in the quaternion is the vehicle's current yaw from ATTITUDE when that is younger than
    /// `link_timeout`, else 0; see [`setpoint::attitude_target`] for why and why it does not change the
    /// commanded roll. A non-finite roll is an error and nothing is sent.
    pub fn send_roll_setpoint(&self, roll_rad: f64) -> Result<(), VehicleError> {
        let yaw = self.state().attitude.filter(|a| a.age() < self.cfg.link_timeout).map_or(0.0, |a| a.value.yaw);
        let msg = setpoint::attitude_target(
            roll_rad,
            yaw,
            self.cfg.thrust,
            self.sender.time_boot_ms(),
            self.cfg.target_sysid,
            self.cfg.target_compid,
        )?;
        self.sender.send(&msg)
    }

    /// Sends one HEARTBEAT now, in addition to the background ones.
    pub fn send_heartbeat(&self) -> Result<(), VehicleError> {
        self.sender.send(&setpoint::heartbeat())
    }

    /// Asks the vehicle to switch to PX4's OFFBOARD mode (COMMAND_LONG MAV_CMD_DO_SET_MODE, base mode
    /// custom, main mode 6). The JSBSim plant may not need this; a real PX4 does. Confirm the switch with
    /// [`Heartbeat::is_offboard`](crate::Heartbeat::is_offboard); the COMMAND_ACK is not waited for.
    ///
    /// What a real PX4 needs first:
    /// * A stream of setpoints (here: [`send_roll_setpoint`](Self::send_roll_setpoint) every control step)
    ///   faster than 2 Hz, already running for about a second before the switch; PX4 refuses OFFBOARD
    ///   without it, and leaves OFFBOARD for its failsafe (`COM_OBL_RC_ACT`) if the stream stops for
    ///   `COM_OF_LOSS_T`.
    /// * Armed and flying: this crate neither arms nor takes off. Take off in a normal mode (e.g. Takeoff
    ///   or Mission), then switch to OFFBOARD in the air.
    /// * A valid position estimate, and a MAVLink instance on this UDP link (`MAV_n_CONFIG`, mode
    ///   Onboard) streaming ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT at the control rate.
    /// * `target_sysid` equal to the aircraft's `MAV_SYS_ID` (distinct per aircraft in a flock).
    pub fn set_offboard(&self) -> Result<(), VehicleError> {
        self.sender.send(&setpoint::set_offboard_command(self.cfg.target_sysid, self.cfg.target_compid))
    }

    /// Blocks until ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT have all arrived stamped later
    /// than `time_boot_ms`, or `timeout` passes (None). This is for the plant's lockstep mode (send a
    /// setpoint, wait for the state of the next step); a free-running control loop uses
    /// [`state`](Self::state), which never waits.
    pub fn wait_newer_than(&self, time_boot_ms: u32, timeout: Duration) -> Option<VehicleState> {
        let newer = |s: &VehicleState| {
            s.attitude.is_some_and(|p| p.value.time_boot_ms > time_boot_ms)
                && s.local.is_some_and(|p| p.value.time_boot_ms > time_boot_ms)
                && s.global.is_some_and(|p| p.value.time_boot_ms > time_boot_ms)
        };
        let guard = self.lock();
        let (guard, _) = self
            .shared
            .updated
            .wait_timeout_while(guard, timeout, |r| !newer(&r.state))
            .unwrap_or_else(|e| e.into_inner());
        newer(&guard.state).then_some(guard.state)
    }

    fn lock(&self) -> MutexGuard<'_, Received> {
        self.shared.lock()
    }
}

impl LinkStatus for VehicleLink {
    fn link_alive(&self) -> bool {
        VehicleLink::link_alive(self)
    }
}

impl Drop for VehicleLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.heartbeat_stop.take();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

fn receive_loop(socket: &UdpSocket, shared: &Shared, stop: &AtomicBool, target: (u8, u8)) {
    let mut buf = vec![0u8; RECV_BUF];
    while !stop.load(Ordering::Relaxed) {
        let n = match socket.recv_from(&mut buf) {
            Ok((n, _from)) => n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => {
                continue;
            }
            Err(_) => {
                // E.g. ICMP port unreachable reported on some platforms; count, and do not spin.
                shared.lock().stats.recv_errors += 1;
                thread::sleep(Duration::from_millis(10));
                continue;
            }
        };
        // Decode outside the lock so the control loop is never held up by parsing.
        let decoded = decode_datagram(&buf[..n]);
        let now = Instant::now();
        let mut r = shared.lock();
        r.stats.datagrams += 1;
        r.stats.bad_packets += u64::from(decoded.bad);
        r.stats.unknown_messages += decoded.unknown as u64;
        for (header, msg) in &decoded.messages {
            if (header.system_id, header.component_id) != (u32::from(target.0), target.1) {
                r.stats.foreign_messages += 1;
                continue;
            }
            r.stats.messages += 1;
            r.last_heard = Some(now);
            r.state.apply(msg, now);
        }
        drop(r);
        if !decoded.messages.is_empty() {
            shared.updated.notify_all();
        }
    }
}
