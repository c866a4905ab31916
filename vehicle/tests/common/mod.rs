//! A fake fixed-wing vehicle on its own UDP socket: streams PX4-like telemetry at 50 Hz and records
//! every message it receives.
#![allow(dead_code)] // each test file uses a different part

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use mavlink::{MavHeader, MavlinkReader};
use vehicle::dialect::*;

pub const SYSID: u8 = 1;
pub const COMPID: u8 = 1;
pub const PERIOD: Duration = Duration::from_millis(20);

pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 6 << 16,
        mavtype: MavType::MAV_TYPE_FIXED_WING,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

pub fn attitude(t: u32) -> MavMessage {
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: t,
        roll: 0.1,
        pitch: 0.05,
        yaw: 1.5,
        rollspeed: 0.01,
        pitchspeed: 0.02,
        yawspeed: 0.03,
    })
}

pub fn local_position(t: u32) -> MavMessage {
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: t,
        x: 100.0,
        y: -50.0,
        z: -120.0,
        vx: 15.0,
        vy: 5.0,
        vz: -1.0,
    })
}

pub fn global_position(t: u32) -> MavMessage {
    MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        time_boot_ms: t,
        lat: 473_977_420,
        lon: 85_455_940,
        alt: 608_000,
        relative_alt: 120_000,
        vx: 1500,
        vy: 500,
        vz: -100,
        hdg: 1843,
    })
}

pub fn encode(sysid: u8, msg: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::new();
    let header = MavHeader { system_id: sysid.into(), component_id: COMPID, sequence: 0 };
    mavlink::write_v2_msg(&mut buf, header, msg).unwrap();
    buf
}

pub struct FakeVehicle {
    socket: Arc<UdpSocket>,
    pub addr: SocketAddr,
    target: Arc<Mutex<Option<SocketAddr>>>,
    streaming: Arc<AtomicBool>,
    received: Arc<Mutex<Vec<(MavHeader, MavMessage)>>>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl FakeVehicle {
    /// Starts listening; telemetry flows once [`stream_to`](Self::stream_to) names the link's address.
    pub fn start() -> FakeVehicle {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        let addr = socket.local_addr().unwrap();
        let socket = Arc::new(socket);
        let target: Arc<Mutex<Option<SocketAddr>>> = Arc::default();
        let streaming = Arc::new(AtomicBool::new(true));
        let received: Arc<Mutex<Vec<(MavHeader, MavMessage)>>> = Arc::default();
        let stop: Arc<AtomicBool> = Arc::default();

        let rx = {
            let (socket, received, stop) = (socket.clone(), received.clone(), stop.clone());
            thread::spawn(move || {
                let mut buf = [0u8; 2048];
                while !stop.load(Ordering::Relaxed) {
                    if let Ok((n, _)) = socket.recv_from(&mut buf) {
                        let mut reader = MavlinkReader::new(&buf[..n]);
                        while let Ok(m) = reader.read_any_message::<MavMessage>() {
                            received.lock().unwrap().push(m);
                        }
                    }
                }
            })
        };
        let tx = {
            let (socket, target, streaming, stop) = (socket.clone(), target.clone(), streaming.clone(), stop.clone());
            thread::spawn(move || {
                let start = Instant::now();
                while !stop.load(Ordering::Relaxed) {
                    let to = *target.lock().unwrap();
                    if let (Some(to), true) = (to, streaming.load(Ordering::Relaxed)) {
                        let t = start.elapsed().as_millis() as u32;
                        // Two frames in one datagram, as PX4 packs them, and two on their own.
                        let mut packed = encode(SYSID, &attitude(t));
                        packed.extend(encode(SYSID, &local_position(t)));
                        for d in [packed, encode(SYSID, &global_position(t)), encode(SYSID, &heartbeat())] {
                            let _ = socket.send_to(&d, to);
                        }
                    }
                    thread::sleep(PERIOD);
                }
            })
        };
        FakeVehicle { socket, addr, target, streaming, received, stop, threads: vec![rx, tx] }
    }

    pub fn stream_to(&self, addr: SocketAddr) {
        *self.target.lock().unwrap() = Some(addr);
    }

    pub fn set_streaming(&self, on: bool) {
        self.streaming.store(on, Ordering::Relaxed);
    }

    /// Sends raw bytes to the link, bypassing the stream.
    pub fn send_raw(&self, bytes: &[u8]) {
        let to = self.target.lock().unwrap().expect("stream_to first");
        self.socket.send_to(bytes, to).unwrap();
    }

    pub fn received(&self) -> Vec<(MavHeader, MavMessage)> {
        self.received.lock().unwrap().clone()
    }

    /// Waits up to `timeout` for a received message that `pick` accepts.
    pub fn wait_for<T>(&self, timeout: Duration, pick: impl Fn(&MavHeader, &MavMessage) -> Option<T>) -> Option<T> {
        wait_until(timeout, || self.received().iter().rev().find_map(|(h, m)| pick(h, m)))
    }
}

impl Drop for FakeVehicle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Polls `f` every 5 ms until it gives Some or `timeout` passes.
pub fn wait_until<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if Instant::now() > deadline {
            return None;
        }
        thread::sleep(Duration::from_millis(5));
    }
}

/// A link on a free loopback port talking to `fake`, with the given link timeout.
pub fn connect(fake: &FakeVehicle, link_timeout: Duration) -> vehicle::VehicleLink {
    let mut cfg = vehicle::LinkConfig::new("127.0.0.1:0".parse().unwrap(), fake.addr);
    cfg.link_timeout = link_timeout;
    let link = vehicle::VehicleLink::connect(cfg).unwrap();
    fake.stream_to(link.local_addr());
    link
}
