//! `Pilot::engage_offboard` against a fake autopilot that keeps PX4's rule: setpoints must
//! stream before the mode command, the switch shows in HEARTBEAT; one that refuses, and one
//! that never answers.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use mavlink::{MavHeader, MavlinkReader};
use vehicle::dialect::*;
use vehicle::{Handshake, LinkConfig, Pilot, VehicleError};

#[derive(Clone, Copy, PartialEq)]
enum Answer {
    /// Accept while setpoints are younger than 1 s, switch, say so in HEARTBEAT.
    Px4,
    Deny,
    Silent,
}

#[derive(Default)]
struct Seen {
    /// Setpoints received before the first mode command, and mode commands.
    setpoints_before_command: usize,
    commands: usize,
}

struct FakeAutopilot {
    addr: std::net::SocketAddr,
    seen: Arc<Mutex<Seen>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

fn frame(msg: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::new();
    mavlink::write_v2_msg(&mut buf, MavHeader { system_id: 1, component_id: 1, sequence: 0 }, msg).unwrap();
    buf
}

impl FakeAutopilot {
    fn start(answer: Answer) -> FakeAutopilot {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket.set_read_timeout(Some(Duration::from_millis(10))).unwrap();
        let addr = socket.local_addr().unwrap();
        let seen: Arc<Mutex<Seen>> = Arc::default();
        let stop: Arc<AtomicBool> = Arc::default();
        let (seen2, stop2) = (seen.clone(), stop.clone());
        let thread = thread::spawn(move || {
            let start = Instant::now();
            let (mut peer, mut offboard, mut last_sp, mut last_tx) = (None, false, None::<Instant>, Instant::now());
            let mut buf = [0u8; 2048];
            while !stop2.load(Ordering::Relaxed) {
                if let Ok((n, from)) = socket.recv_from(&mut buf) {
                    peer = Some(from);
                    let mut reader = MavlinkReader::new(&buf[..n]);
                    while let Ok((_, m)) = reader.read_any_message::<MavMessage>() {
                        let mut s = seen2.lock().unwrap();
                        match m {
                            MavMessage::SET_ATTITUDE_TARGET(_) => {
                                last_sp = Some(Instant::now());
                                if s.commands == 0 {
                                    s.setpoints_before_command += 1;
                                }
                            }
                            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => {
                                s.commands += 1;
                                let fresh = last_sp.is_some_and(|t| t.elapsed() < Duration::from_secs(1));
                                let result = match answer {
                                    Answer::Silent => continue,
                                    Answer::Deny => MavResult::MAV_RESULT_DENIED,
                                    Answer::Px4 if fresh && c.param2 == 6.0 => {
                                        offboard = true;
                                        MavResult::MAV_RESULT_ACCEPTED
                                    }
                                    Answer::Px4 => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                                };
                                let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command: c.command, result });
                                let _ = socket.send_to(&frame(&ack), from);
                                last_tx = Instant::now() - Duration::from_secs(1); // heartbeat now
                            }
                            _ => {}
                        }
                    }
                }
                let Some(to) = peer else { continue };
                if last_tx.elapsed() >= Duration::from_millis(20) {
                    last_tx = Instant::now();
                    let t = start.elapsed().as_millis() as u32;
                    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                        custom_mode: if offboard { 6 << 16 } else { 2 << 16 },
                        mavtype: MavType::MAV_TYPE_FIXED_WING,
                        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                            | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
                        system_status: MavState::MAV_STATE_ACTIVE,
                        mavlink_version: 3,
                    });
                    let att = MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: t, ..Default::default() });
                    let lpn = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                        time_boot_ms: t,
                        ..Default::default()
                    });
                    for m in [hb, att, lpn] {
                        let _ = socket.send_to(&frame(&m), to);
                    }
                }
            }
        });
        FakeAutopilot { addr, seen, stop, thread: Some(thread) }
    }
}

impl Drop for FakeAutopilot {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn pilot(fake: &FakeAutopilot) -> Pilot {
    let cfg = LinkConfig::new("127.0.0.1:0".parse().unwrap(), fake.addr);
    Pilot::connect(cfg, None, vehicle::STREAM_INTERVAL).unwrap()
}

fn quick(attempts: u32) -> Handshake {
    Handshake {
        warmup: Duration::from_millis(500),
        confirm: Duration::from_millis(300),
        attempts,
        ..Handshake::default()
    }
}

#[test]
fn setpoints_stream_first_then_the_mode_command_confirmed_from_heartbeat() {
    let fake = FakeAutopilot::start(Answer::Px4);
    let mut p = pilot(&fake);
    let e = p.engage_offboard(quick(3), false).unwrap();
    assert_eq!(e.attempts, 1, "{e:?}");
    assert!(e.took >= Duration::from_millis(500), "the warm-up ran first: {e:?}");
    assert!(p.in_offboard());
    let seen = fake.seen.lock().unwrap();
    // 0.5 s at 10 Hz.
    assert!(seen.setpoints_before_command >= 4, "{} setpoints before the command", seen.setpoints_before_command);
    assert_eq!(seen.commands, 1);
}

#[test]
fn a_refusal_is_a_clear_error_at_once() {
    let fake = FakeAutopilot::start(Answer::Deny);
    let mut p = pilot(&fake);
    let err = p.engage_offboard(quick(5), false).unwrap_err();
    assert!(matches!(err, VehicleError::OffboardRefused { result: "DENIED", .. }), "{err}");
    assert!(err.to_string().contains("refused OFFBOARD"), "{err}");
    assert_eq!(fake.seen.lock().unwrap().commands, 1, "no retry after DENIED");
    assert!(!p.in_offboard());
}

#[test]
fn an_unconfirmed_command_is_retried_a_bounded_number_of_times() {
    let fake = FakeAutopilot::start(Answer::Silent);
    let mut p = pilot(&fake);
    let since = Instant::now();
    let err = p.engage_offboard(quick(3), false).unwrap_err();
    assert!(matches!(err, VehicleError::OffboardNotConfirmed { attempts: 3, .. }), "{err}");
    assert_eq!(fake.seen.lock().unwrap().commands, 3);
    // Warm-up 0.5 s + 3 x 0.3 s, with room for a slow machine.
    assert!(since.elapsed() < Duration::from_secs(5), "{:?}", since.elapsed());
}
